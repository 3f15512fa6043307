/* FMI 2.0 co-simulation glue of a native model: model-independent (the model is model.c and
 * its generated model_table.h, see native_model.h and README.md).
 *
 * After the Modelica Reference-FMUs' layout: the equations live in model.c, this file is the
 * instance, the call-sequence checks (a mask of allowed modes per function, one BEGIN/END
 * pattern that escalates the status) and the FMI calls; variables are read and written through
 * the generated variable table, the FMU state is serialised by fmu_state.c. Rules it keeps:
 * - no global or static mutable state (only constant tables), so any number of instances may
 *   live in one process; memory only through the host's callbacks, and none in fmi2DoStep;
 * - a refused call changes nothing: a bad call sequence, value reference, time or FMU state
 *   blob gives fmi2Error, a step the model refuses fmi2Discard, with the instance exactly as
 *   before (unlike the Reference-FMUs, an error does not end the instance: it stays usable);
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
#include "fmu_state.h"
#include "native_model.h"

enum { LOG_WARNING = 0, LOG_DISCARD = 1, LOG_ERROR = 2, N_CATEGORIES = 3 };
static const char *const CATEGORIES[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError"};

/* FMI 2.0 co-simulation modes (bit flags, so a call names the modes it is allowed in) */
enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP = 4,
    MODE_TERMINATED = 8,
    MODE_ANY = 15
};

/* the modes each function is allowed in */
#define MASK_fmi2SetupExperiment MODE_INSTANTIATED
#define MASK_fmi2EnterInitializationMode MODE_INSTANTIATED
#define MASK_fmi2ExitInitializationMode MODE_INITIALIZATION
#define MASK_fmi2Terminate MODE_STEP
#define MASK_fmi2Reset MODE_ANY
#define MASK_fmi2SetDebugLogging MODE_ANY
#define MASK_fmi2GetReal MODE_ANY
#define MASK_fmi2GetInteger MODE_ANY
#define MASK_fmi2GetBoolean MODE_ANY
#define MASK_fmi2GetString MODE_ANY
#define MASK_fmi2SetReal (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
#define MASK_fmi2GetFMUstate MODE_ANY
#define MASK_fmi2SetFMUstate MODE_ANY
#define MASK_fmi2FreeFMUstate MODE_ANY
#define MASK_fmi2SerializedFMUstateSize MODE_ANY
#define MASK_fmi2SerializeFMUstate MODE_ANY
#define MASK_fmi2DeSerializeFMUstate MODE_ANY
#define MASK_fmi2DoStep MODE_STEP
#define MASK_fmi2CancelStep MODE_STEP
#define MASK_fmi2GetStatus MODE_ANY
#define MASK_fmi2GetRealStatus MODE_ANY
#define MASK_fmi2GetIntegerStatus MODE_ANY
#define MASK_fmi2GetBooleanStatus MODE_ANY
#define MASK_fmi2GetStringStatus MODE_ANY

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
    Snapshot s;      /* everything an FMU state holds */
} Instance;

typedef struct {
    unsigned magic;
    Snapshot s;
} SavedState;

/* ------------------------------------------------------------------------------------------
 * logging, call sequence */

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

/* logs an error and gives fmi2Error, for CALL(refuse(...)) */
#define refuse(inst, ...) (log_message((inst), fmi2Error, LOG_ERROR, __VA_ARGS__), fmi2Error)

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

static fmi2Status allowed(Instance *inst, const char *function, int modes) {
    if (inst->s.mode & modes) return fmi2OK;
    return refuse(inst, "%s: %s refused: the instance is in %s mode; %s is allowed %s", MODEL_IDENTIFIER, function,
                  mode_name(inst->s.mode), function, allowed_text(modes));
}

/* Every function with an instance: BEGIN_FUNCTION finds the instance (NULL or not ours: fmi2Error,
 * nothing logged) and checks the mode; CALL escalates the status and leaves at fmi2Discard or
 * worse, with nothing changed; END_FUNCTION returns the status. */
