/* Loader placed in front of a pythonfmu binary so that FMI hosts without Python can use it.
 *
 * pythonfmu's binary calls into libpython without linking it (NTNU-IHB/PythonFMU#202): it
 * only loads in a process that already has libpython's symbols in its global scope. This
 * library, with no Python dependency of its own, is the FMU's binaries/linux64/<id>.so. At the
 * first fmi2Instantiate it
 *   1. uses the Python already in the process (fmpy, libcosimpy) when there is one, else
 *      loads libpython with RTLD_GLOBAL (the stdlib's extension modules need its symbols
 *      there): the path recorded at build time first, then the soname on the library path;
 *   2. points the interpreter at the standard library next to that libpython unless the host
 *      set PYTHONHOME or Python is already running (else it uses whichever python3 is on PATH);
 *   3. loads pythonfmu's binary (renamed in the FMU) and forwards every fmi2 call to it.
 * Where a step fails it says what is missing through the host's logger and returns NULL.
 * tdpa/pyhost.py compiles it with the build-time facts in pyhost_config.h. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "pyhost_config.h" /* TDPA_FMU, TDPA_REAL_BINARY, TDPA_PY_VERSION, TDPA_LIBPYTHON, TDPA_SONAME, TDPA_HINT */

typedef const char *PyGetVersionT(void);
typedef int PyIsInitializedT(void);
typedef void PySetPythonHomeT(const wchar_t *home);

#define FMI2_CALLS(X)                                                                              \
    X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)          \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)   \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal)           \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)   \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate)                    \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)    \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus)              \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define MEMBER(name) name##TYPE *name;
typedef void finalizePythonInterpreterTYPE(void);
static struct { FMI2_CALLS(MEMBER) finalizePythonInterpreterTYPE *finalize; } real;
static int loaded;
static wchar_t python_home[4096]; /* Py_SetPythonHome keeps the pointer */

static void report(const fmi2CallbackFunctions *f, fmi2String instance, const char *fmt, ...) {
    char text[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    if (f && f->logger)
        f->logger(f->componentEnvironment, instance ? instance : TDPA_FMU, fmi2Error, "logStatusError", "%s", text);
    else
        fprintf(stderr, "%s\n", text);
}

static int same_version(const char *version) { /* "3.11.7 (main, ...)" vs "3.11" */
    size_t n = strlen(TDPA_PY_VERSION);
    return strncmp(version, TDPA_PY_VERSION, n) == 0 && version[n] == '.';
}

/* The folder holding this library, with a trailing slash. */
static int own_folder(char *out, size_t size) {
    Dl_info info;
    if (!dladdr((void *)&own_folder, &info) || !info.dli_fname) return 0;
    const char *slash = strrchr(info.dli_fname, '/');
    size_t n = slash ? (size_t)(slash - info.dli_fname) + 1 : 0;
    if (n + 1 > size) return 0;
    memcpy(out, info.dli_fname, n);
    out[n] = '\0';
    return 1;
}

/* The prefix of the Python that owns the libpython at lib_path: the first of its folder's
 * parents that holds lib/pythonX.Y/os.py (<prefix>/lib or <prefix>/lib/<multiarch>). */
static int find_home(const char *lib_path, char *home, size_t size) {
    char probe[4096];
    if (strlen(lib_path) >= size) return 0;
    strcpy(home, lib_path);
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(home, '/');
        if (!slash) return 0;
        *slash = '\0';
        if (up == 0) continue; /* the library's own folder */
        snprintf(probe, sizeof probe, "%s/lib/python%s/os.py", home, TDPA_PY_VERSION);
        if (access(probe, R_OK) == 0) return 1;
    }
    return 0;
}

