/* The FMI call floor of the closed loop: a C program with no Python in it that loads the FMUs'
 * binaries, instantiates and initialises them as tdpa.master does, and runs the communication
 * steps making the same FMI calls as the master (the same value buffers, the same get and set
 * groups, the same order), recording every step into a row array in memory. Only the stepping
 * loop is timed. benchmarks/bench_loop.py writes the plan file from the master's own layout.
 *
 *   c_floor PLAN     prints "seconds <loop time> steps <n> last <value of the first recorded column>"
 *
 * Plan lines (whitespace separated):
 *   fmu NAME LIBRARY GUID RESOURCE_URI      one per instance, in system order (index 0, 1, ...)
 *   start INST R|I|B VR VALUE               a start value
 *   buffer INST R|I|B SIZE                  value buffers, numbered in order of appearance
 *   set INST R|I|B BUFFER OFFSET N VR...    one fmi2Set<T> of a connection group
 *   get INST R|I|B BUFFER N VR...           one fmi2Get<T> of a whole buffer
 *   column BUFFER INDEX                     a recorded column
 *   order INST...                           the coupling order
 *   run N_STEPS NH DEN gauss-seidel|jacobi  steps of NH / DEN s from t = 0, t_k = (k NH) / DEN
 *                                           (tdpa.master.system.TimeGrid's decimal grid)
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_BUFFERS 32
#define MAX_CALLS 64
#define MAX_VRS 256

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetIntegerTYPE *get_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetBooleanTYPE *get_boolean;
} Fmu;

typedef struct {
    int inst;
    char type;
    size_t size;
    void *values; /* fmi2Real or fmi2Integer/fmi2Boolean (both int) */
} Buffer;

typedef struct {
    int set; /* 1: fmi2Set<T>, 0: fmi2Get<T> */
    int inst;
    char type;
    int buffer;
    size_t offset, n;
    fmi2ValueReference vr[MAX_VRS];
} Call;

static Fmu fmus[MAX_FMUS];
static Buffer buffers[MAX_BUFFERS];
static Call calls[MAX_CALLS];
static int n_fmus, n_buffers, n_calls, order[MAX_FMUS], n_order;
static int col_buffer[MAX_VRS], col_index[MAX_VRS], n_columns;
/* one communication step: call index, or -1 - INST for that instance's fmi2DoStep */
static int program[2 * MAX_CALLS + MAX_FMUS], n_program;

