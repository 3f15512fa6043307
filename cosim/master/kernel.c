/* The master's stepping loop in C: the same FMI calls as tdpa.master.loops' Python loops, in the same
 * order, through the function pointers fmpy bound, recording into the result array.
 *
 * The master (tdpa.master.kernel) lays the calls of one communication step out as a program: for
 * Gauss-Seidel, per instance in order, its fmi2Set<T> calls, fmi2DoStep, its fmi2Get<T> calls;
 * for Jacobi every set, then every step, then every get. Each step runs the program, then copies
 * the recorded values from the value buffers into the row of the structured result array. The
 * first call whose status is above fmi2Warning stops the loop; the caller names it.
 * No FMI header: the calls are typed here by their FMI 2.0 C signatures (fmi2Component is a
 * void pointer, fmi2ValueReference an unsigned int, fmi2Boolean an int, fmi2Status an int enum).
 */
#include <stddef.h>
#include <string.h>

typedef int (*ValuesFn)(void *component, const unsigned int *vr, size_t nvr, void *values);
typedef int (*DoStepFn)(void *component, double t, double h, int no_set_prior);

enum { CALL_VALUES = 0, CALL_DO_STEP = 1 };
enum { SRC_DOUBLE = 0, SRC_INT = 1 };
enum { DST_FLOAT64 = 0, DST_BOOL = 1 };

typedef struct {
    int kind; /* CALL_VALUES (an fmi2Get<T> or fmi2Set<T>) or CALL_DO_STEP */
    void *fn;
    void *component;
    const unsigned int *vr;
    size_t nvr;
    void *values;
} KernelCall;

typedef struct {
    const void *src;   /* the value in its buffer */
    int src_type;      /* SRC_DOUBLE (Real) or SRC_INT (Integer, Boolean) */
    size_t dst_offset; /* of the column in a row, bytes */
    int dst_type;      /* DST_FLOAT64 or DST_BOOL (numpy's one-byte bool) */
} KernelColumn;

#if defined(_WIN32)
#define KERNEL_EXPORT __declspec(dllexport)
#else
#define KERNEL_EXPORT __attribute__((visibility("default")))
#endif

/* Steps k = k_lo .. k_lo + n_steps - 1, step k from starts[k - k_lo]; row k + 1 - base of
 * storage (itemsize bytes a row) receives the values at t_(k+1). Returns -1, or the index of the
 * failed call with *failed_k and *failed_status set (the row of that step is not written). */
KERNEL_EXPORT long tdpa_kernel_run(const KernelCall *calls, long n_calls, const KernelColumn *columns, long n_columns,
                                   char *storage, long itemsize, const double *starts, long n_steps, double h,
                                   long long k_lo, long long base, long long *failed_k, int *failed_status) {
    long i, c;
    for (i = 0; i < n_steps; i++) {
        const double t = starts[i];
        char *row = storage + (k_lo + i + 1 - base) * itemsize;
        for (c = 0; c < n_calls; c++) {
            const KernelCall *call = &calls[c];
            int status = call->kind == CALL_DO_STEP
                             ? ((DoStepFn)call->fn)(call->component, t, h, 1)
                             : ((ValuesFn)call->fn)(call->component, call->vr, call->nvr, call->values);
            if (status > 1) { /* discard, error, fatal (warning goes on, as in the Python loop) */
                *failed_k = k_lo + i;
                *failed_status = status;
                return c;
            }
        }
        for (c = 0; c < n_columns; c++) {
            const KernelColumn *col = &columns[c];
            double x = col->src_type == SRC_DOUBLE ? *(const double *)col->src : (double)*(const int *)col->src;
            if (col->dst_type == DST_FLOAT64)
                memcpy(row + col->dst_offset, &x, sizeof x);
            else
                row[col->dst_offset] = (char)(x != 0.0);
        }
    }
    return -1;
}
