/* One axis of the Excalibur haptic device with hand, haptic controller and virtual wall in C99:
 * the constants of fmu_src/tdpa_excalibur_core.py and its step.
 *
 * A line-for-line mirror of that module (its docstring gives the equations and the sign
 * convention). Same operations in the same order and the same libm calls (tanh, exp, sqrt, pow),
 * so with IEEE doubles, round-to-nearest and no contraction (-ffp-contract=off) every result is
 * the same double as CPython's; tests/fmus/test_native_plant_model.py holds the two bit-equal. The
 * parameters, state, inputs and outputs (ModelParams, ModelState, ModelInputs, ModelOutputs) and
 * the parameters' defaults and ranges are generated from the core's tables into model_table.h;
 * no FMI here.
 */
#ifndef EXCALIBUR_MODEL_H
#define EXCALIBUR_MODEL_H

#include "native_model.h"

/* the core's MAX_DELAY_SAMPLES (the length of ModelState.f_pending) and RK4_STABLE_RADIUS */
#define EXCALIBUR_MAX_DELAY_SAMPLES 1000
#define EXCALIBUR_RK4_STABLE_RADIUS 2.5
/* the adapter's DEFAULT_STEP: the step the initial measured velocity assumes */
#define EXCALIBUR_DEFAULT_STEP 0.001

/* initial_state(p, h) */
void excalibur_initial_state(const ModelParams *p, double h, ModelState *s);
/* outputs_of(p, s) */
void excalibur_outputs_of(const ModelParams *p, const ModelState *s, ModelOutputs *out);
/* max_step_size(p) [s] */
double excalibur_max_step_size(const ModelParams *p);
/* plant_step(): 0 and *next, *out written; or 1, *err set and nothing written. *s is never
 * modified (next may alias s: it is written last, after every check). */
int excalibur_step(const ModelParams *p, const ModelState *s, double f_cmd, double h, ModelState *next,
                   ModelOutputs *out, ModelError *err);

#endif
