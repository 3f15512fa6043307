/* FMI 3.0 co-simulation glue of a native model: model-independent, the same model files as the
 * FMI 2.0 glue (model.c, model_table.h; see native_model.h and README.md) and the same pattern
 * (mode masks, BEGIN/CALL/END, variables through the generated table, fmu_state.c).
 *
 * FMI 3 specifics:
 * - value references are the table's; the independent variable `time` follows them
 *   (MODEL_N_VARIABLES). Real is Float64, Integer Int32, Boolean fmi3Boolean; a variable is a
 *   scalar or an array of consecutive fields (MODEL_VARIABLE_COUNT_TABLE), and nValues must be
 *   the number of values the value references hold;
 * - the instantiationToken is MODEL_TOKEN; a saved state carries it;
 * - a sampled model (MODEL_FIXED_STEP > 0, the controller) declares fixedInternalStepSize =
 *   MODEL_FIXED_STEP and takes samples of exactly that length. A communication step of n whole
 *   samples (n >= 1, to 1e-9 relative) runs n samples with the inputs held, all or nothing (a
 *   sample the model refuses: fmi3Discard, nothing changed), with one warning for the first step
 *   of n > 1; any other step size is refused with fmi3Error and nothing changed;
 * - a model that integrates over the step itself (MODEL_FIXED_STEP = 0, the plant) takes any
 *   communication step as one model_step, as in FMI 2.0: a step it refuses is fmi3Discard with
 *   nothing changed, and MODEL_NOMINAL_STEP's one-time warning is the FMI 2.0 glue's;
 * - no event mode, clocks, early return or intermediate update (Scheduled Execution and Model
 *   Exchange instantiation are refused).
 * Rules as in fmi2_glue.c: no mutable globals, no allocation in fmi3DoStep, a refused call
 * changes nothing and the instance stays usable, errors and warnings logged always, the rest
 * only with logging on.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_state.h"
#include "native_model.h"

#define VR_TIME MODEL_N_VARIABLES

/* values per variable: 1 for a scalar, an array's length */
static const size_t VARIABLE_COUNTS[MODEL_N_VARIABLES] = MODEL_VARIABLE_COUNT_TABLE;

enum { LOG_WARNING = 0, LOG_DISCARD = 1, LOG_ERROR = 2, N_CATEGORIES = 3 };
static const char *const CATEGORIES[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError"};

/* FMI 3.0 co-simulation modes this FMU has (bit flags) */
enum {
    MODE_INSTANTIATED = 1,
    MODE_INITIALIZATION = 2,
    MODE_STEP = 4,
    MODE_TERMINATED = 8,
    MODE_ANY = 15
};
#define MODE_BEFORE_TERMINATE (MODE_INSTANTIATED | MODE_INITIALIZATION | MODE_STEP)

#define MASK_fmi3SetDebugLogging MODE_ANY
#define MASK_fmi3EnterInitializationMode MODE_INSTANTIATED
#define MASK_fmi3ExitInitializationMode MODE_INITIALIZATION
#define MASK_fmi3Terminate MODE_STEP
#define MASK_fmi3Reset MODE_ANY
#define MASK_fmi3GetFloat64 MODE_ANY
#define MASK_fmi3GetInt32 MODE_ANY
#define MASK_fmi3GetBoolean MODE_ANY
#define MASK_fmi3SetFloat64 MODE_BEFORE_TERMINATE
#define MASK_fmi3SetInt32 MODE_BEFORE_TERMINATE
#define MASK_fmi3SetBoolean MODE_BEFORE_TERMINATE
#define MASK_fmi3GetFMUState MODE_ANY
#define MASK_fmi3SetFMUState MODE_ANY
#define MASK_fmi3FreeFMUState MODE_ANY
#define MASK_fmi3SerializedFMUStateSize MODE_ANY
#define MASK_fmi3SerializeFMUState MODE_ANY
#define MASK_fmi3DeserializeFMUState MODE_ANY
#define MASK_fmi3DoStep MODE_STEP
#define MASK_fmi3GetNumberOfVariableDependencies MODE_ANY
#define MASK_fmi3GetVariableDependencies MODE_ANY

#define INSTANCE_MAGIC 0x54445033u /* "TDP3" */
#define SAVED_MAGIC 0x50435333u    /* "PCS3" */

typedef struct {
    unsigned magic;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    int log_on[N_CATEGORIES];
    int warned_step; /* the held-inputs warning is given once per instance (and fmi3Reset) */
    Snapshot s;
} Instance;

typedef struct {
    unsigned magic;
    Snapshot s;
} SavedState;

/* ------------------------------------------------------------------------------------------
 * logging, call sequence */

static void log_message(const Instance *c, fmi3Status status, int category, const char *fmt, ...) {
    char text[1024];
    va_list ap;
    /* errors and warnings always reach the host; the rest follows fmi3SetDebugLogging */
    if (c == NULL || c->logger == NULL || (status == fmi3OK && !c->log_on[category])) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    c->logger(c->env, status, CATEGORIES[category], text); /* FMI 3: the message is plain text */
}

#define refuse(inst, ...) (log_message((inst), fmi3Error, LOG_ERROR, __VA_ARGS__), fmi3Error)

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
    case MODE_INSTANTIATED: return "only after fmi3InstantiateCoSimulation or fmi3Reset";
    case MODE_INITIALIZATION: return "only after fmi3EnterInitializationMode";
    case MODE_STEP: return "only after fmi3ExitInitializationMode and before fmi3Terminate";
    case MODE_BEFORE_TERMINATE: return "only before fmi3Terminate";
    default: return "not now";
    }
}

