/* One side of the two-port TDPA of a delayed channel in C99: the model hooks of native_model.h.
 *
 * A line-for-line mirror of fmu_src/tdpa_twoport_core.py (that module's docstring gives the
 * equations and the power convention). Same operations in the same order, so with IEEE doubles,
 * round-to-nearest and no contraction every result is the same double as CPython's. The structs
 * ModelInputs, ModelParams, ModelState and ModelOutputs come from the generated model_table.h.
 */
#ifndef TWOPORT_MODEL_H
#define TWOPORT_MODEL_H

#include "native_model.h"

#define TWOPORT_SIDE_MASTER 0
#define TWOPORT_SIDE_SLAVE 1
/* |input| above this is refused (the one-port core's INPUT_LIMIT) */
#define TWOPORT_INPUT_LIMIT 1.0e100

#endif
