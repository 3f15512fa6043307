/* The gain of gain_table.py: the model hooks of native_model.h (fmu_src/native/), nothing else.
 * y = clip(s k 2^exponent u, -y_max, y_max), s = -1 when invert; y_integral = sum y dt. */
#include <math.h>
#include <string.h>

#include "native_model.h"

int model_validate(const ModelParams *p, ModelError *err) {
    (void)p; /* the table's ranges are all */
    (void)err;
    return 0;
}

void model_initial_state(const ModelParams *p, ModelState *s) {
    (void)p;
    memset(s, 0, sizeof *s);
}

void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    (void)p;
    out->y = 0.0;
    out->y_integral = s->y_integral;
    out->steps = (int)s->steps;
    out->saturated = s->saturated;
}

int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    double y, integral;
    int saturated;
    long long steps = s->steps + 1;
    if (!isfinite(in->u)) return model_refuse(err, "input", "u", in->u, 0, "is not a finite number");
    y = ldexp(p->invert ? -p->k : p->k, p->exponent) * in->u;
    saturated = y > p->y_max || y < -p->y_max;
    y = y > p->y_max ? p->y_max : (y < -p->y_max ? -p->y_max : y);
    integral = s->y_integral + y * dt;
    if (!isfinite(integral)) return model_refuse(err, "result", "y_integral", integral, 0, "would result from these inputs");
    out->y = y;
    out->y_integral = integral;
    out->steps = (int)steps;
    out->saturated = saturated;
    next->y_integral = integral;
    next->steps = steps;
    next->saturated = saturated;
    return 0;
}

const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    if (s->steps < 0 || out->steps < 0) return "it holds a negative step count";
    return NULL;
}