static Instance *instance_of(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    return (inst != NULL && inst->magic == INSTANCE_MAGIC) ? inst : NULL;
}

static fmi3Status allowed(Instance *inst, const char *function, int modes) {
    if (inst->s.mode & modes) return fmi3OK;
    return refuse(inst, "%s: %s refused: the instance is in %s mode; %s is allowed %s", MODEL_IDENTIFIER, function,
                  mode_name(inst->s.mode), function, allowed_text(modes));
}

#define BEGIN_FUNCTION_IN(F, MODES)                             \
    const char *const function = #F;                            \
    fmi3Status status = fmi3OK;                                 \
    Instance *inst = instance_of(instance);                     \
    (void)function;                                             \
    if (inst == NULL) return fmi3Error;                         \
    CALL(allowed(inst, #F, MODES))

#define BEGIN_FUNCTION(F) BEGIN_FUNCTION_IN(F, MASK_##F)

#define CALL(expression)                              \
    do {                                              \
        const fmi3Status s_ = (expression);           \
        if (s_ > status) status = s_;                 \
        if (status >= fmi3Discard) goto END_FUNCTION; \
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

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    Instance probe; /* logs before the instance exists */
    int k;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* the FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate is false */
    memset(&probe, 0, sizeof probe);
    probe.logger = logMessage;
    probe.env = instanceEnvironment;
    probe.log_on[LOG_ERROR] = loggingOn;
    if (instanceName == NULL || instanceName[0] == '\0') {
        (void)refuse(&probe, "%s: fmi3InstantiateCoSimulation refused: the instance name is empty", MODEL_IDENTIFIER);
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, MODEL_TOKEN) != 0) {
        (void)refuse(&probe, "%s: fmi3InstantiateCoSimulation refused: instantiationToken %s is not this FMU's %s (a "
                             "modelDescription.xml of another build?)",
                     MODEL_IDENTIFIER, instantiationToken != NULL ? instantiationToken : "(null)", MODEL_TOKEN);
        return NULL;
    }
    if (eventModeUsed) {
        (void)refuse(&probe, "%s: fmi3InstantiateCoSimulation refused: eventModeUsed, but hasEventMode is false",
                     MODEL_IDENTIFIER);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        (void)refuse(&probe, "%s: fmi3InstantiateCoSimulation refused: %u required intermediate variables, but "
                             "providesIntermediateUpdate is false",
                     MODEL_IDENTIFIER, (unsigned)nRequiredIntermediateVariables);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance)); /* FMI 3: the FMU allocates its own memory */
    if (inst == NULL) return NULL;
    inst->magic = INSTANCE_MAGIC;
    inst->logger = logMessage;
    inst->env = instanceEnvironment;
    for (k = 0; k < N_CATEGORIES; k++) inst->log_on[k] = loggingOn;
    reset_snapshot(&inst->s);
    return inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    Instance probe;
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    memset(&probe, 0, sizeof probe);
    probe.logger = logMessage;
    probe.env = instanceEnvironment;
    probe.log_on[LOG_ERROR] = loggingOn;
    (void)refuse(&probe, "%s: fmi3InstantiateModelExchange refused: this FMU supports co-simulation only",
                 MODEL_IDENTIFIER);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    Instance probe;
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    memset(&probe, 0, sizeof probe);
    probe.logger = logMessage;
    probe.env = instanceEnvironment;
    probe.log_on[LOG_ERROR] = loggingOn;
    (void)refuse(&probe, "%s: fmi3InstantiateScheduledExecution refused: this FMU supports co-simulation only",
                 MODEL_IDENTIFIER);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *inst = instance_of(instance);
    if (inst == NULL) return;
    inst->magic = 0; /* a second free of the same pointer then finds no instance */
    free(inst);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    int on[N_CATEGORIES];
    size_t i;
    int k;
    BEGIN_FUNCTION(fmi3SetDebugLogging);
    if (nCategories > 0 && categories == NULL)
        CALL(refuse(inst, "%s: fmi3SetDebugLogging refused: %u categories but no array", MODEL_IDENTIFIER,
                    (unsigned)nCategories));
    memcpy(on, inst->log_on, sizeof on);
    if (nCategories == 0)
        for (k = 0; k < N_CATEGORIES; k++) on[k] = loggingOn;
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < N_CATEGORIES; k++)
            if (categories[i] != NULL && strcmp(categories[i], CATEGORIES[k]) == 0) break;
        if (k == N_CATEGORIES)
            CALL(refuse(inst, "%s: fmi3SetDebugLogging refused: unknown log category %s (known: %s, %s, %s)",
                        MODEL_IDENTIFIER, categories[i] != NULL ? categories[i] : "(null)", CATEGORIES[0],
                        CATEGORIES[1], CATEGORIES[2]));
        on[k] = loggingOn;
    }
    memcpy(inst->log_on, on, sizeof on);
    END_FUNCTION();
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    char t0[48], t1[48];
    BEGIN_FUNCTION(fmi3EnterInitializationMode);
    (void)toleranceDefined;
    (void)tolerance;
    glue_repr(startTime, t0, sizeof t0);
    glue_repr(stopTime, t1, sizeof t1);
    if (!isfinite(startTime))
        CALL(refuse(inst, "%s: fmi3EnterInitializationMode refused: startTime = %s s is not a finite number",
                    MODEL_IDENTIFIER, t0));
    if (stopTimeDefined && !(stopTime >= startTime))
        CALL(refuse(inst, "%s: fmi3EnterInitializationMode refused: stopTime = %s s is before startTime = %s s",
                    MODEL_IDENTIFIER, t1, t0));
    inst->s.time = startTime;
    inst->s.mode = MODE_INITIALIZATION;
    END_FUNCTION();
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ModelError err;
    char why[512];
    BEGIN_FUNCTION(fmi3ExitInitializationMode);
    if (glue_validate(&inst->s.d.params, &err)) {
        glue_format_error(&err, why, sizeof why);
        CALL(refuse(inst, "%s refused its parameters: %s", MODEL_IDENTIFIER, why)); /* still initialising */
    }
    inst->s.active = inst->s.d.params;
    model_initial_state(&inst->s.active, &inst->s.d.state);
    model_initial_outputs(&inst->s.active, &inst->s.d.state, &inst->s.d.out);
    inst->s.mode = MODE_STEP; /* eventModeUsed is false: straight to step mode */
    END_FUNCTION();
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN_FUNCTION(fmi3Terminate);
    inst->s.mode = MODE_TERMINATED;
    END_FUNCTION();
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN_FUNCTION(fmi3Reset);
    reset_snapshot(&inst->s);
    inst->warned_step = 0;
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * get and set, through the generated variable table */

