/* The PO/PC with the Kim & Hannaford reset heuristic in C99: parameters, state, one step.
 *
 * A line-for-line mirror of fmu_src/tdpa_passivity_core.py (that module's docstring gives the
 * equations and the sign convention). Same operations in the same order, so with IEEE doubles,
 * round-to-nearest and no contraction (-ffp-contract=off) every result is the same double as
 * CPython's; tests/test_native_controller.py holds the two bit-equal. No FMI here: the FMI 2.0
 * glue is fmi2_controller.c.
 */
#ifndef PASSIVITY_MODEL_H
#define PASSIVITY_MODEL_H

#include <stddef.h>

#define PASSIVITY_PAIRING_PAPER 0
#define PASSIVITY_PAIRING_HELD 1
#define PASSIVITY_RESET_ZERO 0
#define PASSIVITY_RESET_CREDIT_ONLY 1
#define PASSIVITY_A_MAX_NO_CAP 1.0e300
#define PASSIVITY_RESET_SIGNAL_F_VE 0
#define PASSIVITY_RESET_SIGNAL_F_VE_PLUS_F_HC 1
#define PASSIVITY_RESET_AFTER_UPDATE 0
#define PASSIVITY_RESET_BEFORE_UPDATE 1
/* |input| above this is refused (the core's INPUT_LIMIT) */
#define PASSIVITY_INPUT_LIMIT 1.0e100

typedef struct {
    int pc_enabled;    /* boolean */
    int reset_enabled; /* boolean */
    double eps;        /* N, force threshold of the reset rule */
    double tau;        /* s, duration of the reset rule */
    int pairing;
    int reset_mode;
    double f_max; /* N, actuator limit */
    double v_min; /* m/s, the PC is off for |v| <= v_min */
    double a_max; /* N.s/m, cap on the PC damping */
    int reset_signal;
    int reset_order;
} PassivityParams;

typedef struct {
    double E_obs;      /* J, PO after the reset step of the last sample */
    double D_prev;     /* J, dissipation the PC delivered in the last sample */
    double f_out_prev; /* N, output held over the last interval */
    double quiet_time; /* s, how long the reset condition has held */
    int reset_active;  /* boolean: the reset fired in the last sample */
    int reset_count;   /* reset episodes (rising edges of reset_active) */
    double E_pc;          /* J, total dissipation the PC delivered */
    double E_undelivered; /* J, sum of PC shortfalls the actuator limit caused */
    long long n;          /* samples taken */
} PassivityState;

typedef struct {
    double f_out;
    double E_obs;
    double alpha;
    double f_pc;
    double E_pc;
    int reset_count;
    int reset_active;
    double E_undelivered;
} PassivityOutputs;

/* Why a parameter set or a sample was refused (the core's PassivityParameterError /
 * PassivityInputError): "<what> <name> = <value> <requirement>". Static strings only. */
typedef struct {
    const char *what;        /* "parameter", "input" or "result" */
    const char *name;        /* the variable */
    double value;            /* its value (an Integer parameter's value as a double) */
    int is_integer;          /* print value as an integer */
    const char *requirement; /* e.g. "must be >= 0 N" */
} PassivityError;

void passivity_default_params(PassivityParams *p);

/* 0 if valid; else 1 and *err names the first bad parameter (the core's validate() order). */
int passivity_validate(const PassivityParams *p, PassivityError *err);

void passivity_initial_state(PassivityState *s);
void passivity_initial_outputs(const PassivityState *s, PassivityOutputs *out);

/* One sample: 0 and *next, *out written; or 1, *err set and *next, *out untouched.
 * *state is never modified (next may alias state only when the call succeeds: it is written
 * last, after every check). */
int passivity_step(const PassivityParams *p, const PassivityState *state, double v, double f_ve,
                   double f_hc, double dt, double f_reset_noise, PassivityState *next,
                   PassivityOutputs *out, PassivityError *err);

/* Python's repr() of a double into buf: "0.001", "1e+300", "-0.0", "nan", "inf". */
void passivity_repr(double x, char *buf, size_t size);

/* "<what> <name> = <value> <requirement>" into buf (at most size bytes, always terminated);
 * value in the shortest form that reads back as the same double. */
void passivity_format_error(const PassivityError *err, char *buf, size_t size);

#endif