#define BEGIN_FUNCTION(F)                                       \
    const char *const function = #F;                            \
    fmi2Status status = fmi2OK;                                 \
    Instance *inst = instance_of(c);                            \
    (void)function;                                             \
    if (inst == NULL) return fmi2Error;                         \
    CALL(allowed(inst, #F, MASK_##F))

#define CALL(expression)                              \
    do {                                              \
        const fmi2Status s_ = (expression);           \
        if (s_ > status) status = s_;                 \
        if (status >= fmi2Discard) goto END_FUNCTION; \
    } while (0)

#define END_FUNCTION()     \
    goto END_FUNCTION;     \
    END_FUNCTION:          \
    return status

/* ------------------------------------------------------------------------------------------
 * instance */

static void reset_snapshot(Snapshot *s) {
    memset(s, 0, sizeof *s);
    s->mode = MODE_INSTANTIATED;
    s->time = 0.0;
    glue_default_params(&s->d.params);
    s->active = s->d.params;
    model_initial_state(&s->active, &s->d.state);
    model_initial_outputs(&s->active, &s->d.state, &s->d.out);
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
        (void)refuse(&probe, "%s: fmi2Instantiate refused: the instance name is empty", MODEL_IDENTIFIER);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        (void)refuse(&probe, "%s: fmi2Instantiate refused: this FMU supports co-simulation only "
                       "(fmuType = %d, expected fmi2CoSimulation = %d)",
               MODEL_IDENTIFIER, (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_TOKEN) != 0) {
        (void)refuse(&probe, "%s: fmi2Instantiate refused: GUID %s is not this FMU's %s (a modelDescription.xml "
                       "of another build?)",
               MODEL_IDENTIFIER, fmuGUID != NULL ? fmuGUID : "(null)", MODEL_TOKEN);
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
    int on[N_CATEGORIES];
    size_t i;
    int k;
    BEGIN_FUNCTION(fmi2SetDebugLogging);
    if (nCategories > 0 && categories == NULL)
        CALL(refuse(inst, "%s: fmi2SetDebugLogging refused: %u categories but no array", MODEL_IDENTIFIER,
                    (unsigned)nCategories));
    memcpy(on, inst->log_on, sizeof on);
    if (nCategories == 0)
        for (k = 0; k < N_CATEGORIES; k++) on[k] = loggingOn != fmi2False;
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < N_CATEGORIES; k++)
            if (categories[i] != NULL && strcmp(categories[i], CATEGORIES[k]) == 0) break;
        if (k == N_CATEGORIES)
            CALL(refuse(inst, "%s: fmi2SetDebugLogging refused: unknown log category %s (known: %s, %s, %s)",
                        MODEL_IDENTIFIER, categories[i] != NULL ? categories[i] : "(null)", CATEGORIES[0],
                        CATEGORIES[1], CATEGORIES[2]));
        on[k] = loggingOn != fmi2False;
    }
    memcpy(inst->log_on, on, sizeof on);
    END_FUNCTION();
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    char t0[48], t1[48];
    BEGIN_FUNCTION(fmi2SetupExperiment);
    (void)toleranceDefined;
    (void)tolerance;
    glue_repr(startTime, t0, sizeof t0);
    glue_repr(stopTime, t1, sizeof t1);
    if (!isfinite(startTime))
        CALL(refuse(inst, "%s: fmi2SetupExperiment refused: startTime = %s s is not a finite number",
                    MODEL_IDENTIFIER, t0));
    if (stopTimeDefined && !(stopTime >= startTime))
        CALL(refuse(inst, "%s: fmi2SetupExperiment refused: stopTime = %s s is before startTime = %s s",
                    MODEL_IDENTIFIER, t1, t0));
    inst->s.time = startTime;
    END_FUNCTION();
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN_FUNCTION(fmi2EnterInitializationMode);
    inst->s.mode = MODE_INITIALIZATION;
    END_FUNCTION();
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ModelError err;
    char why[512];
    BEGIN_FUNCTION(fmi2ExitInitializationMode);
    if (glue_validate(&inst->s.d.params, &err)) {
        glue_format_error(&err, why, sizeof why);
        /* still in initialization mode: set valid parameters and exit again */
        CALL(refuse(inst, "%s refused its parameters: %s", MODEL_IDENTIFIER, why));
    }
    inst->s.active = inst->s.d.params;
    model_initial_state(&inst->s.active, &inst->s.d.state);
    model_initial_outputs(&inst->s.active, &inst->s.d.state, &inst->s.d.out);
    inst->s.mode = MODE_STEP;
    END_FUNCTION();
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Terminate);
    inst->s.mode = MODE_TERMINATED;
    END_FUNCTION();
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN_FUNCTION(fmi2Reset);
    reset_snapshot(&inst->s); /* as after fmi2Instantiate: parameters back to their start values */
    inst->warned_step = 0;
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * get and set, through the generated variable table */

static const char *type_name(char type) {
    return type == 'R' ? "Real" : type == 'I' ? "Integer" : type == 'B' ? "Boolean" : "String";
}

/* Every value reference names a variable of `type` (arrays not NULL when nvr > 0). */
static fmi2Status check_vrs(Instance *inst, const char *function, const fmi2ValueReference vr[], size_t nvr,
                            const void *values, char type) {
    size_t i;
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || values == NULL)
        return refuse(inst, "%s: %s refused: %u value references but a NULL array", MODEL_IDENTIFIER, function,
                      (unsigned)nvr);
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= MODEL_N_VARIABLES)
            return refuse(inst, "%s: %s refused: unknown value reference %u", MODEL_IDENTIFIER, function,
                          (unsigned)vr[i]);
        if (MODEL_VARIABLES[vr[i]].kind != type)
            return refuse(inst, "%s: %s refused: %s (value reference %u) is not of type %s", MODEL_IDENTIFIER,
                          function, MODEL_VARIABLES[vr[i]].name, (unsigned)vr[i], type_name(type));
    }
    return fmi2OK;
}

