/* The M-port PO/PC over 3 axes: see model.h. Each block names the lines of
 * tdpa_multiaxis_core.py (or of tdpa_passivity_core.py it calls) it mirrors. */
#include "model.h"

#include <float.h>
#include <math.h>
#include <string.h>

#define M MULTIAXIS_N_AXES

/* _component(): the FMU's names of each axis's inputs and results */
static const char *const INPUT_NAMES[4][M] = {
    {"v_x", "v_y", "v_z"},
    {"f_ve_x", "f_ve_y", "f_ve_z"},
    {"f_hc_x", "f_hc_y", "f_hc_z"},
    {"f_reset_noise_x", "f_reset_noise_y", "f_reset_noise_z"},
};
/* a PO's results as _check_finite names them: [0] the summed PO's, [1 + i] axis i's PO */
enum { R_E_OBS, R_ALPHA, R_D_PREV, R_E_PC, R_E_UNDELIVERED, R_QUIET_TIME, N_RESULTS };
static const char *const RESULT_NAMES[M + 1][N_RESULTS] = {
    {"E_obs", "alpha", "D_prev", "E_pc", "E_undelivered", "quiet_time"},
    {"E_obs_x", "alpha_x", "D_prev_x", "E_pc_x", "E_undelivered_x", "quiet_time_x"},
    {"E_obs_y", "alpha_y", "D_prev_y", "E_pc_y", "E_undelivered_y", "quiet_time_y"},
    {"E_obs_z", "alpha_z", "D_prev_z", "E_pc_z", "E_undelivered_z", "quiet_time_z"},
};
static const char *const F_OUT_NAMES[M] = {"f_out_x", "f_out_y", "f_out_z"};
static const char *const F_PC_NAMES[M] = {"f_pc_x", "f_pc_y", "f_pc_z"};

/* What one PO/PC's sample produces (the new state of PO j and the forces of its axes). */
typedef struct {
    double E, delivered, quiet_time, E_pc, E_undelivered, a;
    int fire, reset_count;
    double f_out[M], f_pc[M];
} PoResult;

int model_validate(const ModelParams *p, ModelError *err) {
    /* MultiAxisParams.validate(): the table's ranges are all (glue_validate checks them) */
    (void)p;
    (void)err;
    return 0;
}

static int n_po(const ModelParams *p) {
    return p->po_mode == MULTIAXIS_PO_PER_AXIS ? M : 1;
}

void model_initial_state(const ModelParams *p, ModelState *s) {
    /* initial_state(): no energy observed, no force held */
    (void)p;
    memset(s, 0, sizeof *s);
}

/* _sum(): left to right, starting from the first value */
static double sum_of(const double *x, int m) {
    double total = x[0];
    int i;
    for (i = 1; i < m; i++) total = total + x[i];
    return total;
}

static int sum_int(const int *x, int m) {
    int total = 0, i;
    for (i = 0; i < m; i++) total += x[i];
    return total;
}

static int any_of(const int *x, int m) {
    int i;
    for (i = 0; i < m; i++)
        if (x[i]) return 1;
    return 0;
}

/* publish per-axis values and totals under the FMU's output names (as_fmu_outputs()) */
static void write_outputs(ModelOutputs *out, const double *f_out, const double *f_pc, const double *alpha,
                          const double *e_axis, double E_obs, double E_pc, double E_undelivered, int reset_count,
                          int reset_active) {
    out->f_out_x = f_out[0];
    out->f_out_y = f_out[1];
    out->f_out_z = f_out[2];
    out->f_pc_x = f_pc[0];
    out->f_pc_y = f_pc[1];
    out->f_pc_z = f_pc[2];
    out->alpha_x = alpha[0];
    out->alpha_y = alpha[1];
    out->alpha_z = alpha[2];
    out->E_obs_x = e_axis[0];
    out->E_obs_y = e_axis[1];
    out->E_obs_z = e_axis[2];
    out->E_obs = E_obs;
    out->E_pc = E_pc;
    out->E_undelivered = E_undelivered;
    out->reset_count = reset_count;
    out->reset_active = reset_active;
}