static const char *kind_name(char kind) {
    return kind == 'R' ? "Float64" : kind == 'I' ? "Int32" : kind == 'B' ? "Boolean" : "?";
}

/* Every value reference names a variable of `type` ("Float64", "Int32", "Boolean", or a type
 * the FMU has none of), nValues is the number of values they hold, arrays not NULL. `time` is a
 * Float64 output here. */
static fmi3Status check_vrs(Instance *inst, const char *function, const fmi3ValueReference vr[], size_t nvr,
                            const void *values, size_t nValues, const char *type) {
    size_t i, total = 0;
    if (nvr == 0) {
        if (nValues == 0) return fmi3OK;
        return refuse(inst, "%s: %s refused: nValues = %u for no value references", MODEL_IDENTIFIER, function,
                      (unsigned)nValues);
    }
    if (vr == NULL || values == NULL)
        return refuse(inst, "%s: %s refused: %u value references but a NULL array", MODEL_IDENTIFIER, function,
                      (unsigned)nvr);
    for (i = 0; i < nvr; i++) {
        const char *kind;
        if (vr[i] > VR_TIME)
            return refuse(inst, "%s: %s refused: unknown value reference %u", MODEL_IDENTIFIER, function,
                          (unsigned)vr[i]);
        kind = vr[i] == VR_TIME ? "Float64" : kind_name(MODEL_VARIABLES[vr[i]].kind);
        if (strcmp(kind, type) != 0)
            return refuse(inst, "%s: %s refused: %s (value reference %u) is not of type %s", MODEL_IDENTIFIER,
                          function, vr[i] == VR_TIME ? "time" : MODEL_VARIABLES[vr[i]].name, (unsigned)vr[i], type);
        total += vr[i] == VR_TIME ? 1 : VARIABLE_COUNTS[vr[i]];
    }
    if (nValues != total)
        return refuse(inst, "%s: %s refused: nValues = %u, but the %u value references hold %u values",
                      MODEL_IDENTIFIER, function, (unsigned)nValues, (unsigned)nvr, (unsigned)total);
    return fmi3OK;
}