/* Every variable may be set now: no outputs; parameters (all fixed) only before
 * fmi2ExitInitializationMode. */
static fmi2Status check_settable(Instance *inst, const char *function, const fmi2ValueReference vr[], size_t nvr) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        const VariableInfo *v = &MODEL_VARIABLES[vr[i]];
        if (v->causality == 'o') return refuse(inst, "%s: %s refused: %s is an output", MODEL_IDENTIFIER, function, v->name);
        if (v->causality == 'p' && inst->s.mode == MODE_STEP)
            return refuse(inst, "%s: %s refused: %s cannot be set after fmi2ExitInitializationMode (fixed "
                                "parameter; FMI 2.0 allows only inputs and tunable parameters then)",
                          MODEL_IDENTIFIER, function, v->name);
    }
    return fmi2OK;
}

static char *field_of(Instance *inst, fmi2ValueReference vr) { return (char *)&inst->s.d + MODEL_VARIABLES[vr].offset; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    size_t i;
    BEGIN_FUNCTION(fmi2GetReal);
    CALL(check_vrs(inst, function, vr, nvr, value, 'R'));
    for (i = 0; i < nvr; i++) memcpy(&value[i], field_of(inst, vr[i]), sizeof(double));
    END_FUNCTION();
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    size_t i;
    int x;
    BEGIN_FUNCTION(fmi2GetInteger);
    CALL(check_vrs(inst, function, vr, nvr, value, 'I'));
    for (i = 0; i < nvr; i++) {
        memcpy(&x, field_of(inst, vr[i]), sizeof x);
        value[i] = x;
    }
    END_FUNCTION();
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    size_t i;
    int x;
    BEGIN_FUNCTION(fmi2GetBoolean);
    CALL(check_vrs(inst, function, vr, nvr, value, 'B'));
    for (i = 0; i < nvr; i++) {
        memcpy(&x, field_of(inst, vr[i]), sizeof x);
        value[i] = x ? fmi2True : fmi2False;
    }
    END_FUNCTION();
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    BEGIN_FUNCTION(fmi2GetString);
    CALL(check_vrs(inst, function, vr, nvr, value, 'S')); /* no String variables: only nvr = 0 passes */
    END_FUNCTION();
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    size_t i;
    BEGIN_FUNCTION(fmi2SetReal);
    CALL(check_vrs(inst, function, vr, nvr, value, 'R'));
    CALL(check_settable(inst, function, vr, nvr));
    /* inputs are checked by the step, parameters when initialisation ends */
    for (i = 0; i < nvr; i++) memcpy(field_of(inst, vr[i]), &value[i], sizeof(double));
    END_FUNCTION();
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    size_t i;
    int x;
    BEGIN_FUNCTION(fmi2SetInteger);
    CALL(check_vrs(inst, function, vr, nvr, value, 'I'));
    CALL(check_settable(inst, function, vr, nvr));
    for (i = 0; i < nvr; i++) {
        x = value[i];
        memcpy(field_of(inst, vr[i]), &x, sizeof x);
    }
    END_FUNCTION();
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    size_t i;
    int x;
    BEGIN_FUNCTION(fmi2SetBoolean);
    CALL(check_vrs(inst, function, vr, nvr, value, 'B'));
    CALL(check_settable(inst, function, vr, nvr));
    for (i = 0; i < nvr; i++) {
        x = value[i] != fmi2False;
        memcpy(field_of(inst, vr[i]), &x, sizeof x);
    }
    END_FUNCTION();
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    BEGIN_FUNCTION(fmi2SetString);
    CALL(check_vrs(inst, function, vr, nvr, value, 'S'));
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * FMU state: in memory a SavedState, serialised by fmu_state.c */

static SavedState *saved_of(fmi2FMUstate state) {
    SavedState *saved = (SavedState *)state;
    return (saved != NULL && saved->magic == SAVED_MAGIC) ? saved : NULL;
}

static fmi2Status new_saved(Instance *inst, const char *function, SavedState **saved) {
    *saved = (SavedState *)inst->allocate(1, sizeof(SavedState));
    if (*saved == NULL) return refuse(inst, "%s: %s failed: out of memory", MODEL_IDENTIFIER, function);
    (*saved)->magic = SAVED_MAGIC;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi2GetFMUstate);
    if (FMUstate == NULL) CALL(refuse(inst, "%s: fmi2GetFMUstate refused: NULL FMUstate pointer", MODEL_IDENTIFIER));
    if (*FMUstate != NULL) { /* overwrite a state this FMU gave out before */
        saved = saved_of(*FMUstate);
        if (saved == NULL)
            CALL(refuse(inst, "%s: fmi2GetFMUstate refused: *FMUstate is neither NULL nor a state of this FMU",
                        MODEL_IDENTIFIER));
    } else {
        CALL(new_saved(inst, function, &saved));
        *FMUstate = saved;
    }
    saved->s = inst->s;
    END_FUNCTION();
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi2SetFMUstate);
    saved = saved_of(FMUstate);
    if (saved == NULL)
        CALL(refuse(inst, "%s: fmi2SetFMUstate refused: the FMUstate is not a state of this FMU; the "
                          "instance is unchanged", MODEL_IDENTIFIER));
    inst->s = saved->s;
    END_FUNCTION();
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi2FreeFMUstate);
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    saved = saved_of(*FMUstate);
    if (saved == NULL)
        CALL(refuse(inst, "%s: fmi2FreeFMUstate refused: the FMUstate is not a state of this FMU", MODEL_IDENTIFIER));
    saved->magic = 0;
    inst->free(saved);
    *FMUstate = NULL;
    END_FUNCTION();
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi2SerializedFMUstateSize);
    saved = saved_of(FMUstate);
    if (saved == NULL || size == NULL)
        CALL(refuse(inst, "%s: fmi2SerializedFMUstateSize refused: %s", MODEL_IDENTIFIER,
                    saved == NULL ? "the FMUstate is not a state of this FMU" : "NULL size pointer"));
    *size = state_encode(&saved->s, MODEL_TOKEN, NULL);
    END_FUNCTION();
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    SavedState *saved;
    size_t needed;
    BEGIN_FUNCTION(fmi2SerializeFMUstate);
    saved = saved_of(FMUstate);
    if (saved == NULL || serializedState == NULL)
        CALL(refuse(inst, "%s: fmi2SerializeFMUstate refused: %s", MODEL_IDENTIFIER,
                    saved == NULL ? "the FMUstate is not a state of this FMU" : "NULL buffer"));
    needed = state_encode(&saved->s, MODEL_TOKEN, NULL);
    if (size < needed)
        CALL(refuse(inst, "%s: fmi2SerializeFMUstate refused: the buffer holds %u bytes, the state needs %u",
                    MODEL_IDENTIFIER, (unsigned)size, (unsigned)needed));
    state_encode(&saved->s, MODEL_TOKEN, (unsigned char *)serializedState);
    END_FUNCTION();
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    SavedState *saved;
    Snapshot s;
    const char *why = "";
    BEGIN_FUNCTION(fmi2DeSerializeFMUstate);
    if (FMUstate == NULL)
        CALL(refuse(inst, "%s: fmi2DeSerializeFMUstate refused: NULL FMUstate pointer", MODEL_IDENTIFIER));
    if (*FMUstate != NULL && saved_of(*FMUstate) == NULL)
        CALL(refuse(inst, "%s: fmi2DeSerializeFMUstate refused: *FMUstate is neither NULL nor a state of this FMU",
                    MODEL_IDENTIFIER));
    s = inst->s;
    if (state_decode((const unsigned char *)serializedState, size, MODEL_TOKEN, MODE_ANY,
                     MODE_STEP | MODE_TERMINATED, &s, &why))
        CALL(refuse(inst, "%s: fmi2DeSerializeFMUstate refused a blob of %u bytes: %s; nothing was changed",
                    MODEL_IDENTIFIER, (unsigned)size, why));
    saved = saved_of(*FMUstate);
    if (saved == NULL) CALL(new_saved(inst, function, &saved));
    saved->s = s;
    *FMUstate = saved;
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * co-simulation */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    char message[1024];
    int taken;
    BEGIN_FUNCTION(fmi2DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (glue_step_time_differs(&inst->s, "fmi2DoStep", currentCommunicationPoint, message, sizeof message))
        CALL(refuse(inst, "%s", message));
    taken = glue_step_whole(&inst->s, &inst->warned_step, currentCommunicationPoint, communicationStepSize, message,
                            sizeof message);
    if (taken == GLUE_STEP_REFUSED) {
        log_message(inst, fmi2Discard, LOG_DISCARD, "%s", message);
        CALL(fmi2Discard);
    }
    if (taken == GLUE_STEP_WARNED) {
        log_message(inst, fmi2Warning, LOG_WARNING, "%s", message);
        CALL(fmi2Warning);
    }
    END_FUNCTION();
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN_FUNCTION(fmi2CancelStep);
    CALL(refuse(inst, "%s: fmi2CancelStep refused: fmi2DoStep is synchronous, there is no step to cancel",
                MODEL_IDENTIFIER));
    END_FUNCTION();
}