void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    /* initial_outputs(): no force yet, the sums the state holds */
    static const double zeros[M] = {0.0, 0.0, 0.0};
    double e_axis[M];
    int k = n_po(p), i;
    for (i = 0; i < M; i++) e_axis[i] = k == M ? s->E_obs[i] : s->E_obs[0];
    write_outputs(out, zeros, zeros, zeros, e_axis, sum_of(s->E_obs, k), sum_of(s->E_pc, k),
                  sum_of(s->E_undelivered, k), sum_int(s->reset_count, k), any_of(s->reset_active, k));
}

/* one_port.check_input() (via _vector()): finite and within INPUT_LIMIT */
static int check_input(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "input", name, x, 0, "is not a finite number");
    if (fabs(x) > MULTIAXIS_INPUT_LIMIT)
        return model_refuse(err, "input", name, x, 0, "is beyond the input limit of 1e+100 in magnitude");
    return 0;
}

/* one_port clip() */
static double clip(double x, double limit) {
    return x > limit ? limit : (x < -limit ? -limit : x);
}

/* one_port reset_energy(): zero forgets everything, credit_only only a credit; min(E, 0.0) as
 * Python's min (E unless 0.0 < E) */
static double reset_energy(const ModelParams *p, double E) {
    if (p->reset_mode == MULTIAXIS_RESET_ZERO) return 0.0;
    return 0.0 < E ? 0.0 : E;
}

/* one_port check_finite(): one value it would store */
static int check_result(ModelError *err, const char *name, double x) {
    if (!isfinite(x)) return model_refuse(err, "result", name, x, 0, "would result from these inputs");
    return 0;
}

/* _norm(): s * sqrt(sum_i (x_i / s)^2), s the largest magnitude, summed left to right */
static double norm(const double *x, int m) {
    double s = 0.0, total = 0.0, r;
    int i;
    for (i = 0; i < m; i++)
        if (fabs(x[i]) > s) s = fabs(x[i]);
    if (s == 0.0) return 0.0;
    for (i = 0; i < m; i++) {
        r = x[i] / s;
        total = total + r * r;
    }
    return s * sqrt(total);
}

/* _summed_step(): PO number j over the m axes first, ..., first + m - 1 (its results named by
 * names); *r written, or 1 with *err set */
