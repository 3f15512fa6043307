/* The PO/PC with the Kim & Hannaford reset heuristic: see passivity_model.h.
 * Each block below names the lines of tdpa_passivity_core.py it mirrors. */
#include "passivity_model.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void passivity_default_params(PassivityParams *p) {
    /* PassivityParams' defaults */
    p->pc_enabled = 1;
    p->reset_enabled = 0;
    p->eps = 0.2;
    p->tau = 0.01;
    p->pairing = PASSIVITY_PAIRING_PAPER;
    p->reset_mode = PASSIVITY_RESET_ZERO;
    p->f_max = 200.0;
    p->v_min = 0.0;
    p->a_max = PASSIVITY_A_MAX_NO_CAP;
    p->reset_signal = PASSIVITY_RESET_SIGNAL_F_VE;
    p->reset_order = PASSIVITY_RESET_AFTER_UPDATE;
}

static int refuse(PassivityError *err, const char *what, const char *name, double value, int is_integer,
                  const char *requirement) {
    err->what = what;
    err->name = name;
    err->value = value;
    err->is_integer = is_integer;
    err->requirement = requirement;
    return 1;
}

static int bad_real(PassivityError *err, const char *name, double value, const char *requirement) {
    return refuse(err, "parameter", name, value, 0, requirement);
}

static int bad_int(PassivityError *err, const char *name, int value, const char *requirement) {
    return refuse(err, "parameter", name, (double)value, 1, requirement);
}

int passivity_validate(const PassivityParams *p, PassivityError *err) {
    /* PassivityParams.validate(), same checks in the same order */
    if (!isfinite(p->eps)) return bad_real(err, "eps", p->eps, "must be a finite number");
    if (!isfinite(p->tau)) return bad_real(err, "tau", p->tau, "must be a finite number");
    if (!isfinite(p->f_max)) return bad_real(err, "f_max", p->f_max, "must be a finite number");
    if (!isfinite(p->v_min)) return bad_real(err, "v_min", p->v_min, "must be a finite number");
    if (!isfinite(p->a_max)) return bad_real(err, "a_max", p->a_max, "must be a finite number");
    if (p->eps < 0) return bad_real(err, "eps", p->eps, "must be >= 0 N");
    if (p->tau < 0) return bad_real(err, "tau", p->tau, "must be >= 0 s");
    if (p->f_max <= 0) return bad_real(err, "f_max", p->f_max, "must be > 0 N");
    if (p->v_min < 0) return bad_real(err, "v_min", p->v_min, "must be >= 0 m/s");
    if (p->a_max < 0) return bad_real(err, "a_max", p->a_max, "must be >= 0 N.s/m");
    if (p->pairing != PASSIVITY_PAIRING_PAPER && p->pairing != PASSIVITY_PAIRING_HELD)
        return bad_int(err, "pairing", p->pairing, "must be 0 (paper) or 1 (held)");
    if (p->reset_mode != PASSIVITY_RESET_ZERO && p->reset_mode != PASSIVITY_RESET_CREDIT_ONLY)
        return bad_int(err, "reset_mode", p->reset_mode, "must be 0 (zero) or 1 (credit_only)");
    if (p->reset_signal != PASSIVITY_RESET_SIGNAL_F_VE && p->reset_signal != PASSIVITY_RESET_SIGNAL_F_VE_PLUS_F_HC)
        return bad_int(err, "reset_signal", p->reset_signal, "must be 0 (f_ve) or 1 (f_ve + f_hc)");
    if (p->reset_order != PASSIVITY_RESET_AFTER_UPDATE && p->reset_order != PASSIVITY_RESET_BEFORE_UPDATE)
        return bad_int(err, "reset_order", p->reset_order, "must be 0 (after the PO update) or 1 (before it)");
    return 0;
}

void passivity_initial_state(PassivityState *s) {
    memset(s, 0, sizeof *s);
    s->E_obs = 0.0;
    s->D_prev = 0.0;
    s->f_out_prev = 0.0;
    s->quiet_time = 0.0;
    s->reset_active = 0;
    s->reset_count = 0;
    s->E_pc = 0.0;
    s->E_undelivered = 0.0;
    s->n = 0;
}

void passivity_initial_outputs(const PassivityState *s, PassivityOutputs *out) {
    /* initial_outputs(): no force yet, the sums the state holds */
    out->f_out = 0.0;
    out->E_obs = s->E_obs;
    out->alpha = 0.0;
    out->f_pc = 0.0;
    out->E_pc = s->E_pc;
    out->reset_count = s->reset_count;
    out->reset_active = s->reset_active;
    out->E_undelivered = s->E_undelivered;
}

/* _input(): finite and within INPUT_LIMIT */
static int check_input(PassivityError *err, const char *name, double x) {
    if (!isfinite(x)) return refuse(err, "input", name, x, 0, "is not a finite number");
    if (fabs(x) > PASSIVITY_INPUT_LIMIT)
        return refuse(err, "input", name, x, 0, "is beyond the input limit of 1e+100 in magnitude");
    return 0;
}

/* _clip() */
static double clip(double x, double limit) {
    return x > limit ? limit : (x < -limit ? -limit : x);
}

/* _reset(): zero forgets everything, credit_only only a credit; min(E, 0.0) as Python's min
 * (E unless 0.0 < E) */