/* not supported (the capability flags say so): always fmi2Error, in any mode */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return refuse(instance_of(c), "%s: fmi2SetRealInputDerivatives refused: canInterpolateInputs is false",
                  MODEL_IDENTIFIER);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return refuse(instance_of(c), "%s: fmi2GetRealOutputDerivatives refused: maxOutputDerivativeOrder is 0",
                  MODEL_IDENTIFIER);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return refuse(instance_of(c), "%s: fmi2GetDirectionalDerivative refused: providesDirectionalDerivative is false",
                  MODEL_IDENTIFIER);
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN_FUNCTION(fmi2GetStatus);
    (void)s;
    (void)value;
    CALL(fmi2Discard); /* fmi2DoStep never returns fmi2Pending: no status to ask for */
    END_FUNCTION();
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN_FUNCTION(fmi2GetRealStatus);
    if (s != fmi2LastSuccessfulTime || value == NULL) CALL(fmi2Discard);
    *value = inst->s.time;
    END_FUNCTION();
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN_FUNCTION(fmi2GetIntegerStatus);
    (void)s;
    (void)value;
    CALL(fmi2Discard);
    END_FUNCTION();
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN_FUNCTION(fmi2GetBooleanStatus);
    if (s != fmi2Terminated || value == NULL) CALL(fmi2Discard);
    *value = fmi2False; /* the model never asks to end the simulation */
    END_FUNCTION();
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN_FUNCTION(fmi2GetStringStatus);
    (void)s;
    (void)value;
    CALL(fmi2Discard);
    END_FUNCTION();
}
