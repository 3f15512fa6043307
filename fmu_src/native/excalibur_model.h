/* One axis of the Excalibur haptic device with hand, haptic controller and virtual wall in C99:
 * parameters, their validation, state, one communication step.
 *
 * A line-for-line mirror of fmu_src/tdpa_excalibur_core.py (that module's docstring gives the
 * equations and the sign convention). Same operations in the same order, the same libm calls
 * (tanh, exp, sqrt, pow), so with IEEE doubles, round-to-nearest and no contraction
 * (-ffp-contract=off) every result is the same double as CPython's; tests/test_native_plant.py
 * holds the two bit-equal. No FMI here.
 */
#ifndef EXCALIBUR_MODEL_H
#define EXCALIBUR_MODEL_H

#include <stddef.h>

/* the core's MAX_DELAY_SAMPLES, MAX_SUBSTEPS, MAX_NOISE_SEED, RK4_STABLE_RADIUS */
#define EXCALIBUR_MAX_DELAY_SAMPLES 1000
#define EXCALIBUR_MAX_SUBSTEPS 1000
#define EXCALIBUR_MAX_NOISE_SEED 2147483647
#define EXCALIBUR_RK4_STABLE_RADIUS 2.5

/* The fields of ExcaliburParams in PARAMETER_SPECS order (Real: double, Integer and Boolean:
 * int); tests/test_native_plant.py checks the order against the table. */
typedef struct {
    double k_wall;             /* N/m */
    double b_wall;             /* N.s/m */
    double x_wall;             /* m */
    double m_device;           /* kg */
    double b_device;           /* N.s/m */
    double f_coulomb;          /* N */
    double v_coulomb_smooth;   /* m/s */
    double encoder_resolution; /* m */
    double f_max;              /* N */
    double m_hand;             /* kg */
    double b_hand;             /* N.s/m */
    double k_hand;             /* N/m */
    double x_push;             /* m */
    double v_approach;         /* m/s */
    double gap;                /* m */
    double fc_gain;            /* N */
    double fc_deadband;        /* m/s */
    double f_gravity_comp;     /* N */
    int delay_samples;
    double v_filter_cutoff; /* Hz */
    int obj_enabled;        /* boolean */
    double b_obj;           /* N.s/m */
    double obj_x_start;     /* m */
    double obj_x_end;       /* m */
    int n_substeps;
    double reset_noise; /* N */
    int noise_seed;
} ExcaliburParams;

/* PlantState; the delay line is a ring buffer of the first delay_samples entries of f_pending,
 * oldest at f_pending[oldest]. */
typedef struct {
    double x;      /* m, true position of handle and hand */
    double v;      /* m/s, true velocity */
    double x_meas; /* m, quantised position sampled at the last communication point */
    double v_meas; /* m/s, measured velocity at the last communication point */
    double f_applied;  /* N, force held over the last step, after saturation */
    double E_actuator; /* J */
    double W_hand;     /* J */
    double D_damping;  /* J */
    double D_friction; /* J */
    long long n;       /* samples taken */
    int n_pending;     /* delay_samples */
    int oldest;
    double f_pending[EXCALIBUR_MAX_DELAY_SAMPLES]; /* N, commands waiting out the delay */
} ExcaliburState;

/* PlantOutputs, in its field order */
typedef struct {
    double x;
    double v;
    double f_ve;
    double f_hc;
    double x_true;
    double v_true;
    double f_applied;
    double E_actuator;
    int in_contact; /* boolean */
    double W_hand;
    double D_damping;
    double D_friction;
    double E_kinetic;
    double f_reset_noise;
} ExcaliburOutputs;

/* Why a parameter set or a step was refused (the core's PlantParameterError / PlantInputError):
 * "parameter <name> = <value> is invalid: <requirement>" or
 * "<what> <name> = <value> <requirement>; the plant state was left unchanged". */
typedef struct {
    const char *what;     /* "parameter", "input" or "result" */
    const char *name;     /* the variable */
    double value;         /* its value (an Integer or Boolean parameter's value as a double) */
    int is_integer;       /* print value as an integer */
    char requirement[160]; /* e.g. "must be >= 0 N/m" */
} ExcaliburError;

void excalibur_default_params(ExcaliburParams *p);

/* ExcaliburParams.validate(): 0 if valid; else 1 and *err names the first bad parameter. */
int excalibur_validate(const ExcaliburParams *p, ExcaliburError *err);

/* max_step_size(): the longest communication step [s] the RK4 sub-steps integrate stably. */
double excalibur_max_step_size(const ExcaliburParams *p);

/* initial_state(p, h) and outputs_of(p, s) */
void excalibur_initial_state(const ExcaliburParams *p, double h, ExcaliburState *s);
void excalibur_outputs_of(const ExcaliburParams *p, const ExcaliburState *s, ExcaliburOutputs *out);

/* plant_step(): 0 and *next, *out written; or 1, *err set and *next, *out untouched. *state is
 * never modified unless next == state and the call succeeds (written last, after every check). */
int excalibur_step(const ExcaliburParams *p, const ExcaliburState *state, double f_cmd, double h,
                   ExcaliburState *next, ExcaliburOutputs *out, ExcaliburError *err);

/* The core's exception message for *err into buf (at most size bytes, always terminated). */
void excalibur_format_error(const ExcaliburError *err, char *buf, size_t size);

#endif
