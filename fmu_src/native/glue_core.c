/* The model-independent part of the glue that neither FMI version owns: the generated tables,
 * default parameters, the parameter ranges, messages worded as the Python core words them, and
 * the communication step both glues take. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_state.h"
#include "native_model.h"

/* the tables of model_table.h, instantiated once (constant: nothing here is written at run time) */
const VariableInfo MODEL_VARIABLES[MODEL_N_VARIABLES] = MODEL_VARIABLE_TABLE;
const ParameterRule MODEL_PARAMETERS[MODEL_N_PARAMETERS] = MODEL_PARAMETER_TABLE;
const FieldInfo MODEL_INPUT_FIELDS[MODEL_N_INPUT_FIELDS] = MODEL_INPUT_FIELD_TABLE;
const FieldInfo MODEL_STATE_FIELDS[MODEL_N_STATE_FIELDS] = MODEL_STATE_FIELD_TABLE;
const FieldInfo MODEL_OUTPUT_FIELDS[MODEL_N_OUTPUT_FIELDS] = MODEL_OUTPUT_FIELD_TABLE;

void glue_default_params(ModelParams *p) {
    static const ModelParams defaults = MODEL_DEFAULT_PARAMS;
    *p = defaults;
}

int model_refuse(ModelError *err, const char *what, const char *name, double value, int is_integer,
                 const char *requirement) {
    err->what = what;
    err->name = name;
    err->value = value;
    err->is_integer = is_integer;
    err->requirement = requirement;
    return 1;
}

/* The checks of the core's ParamSpec.check for one parameter, in its order: a Real must be finite,
 * then at least its minimum, then at most its maximum; an Integer is in its range (Booleans are
 * 0 or 1 by construction: the glue stores them so). */
static int check_parameter(const ParameterRule *r, const ModelParams *p, ModelError *err) {
    const char *base = (const char *)p + r->offset;
    double x;
    int integer = r->kind != 'R';
    if (r->kind == 'B') return 0;
    if (integer) {
        int i;
        memcpy(&i, base, sizeof i);
        x = (double)i;
    } else {
        memcpy(&x, base, sizeof x);
        if (!isfinite(x)) return model_refuse(err, "parameter", r->name, x, 0, r->not_finite);
    }
    if (r->has_min && (r->strict_min ? !(x > r->min) : !(x >= r->min)))
        return model_refuse(err, "parameter", r->name, x, integer, r->below);
    if (r->has_max && !(x <= r->max)) return model_refuse(err, "parameter", r->name, x, integer, r->above);
    return 0;
}

int glue_validate(const ModelParams *p, ModelError *err) {
    size_t i;
    for (i = 0; i < MODEL_N_PARAMETERS; i++)
        if (check_parameter(&MODEL_PARAMETERS[i], p, err)) return 1;
    return model_validate(p, err);
}

/* Python's repr() of a float: the shortest digits that read back as x, fixed notation for
 * decimal exponents -4..15, else d.ddde+XX */
void glue_repr(double x, char *buf, size_t size) {
    char tmp[40], digits[24], *out = buf;
    const char *s;
    int prec, nd = 0, exp10, neg, i;
    size_t left = size;

    if (x != x) {
        snprintf(buf, size, "nan");
        return;
    }
    if (x > DBL_MAX || x < -DBL_MAX) {
        snprintf(buf, size, x > 0 ? "inf" : "-inf");
        return;
    }
    for (prec = 1; prec <= 17; prec++) {
        snprintf(tmp, sizeof tmp, "%.*e", prec - 1, x);
        if (strtod(tmp, NULL) == x) break;
    }
    s = tmp;
    neg = *s == '-';
    if (neg) s++;
    while (*s && *s != 'e' && nd < (int)sizeof digits - 1) {
        if (*s >= '0' && *s <= '9') digits[nd++] = *s;
        s++;
    }
    exp10 = *s == 'e' ? atoi(s + 1) : 0;
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    digits[nd] = '\0';

#define EMIT(c)                   \
    do {                          \
        if (left > 1) {           \
            *out++ = (c);         \
            left--;               \
        }                         \
    } while (0)
    if (neg) EMIT('-');
    if (exp10 >= -4 && exp10 < 16) {
        if (exp10 >= 0) {
            for (i = 0; i <= exp10; i++) EMIT(i < nd ? digits[i] : '0');
            EMIT('.');
            if (nd > exp10 + 1)
                for (i = exp10 + 1; i < nd; i++) EMIT(digits[i]);
            else
                EMIT('0');
        } else {
            EMIT('0');
            EMIT('.');
            for (i = 0; i < -exp10 - 1; i++) EMIT('0');
            for (i = 0; i < nd; i++) EMIT(digits[i]);
        }
        *out = '\0';
    } else {
        EMIT(digits[0]);
        if (nd > 1) {
            EMIT('.');
            for (i = 1; i < nd; i++) EMIT(digits[i]);
        }
        *out = '\0';
        snprintf(out, left, "e%c%02d", exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
    }
#undef EMIT
}

void glue_format_error(const ModelError *err, char *buf, size_t size) {
    char value[48];
    if (err->is_integer)
        snprintf(value, sizeof value, "%d", (int)err->value);
    else
        glue_repr(err->value, value, sizeof value);
    if (strcmp(err->what, "parameter") == 0)
        snprintf(buf, size, "parameter %s = %s is invalid: %s", err->name, value, err->requirement);
    else
        snprintf(buf, size, "%s %s = %s %s; %s", err->what, err->name, value, err->requirement, MODEL_UNCHANGED);
}

int glue_step_time_differs(const Snapshot *s, const char *function, double t, char *message, size_t size) {
    char t_given[48], t_own[48];
    const double scale = fabs(s->time) > 1.0 ? fabs(s->time) : 1.0;
    if (fabs(t - s->time) <= 1e-9 * scale) return 0;
    glue_repr(t, t_given, sizeof t_given);
    glue_repr(s->time, t_own, sizeof t_own);
    snprintf(message, size, "%s: %s refused: currentCommunicationPoint = %s s but the instance's time is %s s (its "
             "start time plus the steps taken); nothing was changed", MODEL_IDENTIFIER, function, t_given, t_own);
    return 1;
}

int glue_step_whole(Snapshot *s, int *warned, double t, double h, char *message, size_t size) {
    ModelOutputs out;
    ModelError err;
    char why[512], text[48];
    /* in place: a model writes next only once the step is accepted, after reading all of s (so no
     * copy of a state that may hold long delay lines) */
    if (model_step(&s->active, &s->d.state, &s->d.in, h, &s->d.state, &out, &err)) {
        /* a discard: the state is untouched and the host may retry with good inputs */
        glue_format_error(&err, why, sizeof why);
        glue_repr(t, text, sizeof text);
        snprintf(message, size, "%s step at t = %s s refused: %s", MODEL_IDENTIFIER, text, why);
        return GLUE_STEP_REFUSED;
    }
    s->d.out = out;
    s->time = t + h;
    if (MODEL_NOMINAL_STEP > 0.0 && !*warned &&
        (MODEL_STEP_WARNING_ABOVE ? h > MODEL_NOMINAL_STEP
                                  : !(fabs(h - MODEL_NOMINAL_STEP) <= 1e-9 * MODEL_NOMINAL_STEP))) {
        *warned = 1;
        glue_repr(h, text, sizeof text);
        snprintf(message, size, "%s: communication step size %s s %s (warned once)", MODEL_IDENTIFIER, text,
                 MODEL_STEP_WARNING);
        return GLUE_STEP_WARNED;
    }
    return GLUE_STEP_TAKEN;
}
