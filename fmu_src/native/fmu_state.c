/* Serialised FMU state of a native model: see fmu_state.h for the layout. Model-independent:
 * the fields come from the model's generated tables. */
#include "fmu_state.h"

#include <math.h>
#include <string.h>

static const unsigned char MAGIC[8] = MODEL_STATE_MAGIC;

typedef struct {
    unsigned char *p;       /* writing: NULL only counts */
    const unsigned char *q; /* reading */
    size_t pos;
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
static void put_bytes(Cursor *w, const void *data, size_t n) {
    if (w->p) memcpy(w->p + w->pos, data, n);
    w->pos += n;
}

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
static int as_i32(unsigned long u) { return u >= 0x80000000ul ? (int)((long long)u - 0x100000000ll) : (int)u; }

/* one value of a field of kind k at base (an element of the struct field) */
static void put_value(Cursor *w, char k, const char *base) {
    if (k == 'R') {
        unsigned long long u;
        memcpy(&u, base, sizeof u);
        put_u64(w, u);
    } else if (k == 'L') {
        long long x;
        memcpy(&x, base, sizeof x);
        put_u64(w, (unsigned long long)x);
    } else {
        int x;
        memcpy(&x, base, sizeof x);
        put_u32(w, (unsigned long)(unsigned)x);
    }
}
static void get_value(Cursor *r, char k, char *base) {
    if (k == 'R') {
        unsigned long long u = get_u64(r);
        memcpy(base, &u, sizeof u);
    } else if (k == 'L') {
        unsigned long long u = get_u64(r);
        long long x = u >= 0x8000000000000000ull ? -(long long)(~u) - 1 : (long long)u;
        memcpy(base, &x, sizeof x);
    } else {
        int x = as_i32(get_u32(r));
        memcpy(base, &x, sizeof x);
    }
}
static size_t width(char k) { return k == 'R' ? sizeof(double) : k == 'L' ? sizeof(long long) : sizeof(int); }

static void put_fields(Cursor *w, const FieldInfo *f, size_t n, const void *base) {
    size_t i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < f[i].count; j++) put_value(w, f[i].kind, (const char *)base + f[i].offset + j * width(f[i].kind));
}
static void get_fields(Cursor *r, const FieldInfo *f, size_t n, void *base) {
    size_t i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < f[i].count; j++) get_value(r, f[i].kind, (char *)base + f[i].offset + j * width(f[i].kind));
}
static void put_params(Cursor *w, const ModelParams *p) {
    size_t i;
    for (i = 0; i < MODEL_N_PARAMETERS; i++) put_value(w, MODEL_PARAMETERS[i].kind, (const char *)p + MODEL_PARAMETERS[i].offset);
}
static void get_params(Cursor *r, ModelParams *p) {
    size_t i;
    for (i = 0; i < MODEL_N_PARAMETERS; i++) get_value(r, MODEL_PARAMETERS[i].kind, (char *)p + MODEL_PARAMETERS[i].offset);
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

size_t state_encode(const Snapshot *s, const char *token, unsigned char *out) {
    Cursor w;
    char padded[STATE_TOKEN_BYTES];
    unsigned long long time_bits;
    size_t total;
    w.p = out;
    w.q = NULL;
    w.pos = 0;
    put_bytes(&w, MAGIC, sizeof MAGIC);
    put_u32(&w, STATE_LAYOUT_VERSION);
    put_u32(&w, 0); /* total size, filled in below */
    memset(padded, 0, sizeof padded);
    strncpy(padded, token, sizeof padded - 1);
    put_bytes(&w, padded, sizeof padded);
    put_u32(&w, (unsigned long)(unsigned)s->mode);
    memcpy(&time_bits, &s->time, sizeof time_bits);
    put_u64(&w, time_bits);
    put_fields(&w, MODEL_INPUT_FIELDS, MODEL_N_INPUT_FIELDS, &s->d.in);
    put_params(&w, &s->d.params);
    put_params(&w, &s->active);
    put_fields(&w, MODEL_STATE_FIELDS, MODEL_N_STATE_FIELDS, &s->d.state);
    put_fields(&w, MODEL_OUTPUT_FIELDS, MODEL_N_OUTPUT_FIELDS, &s->d.out);
    total = w.pos + 8;
    if (out) {
        Cursor h;
        h.p = out;
        h.q = NULL;
        h.pos = sizeof MAGIC + 4;
        put_u32(&h, (unsigned long)total);
        put_u64(&w, fnv1a(out, w.pos));
    }
    return total;
}

/* Whether every field of the table is finite (Reals) and 0 or 1 (Booleans). */
static int fields_sound(const FieldInfo *f, size_t n, const void *base) {
    size_t i, j;
    for (i = 0; i < n; i++)
        for (j = 0; j < f[i].count; j++) {
            const char *at = (const char *)base + f[i].offset + j * width(f[i].kind);
            if (f[i].kind == 'R') {
                double x;
                memcpy(&x, at, sizeof x);
                if (!isfinite(x)) return 0;
            } else if (f[i].kind == 'B') {
                int x;
                memcpy(&x, at, sizeof x);
                if (x != 0 && x != 1) return 0;
            }
        }
    return 1;
}

static int flags_sound(const ModelParams *p) {
    size_t i;
    for (i = 0; i < MODEL_N_PARAMETERS; i++)
        if (MODEL_PARAMETERS[i].kind == 'B') {
            int x;
            memcpy(&x, (const char *)p + MODEL_PARAMETERS[i].offset, sizeof x);
            if (x != 0 && x != 1) return 0;
        }
    return 1;
}

int state_decode(const unsigned char *data, size_t size, const char *token, int valid_modes, int validated_modes,
                 Snapshot *s, const char **why) {
    Cursor r;
    Snapshot t;
    ModelError err;
    unsigned long long time_bits;
    const char *model_why;
    size_t expected = state_encode(s, token, NULL), i;
    char saved_token[STATE_TOKEN_BYTES];
    if (data == NULL || size < sizeof MAGIC + 8) {
        *why = "it is too short to hold the header";
        return 1;
    }
    if (memcmp(data, MAGIC, sizeof MAGIC) != 0) {
        *why = "it is not a " MODEL_IDENTIFIER " FMU state (wrong magic bytes: another FMU's state?)";
        return 1;
    }
    r.p = NULL;
    r.q = data;
    r.pos = sizeof MAGIC;
    if (get_u32(&r) != STATE_LAYOUT_VERSION) {
        *why = "its layout version is not 1";
        return 1;
    }
    if (get_u32(&r) != size || size != expected) {
        *why = "its size does not match its header and layout version 1 (truncated or padded)";
        return 1;
    }
    {
        Cursor c;
        c.p = NULL;
        c.q = data;
        c.pos = size - 8;
        if (get_u64(&c) != fnv1a(data, size - 8)) {
            *why = "its checksum does not match (corrupt)";
            return 1;
        }
    }
    for (i = 0; i < sizeof saved_token; i++) saved_token[i] = (char)data[r.pos++];
    saved_token[sizeof saved_token - 1] = '\0';
    if (strcmp(saved_token, token) != 0) {
        *why = "it was saved by a build of the FMU with another GUID";
        return 1;
    }
    memset(&t, 0, sizeof t);
    t.mode = as_i32(get_u32(&r));
    time_bits = get_u64(&r);
    memcpy(&t.time, &time_bits, sizeof t.time);
    get_fields(&r, MODEL_INPUT_FIELDS, MODEL_N_INPUT_FIELDS, &t.d.in);
    get_params(&r, &t.d.params);
    get_params(&r, &t.active);
    get_fields(&r, MODEL_STATE_FIELDS, MODEL_N_STATE_FIELDS, &t.d.state);
    get_fields(&r, MODEL_OUTPUT_FIELDS, MODEL_N_OUTPUT_FIELDS, &t.d.out);
    /* a consistent checksum over inconsistent content: built by hand, refuse it too */
    if (!(t.mode & valid_modes) || (t.mode & (t.mode - 1)) != 0) {
        *why = "its FMI mode is not one an instance of this FMU can be in";
        return 1;
    }
    if (!isfinite(t.time) || !fields_sound(MODEL_STATE_FIELDS, MODEL_N_STATE_FIELDS, &t.d.state) ||
        !fields_sound(MODEL_OUTPUT_FIELDS, MODEL_N_OUTPUT_FIELDS, &t.d.out) || !flags_sound(&t.d.params) ||
        !flags_sound(&t.active)) {
        *why = "it holds a non-finite time, state or output, or an out-of-range count or flag";
        return 1;
    }
    model_why = model_check_state(&t.d.state, &t.d.out);
    if (model_why != NULL) {
        *why = model_why;
        return 1;
    }
    if ((t.mode & validated_modes) && glue_validate(&t.active, &err)) {
        *why = "it holds parameters the FMU would not have accepted";
        return 1;
    }
    *s = t;
    return 0;
}
