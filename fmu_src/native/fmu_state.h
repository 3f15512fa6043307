/* The FMU state of a native model: what an instance saves, and its serialised form.
 *
 * Serialised, a fixed little-endian layout that does not depend on the platform:
 *   0  8 bytes  MODEL_STATE_MAGIC
 *   8  u32      layout version (1)
 *  12  u32      total size in bytes, this header and the checksum included
 *  16  40 bytes the instantiation token (FMI 2: the GUID), NUL-padded
 *  56  ...      mode (i32), time (f64), then the fields of the model's tables: inputs, the
 *               parameters as set, the parameters accepted, state, outputs (Reals as IEEE 754
 *               binary64, Integers and Booleans as i32, 'L' fields as i64)
 * end-8 u64     FNV-1a 64 of every byte before it
 * The glue of each FMI version keeps its own modes (bit flags) and time in the Snapshot. */
#ifndef FMU_STATE_H
#define FMU_STATE_H

#include <stddef.h>

#include "native_model.h"

#define STATE_LAYOUT_VERSION 1u
#define STATE_TOKEN_BYTES 40

typedef struct {
    int mode;            /* the glue's FMI mode, one bit */
    double time;         /* s */
    ModelData d;         /* variables and model state */
    ModelParams active;  /* the parameters accepted when initialisation ended */
} Snapshot;

/* Writes the blob of *s into out (NULL: only counts); returns its size. */
size_t state_encode(const Snapshot *s, const char *token, unsigned char *out);

/* Decodes a blob into *s: 0 on success; else 1, *why says what is wrong and *s is untouched.
 * valid_modes: the mode bits an instance can be in; validated_modes: those in which the
 * accepted parameters must pass glue_validate. */
int state_decode(const unsigned char *data, size_t size, const char *token, int valid_modes, int validated_modes,
                 Snapshot *s, const char **why);

/* The communication step, the same in both FMI glues (glue_core.c). */
enum { GLUE_STEP_TAKEN = 0, GLUE_STEP_WARNED = 1, GLUE_STEP_REFUSED = 2 };

/* 0 when currentCommunicationPoint t is the instance's time (to 1e-9 relative); else 1, with the
 * refusal of `function` (fmi2DoStep, fmi3DoStep) in message. */
int glue_step_time_differs(const Snapshot *s, const char *function, double t, char *message, size_t size);

/* One model_step over the whole communication step h from t (FMI 2.0; FMI 3.0 for a model without
 * a fixed internal step): GLUE_STEP_TAKEN (state, outputs and time advanced), GLUE_STEP_WARNED
 * (taken; message: the model's step-size warning, given once per *warned), GLUE_STEP_REFUSED
 * (nothing changed; message: the model's reason). */
int glue_step_whole(Snapshot *s, int *warned, double t, double h, char *message, size_t size);

#endif