/* Every variable may be set now: no outputs or time; parameters (all fixed) only before
 * fmi3ExitInitializationMode. */
static fmi3Status check_settable(Instance *inst, const char *function, const fmi3ValueReference vr[], size_t nvr) {
    size_t i;
    for (i = 0; i < nvr; i++) {
        const VariableInfo *v;
        if (vr[i] == VR_TIME)
            return refuse(inst, "%s: %s refused: time is the independent variable", MODEL_IDENTIFIER, function);
        v = &MODEL_VARIABLES[vr[i]];
        if (v->causality == 'o') return refuse(inst, "%s: %s refused: %s is an output", MODEL_IDENTIFIER, function, v->name);
        if (v->causality == 'p' && inst->s.mode == MODE_STEP)
            return refuse(inst, "%s: %s refused: %s cannot be set after fmi3ExitInitializationMode (fixed "
                                "parameter)", MODEL_IDENTIFIER, function, v->name);
    }
    return fmi3OK;
}

static char *field_of(Instance *inst, fmi3ValueReference vr) { return (char *)&inst->s.d + MODEL_VARIABLES[vr].offset; }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    size_t i, k = 0;
    BEGIN_FUNCTION(fmi3GetFloat64);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Float64"));
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VR_TIME) {
            values[k++] = inst->s.time;
        } else {
            memcpy(&values[k], field_of(inst, vr[i]), VARIABLE_COUNTS[vr[i]] * sizeof(double));
            k += VARIABLE_COUNTS[vr[i]];
        }
    }
    END_FUNCTION();
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    size_t i, j, k = 0;
    int x;
    BEGIN_FUNCTION(fmi3GetInt32);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Int32"));
    for (i = 0; i < nvr; i++)
        for (j = 0; j < VARIABLE_COUNTS[vr[i]]; j++) {
            memcpy(&x, field_of(inst, vr[i]) + j * sizeof x, sizeof x);
            values[k++] = x;
        }
    END_FUNCTION();
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues) {
    size_t i, j, k = 0;
    int x;
    BEGIN_FUNCTION(fmi3GetBoolean);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Boolean"));
    for (i = 0; i < nvr; i++)
        for (j = 0; j < VARIABLE_COUNTS[vr[i]]; j++) {
            memcpy(&x, field_of(inst, vr[i]) + j * sizeof x, sizeof x);
            values[k++] = x ? fmi3True : fmi3False;
        }
    END_FUNCTION();
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    size_t i, k = 0;
    BEGIN_FUNCTION(fmi3SetFloat64);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Float64"));
    CALL(check_settable(inst, function, vr, nvr));
    for (i = 0; i < nvr; i++) {
        memcpy(field_of(inst, vr[i]), &values[k], VARIABLE_COUNTS[vr[i]] * sizeof(double));
        k += VARIABLE_COUNTS[vr[i]];
    }
    END_FUNCTION();
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    size_t i, j, k = 0;
    int x;
    BEGIN_FUNCTION(fmi3SetInt32);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Int32"));
    CALL(check_settable(inst, function, vr, nvr));
    for (i = 0; i < nvr; i++)
        for (j = 0; j < VARIABLE_COUNTS[vr[i]]; j++) {
            x = values[k++];
            memcpy(field_of(inst, vr[i]) + j * sizeof x, &x, sizeof x);
        }
    END_FUNCTION();
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    size_t i, j, k = 0;
    int x;
    BEGIN_FUNCTION(fmi3SetBoolean);
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Boolean"));
    CALL(check_settable(inst, function, vr, nvr));
    for (i = 0; i < nvr; i++)
        for (j = 0; j < VARIABLE_COUNTS[vr[i]]; j++) {
            x = values[k++] ? 1 : 0;
            memcpy(field_of(inst, vr[i]) + j * sizeof x, &x, sizeof x);
        }
    END_FUNCTION();
}

