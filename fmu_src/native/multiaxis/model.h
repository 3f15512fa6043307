/* The M-port PO/PC over the 3 axes of a haptic device in C99: the model hooks of native_model.h.
 *
 * A line-for-line mirror of fmu_src/tdpa_multiaxis_core.py (that module's docstring gives the
 * equations, the two PO modes and the sign convention) for M = 3. Same operations in the same
 * order, so with IEEE doubles, round-to-nearest and no contraction (-ffp-contract=off) every
 * result is the same double as CPython's; tests/fmus/test_multiaxis_native.py holds the two
 * bit-equal. po_step() is the core's _summed_step over a group of axes: all three (summed PO) or
 * each axis alone (per-axis PO: over one axis it is the one-port core's passivity_step, the core's
 * M = 1 identity, which the core's tests hold). The structs ModelInputs, ModelParams, ModelState
 * and ModelOutputs come from the generated model_table.h; the state's per-PO arrays use entry 0
 * only with the summed PO.
 */
#ifndef MULTIAXIS_MODEL_H
#define MULTIAXIS_MODEL_H

#include "native_model.h"

#define MULTIAXIS_N_AXES 3
#define MULTIAXIS_PO_SUMMED 0
#define MULTIAXIS_PO_PER_AXIS 1
/* the one-port core's constants */
#define MULTIAXIS_PAIRING_PAPER 0
#define MULTIAXIS_RESET_ZERO 0
#define MULTIAXIS_RESET_SIGNAL_F_VE 0
#define MULTIAXIS_RESET_AFTER_UPDATE 0
#define MULTIAXIS_RESET_BEFORE_UPDATE 1
/* |input| above this is refused (the one-port core's INPUT_LIMIT) */
#define MULTIAXIS_INPUT_LIMIT 1.0e100

#endif
