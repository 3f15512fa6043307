/* The three axes of the Excalibur haptic device with a hand in 3-D, a haptic controller and a
 * virtual environment of axis-aligned stiff blocks in C99: the model hooks of native_model.h.
 *
 * A line-for-line mirror of fmu_src/tdpa_excalibur3_core.py (its docstring gives the equations,
 * the nearest-face contact model and the sign convention), built on the one-axis plant's own C
 * model as that module is built on tdpa_excalibur_core.py: blocks.c includes
 * fmu_src/native/plant/model.c (in sources/ as excalibur_model.c, with its header model.h) on the
 * one-axis structs AxisInputs, AxisParams, AxisState, AxisOutputs of the generated
 * excalibur_table.h, and steps each axis with excalibur_step() with the wall switched off. Same
 * operations in the same order, so with IEEE doubles, round-to-nearest and no contraction
 * (-ffp-contract=off) every result is the same double as CPython's;
 * tests/fmus/test_blocks_native.py holds the two bit-equal. The 3-axis structs come from
 * model_table.h: the one-axis state's fields as arrays of one entry per axis, a delay line per
 * axis, one sample count.
 */
#ifndef BLOCKS_MODEL_H
#define BLOCKS_MODEL_H

#include "native_model.h"

#define BLOCKS_N_AXES 3
#define BLOCKS_N_BLOCKS 2
/* the one-axis core's MAX_NOISE_SEED: each axis's seed is (noise_seed + axis) modulo this + 1 */
#define BLOCKS_MAX_NOISE_SEED 2147483647LL
/* the adapter's DEFAULT_STEP: the step the initial measured velocity assumes */
#define BLOCKS_DEFAULT_STEP 0.001

#endif
