/* FMI 2.0 co-simulation glue of the native PassivityController (model: passivity_model.c).
 *
 * After the Modelica Reference-FMUs' layout: the model equations live in their own file, this
 * file is the instance, the call-sequence checks and the FMU state. Rules it keeps:
 * - no global or static mutable state (only constant tables), so any number of instances may
 *   live in one process; memory only through the host's callbacks, and none in fmi2DoStep;
 * - a refused call changes nothing: a bad call sequence, value reference, time or FMU state
 *   blob gives fmi2Error, bad inputs fmi2Discard, with the instance exactly as before;
 * - messages go to the host's logger by category: errors and warnings always, the rest only
 *   when logging is on;
 * - the instance keeps its own time: set by fmi2SetupExperiment, advanced to
 *   currentCommunicationPoint + h by each accepted step, restored with the FMU state; a step
 *   whose currentCommunicationPoint differs from it is refused.
 * The FMI 2.0 headers come from the host tool (tdpa build: fmpy's c-code folder).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "passivity_model.h"

#define MODEL_IDENTIFIER "PassivityControllerNative"
/* tdpa build copies this GUID into modelDescription.xml; change it when the interface changes */
#define MODEL_GUID "{9a77446c-54fe-4ecb-a816-12016ac2c173}"
#define NOMINAL_STEP_S 0.001 /* the step the default parameters assume (tau = 10 samples) */

/* The variables, in value-reference order (the pythonfmu controller's VARIABLES table order):
 * tdpa build checks this table and the enum against that table before it compiles. */
enum ValueReference {
    VR_v = 0,
    VR_f_ve = 1,
    VR_f_hc = 2,
    VR_f_reset_noise = 3,
    VR_f_out = 4,
    VR_E_obs = 5,
    VR_alpha = 6,
    VR_f_pc = 7,
    VR_E_pc = 8,
    VR_E_undelivered = 9,
    VR_reset_count = 10,
    VR_reset_active = 11,
    VR_pc_enabled = 12,
    VR_reset_enabled = 13,
    VR_eps = 14,
    VR_tau = 15,
    VR_pairing = 16,
    VR_reset_mode = 17,
    VR_f_max = 18,
    VR_v_min = 19,
    VR_a_max = 20,
    VR_reset_signal = 21,
    VR_reset_order = 22,
    N_VARIABLES = 23
};

typedef struct {
    const char *name;
    char type;      /* 'R' Real, 'I' Integer, 'B' Boolean */
    char causality; /* 'i' input, 'o' output, 'p' parameter */
} VariableInfo;

static const VariableInfo VARIABLES[N_VARIABLES] = {
    {"v", 'R', 'i'},
    {"f_ve", 'R', 'i'},
    {"f_hc", 'R', 'i'},
    {"f_reset_noise", 'R', 'i'},
    {"f_out", 'R', 'o'},
    {"E_obs", 'R', 'o'},
    {"alpha", 'R', 'o'},
    {"f_pc", 'R', 'o'},
    {"E_pc", 'R', 'o'},
    {"E_undelivered", 'R', 'o'},
    {"reset_count", 'I', 'o'},
    {"reset_active", 'B', 'o'},
    {"pc_enabled", 'B', 'p'},
    {"reset_enabled", 'B', 'p'},
    {"eps", 'R', 'p'},
    {"tau", 'R', 'p'},
    {"pairing", 'I', 'p'},
    {"reset_mode", 'I', 'p'},
    {"f_max", 'R', 'p'},
    {"v_min", 'R', 'p'},
    {"a_max", 'R', 'p'},
    {"reset_signal", 'I', 'p'},
    {"reset_order", 'I', 'p'},
};

enum { LOG_WARNING = 0, LOG_DISCARD = 1, LOG_ERROR = 2, N_CATEGORIES = 3 };
static const char *const CATEGORIES[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError"};

/* FMI 2.0 co-simulation states (bit flags, so a call can name the states it is allowed in) */
enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP = 4,
    MODE_TERMINATED = 8,
    MODE_ANY = 15
};

/* Everything an FMU state holds: the instance minus the host's callbacks, name and logging. */
typedef struct {
    int mode;
    double time;                 /* s */
    double inputs[4];            /* v, f_ve, f_hc, f_reset_noise */
    PassivityParams params;      /* the parameter variables as set */
    PassivityParams active;      /* the parameters accepted by fmi2ExitInitializationMode */
    PassivityState state;
    PassivityOutputs out;
} Snapshot;

#define INSTANCE_MAGIC 0x54445041u /* "TDPA" */
#define SAVED_MAGIC 0x50435354u    /* "PCST" */

typedef struct {
    unsigned magic;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocate;
    fmi2CallbackFreeMemory free;
    fmi2ComponentEnvironment env;
    char *name;
    int log_on[N_CATEGORIES];
    int warned_step; /* the step-size warning is given once per instance (and fmi2Reset) */
    Snapshot s;
} Instance;

