/* The 3-axis Excalibur with Lego-like blocks: see blocks.h. Each block below names the lines of
 * tdpa_excalibur3_core.py it mirrors. */
#include "blocks.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

/* The one-axis plant, its model.c compiled here on its own structs (its hooks renamed, so they
 * are not this model's): the Python 3-axis core's `one_axis` module. */
#include "excalibur_table.h"
#define ModelInputs AxisInputs
#define ModelParams AxisParams
#define ModelState AxisState
#define ModelOutputs AxisOutputs
#define model_validate axis_model_validate
#define model_initial_state axis_model_initial_state
#define model_initial_outputs axis_model_initial_outputs
#define model_step axis_model_step
#define model_check_state axis_model_check_state
#include "excalibur_model.c"
#undef ModelInputs
#undef ModelParams
#undef ModelState
#undef ModelOutputs
#undef model_validate
#undef model_initial_state
#undef model_initial_outputs
#undef model_step
#undef model_check_state

static const char *const AXIS_NAMES[BLOCKS_N_AXES] = {"x", "y", "z"};

/* Excalibur3Params.validate() after the table's ranges (glue_validate checks those) */
int model_validate(const ModelParams *p, ModelError *err) {
    const double m_device[BLOCKS_N_AXES] = {p->m_device_x, p->m_device_y, p->m_device_z};
    const double faces[BLOCKS_N_BLOCKS][BLOCKS_N_AXES][2] = {
        {{p->block1_x_min, p->block1_x_max}, {p->block1_y_min, p->block1_y_max}, {p->block1_z_min, p->block1_z_max}},
        {{p->block2_x_min, p->block2_x_max}, {p->block2_y_min, p->block2_y_max}, {p->block2_z_min, p->block2_z_max}},
    };
    static const char *const MAX_NAMES[BLOCKS_N_BLOCKS][BLOCKS_N_AXES] = {
        {"block1_x_max", "block1_y_max", "block1_z_max"}, {"block2_x_max", "block2_y_max", "block2_z_max"}};
    static const char *const MASS_RULES[BLOCKS_N_AXES] = {
        "m_device_x + m_hand must be > 0 kg", "m_device_y + m_hand must be > 0 kg", "m_device_z + m_hand must be > 0 kg"};
    int a, b;
    for (a = 0; a < BLOCKS_N_AXES; a++)
        if (m_device[a] + p->m_hand <= 0) return model_refuse(err, "parameter", "m_hand", p->m_hand, 0, MASS_RULES[a]);
    for (b = 0; b < BLOCKS_N_BLOCKS; b++)
        for (a = 0; a < BLOCKS_N_AXES; a++) {
            double lo = faces[b][a][0], hi = faces[b][a][1];
            if (!(hi > lo)) {
                char bound[48];
                glue_repr(lo, bound, sizeof bound);
                snprintf(err->text, sizeof err->text, "must be > block%d_%s_min = %s m", b + 1, AXIS_NAMES[a], bound);
                return model_refuse(err, "parameter", MAX_NAMES[b][a], hi, 0, err->text);
            }
        }
    return 0;
}

/* _axis_params(): the one-axis plant of axis i, its wall and damped object off, positions
 * relative to the origin (x_wall = 0: start 0 - gap, equilibrium 0 + x_push) */
static void axis_params(const ModelParams *p, int i, AxisParams *q) {
    const AxisParams defaults = AXIS_DEFAULT_PARAMS;
    const double m_device[BLOCKS_N_AXES] = {p->m_device_x, p->m_device_y, p->m_device_z};
    const double b_device[BLOCKS_N_AXES] = {p->b_device_x, p->b_device_y, p->b_device_z};
    const double f_coulomb[BLOCKS_N_AXES] = {p->f_coulomb_x, p->f_coulomb_y, p->f_coulomb_z};
    const double x_eq[BLOCKS_N_AXES] = {p->x_eq_x, p->x_eq_y, p->x_eq_z};
    const double x0[BLOCKS_N_AXES] = {p->x0_x, p->x0_y, p->x0_z};
    const double v0[BLOCKS_N_AXES] = {p->v0_x, p->v0_y, p->v0_z};
    const double fc_gain[BLOCKS_N_AXES] = {p->fc_gain_x, p->fc_gain_y, p->fc_gain_z};
    const double f_gravity_comp[BLOCKS_N_AXES] = {p->f_gravity_comp_x, p->f_gravity_comp_y, p->f_gravity_comp_z};
    *q = defaults;
    q->k_wall = 0.0;
    q->b_wall = 0.0;
    q->x_wall = 0.0;
    q->obj_enabled = 0;
    q->m_device = m_device[i];
    q->b_device = b_device[i];
    q->f_coulomb = f_coulomb[i];
    q->v_coulomb_smooth = p->v_coulomb_smooth;
    q->encoder_resolution = p->encoder_resolution;
    q->f_max = p->f_max;
    q->m_hand = p->m_hand;
    q->b_hand = p->b_hand;
    q->k_hand = p->k_hand;
    q->x_push = x_eq[i];
    q->gap = -x0[i];
    q->v_approach = v0[i];
    q->fc_gain = fc_gain[i];
    q->fc_deadband = p->fc_deadband;
    q->f_gravity_comp = f_gravity_comp[i];
    q->delay_samples = p->delay_samples;
    q->v_filter_cutoff = p->v_filter_cutoff;
    q->n_substeps = p->n_substeps;
    q->reset_noise = p->reset_noise;
    q->noise_seed = (int)(((long long)p->noise_seed + i) % (BLOCKS_MAX_NOISE_SEED + 1));
}