static int load_python(const fmi2CallbackFunctions *f, fmi2String instance) {
    void *lib = RTLD_DEFAULT;
    PyGetVersionT *get_version = (PyGetVersionT *)dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (get_version) { /* a Python host: its interpreter runs the FMU, as without this loader */
        if (!same_version(get_version())) {
            report(f, instance, "%s was built for Python %s but this process runs Python %s; "
                   "load it in a Python %s process or rebuild it with this one (tdpa build --force)",
                   TDPA_FMU, TDPA_PY_VERSION, get_version(), TDPA_PY_VERSION);
            return 0;
        }
    } else {
        char first_error[1024] = "no path recorded: the building Python had no shared libpython";
        lib = NULL;
        if (TDPA_LIBPYTHON[0]) {
            lib = dlopen(TDPA_LIBPYTHON, RTLD_NOW | RTLD_GLOBAL);
            if (!lib) snprintf(first_error, sizeof first_error, "%s", dlerror());
        }
        if (!lib) lib = dlopen(TDPA_SONAME, RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            report(f, instance, "%s needs the shared Python library %s (Python %s) and cannot find it "
                   "(%s; %s). Install Python %s with its shared library: %s",
                   TDPA_FMU, TDPA_SONAME, TDPA_PY_VERSION, first_error, dlerror(), TDPA_PY_VERSION, TDPA_HINT);
            return 0;
        }
        get_version = (PyGetVersionT *)dlsym(lib, "Py_GetVersion");
        if (!get_version || !same_version(get_version())) {
            report(f, instance, "%s needs Python %s; the library loaded as %s is %s. Install Python %s "
                   "with its shared library: %s", TDPA_FMU, TDPA_PY_VERSION, TDPA_SONAME,
                   get_version ? get_version() : "not a Python library", TDPA_PY_VERSION, TDPA_HINT);
            return 0;
        }
    }
    PyIsInitializedT *is_initialized = (PyIsInitializedT *)dlsym(lib, "Py_IsInitialized");
    PySetPythonHomeT *set_home = (PySetPythonHomeT *)dlsym(lib, "Py_SetPythonHome");
    /* a process with libpython but no running interpreter gets the home too */
    if (is_initialized && !is_initialized() && !getenv("PYTHONHOME")) {
        Dl_info info;
        char home[4096];
        if (!dladdr((void *)get_version, &info) || !info.dli_fname ||
            !find_home(info.dli_fname, home, sizeof home)) {
            report(f, instance, "%s: found %s but not the standard library of Python %s next to it "
                   "(lib/python%s/os.py); install Python %s completely (%s) or set PYTHONHOME",
                   TDPA_FMU, info.dli_fname ? info.dli_fname : TDPA_SONAME, TDPA_PY_VERSION,
                   TDPA_PY_VERSION, TDPA_PY_VERSION, TDPA_HINT);
            return 0;
        }
        if (!set_home) { /* a Python without the (deprecated) call: the variable does the same */
            setenv("PYTHONHOME", home, 0);
        } else if (mbstowcs(python_home, home, sizeof python_home / sizeof python_home[0] - 1) != (size_t)-1) {
            set_home(python_home);
        } else {
            report(f, instance, "%s: cannot use the Python home %s (not valid in this locale)", TDPA_FMU, home);
            return 0;
        }
    }
    return 1;
}

static int load_real_binary(const fmi2CallbackFunctions *f, fmi2String instance) {
    char path[4096];
    if (!own_folder(path, sizeof path - strlen(TDPA_REAL_BINARY))) {
        report(f, instance, "%s: cannot tell where its binary is", TDPA_FMU);
        return 0;
    }
    strcat(path, TDPA_REAL_BINARY);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        report(f, instance, "%s: cannot load pythonfmu's binary: %s", TDPA_FMU, dlerror());
        return 0;
    }
#define LOOKUP(name)                                                                  \
    real.name = (name##TYPE *)dlsym(lib, #name);                                      \
    if (!real.name) {                                                                 \
        report(f, instance, "%s: %s does not export %s", TDPA_FMU, path, #name);      \
        return 0;                                                                     \
    }
    FMI2_CALLS(LOOKUP)
#undef LOOKUP
    real.finalize = (finalizePythonInterpreterTYPE *)dlsym(lib, "finalizePythonInterpreter");
    return 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (!loaded) {
        if (!load_python(functions, instanceName) || !load_real_binary(functions, instanceName)) return NULL;
        loaded = 1;
    }
    return real.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible, loggingOn);
}

void fmi2FreeInstance(fmi2Component c) {
    if (loaded) real.fmi2FreeInstance(c);
}

/* pythonfmu's own export, which the FMUs' glue (tdpa_fmi_glue.finalize_binary_at_exit) calls
 * from a Python exit handler to avoid pythonfmu's double free at exit: passed on as well */
void finalizePythonInterpreter(void);
void finalizePythonInterpreter(void) {
    if (loaded && real.finalize) real.finalize();
}

/* every other call takes an instance, which only exists once the binary is loaded */
#define FORWARD(name, params, args) \
    fmi2Status name params { return loaded ? real.name args : fmi2Error; }

FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1),
        (c, td, tol, t0, sd, t1))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, (fmi2Component c), (c))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (c, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (c, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (c, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (c, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s),
        (c, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference vu[], size_t nu,
        const fmi2ValueReference vk[], size_t nk, const fmi2Real dvk[], fmi2Real dvu[]),
        (c, vu, nu, vk, nk, dvk, dvu))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior), (c, t, h, no_set_prior))
FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *v), (c, s, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *v), (c, s, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *v), (c, s, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v), (c, s, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *v), (c, s, v))