static int po_step(const ModelParams *p, const ModelState *s, int j, int first, int m, const double *v_all,
                   const double *f_ve_all, const double *f_hc_all, const double *noise_all, double dt,
                   const char *const *names, PoResult *r, ModelError *err) {
    const double *v = v_all + first, *f_ve = f_ve_all + first, *f_hc = f_hc_all + first;
    const double *noise = noise_all + first, *f_out_prev = s->f_out_prev + first;
    double f2[M], x[M], terms[M], f_out[M], f_pc[M];
    double quiet_time, tau_or_dt, E, a, speed, den, delivered, wanted, E_pc, E_undelivered;
    int i, quiet, fire, reset_count;

    for (i = 0; i < m; i++) f2[i] = f_ve[i] + f_hc[i];
    /* 3. (tested first: reset_order may apply it before step 2) the reset rule on the force norm */
    for (i = 0; i < m; i++) x[i] = (p->reset_signal == MULTIAXIS_RESET_SIGNAL_F_VE ? f_ve[i] : f2[i]) + noise[i];
    quiet = norm(x, m) < p->eps;
    quiet_time = quiet ? s->quiet_time[j] + dt : 0.0;
    tau_or_dt = dt > p->tau ? dt : p->tau; /* Python's max(tau, dt) */
    fire = p->reset_enabled && quiet && quiet_time >= p->tau - 0.5 * dt - 1e-12 * tau_or_dt;
    E = s->E_obs[j];
    if (fire && p->reset_order == MULTIAXIS_RESET_BEFORE_UPDATE) E = reset_energy(p, E);
    /* 2. PO update over the sum of the ports; a * b * c is (a * b) * c as in Python */
    if (p->pairing == MULTIAXIS_PAIRING_PAPER) {
        for (i = 0; i < m; i++) terms[i] = v[i] * f2[i];
        E = E + sum_of(terms, m) * dt + s->D_prev[j];
    } else {
        for (i = 0; i < m; i++) terms[i] = f_out_prev[i] * v[i];
        E = E + sum_of(terms, m) * dt;
    }
    if (fire && p->reset_order == MULTIAXIS_RESET_AFTER_UPDATE) E = reset_energy(p, E);
    reset_count = s->reset_count[j] + (fire && !s->reset_active[j] ? 1 : 0);

    /* 4. PC damping along the velocity vector */
    a = 0.0;
    speed = norm(v, m);
    if (p->pc_enabled && E < 0.0 && speed != 0.0 && speed > p->v_min) {
        for (i = 0; i < m; i++) terms[i] = dt * v[i] * v[i];
        den = sum_of(terms, m);
        a = den >= DBL_MIN ? -E / den : p->a_max;
        if (a < DBL_MIN) a = DBL_MIN;
        if (a > p->a_max) a = p->a_max;
    }

    /* 5. each axis's actuator limit; credit only for the PC force delivered */
    for (i = 0; i < m; i++) f_out[i] = clip(f2[i] + a * v[i], p->f_max);
    for (i = 0; i < m; i++) f_pc[i] = f_out[i] - clip(f2[i], p->f_max);
    for (i = 0; i < m; i++) terms[i] = f_pc[i] * v[i];
    delivered = sum_of(terms, m) * dt;
    for (i = 0; i < m; i++) terms[i] = a * v[i] * v[i];
    wanted = sum_of(terms, m) * dt;
    E_pc = s->E_pc[j] + delivered;
    E_undelivered = s->E_undelivered[j] + (wanted - delivered);
    if (check_result(err, names[R_E_OBS], E) || check_result(err, names[R_ALPHA], a) ||
        check_result(err, names[R_D_PREV], delivered) || check_result(err, names[R_E_PC], E_pc) ||
        check_result(err, names[R_E_UNDELIVERED], E_undelivered) ||
        check_result(err, names[R_QUIET_TIME], quiet_time))
        return 1;
    for (i = 0; i < m; i++)
        if (check_result(err, F_OUT_NAMES[first + i], f_out[i]) || check_result(err, F_PC_NAMES[first + i], f_pc[i]))
            return 1;
    r->E = E;
    r->delivered = delivered;
    r->quiet_time = quiet_time;
    r->E_pc = E_pc;
    r->E_undelivered = E_undelivered;
    r->a = a;
    r->fire = fire;
    r->reset_count = reset_count;
    for (i = 0; i < m; i++) {
        r->f_out[i] = f_out[i];
        r->f_pc[i] = f_pc[i];
    }
    return 0;
}

