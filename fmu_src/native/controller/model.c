/* The PO/PC with the Kim & Hannaford reset heuristic: see model.h. The model hooks of
 * native_model.h; each block below names the lines of tdpa_passivity_core.py it mirrors. */
#include "model.h"

#include <float.h>
#include <math.h>
#include <string.h>

int model_validate(const ModelParams *p, ModelError *err) {
    /* PassivityParams.validate(): the table's ranges are all (glue_validate checks them) */
    (void)p;
    (void)err;
    return 0;
}

void model_initial_state(const ModelParams *p, ModelState *s) {
    /* initial_state() */
    (void)p;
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

void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    (void)p;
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
static int check_input(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "input", name, x, 0, "is not a finite number");
    if (fabs(x) > PASSIVITY_INPUT_LIMIT)
        return model_refuse(err, "input", name, x, 0, "is beyond the input limit of 1e+100 in magnitude");
    return 0;
}

/* _clip() */
static double clip(double x, double limit) {
    return x > limit ? limit : (x < -limit ? -limit : x);
}

/* _reset(): zero forgets everything, credit_only only a credit; min(E, 0.0) as Python's min
 * (E unless 0.0 < E) */
static double reset_energy(const ModelParams *p, double E) {
    if (p->reset_mode == PASSIVITY_RESET_ZERO) return 0.0;
    return 0.0 < E ? 0.0 : E;
}

/* _check_finite(): one value it would store */
static int check_result(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "result", name, x, 0, "would result from these inputs");
    return 0;
}

int passivity_step(const ModelParams *p, const ModelState *state, double v, double f_ve, double f_hc, double dt,
                   double f_reset_noise, ModelState *next, ModelOutputs *out, ModelError *err) {
    double f2, f_r, quiet_time, E, a, den, f2_clipped, f_out, f_pc, delivered, wanted, E_pc, E_undelivered;
    double tau_or_dt;
    int quiet, fire, reset_count;

    if (check_input(err, "v", v) || check_input(err, "f_ve", f_ve) || check_input(err, "f_hc", f_hc) ||
        check_input(err, "f_reset_noise", f_reset_noise))
        return 1;
    if (!isfinite(dt)) return model_refuse(err, "input", "dt", dt, 0, "is not a finite number");
    if (dt <= 0.0) return model_refuse(err, "input", "dt", dt, 0, "must be > 0 s");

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

int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    return passivity_step(p, s, in->v, in->f_ve, in->f_hc, dt, in->f_reset_noise, next, out, err);
}

const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    /* counts only grow from 0 */
    if (s->reset_count < 0 || out->reset_count < 0 || s->n < 0)
        return "it holds a non-finite time, state or output, or an out-of-range count or flag";
    return NULL;
}
