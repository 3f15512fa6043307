/* The Excalibur plant: see model.h. The model hooks of native_model.h; each block below names
 * the lines of tdpa_excalibur_core.py it mirrors. */
#include "model.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

int model_validate(const ModelParams *p, ModelError *err) {
    /* ExcaliburParams.validate() after the table's ranges (glue_validate checks those) */
    if (p->obj_x_end < p->obj_x_start) {
        char bound[48];
        glue_repr(p->obj_x_start, bound, sizeof bound);
        snprintf(err->text, sizeof err->text, "must be >= obj_x_start = %s m", bound);
        return model_refuse(err, "parameter", "obj_x_end", p->obj_x_end, 0, err->text);
    }
    if (p->m_device + p->m_hand <= 0)
        return model_refuse(err, "parameter", "m_hand", p->m_hand, 0, "m_device + m_hand must be > 0 kg");
    return 0;
}

/* quantise(): resolution * round(x / resolution); Python's round() is round-half-even to an int,
 * so its 0 has no sign (nearbyint gives -0.0 for -0.3), and an infinite count stays infinite */
static double quantise(double x, double resolution) {
    double counts;
    if (resolution <= 0.0) return x;
    counts = x / resolution;
    if (!isfinite(counts)) return resolution * counts;
    counts = nearbyint(counts);
    if (counts == 0.0) counts = 0.0;
    return resolution * counts;
}

/* reset_noise_force(): splitmix64 of (seed, sample n), uniform in [-1, 1) */
static double reset_noise_force(const ModelParams *p, long long n) {
    uint64_t z;
    double u;
    if (p->reset_noise == 0.0) return 0.0;
    z = (uint64_t)p->noise_seed * UINT64_C(0x9E3779B97F4A7C15) + ((uint64_t)n + 1u) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 30)) * UINT64_C(0xBF58476D1CE4E5B9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94D049BB133111EB);
    z ^= z >> 31;
    u = (double)(z >> 11) * 0x1p-53 * 2.0 - 1.0;
    return p->reset_noise * u;
}

/* virtual_environment_force() */
static double virtual_environment_force(const ModelParams *p, double x_meas, double v_meas) {
    double f = 0.0;
    double pen = x_meas - p->x_wall;
    if (pen > 0.0) {
        f = p->k_wall * pen + p->b_wall * v_meas;
        if (f < 0.0) f = 0.0; /* the wall's damper never pulls */
    }
    if (p->obj_enabled && p->obj_x_start <= x_meas && x_meas <= p->obj_x_end) f += p->b_obj * v_meas;
    return f;
}

/* haptic_controller_force() */
static double haptic_controller_force(const ModelParams *p, double v_meas) {
    double f = p->f_gravity_comp;
    if (v_meas > p->fc_deadband)
        f -= p->fc_gain;
    else if (v_meas < -p->fc_deadband)
        f += p->fc_gain;
    return f;
}

void excalibur_initial_state(const ModelParams *p, double h, ModelState *s) {
    /* initial_state(): a gap in front of the wall, moving at the approach speed; the previous
     * encoder sample is where the device was one step earlier */
    double x0 = p->x_wall - p->gap;
    double v0 = p->v_approach;
    double xm = quantise(x0, p->encoder_resolution);
    double xm_prev = quantise(x0 - v0 * h, p->encoder_resolution);
    int i;
    s->x = x0;
    s->v = v0;
    s->x_meas = xm;
    s->v_meas = (xm - xm_prev) / h;
    s->f_applied = 0.0;
    s->E_actuator = 0.0;
    s->W_hand = 0.0;
    s->D_damping = 0.0;
    s->D_friction = 0.0;
    s->n = 0;
    s->n_pending = p->delay_samples;
    s->oldest = 0;
    for (i = 0; i < EXCALIBUR_MAX_DELAY_SAMPLES; i++) s->f_pending[i] = 0.0;
}

void excalibur_outputs_of(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    /* outputs_of(); kinetic_energy() is 0.5 * (m_device + m_hand) * v * v */
    out->x = s->x_meas;
    out->v = s->v_meas;
    out->f_ve = virtual_environment_force(p, s->x_meas, s->v_meas);
    out->f_hc = haptic_controller_force(p, s->v_meas);
    out->x_true = s->x;
    out->v_true = s->v;
    out->f_applied = s->f_applied;
    out->E_actuator = s->E_actuator;
    out->in_contact = s->x_meas > p->x_wall;
    out->W_hand = s->W_hand;
    out->D_damping = s->D_damping;
    out->D_friction = s->D_friction;
    out->E_kinetic = 0.5 * (p->m_device + p->m_hand) * s->v * s->v;
    out->f_reset_noise = reset_noise_force(p, s->n);
}