int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    /* multiaxis_step() */
    const double v[M] = {in->v_x, in->v_y, in->v_z};
    const double f_ve[M] = {in->f_ve_x, in->f_ve_y, in->f_ve_z};
    const double f_hc[M] = {in->f_hc_x, in->f_hc_y, in->f_hc_z};
    const double noise[M] = {in->f_reset_noise_x, in->f_reset_noise_y, in->f_reset_noise_z};
    const double *vectors[4] = {v, f_ve, f_hc, noise};
    PoResult r[M];
    double f_out[M], f_pc[M], alpha[M], e_axis[M], E_pc[M], E_undelivered[M], E_obs, E_pc_total,
        E_undelivered_total;
    int reset_count[M], reset_active[M], k, i, j;
    long long n = s->n;

    for (k = 0; k < 4; k++)
        for (i = 0; i < M; i++)
            if (check_input(err, INPUT_NAMES[k][i], vectors[k][i])) return 1;
    if (!isfinite(dt)) return model_refuse(err, "input", "dt", dt, 0, "is not a finite number");
    if (dt <= 0.0) return model_refuse(err, "input", "dt", dt, 0, "must be > 0 s");

    if (p->po_mode == MULTIAXIS_PO_PER_AXIS) {
        /* _per_axis_step(): each axis a one-port, its results named with the axis */
        for (j = 0; j < M; j++)
            if (po_step(p, s, j, j, 1, v, f_ve, f_hc, noise, dt, RESULT_NAMES[1 + j], &r[j], err)) return 1;
        for (j = 0; j < M; j++) {
            f_out[j] = r[j].f_out[0];
            f_pc[j] = r[j].f_pc[0];
            alpha[j] = r[j].a;
            e_axis[j] = r[j].E;
            E_pc[j] = r[j].E_pc;
            E_undelivered[j] = r[j].E_undelivered;
            reset_count[j] = r[j].reset_count;
            reset_active[j] = r[j].fire;
        }
        E_obs = sum_of(e_axis, M);
        E_pc_total = sum_of(E_pc, M);
        E_undelivered_total = sum_of(E_undelivered, M);
        if (check_result(err, "E_obs", E_obs) || check_result(err, "E_pc", E_pc_total) ||
            check_result(err, "E_undelivered", E_undelivered_total))
            return 1;
        write_outputs(out, f_out, f_pc, alpha, e_axis, E_obs, E_pc_total, E_undelivered_total,
                      sum_int(reset_count, M), any_of(reset_active, M));
        for (j = 0; j < M; j++) { /* next may alias s: everything of s has been read */
            next->E_obs[j] = r[j].E;
            next->D_prev[j] = r[j].delivered;
            next->quiet_time[j] = r[j].quiet_time;
            next->reset_active[j] = r[j].fire;
            next->reset_count[j] = r[j].reset_count;
            next->E_pc[j] = r[j].E_pc;
            next->E_undelivered[j] = r[j].E_undelivered;
            next->f_out_prev[j] = r[j].f_out[0];
        }
    } else {
        /* _summed_step(): one PO over the sum of the ports */
        if (po_step(p, s, 0, 0, M, v, f_ve, f_hc, noise, dt, RESULT_NAMES[0], &r[0], err)) return 1;
        for (i = 0; i < M; i++) {
            alpha[i] = r[0].a;
            e_axis[i] = r[0].E;
        }
        write_outputs(out, r[0].f_out, r[0].f_pc, alpha, e_axis, r[0].E, r[0].E_pc, r[0].E_undelivered,
                      r[0].reset_count, r[0].fire);
        next->E_obs[0] = r[0].E;
        next->D_prev[0] = r[0].delivered;
        next->quiet_time[0] = r[0].quiet_time;
        next->reset_active[0] = r[0].fire;
        next->reset_count[0] = r[0].reset_count;
        next->E_pc[0] = r[0].E_pc;
        next->E_undelivered[0] = r[0].E_undelivered;
        for (i = 0; i < M; i++) next->f_out_prev[i] = r[0].f_out[i];
        for (j = 1; j < M; j++) { /* the summed PO holds one entry */
            next->E_obs[j] = next->D_prev[j] = next->quiet_time[j] = next->E_pc[j] = next->E_undelivered[j] = 0.0;
            next->reset_active[j] = next->reset_count[j] = 0;
        }
    }
    next->n = n + 1;
    return 0;
}

const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    /* counts only grow from 0 */
    int i, negative = out->reset_count < 0 || s->n < 0;
    for (i = 0; i < M; i++) negative = negative || s->reset_count[i] < 0;
    if (negative)
        return "it holds a non-finite time, state or output, or an out-of-range count or flag";
    return NULL;
}
