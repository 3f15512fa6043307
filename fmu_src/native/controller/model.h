/* The PO/PC with the Kim & Hannaford reset heuristic in C99: the constants of
 * fmu_src/tdpa_passivity_core.py and its step.
 *
 * A line-for-line mirror of that module (its docstring gives the equations and the sign
 * convention). Same operations in the same order, so with IEEE doubles, round-to-nearest and no
 * contraction (-ffp-contract=off) every result is the same double as CPython's;
 * tests/test_native_controller.py holds the two bit-equal. The parameters, state, inputs and
 * outputs (ModelParams, ModelState, ModelInputs, ModelOutputs) and the parameters' defaults and
 * ranges are generated from the core's tables into model_table.h; no FMI here.
 */
#ifndef PASSIVITY_MODEL_H
#define PASSIVITY_MODEL_H

#include "native_model.h"

#define PASSIVITY_PAIRING_PAPER 0
#define PASSIVITY_PAIRING_HELD 1
#define PASSIVITY_RESET_ZERO 0
#define PASSIVITY_RESET_CREDIT_ONLY 1
#define PASSIVITY_RESET_SIGNAL_F_VE 0
#define PASSIVITY_RESET_SIGNAL_F_VE_PLUS_F_HC 1
#define PASSIVITY_RESET_AFTER_UPDATE 0
#define PASSIVITY_RESET_BEFORE_UPDATE 1
/* |input| above this is refused (the core's INPUT_LIMIT) */
#define PASSIVITY_INPUT_LIMIT 1.0e100

/* passivity_step(): one sample; 0 and *next, *out written, or 1 with *err set and nothing
 * written. *state is never modified (next may alias state: it is written last). */
int passivity_step(const ModelParams *p, const ModelState *state, double v, double f_ve, double f_hc, double dt,
                   double f_reset_noise, ModelState *next, ModelOutputs *out, ModelError *err);

#endif
