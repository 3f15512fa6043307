/* A minimal FMI co-simulation host for the platform tests: it loads an FMU's binary (dlopen or
 * LoadLibrary), runs the calls of a script read from standard input and prints what each call
 * gave, exactly, so that a test can compare a binary run on any platform (natively, under Wine,
 * under QEMU) with the Python core bit for bit.
 *
 * Usage: fmu_driver LIBRARY < script
 * Compiled with -DDRIVER_FMI=2 (FMI 2.0, the default) or -DDRIVER_FMI=3 (FMI 3.0).
 *
 * Script: one call a line, numbers as the test writes them (a double as the 16 hex digits of its
 * IEEE 754 bits, so no decimal conversion is involved).
 *   instantiate NAME TOKEN            FMI 2 GUID or FMI 3 instantiation token
 *   real VR BITS | int VR N | bool VR 0/1   set one variable
 *   init START_BITS                   setup/enter initialization mode (start time)
 *   exit                              exit initialization mode
 *   step T_BITS H_BITS                doStep(currentCommunicationPoint, communicationStepSize)
 *   getreal VR... | getint VR... | getbool VR...
 *   save                              get the FMU state and serialise it
 *   restore HEX                       deserialise HEX (a saved blob) and set it as the FMU state
 *   reset | terminate | free
 * Output: "log STATUS CATEGORY MESSAGE" for each logger call, then "CALL STATUS" for each call
 * (status as the FMI enum's number); a get prints "r VR BITS HEX" (HEX: printf %a), "i VR N" or
 * "b VR 0/1" per value; save prints "blob HEX" (the serialised bytes). A script line it cannot read ends the run with exit code 2.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
typedef HMODULE Library;
static Library open_library(const char *path) { return LoadLibraryA(path); }
static void *symbol(Library lib, const char *name) { return (void *)GetProcAddress(lib, name); }
static void close_library(Library lib) { FreeLibrary(lib); }
#else
#include <dlfcn.h>
typedef void *Library;
static Library open_library(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *symbol(Library lib, const char *name) { return dlsym(lib, name); }
static void close_library(Library lib) { dlclose(lib); }
#endif

#ifndef DRIVER_FMI
#define DRIVER_FMI 2
#endif

#define MAX_VRS 64
#define MAX_BLOB 4096 /* bytes of a serialised FMU state */
#define MAX_LINE (2 * MAX_BLOB + 64)

static double from_bits(const char *hex) {
    unsigned long long bits = strtoull(hex, NULL, 16);
    double x;
    memcpy(&x, &bits, sizeof x);
    return x;
}

static void print_real(unsigned vr, double x) {
    unsigned long long bits;
    memcpy(&bits, &x, sizeof bits);
    printf("r %u %016llx %a\n", vr, bits, x);
}

static void print_blob(const unsigned char *data, size_t size) {
    size_t i;
    printf("blob ");
    for (i = 0; i < size; i++) printf("%02x", data[i]);
    printf("\n");
}

/* HEX into data; returns the byte count, or 0 if it is not an even run of hex digits that fits */
static size_t read_blob(const char *hex, unsigned char *data) {
    size_t n = 0;
    unsigned byte;
    while (hex[0] != '\0' && hex[0] != '\n' && hex[0] != '\r' && hex[0] != ' ') {
        if (n == MAX_BLOB || sscanf(hex, "%2x", &byte) != 1) return 0;
        data[n++] = (unsigned char)byte;
        hex += 2;
    }
    return n;
}

/* the value references after the command word; returns how many */
static size_t read_vrs(char *rest, unsigned *vrs) {
    size_t n = 0;
    char *tok = strtok(rest, " \t\r\n");
    while (tok != NULL && n < MAX_VRS) {
        vrs[n++] = (unsigned)strtoul(tok, NULL, 10);
        tok = strtok(NULL, " \t\r\n");
    }
    return n;
}

#if DRIVER_FMI == 2
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    char text[4096];
    va_list ap;
    (void)env;
    (void)name;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap);
    va_end(ap);
    printf("log %d %s %s\n", (int)status, category, text);
}