static void die(const char *what, const char *detail) {
    fprintf(stderr, "c_floor: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
    exit(1);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (f == NULL) die("missing symbol", name);
    return f;
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    if (status > fmi2Warning) fprintf(stderr, "[%s] %s: %s\n", name, category, message);
}

static void check(fmi2Status status, const char *what, int inst, long k) {
    if (status > fmi2Warning) {
        fprintf(stderr, "c_floor: %s of instance %d failed with status %d (step %ld)\n", what, inst, (int)status, k);
        exit(1);
    }
}

static fmi2Status do_call(const Call *c) {
    Fmu *f = &fmus[c->inst];
    Buffer *b = &buffers[c->buffer];
    if (c->type == 'R') {
        fmi2Real *v = (fmi2Real *)b->values + c->offset;
        return c->set ? f->set_real(f->c, c->vr, c->n, v) : f->get_real(f->c, c->vr, c->n, v);
    }
    {
        fmi2Integer *v = (fmi2Integer *)b->values + c->offset;
        if (c->type == 'I') return c->set ? f->set_integer(f->c, c->vr, c->n, v) : f->get_integer(f->c, c->vr, c->n, v);
        return c->set ? f->set_boolean(f->c, c->vr, c->n, v) : f->get_boolean(f->c, c->vr, c->n, v);
    }
}

static void add_calls(int inst, int set) {
    int i;
    for (i = 0; i < n_calls; i++)
        if (calls[i].inst == inst && calls[i].set == set) program[n_program++] = i;
}

/* the calls of one instance, sets (1) or gets (0) */
static void calls_of(int inst, int set, long k) {
    int i;
    for (i = 0; i < n_calls; i++)
        if (calls[i].inst == inst && calls[i].set == set) check(do_call(&calls[i]), set ? "fmi2Set" : "fmi2Get", inst, k);
}

static double column_value(int j) {
    const Buffer *b = &buffers[col_buffer[j]];
    return b->type == 'R' ? ((fmi2Real *)b->values)[col_index[j]] : (double)((fmi2Integer *)b->values)[col_index[j]];
}

int main(int argc, char **argv) {
    FILE *plan;
    char word[64];
    long n_steps = 0, k;
    long long nh = 0, den = 1;
    double h, *rows;
    char coupling[32] = "gauss-seidel";
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    struct timespec t0, t1;
    int i, j;

    if (argc != 2) die("usage: c_floor PLAN", NULL);
    plan = fopen(argv[1], "r");
    if (plan == NULL) die("cannot open", argv[1]);
    while (fscanf(plan, "%63s", word) == 1) {
        if (strcmp(word, "fmu") == 0) {
            char name[256], path[4096], guid[128], uri[4096];
            Fmu *f = &fmus[n_fmus];
            if (n_fmus == MAX_FMUS || fscanf(plan, "%255s %4095s %127s %4095s", name, path, guid, uri) != 4)
                die("bad fmu line", NULL);
            f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (f->lib == NULL) die("dlopen failed", dlerror());
            f->instantiate = (fmi2InstantiateTYPE *)sym(f->lib, "fmi2Instantiate");
            f->setup = (fmi2SetupExperimentTYPE *)sym(f->lib, "fmi2SetupExperiment");
            f->enter = (fmi2EnterInitializationModeTYPE *)sym(f->lib, "fmi2EnterInitializationMode");
            f->exit_init = (fmi2ExitInitializationModeTYPE *)sym(f->lib, "fmi2ExitInitializationMode");
            f->do_step = (fmi2DoStepTYPE *)sym(f->lib, "fmi2DoStep");
            f->terminate = (fmi2TerminateTYPE *)sym(f->lib, "fmi2Terminate");
            f->free_instance = (fmi2FreeInstanceTYPE *)sym(f->lib, "fmi2FreeInstance");
            f->set_real = (fmi2SetRealTYPE *)sym(f->lib, "fmi2SetReal");
            f->get_real = (fmi2GetRealTYPE *)sym(f->lib, "fmi2GetReal");
            f->set_integer = (fmi2SetIntegerTYPE *)sym(f->lib, "fmi2SetInteger");
            f->get_integer = (fmi2GetIntegerTYPE *)sym(f->lib, "fmi2GetInteger");
            f->set_boolean = (fmi2SetBooleanTYPE *)sym(f->lib, "fmi2SetBoolean");
            f->get_boolean = (fmi2GetBooleanTYPE *)sym(f->lib, "fmi2GetBoolean");
            f->c = f->instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
            if (f->c == NULL) die("fmi2Instantiate failed", name);
            n_fmus++;
        } else if (strcmp(word, "start") == 0) {
            int inst;
            char type;
            unsigned vr;
            double value;
            if (fscanf(plan, "%d %c %u %lf", &inst, &type, &vr, &value) != 4) die("bad start line", NULL);
            fmi2ValueReference r = vr;
            if (type == 'R') {
                fmi2Real v = value;
                check(fmus[inst].set_real(fmus[inst].c, &r, 1, &v), "start value", inst, -1);
            } else {
                fmi2Integer v = (fmi2Integer)value;
                check(type == 'I' ? fmus[inst].set_integer(fmus[inst].c, &r, 1, &v)
                                  : fmus[inst].set_boolean(fmus[inst].c, &r, 1, &v),
                      "start value", inst, -1);
            }
        } else if (strcmp(word, "buffer") == 0) {
            Buffer *b = &buffers[n_buffers];
            if (n_buffers == MAX_BUFFERS || fscanf(plan, "%d %c %zu", &b->inst, &b->type, &b->size) != 3)
                die("bad buffer line", NULL);
            b->values = calloc(b->size, b->type == 'R' ? sizeof(fmi2Real) : sizeof(fmi2Integer));
            n_buffers++;
        } else if (strcmp(word, "set") == 0 || strcmp(word, "get") == 0) {
            Call *c = &calls[n_calls];
            size_t m;
            c->set = word[0] == 's';
            c->offset = 0;
            if (n_calls == MAX_CALLS || fscanf(plan, "%d %c %d", &c->inst, &c->type, &c->buffer) != 3 ||
                (c->set && fscanf(plan, "%zu", &c->offset) != 1) || fscanf(plan, "%zu", &c->n) != 1 || c->n > MAX_VRS)
                die("bad set/get line", NULL);
            for (m = 0; m < c->n; m++)
                if (fscanf(plan, "%u", &c->vr[m]) != 1) die("bad value reference", NULL);
            n_calls++;
        } else if (strcmp(word, "column") == 0) {
            if (n_columns == MAX_VRS || fscanf(plan, "%d %d", &col_buffer[n_columns], &col_index[n_columns]) != 2)
                die("bad column line", NULL);
            n_columns++;
        } else if (strcmp(word, "order") == 0) {
            for (n_order = 0; n_order < n_fmus; n_order++)
                if (fscanf(plan, "%d", &order[n_order]) != 1) die("bad order line", NULL);
        } else if (strcmp(word, "run") == 0) {
            if (fscanf(plan, "%ld %lld %lld %31s", &n_steps, &nh, &den, coupling) != 4) die("bad run line", NULL);
        } else {
            die("unknown plan line", word);
        }
    }
    fclose(plan);
    h = (double)nh / (double)den;
    if (strcmp(coupling, "gauss-seidel") == 0) {
        for (i = 0; i < n_order; i++) {
            add_calls(order[i], 1);
            program[n_program++] = -1 - order[i];
            add_calls(order[i], 0);
        }
    } else {
        for (i = 0; i < n_order; i++) add_calls(order[i], 1);
        for (i = 0; i < n_order; i++) program[n_program++] = -1 - order[i];
        for (i = 0; i < n_order; i++) add_calls(order[i], 0);
    }
    rows = (double *)calloc((size_t)(n_steps + 1) * (size_t)(n_columns > 0 ? n_columns : 1), sizeof(double));
    if (rows == NULL) die("out of memory", NULL);

    /* the master's initialisation (tdpa.master's docstring) */
    for (i = 0; i < n_fmus; i++) check(fmus[i].setup(fmus[i].c, fmi2False, 0.0, 0.0, fmi2True, n_steps * h), "setup", i, -1);
    for (i = 0; i < n_fmus; i++) check(fmus[i].enter(fmus[i].c), "enter", i, -1);
    for (i = 0; i < n_fmus; i++) calls_of(i, 0, -1);
    for (i = 0; i < n_order; i++) {
        calls_of(order[i], 1, -1);
        if (strcmp(coupling, "gauss-seidel") == 0) calls_of(order[i], 0, -1);
    }
    for (i = 0; i < n_order; i++) check(fmus[order[i]].exit_init(fmus[order[i]].c), "exit", order[i], -1);
    for (i = 0; i < n_order; i++) calls_of(order[i], 0, -1);
    for (j = 0; j < n_columns; j++) rows[j] = column_value(j);

    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (k = 0; k < n_steps; k++) {
        const double t = (double)(k * nh) / (double)den;
        for (i = 0; i < n_program; i++) {
            int p = program[i];
            if (p < 0) {
                Fmu *f = &fmus[-1 - p];
                check(f->do_step(f->c, t, h, fmi2True), "fmi2DoStep", -1 - p, k);
            } else {
                check(do_call(&calls[p]), calls[p].set ? "fmi2Set" : "fmi2Get", calls[p].inst, k);
            }
        }
        for (j = 0; j < n_columns; j++) rows[(size_t)(k + 1) * (size_t)n_columns + (size_t)j] = column_value(j);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("seconds %.9f steps %ld last %.17g\n", (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec),
           n_steps, n_columns > 0 ? rows[(size_t)n_steps * (size_t)n_columns] : 0.0);
    for (i = 0; i < n_fmus; i++) {
        fmus[i].terminate(fmus[i].c);
        fmus[i].free_instance(fmus[i].c);
    }
    free(rows);
    return 0;
}