double excalibur_max_step_size(const ModelParams *p) {
    /* max_step_size(): RK4's stable radius over the fastest eigenvalue, friction at its steepest */
    double m = p->m_device + p->m_hand;
    double c = p->b_device + p->b_hand + p->f_coulomb / p->v_coulomb_smooth;
    double disc = c * c - 4.0 * m * p->k_hand;
    double lam = disc >= 0.0 ? (c + sqrt(disc)) / (2.0 * m) : sqrt(p->k_hand / m);
    return lam == 0.0 ? INFINITY : p->n_substeps * EXCALIBUR_RK4_STABLE_RADIUS / lam;
}

/* The right-hand side of the step's ODE: accel() of plant_step() */
typedef struct {
    double f_app, bd, bh, kh, fc, vs, x_eq, inv_m;
} Forces;

static double accel(const Forces *q, double x, double v) {
    return (-q->f_app - q->bd * v - q->fc * tanh(v / q->vs) + q->kh * (q->x_eq - x) - q->bh * v) * q->inv_m;
}

/* _integrate(): classical RK4 over n_sub sub-steps of h, with the dissipation integrals */
static void integrate(const Forces *q, double *px, double *pv, double h, int n_sub, double *pdd, double *pdf,
                      double *pdh) {
    double x = *px, v = *pv, dd = 0.0, df = 0.0, dh = 0.0;
    double dt = h / n_sub;
    double half = 0.5 * dt;
    double bd = q->bd, bh = q->bh, fc = q->fc, vs = q->vs;
    int i;
    for (i = 0; i < n_sub; i++) {
        double k1x = v;
        double k1v = accel(q, x, v);
        double x2 = x + half * k1x;
        double v2 = v + half * k1v;
        double k2v = accel(q, x2, v2);
        double x3 = x + half * v2;
        double v3 = v + half * k2v;
        double k3v = accel(q, x3, v3);
        double x4 = x + dt * v3;
        double v4 = v + dt * k3v;
        double k4v = accel(q, x4, v4);
        /* power integrands at the four RK stages (velocities v, v2, v3, v4) */
        dd += dt / 6.0 * bd * (v * v + 2 * v2 * v2 + 2 * v3 * v3 + v4 * v4);
        dh += dt / 6.0 * bh * (v * v + 2 * v2 * v2 + 2 * v3 * v3 + v4 * v4);
        df += dt / 6.0 * fc * (v * tanh(v / vs) + 2 * v2 * tanh(v2 / vs) + 2 * v3 * tanh(v3 / vs) + v4 * tanh(v4 / vs));
        x = x + dt / 6.0 * (k1x + 2 * v2 + 2 * v3 + v4);
        v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v);
    }
    *px = x;
    *pv = v;
    *pdd = dd;
    *pdf = df;
    *pdh = dh;
}

/* Python's float ** 2: libm's pow() of the magnitude, which is not always d * d (so the exponent
 * is volatile: the compiler would turn pow(d, 2.0) into d * d); OverflowError (here: 1) when a
 * finite base overflows */
static int square(double d, double *sq) {
    volatile double two = 2.0;
    *sq = d == 0.0 ? 0.0 : pow(fabs(d), two);
    return isinf(*sq) && isfinite(d);
}

/* _check_finite(): one value the step would store */
static int check_result(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "result", name, x, 0, "would result from this step");
    return 0;
}

