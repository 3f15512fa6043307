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
 *
 * Every instance is wrapped, so that the FMU behaves as FMI 2.0 asks where pythonfmu 0.7.0
 * does not (tdpa_fmi_glue.py holds the rest):
 *   - fmi2Instantiate refuses another FMU's GUID, and hands pythonfmu the resources folder as a
 *     plain path: the URI fully percent-decoded (pythonfmu decodes only %20 and crashes where
 *     it cannot find its files; a host that does not encode it is understood too), checked to
 *     hold the FMU's files and to be UTF-8, or refused with a message; a path pythonfmu would
 *     rewrite (with "%20" or "file://" in it) goes as /proc/self/fd/<fd> of the open folder;
 *   - a C host's embedded Python runs in UTF-8 mode, so a non-ASCII path imports in any locale;
 *   - messages reach the host through a relay: errors and warnings always, fmi2OK messages
 *     only with logging on (fmi2SetDebugLogging), every one with a category, the text as is
 *     (pythonfmu passes it as a printf format); pythonfmu's "Fatal py exception" after a
 *     refusal the glue has logged is dropped;
 *   - the glue names the status a refused call must return (tdpaRequestStatus: fmi2Error for a
 *     bad call sequence, where pythonfmu can only say fmi2Discard or fmi2Fatal).
 * tdpa/build/pyhost.py compiles it with the build-time facts in pyhost_config.h. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <wchar.h>
#include <sys/stat.h>

#include "fmi2Functions.h"
#include "pyhost_config.h" /* TDPA_FMU, TDPA_GUID, TDPA_REAL_BINARY, TDPA_PY_VERSION, TDPA_LIBPYTHON, TDPA_SONAME, TDPA_HINT */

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
static __thread int requested = -1; /* the status the glue asked this call to return */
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
    /* FMI paths are UTF-8: without UTF-8 mode an embedded Python in the C locale (a host started
     * with a clean environment) cannot import from a non-ASCII folder */
    if (is_initialized && !is_initialized()) {
        int *utf8_mode = (int *)dlsym(lib, "Py_UTF8Mode"); /* read by Py_Initialize's legacy configuration */
        if (utf8_mode != NULL && !getenv("PYTHONUTF8")) *utf8_mode = 1;
    }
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

/* The status the glue asks the FMI call under way on this thread to return (it calls this
 * through ctypes just before the call returns into pythonfmu). */
void tdpaRequestStatus(int status);
void tdpaRequestStatus(int status) {
    if (status >= fmi2OK && status <= fmi2Pending) requested = status;
}

#define WRAPPER_MAGIC 0x54445048u /* "TDPH" */
#define N_CATEGORIES 5
static const char *const CATEGORIES[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                                     "logStatusFatal", "logAll"};

typedef struct {
    unsigned magic;
    fmi2Component inner;          /* pythonfmu's instance */
    fmi2CallbackFunctions host;   /* the host's callbacks */
    fmi2CallbackFunctions relayed; /* given to pythonfmu: the logger is relay() */
    int debug_on;                 /* fmi2OK messages reach the host */
    char name[256];               /* the instance name, for the shim's own messages */
    int folder_fd;                /* the descriptor behind /proc/self/fd/<fd> (pythonfmu_safe), or -1 */
} Wrapper;

static Wrapper *wrapper_of(fmi2Component c) {
    Wrapper *w = (Wrapper *)c;
    return (w != NULL && w->magic == WRAPPER_MAGIC) ? w : NULL;
}

static const char *default_category(fmi2Status status) {
    switch (status) {
    case fmi2Warning: return CATEGORIES[0];
    case fmi2Discard: return CATEGORIES[1];
    case fmi2Error: return CATEGORIES[2];
    case fmi2Fatal: return CATEGORIES[3];
    default: return CATEGORIES[4];
    }
}

#define PYTHONFMU_EXCEPTION "Fatal py exception encountered"

static void relay(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                  fmi2String message, ...) {
    const Wrapper *w = (const Wrapper *)env;
    if (w == NULL || w->host.logger == NULL || (status == fmi2OK && !w->debug_on)) return;
    /* the glue has logged why and named the status: pythonfmu's "Fatal py exception" that
     * follows the refusal would only contradict it */
    if (status == fmi2Fatal && requested >= 0 && requested != fmi2Fatal && message != NULL &&
        strncmp(message, PYTHONFMU_EXCEPTION, strlen(PYTHONFMU_EXCEPTION)) == 0)
        return;
    w->host.logger(w->host.componentEnvironment, instance, status,
                   category != NULL && category[0] != '\0' ? category : default_category(status), "%s",
                   message != NULL ? message : "");
}