static void all_axis_params(const ModelParams *p, AxisParams q[BLOCKS_N_AXES]) {
    int i;
    for (i = 0; i < BLOCKS_N_AXES; i++) axis_params(p, i, &q[i]);
}

/* Plant3State.axes[i]: axis i's one-axis state (its delay line's first n_pending entries, the
 * only ones a step reads) */
static double *delay_line(ModelState *s, int i) {
    return i == 0 ? s->f_pending_x : (i == 1 ? s->f_pending_y : s->f_pending_z);
}

static void axis_state(const ModelState *s, int i, AxisState *a) {
    a->x = s->x[i];
    a->v = s->v[i];
    a->x_meas = s->x_meas[i];
    a->v_meas = s->v_meas[i];
    a->f_applied = s->f_applied[i];
    a->E_actuator = s->E_actuator[i];
    a->W_hand = s->W_hand[i];
    a->D_damping = s->D_damping[i];
    a->D_friction = s->D_friction[i];
    a->n = s->n;
    a->n_pending = s->n_pending[i];
    a->oldest = s->oldest[i];
    if (a->n_pending > 0)
        memcpy(a->f_pending, delay_line((ModelState *)s, i), (size_t)a->n_pending * sizeof a->f_pending[0]);
}

static void store_axis_state(const AxisState *a, int i, ModelState *s) {
    s->x[i] = a->x;
    s->v[i] = a->v;
    s->x_meas[i] = a->x_meas;
    s->v_meas[i] = a->v_meas;
    s->f_applied[i] = a->f_applied;
    s->E_actuator[i] = a->E_actuator;
    s->W_hand[i] = a->W_hand;
    s->D_damping[i] = a->D_damping;
    s->D_friction[i] = a->D_friction;
    s->n = a->n;
    s->n_pending[i] = a->n_pending;
    s->oldest[i] = a->oldest;
    if (a->n_pending > 0) memcpy(delay_line(s, i), a->f_pending, (size_t)a->n_pending * sizeof a->f_pending[0]);
}

/* block_force(): 1 and the axis and force (computer-side sign) along the normal of the nearest
 * face, or 0 outside the block; ties go to the first face in the order x_min, x_max, ..., z_max */
static int block_force(double k_wall, double b_wall, const double lo[3], const double hi[3], const double x_meas[3],
                       const double v_meas[3], int *axis, double *force) {
    double best_depth = INFINITY, f;
    int best_axis = 0, best_normal = 0, i;
    for (i = 0; i < BLOCKS_N_AXES; i++) {
        double d_lo = x_meas[i] - lo[i]; /* depth below the x_i-min face (outward normal -e_i) */
        double d_hi = hi[i] - x_meas[i]; /* depth below the x_i-max face (outward normal +e_i) */
        if (!(d_lo > 0.0 && d_hi > 0.0)) return 0;
        if (d_lo < best_depth) {
            best_depth = d_lo;
            best_axis = i;
            best_normal = -1;
        }
        if (d_hi < best_depth) {
            best_depth = d_hi;
            best_axis = i;
            best_normal = 1;
        }
    }
    *axis = best_axis;
    if (best_normal < 0) { /* pushed toward -x_i: positive, as the one-axis wall */
        f = k_wall * best_depth + b_wall * v_meas[best_axis];
        *force = f > 0.0 ? f : 0.0;
        return 1;
    }
    f = k_wall * best_depth + b_wall * -v_meas[best_axis];
    *force = -(f > 0.0 ? f : 0.0);
    return 1;
}

/* virtual_environment_force() (the one-axis plant has its own of that name): the enabled blocks' summed force per axis; 1 if any holds the
 * sampled position */