static double reset_energy(const PassivityParams *p, double E) {
    if (p->reset_mode == PASSIVITY_RESET_ZERO) return 0.0;
    return 0.0 < E ? 0.0 : E;
}

/* _check_finite(): one value it would store */
static int check_result(PassivityError *err, const char *name, double x) {
    if (!isfinite(x)) return refuse(err, "result", name, x, 0, "would result from these inputs");
    return 0;
}

int passivity_step(const PassivityParams *p, const PassivityState *state, double v, double f_ve,
                   double f_hc, double dt, double f_reset_noise, PassivityState *next,
                   PassivityOutputs *out, PassivityError *err) {
    double f2, f_r, quiet_time, E, a, den, f2_clipped, f_out, f_pc, delivered, wanted, E_pc, E_undelivered;
    double tau_or_dt;
    int quiet, fire, reset_count;

    if (check_input(err, "v", v) || check_input(err, "f_ve", f_ve) || check_input(err, "f_hc", f_hc) ||
        check_input(err, "f_reset_noise", f_reset_noise))
        return 1;
    if (!isfinite(dt)) return refuse(err, "input", "dt", dt, 0, "is not a finite number");
    if (dt <= 0.0) return refuse(err, "input", "dt", dt, 0, "must be > 0 s");

    f2 = f_ve + f_hc;
    /* 3. (tested first: reset_order may apply it before step 2) the reset rule */
    f_r = p->reset_signal == PASSIVITY_RESET_SIGNAL_F_VE ? f_ve : f2;
    quiet = fabs(f_r + f_reset_noise) < p->eps;
    quiet_time = quiet ? state->quiet_time + dt : 0.0;
    tau_or_dt = dt > p->tau ? dt : p->tau; /* Python's max(tau, dt) */
    fire = p->reset_enabled && quiet && quiet_time >= p->tau - 0.5 * dt - 1e-12 * tau_or_dt;
    E = state->E_obs;
    if (fire && p->reset_order == PASSIVITY_RESET_BEFORE_UPDATE) E = reset_energy(p, E);
    /* 2. PO update; a * b * c is (a * b) * c as in Python */
    if (p->pairing == PASSIVITY_PAIRING_PAPER)
        E = E + v * f2 * dt + state->D_prev;
    else
        E = E + state->f_out_prev * v * dt;
    if (fire && p->reset_order == PASSIVITY_RESET_AFTER_UPDATE) E = reset_energy(p, E);
    reset_count = state->reset_count;
    if (fire && !state->reset_active) reset_count += 1;

    /* 4. PC damping */
    a = 0.0;
    if (p->pc_enabled && E < 0.0 && v != 0.0 && fabs(v) > p->v_min) {
        den = dt * v * v;
        /* below the normal range (|v| < ~1e-153 at 1 kHz) den has lost digits or is 0: a is then
           beyond any cap, and -E / den would not pay the debt to the PO's precision */
        a = den >= DBL_MIN ? -E / den : p->a_max;
        if (a < DBL_MIN) a = DBL_MIN; /* -E / den is subnormal or 0: the least normal damping over-pays */
        if (a > p->a_max) a = p->a_max;
    }

    /* 5. output with the actuator limit; the PC gets credit only for what is delivered */
    f2_clipped = clip(f2, p->f_max);
    f_out = clip(f2 + a * v, p->f_max);
    f_pc = f_out - f2_clipped;
    delivered = f_pc * v * dt;
    wanted = a * v * v * dt;
    E_pc = state->E_pc + delivered;
    E_undelivered = state->E_undelivered + (wanted - delivered);
    if (check_result(err, "E_obs", E) || check_result(err, "alpha", a) || check_result(err, "f_out", f_out) ||
        check_result(err, "f_pc", f_pc) || check_result(err, "D_prev", delivered) ||
        check_result(err, "E_pc", E_pc) || check_result(err, "E_undelivered", E_undelivered) ||
        check_result(err, "quiet_time", quiet_time))
        return 1;

    out->f_out = f_out;
    out->E_obs = E;
    out->alpha = a;
    out->f_pc = f_pc;
    out->E_pc = E_pc;
    out->reset_count = reset_count;
    out->reset_active = fire;
    out->E_undelivered = E_undelivered;
    next->n = state->n + 1; /* read state before next is written: they may alias */
    next->E_obs = E;
    next->D_prev = delivered;
    next->f_out_prev = f_out;
    next->quiet_time = quiet_time;
    next->reset_active = fire;
    next->reset_count = reset_count;
    next->E_pc = E_pc;
    next->E_undelivered = E_undelivered;
    return 0;
}

/* Python's repr() of a float: the shortest digits that read back as x, fixed notation for
 * decimal exponents -4..15, else d.ddde+XX */
void passivity_repr(double x, char *buf, size_t size) {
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

void passivity_format_error(const PassivityError *err, char *buf, size_t size) {
    char value[48];
    if (err->is_integer)
        snprintf(value, sizeof value, "%d", (int)err->value);
    else
        passivity_repr(err->value, value, sizeof value);
    if (strcmp(err->what, "parameter") == 0)
        snprintf(buf, size, "parameter %s = %s is invalid: %s", err->name, value, err->requirement);
    else
        snprintf(buf, size, "%s %s = %s %s; the PO state was left unchanged", err->what, err->name, value,
                 err->requirement);
}