typedef struct {
    unsigned magic;
    Snapshot s;
} SavedState;

/* ------------------------------------------------------------------------------------------
 * logging */

static void log_message(const Instance *c, fmi2Status status, int category, const char *fmt, ...) {
    char text[1024], escaped[2048];
    size_t i, j = 0;
    va_list ap;
    /* errors and warnings always reach the host, as the Reference-FMUs do; the rest follows
     * fmi2SetDebugLogging */
    if (c == NULL || c->logger == NULL || (status == fmi2OK && !c->log_on[category])) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the logger takes a printf format: double any '%' so the text prints as is */
    for (i = 0; text[i] != '\0' && j + 2 < sizeof escaped; i++) {
        if (text[i] == '%') escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    c->logger(c->env, c->name, status, CATEGORIES[category], escaped);
}

#define LOG_ERROR_MSG(c, ...) log_message((c), fmi2Error, LOG_ERROR, __VA_ARGS__)

static const char *mode_name(int mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "instantiated";
    case MODE_INITIALIZATION: return "initialization";
    case MODE_STEP: return "step";
    case MODE_TERMINATED: return "terminated";
    default: return "unknown";
    }
}

static const char *allowed_text(int modes) {
    switch (modes) {
    case MODE_INSTANTIATED: return "only after fmi2Instantiate or fmi2Reset";
    case MODE_INITIALIZATION: return "only after fmi2EnterInitializationMode";
    case MODE_STEP: return "only after fmi2ExitInitializationMode and before fmi2Terminate";
    case MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP: return "only before fmi2Terminate";
    default: return "not now";
    }
}

static Instance *instance_of(fmi2Component c) {
    Instance *inst = (Instance *)c;
    return (inst != NULL && inst->magic == INSTANCE_MAGIC) ? inst : NULL;
}

/* The instance if it may make call `function` in its current mode; else logs and gives NULL. */
static Instance *checked(fmi2Component c, const char *function, int modes) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return NULL;
    if (!(inst->s.mode & modes)) {
        LOG_ERROR_MSG(inst, "%s: %s refused: the instance is in %s mode; %s is allowed %s", MODEL_IDENTIFIER,
                      function, mode_name(inst->s.mode), function, allowed_text(modes));
        return NULL;
    }
    return inst;
}

/* ------------------------------------------------------------------------------------------
 * instance */