static int blocks_environment_force(const ModelParams *p, const double x_meas[3], const double v_meas[3],
                                     double f[3]) {
    const int enabled[BLOCKS_N_BLOCKS] = {p->block1_enabled, p->block2_enabled};
    const double lo[BLOCKS_N_BLOCKS][3] = {{p->block1_x_min, p->block1_y_min, p->block1_z_min},
                                           {p->block2_x_min, p->block2_y_min, p->block2_z_min}};
    const double hi[BLOCKS_N_BLOCKS][3] = {{p->block1_x_max, p->block1_y_max, p->block1_z_max},
                                           {p->block2_x_max, p->block2_y_max, p->block2_z_max}};
    int contact = 0, b, axis;
    double force;
    f[0] = f[1] = f[2] = 0.0;
    for (b = 0; b < BLOCKS_N_BLOCKS; b++) {
        if (!enabled[b]) continue;
        if (block_force(p->k_wall, p->b_wall, lo[b], hi[b], x_meas, v_meas, &axis, &force)) {
            contact = 1;
            f[axis] += force;
        }
    }
    return contact;
}

/* math.fsum() of three doubles: CPython's msum (Shewchuk's exact partials) with its half-even
 * correction across partials, so the sum is the correctly rounded one as there; an infinite or
 * NaN summand gives their sum as there (where CPython raises, for inf + -inf or an overflow of
 * finite summands, this gives NaN or the infinity: the step's own checks refuse those values) */
static double fsum3(double a, double b, double c) {
    const double items[3] = {a, b, c};
    double p[3], x, y, t, hi, yr, lo = 0.0, special_sum = 0.0;
    int n = 0, i, j, k;
    for (k = 0; k < 3; k++) {
        x = items[k];
        for (i = j = 0; j < n; j++) { /* for y in partials */
            y = p[j];
            if (fabs(x) < fabs(y)) {
                t = x;
                x = y;
                y = t;
            }
            hi = x + y;
            yr = hi - x;
            lo = y - yr;
            if (lo != 0.0) p[i++] = lo;
            x = hi;
        }
        n = i; /* partials[i:] = [x] */
        if (x != 0.0) {
            if (!isfinite(x)) { /* an inf or nan summand (or an intermediate overflow): the partials restart */
                special_sum += isfinite(items[k]) ? x : items[k];
                n = 0;
            } else {
                p[n++] = x;
            }
        }
    }
    if (special_sum != 0.0 || isnan(special_sum)) return special_sum;
    hi = 0.0;
    if (n > 0) {
        hi = p[--n];
        while (n > 0) { /* sum_exact from the top, stop when the sum becomes inexact */
            x = hi;
            y = p[--n];
            hi = x + y;
            yr = hi - x;
            lo = y - yr;
            if (lo != 0.0) break;
        }
        if (n > 0 && ((lo < 0.0 && p[n - 1] < 0.0) || (lo > 0.0 && p[n - 1] > 0.0))) {
            y = lo * 2.0;
            x = hi + y;
            yr = x - hi;
            if (y == yr) hi = x;
        }
    }
    return hi;
}

/* _outputs(): the axes' outputs, the blocks' force from the sampled positions, summed energies */
static void outputs(const ModelParams *p, const AxisOutputs o[BLOCKS_N_AXES], ModelOutputs *out) {
    const double xm[3] = {o[0].x, o[1].x, o[2].x};
    const double vm[3] = {o[0].v, o[1].v, o[2].v};
    double f_ve[3];
    int contact = blocks_environment_force(p, xm, vm, f_ve);
    out->x_x = xm[0];
    out->x_y = xm[1];
    out->x_z = xm[2];
    out->v_x = vm[0];
    out->v_y = vm[1];
    out->v_z = vm[2];
    out->f_ve_x = f_ve[0];
    out->f_ve_y = f_ve[1];
    out->f_ve_z = f_ve[2];
    out->f_hc_x = o[0].f_hc;
    out->f_hc_y = o[1].f_hc;
    out->f_hc_z = o[2].f_hc;
    out->f_reset_noise_x = o[0].f_reset_noise;
    out->f_reset_noise_y = o[1].f_reset_noise;
    out->f_reset_noise_z = o[2].f_reset_noise;
    out->x_true_x = o[0].x_true;
    out->x_true_y = o[1].x_true;
    out->x_true_z = o[2].x_true;
    out->v_true_x = o[0].v_true;
    out->v_true_y = o[1].v_true;
    out->v_true_z = o[2].v_true;
    out->f_applied_x = o[0].f_applied;
    out->f_applied_y = o[1].f_applied;
    out->f_applied_z = o[2].f_applied;
    out->in_contact = contact;
    out->E_actuator = fsum3(o[0].E_actuator, o[1].E_actuator, o[2].E_actuator);
    out->W_hand = fsum3(o[0].W_hand, o[1].W_hand, o[2].W_hand);
    out->D_damping = fsum3(o[0].D_damping, o[1].D_damping, o[2].D_damping);
    out->D_friction = fsum3(o[0].D_friction, o[1].D_friction, o[2].D_friction);
    out->E_kinetic = fsum3(o[0].E_kinetic, o[1].E_kinetic, o[2].E_kinetic);
}