/* the types this FMU has no variable of: only nValueReferences = 0 passes */
#define NO_VARIABLES_OF(T, CT)                                                                            \
    fmi3Status fmi3Get##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CT values[],  \
                          size_t nValues) {                                                               \
        BEGIN_FUNCTION_IN(fmi3Get##T, MODE_ANY);                                                          \
        CALL(check_vrs(inst, function, vr, nvr, values, nValues, #T));                                    \
        END_FUNCTION();                                                                                   \
    }                                                                                                     \
    fmi3Status fmi3Set##T(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,               \
                          const CT values[], size_t nValues) {                                            \
        BEGIN_FUNCTION_IN(fmi3Set##T, MODE_BEFORE_TERMINATE);                                             \
        CALL(check_vrs(inst, function, vr, nvr, values, nValues, #T));                                    \
        END_FUNCTION();                                                                                   \
    }
NO_VARIABLES_OF(Float32, fmi3Float32)
NO_VARIABLES_OF(Int8, fmi3Int8)
NO_VARIABLES_OF(UInt8, fmi3UInt8)
NO_VARIABLES_OF(Int16, fmi3Int16)
NO_VARIABLES_OF(UInt16, fmi3UInt16)
NO_VARIABLES_OF(UInt32, fmi3UInt32)
NO_VARIABLES_OF(Int64, fmi3Int64)
NO_VARIABLES_OF(UInt64, fmi3UInt64)
NO_VARIABLES_OF(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    BEGIN_FUNCTION_IN(fmi3GetBinary, MODE_ANY);
    (void)valueSizes;
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Binary"));
    END_FUNCTION();
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    BEGIN_FUNCTION_IN(fmi3SetBinary, MODE_BEFORE_TERMINATE);
    (void)valueSizes;
    CALL(check_vrs(inst, function, vr, nvr, values, nValues, "Binary"));
    END_FUNCTION();
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    BEGIN_FUNCTION_IN(fmi3GetClock, MODE_ANY);
    CALL(check_vrs(inst, function, vr, nvr, values, nvr, "Clock"));
    END_FUNCTION();
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    BEGIN_FUNCTION_IN(fmi3SetClock, MODE_BEFORE_TERMINATE);
    CALL(check_vrs(inst, function, vr, nvr, values, nvr, "Clock"));
    END_FUNCTION();
}

/* the variables' dependencies are the ModelStructure's (outputs on every input): not listed */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    BEGIN_FUNCTION(fmi3GetNumberOfVariableDependencies);
    (void)valueReference;
    (void)nDependencies;
    CALL(refuse(inst, "%s: fmi3GetNumberOfVariableDependencies refused: dependencies are not provided",
                MODEL_IDENTIFIER));
    END_FUNCTION();
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    BEGIN_FUNCTION(fmi3GetVariableDependencies);
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    CALL(refuse(inst, "%s: fmi3GetVariableDependencies refused: dependencies are not provided", MODEL_IDENTIFIER));
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * FMU state */

static SavedState *saved_of(fmi3FMUState state) {
    SavedState *saved = (SavedState *)state;
    return (saved != NULL && saved->magic == SAVED_MAGIC) ? saved : NULL;
}

static fmi3Status new_saved(Instance *inst, const char *function, SavedState **saved) {
    *saved = (SavedState *)calloc(1, sizeof(SavedState));
    if (*saved == NULL) return refuse(inst, "%s: %s failed: out of memory", MODEL_IDENTIFIER, function);
    (*saved)->magic = SAVED_MAGIC;
    return fmi3OK;
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi3GetFMUState);
    if (FMUState == NULL) CALL(refuse(inst, "%s: fmi3GetFMUState refused: NULL FMUState pointer", MODEL_IDENTIFIER));
    if (*FMUState != NULL) { /* overwrite a state this FMU gave out before */
        saved = saved_of(*FMUState);
        if (saved == NULL)
            CALL(refuse(inst, "%s: fmi3GetFMUState refused: *FMUState is neither NULL nor a state of this FMU",
                        MODEL_IDENTIFIER));
    } else {
        CALL(new_saved(inst, function, &saved));
        *FMUState = saved;
    }
    saved->s = inst->s;
    END_FUNCTION();
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi3SetFMUState);
    saved = saved_of(FMUState);
    if (saved == NULL)
        CALL(refuse(inst, "%s: fmi3SetFMUState refused: the FMUState is not a state of this FMU; the instance is "
                          "unchanged", MODEL_IDENTIFIER));
    inst->s = saved->s;
    END_FUNCTION();
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi3FreeFMUState);
    if (FMUState == NULL || *FMUState == NULL) return fmi3OK;
    saved = saved_of(*FMUState);
    if (saved == NULL)
        CALL(refuse(inst, "%s: fmi3FreeFMUState refused: the FMUState is not a state of this FMU", MODEL_IDENTIFIER));
    saved->magic = 0;
    free(saved);
    *FMUState = NULL;
    END_FUNCTION();
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    SavedState *saved;
    BEGIN_FUNCTION(fmi3SerializedFMUStateSize);
    saved = saved_of(FMUState);
    if (saved == NULL || size == NULL)
        CALL(refuse(inst, "%s: fmi3SerializedFMUStateSize refused: %s", MODEL_IDENTIFIER,
                    saved == NULL ? "the FMUState is not a state of this FMU" : "NULL size pointer"));
    *size = state_encode(&saved->s, MODEL_TOKEN, NULL);
    END_FUNCTION();
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    SavedState *saved;
    size_t needed;
    BEGIN_FUNCTION(fmi3SerializeFMUState);
    saved = saved_of(FMUState);
    if (saved == NULL || serializedState == NULL)
        CALL(refuse(inst, "%s: fmi3SerializeFMUState refused: %s", MODEL_IDENTIFIER,
                    saved == NULL ? "the FMUState is not a state of this FMU" : "NULL buffer"));
    needed = state_encode(&saved->s, MODEL_TOKEN, NULL);
    if (size < needed)
        CALL(refuse(inst, "%s: fmi3SerializeFMUState refused: the buffer holds %u bytes, the state needs %u",
                    MODEL_IDENTIFIER, (unsigned)size, (unsigned)needed));
    state_encode(&saved->s, MODEL_TOKEN, (unsigned char *)serializedState);
    END_FUNCTION();
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    SavedState *saved;
    Snapshot s;
    const char *why = "";
    BEGIN_FUNCTION(fmi3DeserializeFMUState);
    if (FMUState == NULL)
        CALL(refuse(inst, "%s: fmi3DeserializeFMUState refused: NULL FMUState pointer", MODEL_IDENTIFIER));
    if (*FMUState != NULL && saved_of(*FMUState) == NULL)
        CALL(refuse(inst, "%s: fmi3DeserializeFMUState refused: *FMUState is neither NULL nor a state of this FMU",
                    MODEL_IDENTIFIER));
    s = inst->s;
    if (state_decode((const unsigned char *)serializedState, size, MODEL_TOKEN, MODE_ANY, MODE_STEP | MODE_TERMINATED,
                     &s, &why))
        CALL(refuse(inst, "%s: fmi3DeserializeFMUState refused a blob of %u bytes: %s; nothing was changed",
                    MODEL_IDENTIFIER, (unsigned)size, why));
    saved = saved_of(*FMUState);
    if (saved == NULL) CALL(new_saved(inst, function, &saved));
    saved->s = s;
    *FMUState = saved;
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * co-simulation */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                      fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelState next;
    ModelOutputs out;
    ModelError err;
    char why[512], message[1024], t_given[48], h_text[48], fixed_text[48];
    double t = currentCommunicationPoint, h = communicationStepSize, samples;
    long n, j;
    int taken;
    BEGIN_FUNCTION(fmi3DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded != NULL) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation != NULL) *terminateSimulation = fmi3False;
    if (earlyReturn != NULL) *earlyReturn = fmi3False;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = inst->s.time;
    if (glue_step_time_differs(&inst->s, "fmi3DoStep", t, message, sizeof message))
        CALL(refuse(inst, "%s", message));
    if (!(MODEL_FIXED_STEP > 0.0)) { /* no fixed internal step: one model_step over h, as in FMI 2.0 */
        taken = glue_step_whole(&inst->s, &inst->warned_step, t, h, message, sizeof message);
        if (taken == GLUE_STEP_REFUSED) {
            log_message(inst, fmi3Discard, LOG_DISCARD, "%s", message);
            CALL(fmi3Discard);
        }
        if (lastSuccessfulTime != NULL) *lastSuccessfulTime = inst->s.time;
        if (taken == GLUE_STEP_WARNED) {
            log_message(inst, fmi3Warning, LOG_WARNING, "%s", message);
            CALL(fmi3Warning);
        }
        goto END_FUNCTION;
    }
    /* n whole fixed internal steps, to 1e-9 relative */
    samples = h / MODEL_FIXED_STEP;
    n = isfinite(samples) && samples >= 0.5 && samples < 1e9 ? (long)floor(samples + 0.5) : 0;
    if (n < 1 || !(fabs(h - (double)n * MODEL_FIXED_STEP) <= 1e-9 * h)) {
        glue_repr(h, h_text, sizeof h_text);
        glue_repr(MODEL_FIXED_STEP, fixed_text, sizeof fixed_text);
        CALL(refuse(inst, "%s: fmi3DoStep refused: communicationStepSize = %s s is not a whole number of fixed "
                          "internal steps of %s s; nothing was changed",
                    MODEL_IDENTIFIER, h_text, fixed_text));
    }
    next = inst->s.d.state;
    out = inst->s.d.out;
    for (j = 0; j < n; j++) { /* the inputs held; all samples or none */
        if (model_step(&inst->s.active, &next, &inst->s.d.in, MODEL_FIXED_STEP, &next, &out, &err)) {
            glue_format_error(&err, why, sizeof why);
            glue_repr(t + (double)j * MODEL_FIXED_STEP, t_given, sizeof t_given);
            log_message(inst, fmi3Discard, LOG_DISCARD, "%s step at t = %s s refused: %s", MODEL_IDENTIFIER, t_given,
                        why);
            CALL(fmi3Discard);
        }
    }
    inst->s.d.state = next;
    inst->s.d.out = out;
    inst->s.time = t + h;
    if (lastSuccessfulTime != NULL) *lastSuccessfulTime = inst->s.time;
    if (n > 1 && !inst->warned_step) {
        inst->warned_step = 1;
        glue_repr(h, h_text, sizeof h_text);
        glue_repr(MODEL_FIXED_STEP, fixed_text, sizeof fixed_text);
        log_message(inst, fmi3Warning, LOG_WARNING,
                    "%s: communication step size %s s is %ld fixed internal steps of %s s: each takes one sample "
                    "with the inputs held (warned once)",
                    MODEL_IDENTIFIER, h_text, n, fixed_text);
        CALL(fmi3Warning);
    }
    END_FUNCTION();
}

/* ------------------------------------------------------------------------------------------
 * not supported (the model description says so): fmi3Error with a message, in any mode */

#define NOT_SUPPORTED(F, why)                                                                 \
    do {                                                                                      \
        return refuse(instance_of(instance), "%s: " #F " refused: %s", MODEL_IDENTIFIER, why); \
    } while (0)

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { NOT_SUPPORTED(fmi3EnterEventMode, "hasEventMode is false"); }

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    NOT_SUPPORTED(fmi3EnterStepMode, "eventModeUsed is false: fmi3ExitInitializationMode enters step mode");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED(fmi3EnterConfigurationMode, "the FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED(fmi3ExitConfigurationMode, "the FMU has no structural parameters");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr;
    (void)nvr;
    (void)orders;
    (void)values;
    (void)nValues;
    NOT_SUPPORTED(fmi3GetOutputDerivatives, "maxOutputDerivativeOrder is 0");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    NOT_SUPPORTED(fmi3GetDirectionalDerivative, "providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns;
    (void)nUnknowns;
    (void)knowns;
    (void)nKnowns;
    (void)seed;
    (void)nSeed;
    (void)sensitivity;
    (void)nSensitivity;
    NOT_SUPPORTED(fmi3GetAdjointDerivative, "providesAdjointDerivatives is false");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    (void)qualifiers;
    NOT_SUPPORTED(fmi3GetIntervalDecimal, "the FMU has no clocks");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    (void)qualifiers;
    NOT_SUPPORTED(fmi3GetIntervalFraction, "the FMU has no clocks");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    NOT_SUPPORTED(fmi3GetShiftDecimal, "the FMU has no clocks");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(fmi3GetShiftFraction, "the FMU has no clocks");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr;
    (void)nvr;
    (void)intervals;
    NOT_SUPPORTED(fmi3SetIntervalDecimal, "the FMU has no clocks");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(fmi3SetIntervalFraction, "the FMU has no clocks");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr;
    (void)nvr;
    (void)shifts;
    NOT_SUPPORTED(fmi3SetShiftDecimal, "the FMU has no clocks");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr;
    (void)nvr;
    (void)counters;
    (void)resolutions;
    NOT_SUPPORTED(fmi3SetShiftFraction, "the FMU has no clocks");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    NOT_SUPPORTED(fmi3EvaluateDiscreteStates, "the FMU has no clocks or event mode");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    NOT_SUPPORTED(fmi3UpdateDiscreteStates, "hasEventMode is false");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    NOT_SUPPORTED(fmi3EnterContinuousTimeMode, "this FMU supports co-simulation only");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    NOT_SUPPORTED(fmi3CompletedIntegratorStep, "this FMU supports co-simulation only");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    NOT_SUPPORTED(fmi3SetTime, "this FMU supports co-simulation only");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    NOT_SUPPORTED(fmi3SetContinuousStates, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives;
    (void)nContinuousStates;
    NOT_SUPPORTED(fmi3GetContinuousStateDerivatives, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators;
    (void)nEventIndicators;
    NOT_SUPPORTED(fmi3GetEventIndicators, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates;
    (void)nContinuousStates;
    NOT_SUPPORTED(fmi3GetContinuousStates, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals;
    (void)nContinuousStates;
    NOT_SUPPORTED(fmi3GetNominalsOfContinuousStates, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    NOT_SUPPORTED(fmi3GetNumberOfEventIndicators, "this FMU supports co-simulation only");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    NOT_SUPPORTED(fmi3GetNumberOfContinuousStates, "this FMU supports co-simulation only");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    NOT_SUPPORTED(fmi3ActivateModelPartition, "this FMU supports co-simulation only");
}