int excalibur_step(const ModelParams *p, const ModelState *s, double f_cmd, double h,
                   ModelState *next, ModelOutputs *out, ModelError *err) {
    Forces q;
    ModelState ns;
    ModelOutputs o;
    double h_max, f_use, lim, x, v, dd, df, dh, w_act, w_spring, sq0, sq1, xm, vm, alpha;

    /* _finite() of f_cmd and h; h > 0; h within max_step_size() */
    if (!isfinite(f_cmd)) return model_refuse(err, "input", "f_cmd", f_cmd, 0, "is not a finite number");
    if (!isfinite(h)) return model_refuse(err, "input", "step_size", h, 0, "is not a finite number");
    if (h <= 0.0) return model_refuse(err, "input", "step_size", h, 0, "must be > 0 s");
    h_max = excalibur_max_step_size(p);
    if (h > h_max) {
        snprintf(err->text, sizeof err->text,
                 "is too long for %d RK4 sub-steps: their integration is unstable above h = %.6g s (raise n_substeps)",
                 p->n_substeps, h_max);
        return model_refuse(err, "input", "step_size", h, 0, err->text);
    }

    /* computational delay: the oldest command of the ring buffer (overwritten once accepted) */
    f_use = s->n_pending > 0 ? s->f_pending[s->oldest] : f_cmd;
    lim = p->f_max;
    q.f_app = f_use > lim ? lim : (f_use < -lim ? -lim : f_use);

    q.bd = p->b_device;
    q.bh = p->b_hand;
    q.kh = p->k_hand;
    q.fc = p->f_coulomb;
    q.vs = p->v_coulomb_smooth;
    q.x_eq = p->x_wall + p->x_push;
    q.inv_m = 1.0 / (p->m_device + p->m_hand);

    x = s->x;
    v = s->v;
    integrate(&q, &x, &v, h, p->n_substeps, &dd, &df, &dh);
    if (check_result(err, "x_true", x) || check_result(err, "v_true", v)) return 1;
    /* exact work of the constant actuator force and of the hand spring over the step */
    w_act = -q.f_app * (x - s->x);
    if (square(q.x_eq - s->x, &sq0) || square(q.x_eq - x, &sq1))
        return model_refuse(err, "input", "step_size", h, 0, "makes the plant state overflow");
    w_spring = 0.5 * q.kh * (sq0 - sq1);

    /* the sampled 1 kHz loop at the end of the step */
    xm = quantise(x, p->encoder_resolution);
    vm = (xm - s->x_meas) / h;
    if (p->v_filter_cutoff > 0.0) {
        alpha = 1.0 - exp(-2.0 * 3.141592653589793 * p->v_filter_cutoff * h);
        vm = s->v_meas + alpha * (vm - s->v_meas);
    }

    ns.x = x;
    ns.v = v;
    ns.x_meas = xm;
    ns.v_meas = vm;
    ns.f_applied = q.f_app;
    ns.E_actuator = s->E_actuator + w_act;
    ns.W_hand = s->W_hand + w_spring - dh;
    ns.D_damping = s->D_damping + dd;
    ns.D_friction = s->D_friction + df;
    ns.n = s->n + 1;
    excalibur_outputs_of(p, &ns, &o);
    if (check_result(err, "x_meas", ns.x_meas) || check_result(err, "v_meas", ns.v_meas) ||
        check_result(err, "E_actuator", ns.E_actuator) || check_result(err, "W_hand", ns.W_hand) ||
        check_result(err, "D_damping", ns.D_damping) || check_result(err, "D_friction", ns.D_friction) ||
        check_result(err, "f_ve", o.f_ve) || check_result(err, "f_hc", o.f_hc) ||
        check_result(err, "E_kinetic", o.E_kinetic) || check_result(err, "f_reset_noise", o.f_reset_noise))
        return 1;

    /* accepted: only now does the delay line move on (next may alias s: s is not read below) */
    if (next != s) {
        next->n_pending = s->n_pending;
        next->oldest = s->oldest;
        memcpy(next->f_pending, s->f_pending, sizeof s->f_pending); /* all of it: a saved state is all defined */
    }
    if (next->n_pending > 0) {
        next->f_pending[next->oldest] = f_cmd;
        next->oldest = (next->oldest + 1) % next->n_pending;
    }
    next->x = ns.x;
    next->v = ns.v;
    next->x_meas = ns.x_meas;
    next->v_meas = ns.v_meas;
    next->f_applied = ns.f_applied;
    next->E_actuator = ns.E_actuator;
    next->W_hand = ns.W_hand;
    next->D_damping = ns.D_damping;
    next->D_friction = ns.D_friction;
    next->n = ns.n;
    *out = o;
    return 0;
}


void model_initial_state(const ModelParams *p, ModelState *s) {
    excalibur_initial_state(p, EXCALIBUR_DEFAULT_STEP, s);
}

void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    excalibur_outputs_of(p, s, out);
}

int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    return excalibur_step(p, s, in->f_cmd, dt, next, out, err);
}

const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    /* the delay line the Python adapter's _state_from_dict accepts: its length and position in
       range (the glue has checked the parameters; a saved state carries its own line) */
    (void)out;
    if (s->n_pending < 0 || s->n_pending > EXCALIBUR_MAX_DELAY_SAMPLES) return "its delay line length is out of range";
    if (s->oldest < 0 || (s->n_pending > 0 ? s->oldest >= s->n_pending : s->oldest != 0))
        return "its delay line position is out of range";
    if (s->n < 0) return "its sample count is negative";
    return NULL;
}