#define LOAD(type, name)                                                                                \
    type *name = (type *)symbol(lib, #name);                                                            \
    if (name == NULL) {                                                                                 \
        printf("missing %s\n", #name);                                                                  \
        return 1;                                                                                       \
    }

static int run(Library lib) {
    LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
    LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
    LOAD(fmi2SetRealTYPE, fmi2SetReal)
    LOAD(fmi2SetIntegerTYPE, fmi2SetInteger)
    LOAD(fmi2SetBooleanTYPE, fmi2SetBoolean)
    LOAD(fmi2GetRealTYPE, fmi2GetReal)
    LOAD(fmi2GetIntegerTYPE, fmi2GetInteger)
    LOAD(fmi2GetBooleanTYPE, fmi2GetBoolean)
    LOAD(fmi2DoStepTYPE, fmi2DoStep)
    LOAD(fmi2ResetTYPE, fmi2Reset)
    LOAD(fmi2TerminateTYPE, fmi2Terminate)
    LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
    LOAD(fmi2GetFMUstateTYPE, fmi2GetFMUstate)
    LOAD(fmi2SetFMUstateTYPE, fmi2SetFMUstate)
    LOAD(fmi2FreeFMUstateTYPE, fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSizeTYPE, fmi2SerializedFMUstateSize)
    LOAD(fmi2SerializeFMUstateTYPE, fmi2SerializeFMUstate)
    LOAD(fmi2DeSerializeFMUstateTYPE, fmi2DeSerializeFMUstate)
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = NULL;
    static char line[MAX_LINE];
    static unsigned char blob[MAX_BLOB];
    char cmd[32], a[128], b[128];
    unsigned vrs[MAX_VRS];
    while (fgets(line, sizeof line, stdin) != NULL) {
        int status = -1, used = 0;
        size_t i, n;
        if (sscanf(line, "%31s%n", cmd, &used) != 1) continue;
        if (strcmp(cmd, "instantiate") == 0 && sscanf(line + used, "%127s %127s", a, b) == 2) {
            c = fmi2Instantiate(a, fmi2CoSimulation, b, "file:///", &callbacks, fmi2False, fmi2True);
            status = c == NULL ? 3 : 0;
        } else if (strcmp(cmd, "real") == 0 && sscanf(line + used, "%u %127s", &vrs[0], a) == 2) {
            fmi2Real x = from_bits(a);
            status = fmi2SetReal(c, vrs, 1, &x);
        } else if (strcmp(cmd, "int") == 0 && sscanf(line + used, "%u %127s", &vrs[0], a) == 2) {
            fmi2Integer k = (fmi2Integer)strtol(a, NULL, 10);
            status = fmi2SetInteger(c, vrs, 1, &k);
        } else if (strcmp(cmd, "bool") == 0 && sscanf(line + used, "%u %127s", &vrs[0], a) == 2) {
            fmi2Boolean k = (fmi2Boolean)strtol(a, NULL, 10);
            status = fmi2SetBoolean(c, vrs, 1, &k);
        } else if (strcmp(cmd, "init") == 0 && sscanf(line + used, "%127s", a) == 1) {
            status = fmi2SetupExperiment(c, fmi2False, 0.0, from_bits(a), fmi2False, 0.0);
            printf("setup %d\n", status);
            status = fmi2EnterInitializationMode(c);
        } else if (strcmp(cmd, "exit") == 0) {
            status = fmi2ExitInitializationMode(c);
        } else if (strcmp(cmd, "step") == 0 && sscanf(line + used, "%127s %127s", a, b) == 2) {
            status = fmi2DoStep(c, from_bits(a), from_bits(b), fmi2True);
        } else if (strcmp(cmd, "getreal") == 0 && (n = read_vrs(line + used, vrs)) > 0) {
            fmi2Real x[MAX_VRS];
            status = fmi2GetReal(c, vrs, n, x);
            printf("getreal %d\n", status);
            for (i = 0; i < n && status <= 1; i++) print_real(vrs[i], x[i]);
            continue;
        } else if (strcmp(cmd, "getint") == 0 && (n = read_vrs(line + used, vrs)) > 0) {
            fmi2Integer k[MAX_VRS];
            status = fmi2GetInteger(c, vrs, n, k);
            printf("getint %d\n", status);
            for (i = 0; i < n && status <= 1; i++) printf("i %u %d\n", vrs[i], (int)k[i]);
            continue;
        } else if (strcmp(cmd, "getbool") == 0 && (n = read_vrs(line + used, vrs)) > 0) {
            fmi2Boolean k[MAX_VRS];
            status = fmi2GetBoolean(c, vrs, n, k);
            printf("getbool %d\n", status);
            for (i = 0; i < n && status <= 1; i++) printf("b %u %d\n", vrs[i], k[i] ? 1 : 0);
            continue;
        } else if (strcmp(cmd, "save") == 0) {
            fmi2FMUstate state = NULL;
            size_t size = 0;
            status = fmi2GetFMUstate(c, &state);
            if (status <= 1) status = fmi2SerializedFMUstateSize(c, state, &size);
            if (status <= 1 && size > MAX_BLOB) status = 3;
            if (status <= 1) status = fmi2SerializeFMUstate(c, state, (fmi2Byte *)blob, size);
            if (state != NULL) fmi2FreeFMUstate(c, &state);
            printf("save %d\n", status);
            if (status <= 1) print_blob(blob, size);
            continue;
        } else if (strcmp(cmd, "restore") == 0) {
            fmi2FMUstate state = NULL;
            size_t size = read_blob(line + used + strspn(line + used, " \t"), blob);
            status = size == 0 ? 3 : fmi2DeSerializeFMUstate(c, (const fmi2Byte *)blob, size, &state);
            if (status <= 1) status = fmi2SetFMUstate(c, state);
            if (state != NULL) fmi2FreeFMUstate(c, &state);
        } else if (strcmp(cmd, "reset") == 0) {
            status = fmi2Reset(c);
        } else if (strcmp(cmd, "terminate") == 0) {
            status = fmi2Terminate(c);
        } else if (strcmp(cmd, "free") == 0) {
            fmi2FreeInstance(c);
            c = NULL;
            status = 0;
        } else {
            printf("bad script line: %s", line);
            return 2;
        }
        printf("%s %d\n", cmd, status);
    }
    return 0;
}

#else
#include "fmi3FunctionTypes.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    printf("log %d %s %s\n", (int)status, category, message);
}

#define LOAD(type, name)                                                                                \
    type *name = (type *)symbol(lib, #name);                                                            \
    if (name == NULL) {                                                                                 \
        printf("missing %s\n", #name);                                                                  \
        return 1;                                                                                       \
    }

static int run(Library lib) {
    LOAD(fmi3InstantiateCoSimulationTYPE, fmi3InstantiateCoSimulation)
    LOAD(fmi3EnterInitializationModeTYPE, fmi3EnterInitializationMode)
    LOAD(fmi3ExitInitializationModeTYPE, fmi3ExitInitializationMode)
    LOAD(fmi3SetFloat64TYPE, fmi3SetFloat64)
    LOAD(fmi3SetInt32TYPE, fmi3SetInt32)
    LOAD(fmi3SetBooleanTYPE, fmi3SetBoolean)
    LOAD(fmi3GetFloat64TYPE, fmi3GetFloat64)
    LOAD(fmi3GetInt32TYPE, fmi3GetInt32)
    LOAD(fmi3GetBooleanTYPE, fmi3GetBoolean)
    LOAD(fmi3DoStepTYPE, fmi3DoStep)
    LOAD(fmi3ResetTYPE, fmi3Reset)
    LOAD(fmi3TerminateTYPE, fmi3Terminate)
    LOAD(fmi3FreeInstanceTYPE, fmi3FreeInstance)
    LOAD(fmi3GetFMUStateTYPE, fmi3GetFMUState)
    LOAD(fmi3SetFMUStateTYPE, fmi3SetFMUState)
    LOAD(fmi3FreeFMUStateTYPE, fmi3FreeFMUState)
    LOAD(fmi3SerializedFMUStateSizeTYPE, fmi3SerializedFMUStateSize)
    LOAD(fmi3SerializeFMUStateTYPE, fmi3SerializeFMUState)
    LOAD(fmi3DeserializeFMUStateTYPE, fmi3DeserializeFMUState)
    fmi3Instance c = NULL;
    static char line[MAX_LINE];
    static unsigned char blob[MAX_BLOB];
    char cmd[32], a[128], b[128];
    fmi3ValueReference vrs[MAX_VRS];
    unsigned uvrs[MAX_VRS];
    while (fgets(line, sizeof line, stdin) != NULL) {
        int status = -1, used = 0;
        size_t i, n;
        unsigned vr;
        if (sscanf(line, "%31s%n", cmd, &used) != 1) continue;
        n = 0;
        if (strncmp(cmd, "get", 3) == 0) {
            n = read_vrs(line + used, uvrs);
            for (i = 0; i < n; i++) vrs[i] = uvrs[i];
        }
        if (strcmp(cmd, "instantiate") == 0 && sscanf(line + used, "%127s %127s", a, b) == 2) {
            c = fmi3InstantiateCoSimulation(a, b, NULL, fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0, NULL,
                                            logger, NULL);
            status = c == NULL ? 3 : 0;
        } else if (strcmp(cmd, "real") == 0 && sscanf(line + used, "%u %127s", &vr, a) == 2) {
            fmi3Float64 x = from_bits(a);
            vrs[0] = vr;
            status = fmi3SetFloat64(c, vrs, 1, &x, 1);
        } else if (strcmp(cmd, "int") == 0 && sscanf(line + used, "%u %127s", &vr, a) == 2) {
            fmi3Int32 k = (fmi3Int32)strtol(a, NULL, 10);
            vrs[0] = vr;
            status = fmi3SetInt32(c, vrs, 1, &k, 1);
        } else if (strcmp(cmd, "bool") == 0 && sscanf(line + used, "%u %127s", &vr, a) == 2) {
            fmi3Boolean k = strtol(a, NULL, 10) != 0;
            vrs[0] = vr;
            status = fmi3SetBoolean(c, vrs, 1, &k, 1);
        } else if (strcmp(cmd, "init") == 0 && sscanf(line + used, "%127s", a) == 1) {
            printf("setup 0\n"); /* FMI 3 has no separate setup call: the start time goes with the next */
            status = fmi3EnterInitializationMode(c, fmi3False, 0.0, from_bits(a), fmi3False, 0.0);
        } else if (strcmp(cmd, "exit") == 0) {
            status = fmi3ExitInitializationMode(c);
        } else if (strcmp(cmd, "step") == 0 && sscanf(line + used, "%127s %127s", a, b) == 2) {
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            fmi3Float64 last = 0.0;
            status = fmi3DoStep(c, from_bits(a), from_bits(b), fmi3True, &event, &terminate, &early, &last);
        } else if (strcmp(cmd, "getreal") == 0 && n > 0) {
            fmi3Float64 x[MAX_VRS];
            status = fmi3GetFloat64(c, vrs, n, x, n);
            printf("getreal %d\n", status);
            for (i = 0; i < n && status <= 1; i++) print_real(uvrs[i], x[i]);
            continue;
        } else if (strcmp(cmd, "getint") == 0 && n > 0) {
            fmi3Int32 k[MAX_VRS];
            status = fmi3GetInt32(c, vrs, n, k, n);
            printf("getint %d\n", status);
            for (i = 0; i < n && status <= 1; i++) printf("i %u %d\n", uvrs[i], (int)k[i]);
            continue;
        } else if (strcmp(cmd, "getbool") == 0 && n > 0) {
            fmi3Boolean k[MAX_VRS];
            status = fmi3GetBoolean(c, vrs, n, k, n);
            printf("getbool %d\n", status);
            for (i = 0; i < n && status <= 1; i++) printf("b %u %d\n", uvrs[i], k[i] ? 1 : 0);
            continue;
        } else if (strcmp(cmd, "save") == 0) {
            fmi3FMUState state = NULL;
            size_t size = 0;
            status = fmi3GetFMUState(c, &state);
            if (status <= 1) status = fmi3SerializedFMUStateSize(c, state, &size);
            if (status <= 1 && size > MAX_BLOB) status = 3;
            if (status <= 1) status = fmi3SerializeFMUState(c, state, blob, size);
            if (state != NULL) fmi3FreeFMUState(c, &state);
            printf("save %d\n", status);
            if (status <= 1) print_blob(blob, size);
            continue;
        } else if (strcmp(cmd, "restore") == 0) {
            fmi3FMUState state = NULL;
            size_t size = read_blob(line + used + strspn(line + used, " \t"), blob);
            status = size == 0 ? 3 : fmi3DeserializeFMUState(c, blob, size, &state);
            if (status <= 1) status = fmi3SetFMUState(c, state);
            if (state != NULL) fmi3FreeFMUState(c, &state);
        } else if (strcmp(cmd, "reset") == 0) {
            status = fmi3Reset(c);
        } else if (strcmp(cmd, "terminate") == 0) {
            status = fmi3Terminate(c);
        } else if (strcmp(cmd, "free") == 0) {
            fmi3FreeInstance(c);
            c = NULL;
            status = 0;
        } else {
            printf("bad script line: %s", line);
            return 2;
        }
        printf("%s %d\n", cmd, status);
    }
    return 0;
}
#endif

int main(int argc, char **argv) {
    Library lib;
    int rc;
    if (argc != 2) {
        fprintf(stderr, "usage: %s LIBRARY < script\n", argv[0]);
        return 2;
    }
    setvbuf(stdout, NULL, _IOFBF, 1 << 16); /* one write per 64 kB: Wine's console path is slow */
    lib = open_library(argv[1]);
    if (lib == NULL) {
        printf("cannot load %s\n", argv[1]);
        return 1;
    }
    rc = run(lib);
    close_library(lib);
    fflush(stdout);
    return rc;
}