static void reset_snapshot(Snapshot *s) {
    memset(s, 0, sizeof *s);
    s->mode = MODE_INSTANTIATED;
    s->time = 0.0;
    s->inputs[0] = s->inputs[1] = s->inputs[2] = s->inputs[3] = 0.0;
    passivity_default_params(&s->params);
    s->active = s->params;
    passivity_initial_state(&s->state);
    passivity_initial_outputs(&s->state, &s->out);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    Instance probe; /* logs before the instance exists */
    size_t n;
    int k;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL) return NULL;
    memset(&probe, 0, sizeof probe);
    probe.logger = functions->logger;
    probe.env = functions->componentEnvironment;
    probe.name = (char *)(instanceName != NULL ? instanceName : "");
    probe.log_on[LOG_ERROR] = loggingOn != fmi2False;
    if (instanceName == NULL || instanceName[0] == '\0') {
        LOG_ERROR_MSG(&probe, "%s: fmi2Instantiate refused: the instance name is empty", MODEL_IDENTIFIER);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        LOG_ERROR_MSG(&probe, "%s: fmi2Instantiate refused: this FMU supports co-simulation only "
                              "(fmuType = %d, expected fmi2CoSimulation = %d)",
                      MODEL_IDENTIFIER, (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        LOG_ERROR_MSG(&probe, "%s: fmi2Instantiate refused: GUID %s is not this FMU's %s (a modelDescription.xml "
                              "of another build?)",
                      MODEL_IDENTIFIER, fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    n = strlen(instanceName) + 1;
    if (inst == NULL) return NULL;
    memset(inst, 0, sizeof *inst);
    inst->name = (char *)functions->allocateMemory(n, 1);
    if (inst->name == NULL) {
        functions->freeMemory(inst);
        return NULL;
    }
    memcpy(inst->name, instanceName, n);
    inst->magic = INSTANCE_MAGIC;
    inst->logger = functions->logger;
    inst->allocate = functions->allocateMemory;
    inst->free = functions->freeMemory;
    inst->env = functions->componentEnvironment;
    for (k = 0; k < N_CATEGORIES; k++) inst->log_on[k] = loggingOn != fmi2False;
    inst->warned_step = 0;
    reset_snapshot(&inst->s);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = instance_of(c);
    fmi2CallbackFreeMemory release;
    if (inst == NULL) return;
    release = inst->free;
    inst->magic = 0; /* a second free of the same pointer then finds no instance */
    release(inst->name);
    release(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = instance_of(c);
    int on[N_CATEGORIES];
    size_t i;
    int k;
    if (inst == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2SetDebugLogging refused: %u categories but no array", MODEL_IDENTIFIER,
                      (unsigned)nCategories);
        return fmi2Error;
    }
    memcpy(on, inst->log_on, sizeof on);
    if (nCategories == 0)
        for (k = 0; k < N_CATEGORIES; k++) on[k] = loggingOn != fmi2False;
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < N_CATEGORIES; k++)
            if (categories[i] != NULL && strcmp(categories[i], CATEGORIES[k]) == 0) break;
        if (k == N_CATEGORIES) {
            LOG_ERROR_MSG(inst, "%s: fmi2SetDebugLogging refused: unknown log category %s (known: %s, %s, %s)",
                          MODEL_IDENTIFIER, categories[i] != NULL ? categories[i] : "(null)", CATEGORIES[0],
                          CATEGORIES[1], CATEGORIES[2]);
            return fmi2Error;
        }
        on[k] = loggingOn != fmi2False;
    }
    memcpy(inst->log_on, on, sizeof on);
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *inst = checked(c, "fmi2SetupExperiment", MODE_INSTANTIATED);
    char t0[48], t1[48];
    (void)toleranceDefined;
    (void)tolerance;
    if (inst == NULL) return fmi2Error;
    passivity_repr(startTime, t0, sizeof t0);
    passivity_repr(stopTime, t1, sizeof t1);
    if (!isfinite(startTime)) {
        LOG_ERROR_MSG(inst, "%s: fmi2SetupExperiment refused: startTime = %s s is not a finite number",
                      MODEL_IDENTIFIER, t0);
        return fmi2Error;
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        LOG_ERROR_MSG(inst, "%s: fmi2SetupExperiment refused: stopTime = %s s is before startTime = %s s",
                      MODEL_IDENTIFIER, t1, t0);
        return fmi2Error;
    }
    inst->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = checked(c, "fmi2EnterInitializationMode", MODE_INSTANTIATED);
    if (inst == NULL) return fmi2Error;
    inst->s.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = checked(c, "fmi2ExitInitializationMode", MODE_INITIALIZATION);
    PassivityError err;
    char why[512];
    if (inst == NULL) return fmi2Error;
    if (passivity_validate(&inst->s.params, &err)) {
        passivity_format_error(&err, why, sizeof why);
        LOG_ERROR_MSG(inst, "%s refused its parameters: %s", MODEL_IDENTIFIER, why);
        return fmi2Error; /* still in initialization mode: set valid parameters and exit again */
    }
    inst->s.active = inst->s.params;
    passivity_initial_state(&inst->s.state);
    passivity_initial_outputs(&inst->s.state, &inst->s.out);
    inst->s.mode = MODE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = checked(c, "fmi2Terminate", MODE_STEP);
    if (inst == NULL) return fmi2Error;
    inst->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = checked(c, "fmi2Reset", MODE_ANY);
    if (inst == NULL) return fmi2Error;
    reset_snapshot(&inst->s); /* as after fmi2Instantiate: parameters back to their start values */
    inst->warned_step = 0;
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------
 * get and set */

/* Whether every value reference names a variable of `type`; if not, logs why. */
static int check_vrs(Instance *inst, const char *function, const fmi2ValueReference vr[], size_t nvr,
                     const void *values, char type) {
    size_t i;
    if (nvr == 0) return 1;
    if (vr == NULL || values == NULL) {
        LOG_ERROR_MSG(inst, "%s: %s refused: %u value references but a NULL array", MODEL_IDENTIFIER, function,
                      (unsigned)nvr);
        return 0;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= N_VARIABLES) {
            LOG_ERROR_MSG(inst, "%s: %s refused: unknown value reference %u", MODEL_IDENTIFIER, function,
                          (unsigned)vr[i]);
            return 0;
        }
        if (VARIABLES[vr[i]].type != type) {
            LOG_ERROR_MSG(inst, "%s: %s refused: %s (value reference %u) is not of type %s", MODEL_IDENTIFIER,
                          function, VARIABLES[vr[i]].name, (unsigned)vr[i],
                          type == 'R' ? "Real" : type == 'I' ? "Integer" : type == 'B' ? "Boolean" : "String");
            return 0;
        }
    }
    return 1;
}

/* Whether every variable may be set now: no outputs; parameters (all fixed) only before
 * fmi2ExitInitializationMode; nothing after fmi2Terminate. */
static int check_settable(Instance *inst, const char *function, const fmi2ValueReference vr[], size_t nvr) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        const VariableInfo *v = &VARIABLES[vr[i]];
        if (v->causality == 'o') {
            LOG_ERROR_MSG(inst, "%s: %s refused: %s is an output", MODEL_IDENTIFIER, function, v->name);
            return 0;
        }
        if (v->causality == 'p' && inst->s.mode == MODE_STEP) {
            LOG_ERROR_MSG(inst, "%s: %s refused: %s cannot be set after fmi2ExitInitializationMode (fixed "
                                "parameter; FMI 2.0 allows only inputs and tunable parameters then)",
                          MODEL_IDENTIFIER, function, v->name);
            return 0;
        }
    }
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = checked(c, "fmi2GetReal", MODE_ANY);
    const Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2GetReal", vr, nvr, value, 'R')) return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_v: value[i] = s->inputs[0]; break;
        case VR_f_ve: value[i] = s->inputs[1]; break;
        case VR_f_hc: value[i] = s->inputs[2]; break;
        case VR_f_reset_noise: value[i] = s->inputs[3]; break;
        case VR_f_out: value[i] = s->out.f_out; break;
        case VR_E_obs: value[i] = s->out.E_obs; break;
        case VR_alpha: value[i] = s->out.alpha; break;
        case VR_f_pc: value[i] = s->out.f_pc; break;
        case VR_E_pc: value[i] = s->out.E_pc; break;
        case VR_E_undelivered: value[i] = s->out.E_undelivered; break;
        case VR_eps: value[i] = s->params.eps; break;
        case VR_tau: value[i] = s->params.tau; break;
        case VR_f_max: value[i] = s->params.f_max; break;
        case VR_v_min: value[i] = s->params.v_min; break;
        case VR_a_max: value[i] = s->params.a_max; break;
        default: break; /* not Real: excluded by check_vrs */
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *inst = checked(c, "fmi2GetInteger", MODE_ANY);
    const Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2GetInteger", vr, nvr, value, 'I')) return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_reset_count: value[i] = s->out.reset_count; break;
        case VR_pairing: value[i] = s->params.pairing; break;
        case VR_reset_mode: value[i] = s->params.reset_mode; break;
        case VR_reset_signal: value[i] = s->params.reset_signal; break;
        case VR_reset_order: value[i] = s->params.reset_order; break;
        default: break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *inst = checked(c, "fmi2GetBoolean", MODE_ANY);
    const Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2GetBoolean", vr, nvr, value, 'B')) return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_reset_active: value[i] = s->out.reset_active ? fmi2True : fmi2False; break;
        case VR_pc_enabled: value[i] = s->params.pc_enabled ? fmi2True : fmi2False; break;
        case VR_reset_enabled: value[i] = s->params.reset_enabled ? fmi2True : fmi2False; break;
        default: break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Instance *inst = checked(c, "fmi2GetString", MODE_ANY);
    if (inst == NULL || !check_vrs(inst, "fmi2GetString", vr, nvr, value, 'S')) return fmi2Error;
    return fmi2OK; /* no String variables: only nvr = 0 gets here */
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *inst = checked(c, "fmi2SetReal", MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP);
    Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2SetReal", vr, nvr, value, 'R') ||
        !check_settable(inst, "fmi2SetReal", vr, nvr))
        return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) { /* inputs are checked by the step (NaN, inf, beyond 1e100: fmi2Discard) */
        case VR_v: s->inputs[0] = value[i]; break;
        case VR_f_ve: s->inputs[1] = value[i]; break;
        case VR_f_hc: s->inputs[2] = value[i]; break;
        case VR_f_reset_noise: s->inputs[3] = value[i]; break;
        case VR_eps: s->params.eps = value[i]; break; /* parameters: by fmi2ExitInitializationMode */
        case VR_tau: s->params.tau = value[i]; break;
        case VR_f_max: s->params.f_max = value[i]; break;
        case VR_v_min: s->params.v_min = value[i]; break;
        case VR_a_max: s->params.a_max = value[i]; break;
        default: break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *inst = checked(c, "fmi2SetInteger", MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP);
    Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2SetInteger", vr, nvr, value, 'I') ||
        !check_settable(inst, "fmi2SetInteger", vr, nvr))
        return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_pairing: s->params.pairing = value[i]; break;
        case VR_reset_mode: s->params.reset_mode = value[i]; break;
        case VR_reset_signal: s->params.reset_signal = value[i]; break;
        case VR_reset_order: s->params.reset_order = value[i]; break;
        default: break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *inst = checked(c, "fmi2SetBoolean", MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP);
    Snapshot *s;
    size_t i;
    if (inst == NULL || !check_vrs(inst, "fmi2SetBoolean", vr, nvr, value, 'B') ||
        !check_settable(inst, "fmi2SetBoolean", vr, nvr))
        return fmi2Error;
    s = &inst->s;
    for (i = 0; i < nvr; i++) {
        switch (vr[i]) {
        case VR_pc_enabled: s->params.pc_enabled = value[i] != fmi2False; break;
        case VR_reset_enabled: s->params.reset_enabled = value[i] != fmi2False; break;
        default: break;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    Instance *inst = checked(c, "fmi2SetString", MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP);
    if (inst == NULL || !check_vrs(inst, "fmi2SetString", vr, nvr, value, 'S')) return fmi2Error;
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------
 * FMU state: in memory a SavedState; serialised, a fixed little-endian layout:
 *   0  8 bytes  magic "TDPAPCN\0"
 *   8  u32      layout version (1)
 *  12  u32      total size in bytes, this header and the checksum included
 *  16  40 bytes the GUID, NUL-padded
 *  56  ...      the Snapshot, field by field (doubles as IEEE 754 binary64, ints as i32, n as i64)
 * end-8 u64     FNV-1a 64 of every byte before it */

static const unsigned char BLOB_MAGIC[8] = {'T', 'D', 'P', 'A', 'P', 'C', 'N', 0};
#define BLOB_VERSION 1u
#define BLOB_GUID_BYTES 40

typedef struct {
    unsigned char *p; /* NULL: only count */
    const unsigned char *q;
    size_t pos, size;
} Cursor;

static void put_u64(Cursor *w, unsigned long long x) {
    int i;
    for (i = 0; i < 8; i++, w->pos++)
        if (w->p) w->p[w->pos] = (unsigned char)(x >> (8 * i));
}
static void put_u32(Cursor *w, unsigned long x) {
    int i;
    for (i = 0; i < 4; i++, w->pos++)
        if (w->p) w->p[w->pos] = (unsigned char)(x >> (8 * i));
}
static void put_f64(Cursor *w, double x) {
    unsigned long long u;
    memcpy(&u, &x, sizeof u);
    put_u64(w, u);
}
static void put_i32(Cursor *w, int x) { put_u32(w, (unsigned long)(unsigned)x); }

static unsigned long long get_u64(Cursor *r) {
    unsigned long long x = 0;
    int i;
    for (i = 0; i < 8; i++, r->pos++) x |= (unsigned long long)r->q[r->pos] << (8 * i);
    return x;
}
static unsigned long get_u32(Cursor *r) {
    unsigned long x = 0;
    int i;
    for (i = 0; i < 4; i++, r->pos++) x |= (unsigned long)r->q[r->pos] << (8 * i);
    return x;
}
static double get_f64(Cursor *r) {
    unsigned long long u = get_u64(r);
    double x;
    memcpy(&x, &u, sizeof x);
    return x;
}
static int get_i32(Cursor *r) {
    unsigned long u = get_u32(r);
    return u >= 0x80000000ul ? (int)((long)u - 0x100000000l) : (int)u;
}

static void put_params(Cursor *w, const PassivityParams *p) {
    put_i32(w, p->pc_enabled);
    put_i32(w, p->reset_enabled);
    put_f64(w, p->eps);
    put_f64(w, p->tau);
    put_i32(w, p->pairing);
    put_i32(w, p->reset_mode);
    put_f64(w, p->f_max);
    put_f64(w, p->v_min);
    put_f64(w, p->a_max);
    put_i32(w, p->reset_signal);
    put_i32(w, p->reset_order);
}
static void get_params(Cursor *r, PassivityParams *p) {
    p->pc_enabled = get_i32(r);
    p->reset_enabled = get_i32(r);
    p->eps = get_f64(r);
    p->tau = get_f64(r);
    p->pairing = get_i32(r);
    p->reset_mode = get_i32(r);
    p->f_max = get_f64(r);
    p->v_min = get_f64(r);
    p->a_max = get_f64(r);
    p->reset_signal = get_i32(r);
    p->reset_order = get_i32(r);
}

static unsigned long long fnv1a(const unsigned char *data, size_t n) {
    unsigned long long h = 14695981039346656037ull;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= data[i];
        h *= 1099511628211ull;
    }
    return h;
}

/* Writes the blob into out (NULL: only counts); returns its size. */
static size_t encode(const Snapshot *s, unsigned char *out) {
    Cursor w;
    size_t i, total;
    char guid[BLOB_GUID_BYTES];
    w.p = out;
    w.q = NULL;
    w.pos = 0;
    w.size = 0;
    for (i = 0; i < sizeof BLOB_MAGIC; i++, w.pos++)
        if (out) out[w.pos] = BLOB_MAGIC[i];
    put_u32(&w, BLOB_VERSION);
    put_u32(&w, 0); /* total size, filled in below */
    memset(guid, 0, sizeof guid);
    strncpy(guid, MODEL_GUID, sizeof guid - 1);
    for (i = 0; i < sizeof guid; i++, w.pos++)
        if (out) out[w.pos] = (unsigned char)guid[i];
    put_i32(&w, s->mode);
    put_f64(&w, s->time);
    for (i = 0; i < 4; i++) put_f64(&w, s->inputs[i]);
    put_params(&w, &s->params);
    put_params(&w, &s->active);
    put_f64(&w, s->state.E_obs);
    put_f64(&w, s->state.D_prev);
    put_f64(&w, s->state.f_out_prev);
    put_f64(&w, s->state.quiet_time);
    put_i32(&w, s->state.reset_active);
    put_i32(&w, s->state.reset_count);
    put_f64(&w, s->state.E_pc);
    put_f64(&w, s->state.E_undelivered);
    put_u64(&w, (unsigned long long)s->state.n);
    put_f64(&w, s->out.f_out);
    put_f64(&w, s->out.E_obs);
    put_f64(&w, s->out.alpha);
    put_f64(&w, s->out.f_pc);
    put_f64(&w, s->out.E_pc);
    put_i32(&w, s->out.reset_count);
    put_i32(&w, s->out.reset_active);
    put_f64(&w, s->out.E_undelivered);
    total = w.pos + 8;
    if (out) {
        Cursor h;
        h.p = out;
        h.pos = sizeof BLOB_MAGIC + 4;
        put_u32(&h, (unsigned long)total);
        put_u64(&w, fnv1a(out, w.pos));
    }
    return total;
}

static int is_bool(int x) { return x == 0 || x == 1; }

/* Decodes a blob into *s; 0 on success, else 1 and *why says what is wrong (*s untouched). */
static int decode(const unsigned char *data, size_t size, Snapshot *s, const char **why) {
    Cursor r;
    Snapshot t;
    PassivityError err;
    size_t expected = encode(s, NULL), i;
    char guid[BLOB_GUID_BYTES];
    if (data == NULL || size < sizeof BLOB_MAGIC + 8) {
        *why = "it is too short to hold the header";
        return 1;
    }
    if (memcmp(data, BLOB_MAGIC, sizeof BLOB_MAGIC) != 0) {
        *why = "it is not a " MODEL_IDENTIFIER " FMU state (wrong magic bytes: another FMU's state?)";
        return 1;
    }
    r.p = NULL;
    r.q = data;
    r.pos = sizeof BLOB_MAGIC;
    r.size = size;
    if (get_u32(&r) != BLOB_VERSION) {
        *why = "its layout version is not 1";
        return 1;
    }
    if (get_u32(&r) != size || size != expected) {
        *why = "its size does not match its header and layout version 1 (truncated or padded)";
        return 1;
    }
    if (get_u64(&(Cursor){NULL, data, size - 8, size}) != fnv1a(data, size - 8)) {
        *why = "its checksum does not match (corrupt)";
        return 1;
    }
    for (i = 0; i < sizeof guid; i++) guid[i] = (char)data[r.pos++];
    guid[sizeof guid - 1] = '\0';
    if (strcmp(guid, MODEL_GUID) != 0) {
        *why = "it was saved by a build of the FMU with another GUID";
        return 1;
    }
    memset(&t, 0, sizeof t);
    t.mode = get_i32(&r);
    t.time = get_f64(&r);
    for (i = 0; i < 4; i++) t.inputs[i] = get_f64(&r);
    get_params(&r, &t.params);
    get_params(&r, &t.active);
    t.state.E_obs = get_f64(&r);
    t.state.D_prev = get_f64(&r);
    t.state.f_out_prev = get_f64(&r);
    t.state.quiet_time = get_f64(&r);
    t.state.reset_active = get_i32(&r);
    t.state.reset_count = get_i32(&r);
    t.state.E_pc = get_f64(&r);
    t.state.E_undelivered = get_f64(&r);
    t.state.n = (long long)get_u64(&r);
    t.out.f_out = get_f64(&r);
    t.out.E_obs = get_f64(&r);
    t.out.alpha = get_f64(&r);
    t.out.f_pc = get_f64(&r);
    t.out.E_pc = get_f64(&r);
    t.out.reset_count = get_i32(&r);
    t.out.reset_active = get_i32(&r);
    t.out.E_undelivered = get_f64(&r);
    /* a consistent checksum over inconsistent content: built by hand, refuse it too */
    if (t.mode != MODE_INSTANTIATED && t.mode != MODE_INITIALIZATION && t.mode != MODE_STEP &&
        t.mode != MODE_TERMINATED) {
        *why = "its FMI mode is not one of instantiated, initialization, step, terminated";
        return 1;
    }
    if (!isfinite(t.time) || !isfinite(t.state.E_obs) || !isfinite(t.state.D_prev) ||
        !isfinite(t.state.f_out_prev) || !isfinite(t.state.quiet_time) || !isfinite(t.state.E_pc) ||
        !isfinite(t.state.E_undelivered) || !isfinite(t.out.f_out) || !isfinite(t.out.E_obs) ||
        !isfinite(t.out.alpha) || !isfinite(t.out.f_pc) || !isfinite(t.out.E_pc) || !isfinite(t.out.E_undelivered) ||
        t.state.reset_count < 0 || t.out.reset_count < 0 || t.state.n < 0 || !is_bool(t.state.reset_active) ||
        !is_bool(t.out.reset_active) || !is_bool(t.params.pc_enabled) || !is_bool(t.params.reset_enabled)) {
        *why = "it holds a non-finite time, state or output, or an out-of-range count or flag";
        return 1;
    }
    if ((t.mode == MODE_STEP || t.mode == MODE_TERMINATED) && passivity_validate(&t.active, &err)) {
        *why = "it holds parameters the FMU would not have accepted";
        return 1;
    }
    *s = t;
    return 0;
}

static SavedState *saved_of(fmi2FMUstate state) {
    SavedState *saved = (SavedState *)state;
    return (saved != NULL && saved->magic == SAVED_MAGIC) ? saved : NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = checked(c, "fmi2GetFMUstate", MODE_ANY);
    SavedState *saved;
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2GetFMUstate refused: NULL FMUstate pointer", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (*FMUstate != NULL) { /* overwrite a state this FMU gave out before */
        saved = saved_of(*FMUstate);
        if (saved == NULL) {
            LOG_ERROR_MSG(inst, "%s: fmi2GetFMUstate refused: *FMUstate is neither NULL nor a state of this FMU",
                          MODEL_IDENTIFIER);
            return fmi2Error;
        }
    } else {
        saved = (SavedState *)inst->allocate(1, sizeof(SavedState));
        if (saved == NULL) {
            LOG_ERROR_MSG(inst, "%s: fmi2GetFMUstate failed: out of memory", MODEL_IDENTIFIER);
            return fmi2Error;
        }
        saved->magic = SAVED_MAGIC;
        *FMUstate = saved;
    }
    saved->s = inst->s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = checked(c, "fmi2SetFMUstate", MODE_ANY);
    SavedState *saved;
    if (inst == NULL) return fmi2Error;
    saved = saved_of(FMUstate);
    if (saved == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2SetFMUstate refused: the FMUstate is not a state of this FMU; the "
                            "instance is unchanged", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    inst->s = saved->s;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = checked(c, "fmi2FreeFMUstate", MODE_ANY);
    SavedState *saved;
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    saved = saved_of(*FMUstate);
    if (saved == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2FreeFMUstate refused: the FMUstate is not a state of this FMU",
                      MODEL_IDENTIFIER);
        return fmi2Error;
    }
    saved->magic = 0;
    inst->free(saved);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *inst = checked(c, "fmi2SerializedFMUstateSize", MODE_ANY);
    SavedState *saved;
    if (inst == NULL) return fmi2Error;
    saved = saved_of(FMUstate);
    if (saved == NULL || size == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2SerializedFMUstateSize refused: %s", MODEL_IDENTIFIER,
                      saved == NULL ? "the FMUstate is not a state of this FMU" : "NULL size pointer");
        return fmi2Error;
    }
    *size = encode(&saved->s, NULL);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    Instance *inst = checked(c, "fmi2SerializeFMUstate", MODE_ANY);
    SavedState *saved;
    size_t needed;
    if (inst == NULL) return fmi2Error;
    saved = saved_of(FMUstate);
    if (saved == NULL || serializedState == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2SerializeFMUstate refused: %s", MODEL_IDENTIFIER,
                      saved == NULL ? "the FMUstate is not a state of this FMU" : "NULL buffer");
        return fmi2Error;
    }
    needed = encode(&saved->s, NULL);
    if (size < needed) {
        LOG_ERROR_MSG(inst, "%s: fmi2SerializeFMUstate refused: the buffer holds %u bytes, the state needs %u",
                      MODEL_IDENTIFIER, (unsigned)size, (unsigned)needed);
        return fmi2Error;
    }
    encode(&saved->s, (unsigned char *)serializedState);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = checked(c, "fmi2DeSerializeFMUstate", MODE_ANY);
    SavedState *saved;
    Snapshot s;
    const char *why = "";
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2DeSerializeFMUstate refused: NULL FMUstate pointer", MODEL_IDENTIFIER);
        return fmi2Error;
    }
    if (*FMUstate != NULL && saved_of(*FMUstate) == NULL) {
        LOG_ERROR_MSG(inst, "%s: fmi2DeSerializeFMUstate refused: *FMUstate is neither NULL nor a state of this FMU",
                      MODEL_IDENTIFIER);
        return fmi2Error;
    }
    s = inst->s;
    if (decode((const unsigned char *)serializedState, size, &s, &why)) {
        LOG_ERROR_MSG(inst, "%s: fmi2DeSerializeFMUstate refused a blob of %u bytes: %s; nothing was changed",
                      MODEL_IDENTIFIER, (unsigned)size, why);
        return fmi2Error;
    }
    saved = saved_of(*FMUstate);
    if (saved == NULL) {
        saved = (SavedState *)inst->allocate(1, sizeof(SavedState));
        if (saved == NULL) {
            LOG_ERROR_MSG(inst, "%s: fmi2DeSerializeFMUstate failed: out of memory", MODEL_IDENTIFIER);
            return fmi2Error;
        }
        saved->magic = SAVED_MAGIC;
    }
    saved->s = s;
    *FMUstate = saved;
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------
 * co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *inst = checked(c, "fmi2DoStep", MODE_STEP);
    PassivityState next;
    PassivityOutputs out;
    PassivityError err;
    char why[512], t_given[48], t_own[48], h_text[48];
    double t = currentCommunicationPoint, h = communicationStepSize, scale;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (inst == NULL) return fmi2Error;
    scale = fabs(inst->s.time) > 1.0 ? fabs(inst->s.time) : 1.0;
    if (!(fabs(t - inst->s.time) <= 1e-9 * scale)) {
        passivity_repr(t, t_given, sizeof t_given);
        passivity_repr(inst->s.time, t_own, sizeof t_own);
        LOG_ERROR_MSG(inst, "%s: fmi2DoStep refused: currentCommunicationPoint = %s s but the instance's time is "
                            "%s s (its start time plus the steps taken); nothing was changed",
                      MODEL_IDENTIFIER, t_given, t_own);
        return fmi2Error;
    }
    if (passivity_step(&inst->s.active, &inst->s.state, inst->s.inputs[0], inst->s.inputs[1], inst->s.inputs[2], h,
                       inst->s.inputs[3], &next, &out, &err)) {
        passivity_format_error(&err, why, sizeof why);
        passivity_repr(t, t_given, sizeof t_given);
        /* fmi2Discard: the state is untouched and the host may retry with good inputs */
        log_message(inst, fmi2Discard, LOG_DISCARD, "%s step at t = %s s refused: %s", MODEL_IDENTIFIER, t_given,
                    why);
        return fmi2Discard;
    }
    inst->s.state = next;
    inst->s.out = out;
    inst->s.time = t + h;
    if (!inst->warned_step && !(fabs(h - NOMINAL_STEP_S) <= 1e-9 * NOMINAL_STEP_S)) {
        inst->warned_step = 1;
        passivity_repr(h, h_text, sizeof h_text);
        log_message(inst, fmi2Warning, LOG_WARNING,
                    "%s: communication step size %s s is not the 1 ms the defaults assume: each step is one "
                    "sample with dT = the step, and the reset rule counts tau in time (warned once)",
                    MODEL_IDENTIFIER, h_text);
        return fmi2Warning;
    }
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = checked(c, "fmi2CancelStep", MODE_STEP);
    if (inst == NULL) return fmi2Error;
    LOG_ERROR_MSG(inst, "%s: fmi2CancelStep refused: fmi2DoStep is synchronous, there is no step to cancel",
                  MODEL_IDENTIFIER);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    Instance *inst = instance_of(c);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    LOG_ERROR_MSG(inst, "%s: fmi2SetRealInputDerivatives refused: canInterpolateInputs is false",
                  MODEL_IDENTIFIER);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    Instance *inst = instance_of(c);
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    LOG_ERROR_MSG(inst, "%s: fmi2GetRealOutputDerivatives refused: maxOutputDerivativeOrder is 0",
                  MODEL_IDENTIFIER);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    Instance *inst = instance_of(c);
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    LOG_ERROR_MSG(inst, "%s: fmi2GetDirectionalDerivative refused: providesDirectionalDerivative is false",
                  MODEL_IDENTIFIER);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *inst = checked(c, "fmi2GetStatus", MODE_ANY);
    (void)s;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return fmi2Discard; /* fmi2DoStep never returns fmi2Pending: no status to ask for */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = checked(c, "fmi2GetRealStatus", MODE_ANY);
    if (inst == NULL) return fmi2Error;
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = inst->s.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *inst = checked(c, "fmi2GetIntegerStatus", MODE_ANY);
    (void)s;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *inst = checked(c, "fmi2GetBooleanStatus", MODE_ANY);
    if (inst == NULL) return fmi2Error;
    if (s == fmi2Terminated && value != NULL) {
        *value = fmi2False; /* the controller never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *inst = checked(c, "fmi2GetStringStatus", MODE_ANY);
    (void)s;
    (void)value;
    if (inst == NULL) return fmi2Error;
    return fmi2Discard;
}