static int hex_digit(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The path part of a file URI ("file:///p", "file://localhost/p", "file:/p"; "" if it is
 * none), percent-decoded (decode) or as written (!decode, for hosts that do not encode it). */
static int uri_path(const char *uri, int decode, char *out, size_t size) {
    const char *p;
    size_t n = 0;
    if (strncmp(uri, "file://localhost/", 17) == 0) p = uri + 16;
    else if (strncmp(uri, "file:///", 8) == 0) p = uri + 7;
    else if (strncmp(uri, "file:/", 6) == 0 && uri[6] != '/') p = uri + 5;
    else return 0;
    while (*p != '\0' && n + 1 < size) {
        int hi, lo;
        if (decode && p[0] == '%' && (hi = hex_digit(p[1])) >= 0 && (lo = hex_digit(p[2])) >= 0) {
            out[n++] = (char)(hi * 16 + lo);
            p += 3;
        } else {
            out[n++] = *p++;
        }
    }
    out[n] = '\0';
    if (*p != '\0') return 0; /* too long */
    /* a folder URI may end in '/': pythonfmu appends "/slavemodule.txt" itself */
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
    return memchr(out, '\0', n) == NULL && n > 0;
}

static int valid_utf8(const char *s) {
    const unsigned char *p = (const unsigned char *)s;
    while (*p) {
        int extra = *p < 0x80 ? 0 : (*p & 0xE0) == 0xC0 ? 1 : (*p & 0xF0) == 0xE0 ? 2 : (*p & 0xF8) == 0xF0 ? 3 : -1;
        if (extra < 0 || (extra == 1 && *p < 0xC2)) return 0;
        p++;
        while (extra-- > 0) {
            if ((*p & 0xC0) != 0x80) return 0;
            p++;
        }
    }
    return 1;
}

static int holds_fmu_files(const char *folder) {
    char probe[4096 + 32];
    struct stat st;
    snprintf(probe, sizeof probe, "%s/slavemodule.txt", folder);
    return stat(probe, &st) == 0 && S_ISREG(st.st_mode);
}

/* The resources folder as a path pythonfmu uses unchanged; 0 (with a message) if there is none */
static int resources_folder(const fmi2CallbackFunctions *f, fmi2String instance, fmi2String uri, char *out,
                            size_t size) {
    if (uri == NULL || !uri_path(uri, 1, out, size)) {
        report(f, instance, "%s: fmi2Instantiate refused: fmuResourceLocation %s is not a file URI of a folder "
               "(file:///...)", TDPA_FMU, uri != NULL ? uri : "(null)");
        return 0;
    }
    if (!valid_utf8(out)) { /* checked first: the message must not carry invalid UTF-8 itself */
        report(f, instance, "%s: fmi2Instantiate refused: fmuResourceLocation %s decodes to a path that is not valid "
               "UTF-8, which pythonfmu needs; extract the FMU to another folder", TDPA_FMU, uri);
        return 0;
    }
    if (!holds_fmu_files(out)) {
        char raw[4096];
        if (uri_path(uri, 0, raw, sizeof raw) && valid_utf8(raw) && holds_fmu_files(raw)) { /* sent unencoded */
            strcpy(out, raw);
        } else {
            report(f, instance, "%s: fmi2Instantiate refused: fmuResourceLocation %s names the folder %s, which "
                   "does not hold the FMU's resources (slavemodule.txt)", TDPA_FMU, uri, out);
            return 0;
        }
    }
    return 1;
}

/* pythonfmu 0.7.0 turns "%20" into a space and drops "file://" in the path it is given: a folder
 * whose path has either is handed over as /proc/self/fd/<fd> of a descriptor the instance keeps
 * open. Returns that descriptor (-1: the path is used as it is, -2: refused with a message). */
static int pythonfmu_safe(const fmi2CallbackFunctions *f, fmi2String instance, char *folder, size_t size) {
    int fd;
    if (strstr(folder, "%20") == NULL && strstr(folder, "file://") == NULL) return -1;
    fd = open(folder, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0 || (size_t)snprintf(folder, size, "/proc/self/fd/%d", fd) >= size || !holds_fmu_files(folder)) {
        if (fd >= 0) close(fd);
        report(f, instance, "%s: fmi2Instantiate refused: the resources folder %s contains \"%%20\" or "
               "\"file://\", which pythonfmu 0.7.0 rewrites, and /proc/self/fd cannot stand in for it; extract "
               "the FMU to another folder", TDPA_FMU, folder);
        return -2;
    }
    return fd;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char folder[4096];
    Wrapper *w;
    int folder_fd;
    if (functions == NULL || functions->logger == NULL) return NULL; /* FMI 2.0 requires a logger */
    if (instanceName == NULL || instanceName[0] == '\0') {
        report(functions, NULL, "%s: fmi2Instantiate refused: instanceName is empty", TDPA_FMU);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        report(functions, instanceName, "%s: fmi2Instantiate refused: fmuType %d is not fmi2CoSimulation, the only "
               "interface this FMU has", TDPA_FMU, (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, TDPA_GUID) != 0) {
        report(functions, instanceName, "%s: fmi2Instantiate refused: GUID %s is not this FMU's %s (a "
               "modelDescription.xml of another build?)", TDPA_FMU, fmuGUID != NULL ? fmuGUID : "(null)", TDPA_GUID);
        return NULL;
    }
    if (!resources_folder(functions, instanceName, fmuResourceLocation, folder, sizeof folder)) return NULL;
    folder_fd = pythonfmu_safe(functions, instanceName, folder, sizeof folder);
    if (folder_fd == -2) return NULL;
    if (!loaded) {
        if (!load_python(functions, instanceName) || !load_real_binary(functions, instanceName)) return NULL;
        loaded = 1;
    }
    w = (Wrapper *)calloc(1, sizeof *w);
    if (w == NULL) {
        if (folder_fd >= 0) close(folder_fd);
        report(functions, instanceName, "%s: fmi2Instantiate: out of memory", TDPA_FMU);
        return NULL;
    }
    w->folder_fd = folder_fd;
    w->magic = WRAPPER_MAGIC;
    w->host = *functions;
    w->relayed = *functions;
    w->relayed.logger = relay;
    w->relayed.componentEnvironment = w;
    w->debug_on = loggingOn != fmi2False;
    snprintf(w->name, sizeof w->name, "%s", instanceName);
    /* pythonfmu delivers messages only with logging on: it always gets it, relay() filters */
    w->inner = real.fmi2Instantiate(instanceName, fmuType, fmuGUID, folder, &w->relayed, visible, fmi2True);
    if (w->inner == NULL) {
        if (folder_fd >= 0) close(folder_fd);
        free(w);
        return NULL;
    }
    return w;
}

void fmi2FreeInstance(fmi2Component c) {
    Wrapper *w = wrapper_of(c);
    if (w == NULL) return;
    real.fmi2FreeInstance(w->inner);
    if (w->folder_fd >= 0) close(w->folder_fd);
    w->magic = 0;
    free(w);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Wrapper *w = wrapper_of(c);
    size_t i;
    int k;
    if (w == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL) {
        relay(w, w->name, fmi2Error, NULL, TDPA_FMU ": fmi2SetDebugLogging refused: categories is NULL");
        return fmi2Error;
    }
    for (i = 0; i < nCategories; i++) {
        for (k = 0; k < N_CATEGORIES; k++)
            if (categories[i] != NULL && strcmp(categories[i], CATEGORIES[k]) == 0) break;
        if (k == N_CATEGORIES) {
            char text[512];
            snprintf(text, sizeof text, "%s: fmi2SetDebugLogging refused: unknown log category %s (known: %s, %s, "
                     "%s, %s, %s)", TDPA_FMU, categories[i] != NULL ? categories[i] : "(null)", CATEGORIES[0],
                     CATEGORIES[1], CATEGORIES[2], CATEGORIES[3], CATEGORIES[4]);
            relay(w, w->name, fmi2Error, NULL, text);
            return fmi2Error;
        }
    }
    /* errors and warnings are always delivered: the switch is that of the fmi2OK messages */
    w->debug_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* pythonfmu's own export, which the FMUs' glue (tdpa_fmi_glue.finalize_binary_at_exit) calls
 * from a Python exit handler to avoid pythonfmu's double free at exit: passed on as well */
void finalizePythonInterpreter(void);
void finalizePythonInterpreter(void) {
    if (loaded && real.finalize) real.finalize();
}

/* every other call takes an instance; the status is pythonfmu's unless the glue asked for another */
#define FORWARD(name, params, args)                   \
    fmi2Status name params {                          \
        Wrapper *w = wrapper_of(c);                   \
        fmi2Status status;                            \
        if (w == NULL) return fmi2Error;              \
        requested = -1;                               \
        status = real.name args;                      \
        if (requested >= 0) status = (fmi2Status)requested; \
        requested = -1;                               \
        return status;                                \
    }
#define I w->inner

FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1),
        (I, td, tol, t0, sd, t1))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (I))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (I))
FORWARD(fmi2Terminate, (fmi2Component c), (I))
FORWARD(fmi2Reset, (fmi2Component c), (I))
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (I, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (I, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (I, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (I, vr, n, v))
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (I, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
        (I, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
        (I, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (I, vr, n, v))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (I, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (I, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (I, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (I, s, size))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (I, s, b, size))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s),
        (I, b, size, s))
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference vu[], size_t nu,
        const fmi2ValueReference vk[], size_t nk, const fmi2Real dvk[], fmi2Real dvu[]),
        (I, vu, nu, vk, nk, dvk, dvu))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], const fmi2Real v[]), (I, vr, n, order, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
        const fmi2Integer order[], fmi2Real v[]), (I, vr, n, order, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior), (I, t, h, no_set_prior))
FORWARD(fmi2CancelStep, (fmi2Component c), (I))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *v), (I, s, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *v), (I, s, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *v), (I, s, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v), (I, s, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *v), (I, s, v))
