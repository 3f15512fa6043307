/* One side of the two-port TDPA: see model.h. Each block names the lines of
 * tdpa_twoport_core.py it mirrors. */
#include "model.h"

#include <float.h>
#include <math.h>
#include <string.h>

int model_validate(const ModelParams *p, ModelError *err) {
    /* TwoPortParams.validate(): the table's ranges are all (glue_validate checks them) */
    (void)p;
    (void)err;
    return 0;
}

void model_initial_state(const ModelParams *p, ModelState *s) {
    /* initial_state() */
    (void)p;
    memset(s, 0, sizeof *s);
}

void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    /* initial_outputs(): no signal yet, the sums the state holds */
    (void)p;
    out->f_out = 0.0;
    out->v_out = 0.0;
    out->E_in = s->E_in;
    out->E_out = s->E_out;
    out->E_peer = s->E_peer;
    out->W = s->E_peer - s->E_out;
    out->E_owed = 0.0 < s->E_out - s->E_peer ? s->E_out - s->E_peer : 0.0; /* max(0.0, x) */
    out->a = 0.0;
    out->b = 0.0;
    out->f_pc = 0.0;
    out->v_pc = 0.0;
    out->E_pc = s->E_pc;
    out->E_undelivered = s->E_undelivered;
    out->pc_active = 0;
}

/* _input(): finite and within INPUT_LIMIT */
static int check_input(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "input", name, x, 0, "is not a finite number");
    if (fabs(x) > TWOPORT_INPUT_LIMIT)
        return model_refuse(err, "input", name, x, 0, "is beyond the input limit of 1e+100 in magnitude");
    return 0;
}

/* _clip() */
static double clip(double x, double limit) {
    return x > limit ? limit : (x < -limit ? -limit : x);
}

/* port_power(): f v at the master, -f v at the slave */
static double port_power(int side, double f, double v) {
    return side == TWOPORT_SIDE_MASTER ? f * v : -f * v;
}

/* _gain(): deficit / (dt x^2) capped, with the one-port core's floating-point guards */
static double gain_of(double deficit, double dt, double x, double cap) {
    double den = dt * x * x;
    double g = den >= DBL_MIN ? deficit / den : cap;
    if (g < DBL_MIN) g = DBL_MIN;
    return g > cap ? cap : g;
}

/* _check_finite(): one value it would store */
static int check_result(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "result", name, x, 0, "would result from these inputs");
    return 0;
}

int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    double v = in->v, f = in->f, E_peer_recv = in->E_peer_recv;
    double E_peer, out_raw, W, gain, f_new, v_new, wanted, P_new, delivered, E_in, E_out, shortfall, E_pc,
        E_undelivered;
    int master, active;

    if (check_input(err, "v", v) || check_input(err, "f", f) || check_input(err, "E_peer_recv", E_peer_recv))
        return 1;
    if (!isfinite(dt)) return model_refuse(err, "input", "dt", dt, 0, "is not a finite number");
    if (dt <= 0.0) return model_refuse(err, "input", "dt", dt, 0, "must be > 0 s");
    master = p->side == TWOPORT_SIDE_MASTER;

    /* 1. the peer's input energy, held */
    E_peer = E_peer_recv > s->E_peer ? E_peer_recv : s->E_peer;
    /* 2. the port without PC */
    if (master)
        f = clip(f, p->f_max);
    else
        v = clip(v, p->v_max);
    out_raw = -port_power(p->side, f, v) * dt;
    if (out_raw < 0.0) out_raw = 0.0;
    /* 3. observer before this sample's PC */
    W = E_peer - s->E_out - out_raw;

    /* 4. PC: pay the deficit, at most this sample's own output */
    gain = 0.0;
    f_new = f;
    v_new = v;
    wanted = 0.0;
    if (p->pc_enabled && W < 0.0 && out_raw > 0.0) {
        wanted = -W < out_raw ? -W : out_raw;
        if (master) {
            gain = gain_of(wanted, dt, v, p->a_max);
            f_new = clip(f + gain * v, p->f_max);
        } else {
            gain = gain_of(wanted, dt, f, p->b_max);
            v_new = clip(v - gain * f, p->v_max);
        }
    }
    /* 5. energies from the port's output after the PC */
    P_new = port_power(p->side, f_new, v_new) * dt;
    delivered = wanted > 0.0 ? P_new + out_raw : 0.0;
    E_in = s->E_in + (P_new > 0.0 ? P_new : 0.0);
    E_out = s->E_out + (P_new < 0.0 ? -P_new : 0.0);
    shortfall = wanted > delivered ? wanted - delivered : 0.0;
    active = wanted > 0.0;
    E_pc = s->E_pc + delivered;
    E_undelivered = s->E_undelivered + shortfall;
    if (check_result(err, "E_in", E_in) || check_result(err, "E_out", E_out) || check_result(err, "W", W) ||
        check_result(err, master ? "a" : "b", gain) || check_result(err, "f_out", f_new) ||
        check_result(err, "v_out", v_new) || check_result(err, "E_pc", E_pc) ||
        check_result(err, "E_undelivered", E_undelivered))
        return 1;

    out->f_out = f_new;
    out->v_out = v_new;
    out->E_in = E_in;
    out->E_out = E_out;
    out->E_peer = E_peer;
    out->W = W;
    out->E_owed = E_out > E_peer ? E_out - E_peer : 0.0;
    out->a = master ? gain : 0.0;
    out->b = master ? 0.0 : gain;
    out->f_pc = f_new - f;
    out->v_pc = v_new - v;
    out->E_pc = E_pc;
    out->E_undelivered = E_undelivered;
    out->pc_active = active;
    next->n = s->n + 1; /* read s before next is written: they may alias */
    next->n_active = s->n_active + (active ? 1 : 0);
    next->E_in = E_in;
    next->E_out = E_out;
    next->E_peer = E_peer;
    next->E_pc = E_pc;
    next->E_undelivered = E_undelivered;
    return 0;
}

const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    /* what a run can reach: sums that never decrease from 0, a held peer energy, counters */
    (void)out;
    if (s->E_in < 0.0 || s->E_out < 0.0 || s->E_undelivered < 0.0 || s->E_peer < 0.0)
        return "a sum of energies is negative";
    if (s->n < 0 || s->n_active < 0 || s->n_active > s->n) return "the sample counters are inconsistent";
    return NULL;
}