/* initial_state(p, DEFAULT_STEP): each axis as the one-axis plant starts */
void model_initial_state(const ModelParams *p, ModelState *s) {
    AxisParams q[BLOCKS_N_AXES];
    AxisState a;
    int i;
    all_axis_params(p, q);
    memset(s, 0, sizeof *s); /* the delay lines beyond delay_samples: defined, never read */
    for (i = 0; i < BLOCKS_N_AXES; i++) {
        excalibur_initial_state(&q[i], BLOCKS_DEFAULT_STEP, &a);
        store_axis_state(&a, i, s);
    }
}

/* outputs_of() */
void model_initial_outputs(const ModelParams *p, const ModelState *s, ModelOutputs *out) {
    AxisParams q[BLOCKS_N_AXES];
    AxisState a;
    AxisOutputs o[BLOCKS_N_AXES];
    int i;
    all_axis_params(p, q);
    for (i = 0; i < BLOCKS_N_AXES; i++) {
        axis_state(s, i, &a);
        excalibur_outputs_of(&q[i], &a, &o[i]);
    }
    outputs(p, o, out);
}

/* plant3_step(): every axis stepped into a copy, stored only when all three and the blocks'
 * forces are accepted (a refused step changes no axis) */
int model_step(const ModelParams *p, const ModelState *s, const ModelInputs *in, double dt, ModelState *next,
               ModelOutputs *out, ModelError *err) {
    static const char *const F_CMD_NAMES[BLOCKS_N_AXES] = {"f_cmd_x", "f_cmd_y", "f_cmd_z"};
    static const char *const F_VE_NAMES[BLOCKS_N_AXES] = {"f_ve_x", "f_ve_y", "f_ve_z"};
    const double cmds[BLOCKS_N_AXES] = {in->f_cmd_x, in->f_cmd_y, in->f_cmd_z};
    AxisParams q[BLOCKS_N_AXES];
    AxisState a[BLOCKS_N_AXES];
    AxisOutputs o[BLOCKS_N_AXES];
    ModelOutputs res;
    double f_ve[3];
    int i;
    for (i = 0; i < BLOCKS_N_AXES; i++)
        if (!isfinite(cmds[i])) return model_refuse(err, "input", F_CMD_NAMES[i], cmds[i], 0, "is not a finite number");
    all_axis_params(p, q);
    for (i = 0; i < BLOCKS_N_AXES; i++) {
        axis_state(s, i, &a[i]);
        if (excalibur_step(&q[i], &a[i], cmds[i], dt, &a[i], &o[i], err)) {
            if (strcmp(err->name, "step_size") == 0) return 1; /* the same for every axis: named as it is */
            snprintf(err->text, sizeof err->text, "%s_%s", err->name, AXIS_NAMES[i]);
            return model_refuse(err, "result", err->text, err->value, 0, "would result from this step");
        }
    }
    outputs(p, o, &res);
    f_ve[0] = res.f_ve_x;
    f_ve[1] = res.f_ve_y;
    f_ve[2] = res.f_ve_z;
    for (i = 0; i < BLOCKS_N_AXES; i++)
        if (!isfinite(f_ve[i])) return model_refuse(err, "result", F_VE_NAMES[i], f_ve[i], 0, "would result from this step");
    /* accepted (next may alias s: s is not read below) */
    if (next != s) *next = *s;
    for (i = 0; i < BLOCKS_N_AXES; i++) store_axis_state(&a[i], i, next);
    *out = res;
    return 0;
}

/* a restored state: each axis's delay line as the one-axis plant accepts it */
const char *model_check_state(const ModelState *s, const ModelOutputs *out) {
    int i;
    (void)out;
    if (s->n < 0) return "its sample count is negative";
    for (i = 0; i < BLOCKS_N_AXES; i++) {
        if (s->n_pending[i] < 0 || s->n_pending[i] > EXCALIBUR_MAX_DELAY_SAMPLES)
            return "a delay line's length is out of range";
        if (s->oldest[i] < 0 || (s->n_pending[i] > 0 ? s->oldest[i] >= s->n_pending[i] : s->oldest[i] != 0))
            return "a delay line's position is out of range";
    }
    return NULL;
}
