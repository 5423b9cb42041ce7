/*
 * Helpers shared by the compiled modules: growable output columns handed to Python without a copy,
 * buffer-protocol access to numpy arrays, an int64 hash table.
 */
#ifndef VOXELIZE_COMMON_H
#define VOXELIZE_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef __linux__
#include <sys/mman.h>
#if defined(__GLIBC__)
#include <malloc.h> /* malloc_trim */
#endif
#endif

/* Whether to ask for huge pages: numpy's switch, NUMPY_MADVISE_HUGEPAGE (unset: yes; "0": no), read when
 * the module loads, so that the compiled columns and numpy's arrays follow one setting. The command sets
 * it to 0 (cli.main) unless the user set it. */
static int use_huge_pages = 1;

/* Ask for transparent huge pages on a large block, as numpy does for its arrays: far fewer page faults
 * and TLB misses when a column of hundreds of megabytes is written and read. A hint; no effect elsewhere. */
static inline void huge_pages(void *data, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (!use_huge_pages || bytes < ((size_t)4 << 20)) return;
    uintptr_t start = ((uintptr_t)data + 4095) & ~(uintptr_t)4095, end = ((uintptr_t)data + bytes) & ~(uintptr_t)4095;
    if (end > start) madvise((void *)start, end - start, MADV_HUGEPAGE);
#else
    (void)data, (void)bytes;
#endif
}

/* Zeroed memory for a large scratch grid that goes back to the system when freed (zeroed_unmap): on Linux a
 * mapping of its own, since the allocator keeps a freed block of tens of megabytes in its heap once numpy's
 * frees have raised its mapping threshold, and every later stage of the run would carry it in its peak. */
static inline void *zeroed_map(size_t bytes) {
#if defined(__linux__) && defined(MAP_ANONYMOUS)
    if (bytes == 0) bytes = 1;
    void *p = mmap(NULL, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) return NULL;
    huge_pages(p, bytes);
    return p;
#else
    void *p = calloc(bytes ? bytes : 1, 1);
    return p;
#endif
}

static inline void zeroed_unmap(void *p, size_t bytes) {
    if (!p) return;
#if defined(__linux__) && defined(MAP_ANONYMOUS)
    munmap(p, bytes ? bytes : 1);
#else
    (void)bytes;
    free(p);
#endif
}

/* ---------------------------------------------------------------- tasks on threads */

#include <pthread.h>

/* Most threads a compiled call starts: more than any machine here has cores, few enough for the stack. */
#define MAX_THREADS 256

typedef void (*task_fn)(void *context, size_t task);

typedef struct {
    task_fn run;
    void *context;
    size_t tasks, next; /* next: the first task not yet taken (taken atomically) */
} task_queue;

static void *task_worker(void *arg) {
    task_queue *q = (task_queue *)arg;
    for (;;) {
        size_t t = __atomic_fetch_add(&q->next, 1, __ATOMIC_RELAXED);
        if (t >= q->tasks) return NULL;
        q->run(q->context, t);
    }
}

/* run(context, t) for every t < tasks, on up to `threads` threads (this one among them) that take the tasks
 * in order as they come free. The tasks must write disjoint memory. Where a thread cannot be started, the
 * others (at least this one) do its share; with one thread or one task no thread is started. Call without
 * the GIL. */
static inline void run_tasks(task_fn run, void *context, size_t tasks, int threads) {
    task_queue q = {run, context, tasks, 0};
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    if ((size_t)threads > tasks) threads = (int)tasks;
    pthread_t workers[MAX_THREADS];
    int started[MAX_THREADS];
    for (int i = 1; i < threads; i++) started[i] = pthread_create(&workers[i], NULL, task_worker, &q) == 0;
    task_worker(&q);
    for (int i = 1; i < threads; i++)
        if (started[i]) pthread_join(workers[i], NULL);
}

/* 1 when a call's threads and grain (the least work a thread takes) are at least 1, else 0 with a ValueError
 * naming the call. */
static inline int check_threads(int threads, Py_ssize_t grain, const char *call) {
    if (threads >= 1 && grain >= 1) return 1;
    PyErr_Format(PyExc_ValueError, "%s needs threads and grain >= 1, not %d and %zd", call, threads, grain);
    return 0;
}

/* The threads a call starts for `work` items: `threads`, but at least `grain` items each (so a small input
 * stays on one thread, with no buffers for more) and at most MAX_THREADS (so no caller's number sizes the
 * buffers a thread takes). */
static inline int threads_for(size_t work, int threads, Py_ssize_t grain) {
    size_t most = work / (size_t)(grain > 0 ? grain : 1);
    if ((size_t)threads > most) threads = most > 1 ? (int)most : 1;
    return threads > MAX_THREADS ? MAX_THREADS : threads;
}

/* ---------------------------------------------------------------- growable output columns */

typedef struct {
    char *data;
    size_t item; /* bytes per row */
    size_t len, cap;
} column;

static inline int column_init(column *c, size_t item, size_t cap) {
    c->item = item;
    c->len = 0;
    c->cap = cap < 64 ? 64 : cap;
    c->data = malloc(c->cap * item);
    if (c->data) huge_pages(c->data, c->cap * item);
    return c->data != NULL;
}

/* Room for `more` rows; 0 when out of memory. */
static inline int column_reserve(column *c, size_t more) {
    if (c->len + more <= c->cap) return 1;
    size_t cap = c->cap;
    while (cap < c->len + more) cap *= 2;
    char *data = realloc(c->data, cap * c->item);
    if (!data) return 0;
    c->data = data;
    c->cap = cap;
    huge_pages(data, cap * c->item);
    return 1;
}

/* Append one int64 to a column of them (started on first use when it has no memory yet); 0 when out of memory. */
static inline int column_append_i64(column *c, int64_t value) {
    if (!c->data && !column_init(c, sizeof(int64_t), 64)) return 0;
    if (!column_reserve(c, 1)) return 0;
    ((int64_t *)c->data)[c->len++] = value;
    return 1;
}

/* A Python object that owns a malloc'd block and lends it through the buffer protocol, so that
 * numpy can wrap a column's rows without copying them (np.frombuffer keeps the object alive). */
typedef struct {
    PyObject_HEAD char *data;
    Py_ssize_t len;
    Py_ssize_t exports; /* buffers lent out: while any are, the memory must not move */
} owned_block;

static void owned_dealloc(owned_block *self) {
    free(self->data);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int owned_getbuffer(owned_block *self, Py_buffer *view, int flags) {
    if (PyBuffer_FillInfo(view, (PyObject *)self, self->data, self->len, 0, flags) < 0) return -1;
    self->exports++;
    return 0;
}

static void owned_releasebuffer(owned_block *self, Py_buffer *view) { self->exports--; }

static PyBufferProcs owned_as_buffer = {(getbufferproc)owned_getbuffer, (releasebufferproc)owned_releasebuffer};

static PyTypeObject owned_type = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "voxelize_cli.owned_block",
    .tp_basicsize = sizeof(owned_block),
    .tp_dealloc = (destructor)owned_dealloc,
    .tp_as_buffer = &owned_as_buffer,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Memory from a compiled loop, lent to numpy.",
};

/* Append the memory of `rest` (a sequence of owned blocks) to `first`, emptying them: realloc grows
 * `first` in place where it can, so only the appended bytes are new memory. The copies run without the GIL
 * (joins of several columns can run in threads): the blocks of `rest` are emptied and `first` takes its new
 * size (and counts as viewed) before it is released, so no other thread can reach the memory being copied
 * or freed, or move `first`. */
static inline PyObject *py_join(PyObject *self, PyObject *args) {
    PyObject *first, *rest;
    if (!PyArg_ParseTuple(args, "O!O", &owned_type, &first, &rest)) return NULL;
    PyObject *seq = PySequence_Fast(rest, "join needs a sequence of blocks");
    if (!seq) return NULL;
    owned_block *a = (owned_block *)first;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq), total = a->len;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *b = PySequence_Fast_GET_ITEM(seq, i);
        if (!PyObject_TypeCheck(b, &owned_type) || ((owned_block *)b)->exports || b == first) {
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "join takes distinct owned blocks that nothing views");
            return NULL;
        }
        for (Py_ssize_t j = 0; j < i; j++)
            if (PySequence_Fast_GET_ITEM(seq, j) == b) {
                Py_DECREF(seq);
                PyErr_SetString(PyExc_ValueError, "join takes distinct owned blocks that nothing views");
                return NULL;
            }
        total += ((owned_block *)b)->len;
    }
    if (a->exports) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "the first block is viewed: it cannot move");
        return NULL;
    }
    char **parts = malloc(sizeof(char *) * (size_t)(n ? n : 1));
    size_t *sizes = malloc(sizeof(size_t) * (size_t)(n ? n : 1));
    char *data = parts && sizes ? realloc(a->data, (size_t)total + 1) : NULL;
    if (!data) {
        free(parts), free(sizes);
        Py_DECREF(seq);
        return PyErr_NoMemory();
    }
    size_t at = (size_t)a->len;
    a->data = data, a->len = total;
    a->exports++; /* held while the copies run: another join of it is refused, as of a viewed block */
    for (Py_ssize_t i = 0; i < n; i++) { /* detached: each part's memory is this call's alone */
        owned_block *b = (owned_block *)PySequence_Fast_GET_ITEM(seq, i);
        parts[i] = b->data, sizes[i] = (size_t)b->len;
        b->data = NULL, b->len = 0;
    }
    Py_DECREF(seq);
    Py_BEGIN_ALLOW_THREADS;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (sizes[i]) memcpy(data + at, parts[i], sizes[i]); /* an empty part (or one given twice) has no memory */
        at += sizes[i];
        free(parts[i]);
    }
#if defined(__GLIBC__)
    /* The parts grew in the threads' own heaps, which keep what is freed: give it back (the milk truck at 512:
     * 56 MiB of peak memory; a few ms) */
    malloc_trim(0);
#endif
    Py_END_ALLOW_THREADS;
    a->exports--;
    free(parts), free(sizes);
    Py_INCREF(first);
    return first;
}

/* Call once from the module's init (the block type, and the huge-page setting); 0 on failure (with the
 * Python error set). */
static inline int owned_ready(void) {
    const char *setting = getenv("NUMPY_MADVISE_HUGEPAGE");
    use_huge_pages = !(setting && atoi(setting) == 0);
    return PyType_Ready(&owned_type) == 0;
}

/* The column's rows as an owned_block (no copy); the column gives up its memory. */
static inline PyObject *column_finish(column *c) {
    owned_block *out = PyObject_New(owned_block, &owned_type);
    if (!out) {
        free(c->data);
        c->data = NULL;
        return NULL;
    }
    out->len = (Py_ssize_t)(c->len * c->item);
    out->exports = 0;
    char *shrunk = realloc(c->data, c->len * c->item + 1); /* give back the unused capacity */
    out->data = shrunk ? shrunk : c->data;
    c->data = NULL;
    return (PyObject *)out;
}

/* The columns' rows as a tuple of owned blocks, or (ok = 0, or on failure) NULL with MemoryError
 * set; the columns give up their memory either way. */
static inline PyObject *finish_columns(column **cols, int n, int ok) {
    PyObject *out = ok ? PyTuple_New(n) : NULL;
    for (int i = 0; i < n; i++) {
        PyObject *item = out ? column_finish(cols[i]) : NULL;
        if (!item) {
            free(cols[i]->data);
            cols[i]->data = NULL;
            Py_CLEAR(out);
            continue;
        }
        PyTuple_SET_ITEM(out, i, item);
    }
    if (!out && !PyErr_Occurred()) PyErr_NoMemory();
    return out;
}

/* ---------------------------------------------------------------- buffers */

typedef struct {
    Py_buffer view;
    int held;
} buffer;

static inline void release(buffer *b) {
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
}

static inline void release_all(buffer *b, int n) {
    for (int i = 0; i < n; i++) release(&b[i]);
}

/* ---------------------------------------------------------------- checked arguments
 *
 * Every entry point takes its arrays through these: the element type (buffer format), the row width and
 * the index ranges are checked, and a mismatch is a ValueError, never a misread. */

typedef enum { F64, I64, U8, U32 } elem_type;

static const char *const ELEM_NAME[] = {"float64", "int64", "uint8", "uint32"};

/* Whether a view holds elements of type t (its format, less any byte-order mark, and its item size). */
static inline int holds(const Py_buffer *v, elem_type t) {
    const char *f = v->format ? v->format : "B";
    while (*f == '@' || *f == '=' || *f == '<') f++;
    if (f[0] == '\0' || f[1] != '\0') return 0;
    switch (t) {
    case F64: return f[0] == 'd' && v->itemsize == 8;
    case I64: return (f[0] == 'q' || f[0] == 'l') && v->itemsize == 8;
    case U8: return (f[0] == 'B' || f[0] == 'c') && v->itemsize == 1;
    case U32: return (f[0] == 'I' || f[0] == 'L') && v->itemsize == 4;
    }
    return 0;
}

/* A C-contiguous view of obj holding elements of type t (writable when asked); ValueError naming the
 * argument otherwise. */
static inline int get_array(PyObject *obj, buffer *b, elem_type t, int writable, const char *name) {
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0) {
        PyObject *type, *value, *trace;
        PyErr_Fetch(&type, &value, &trace);
        PyErr_Format(PyExc_ValueError, "%s must be a C-contiguous%s %s array", name, writable ? ", writable" : "",
                     ELEM_NAME[t]);
        Py_XDECREF(type), Py_XDECREF(value), Py_XDECREF(trace);
        return 0;
    }
    b->held = 1;
    if (!holds(&b->view, t)) {
        PyErr_Format(PyExc_ValueError, "%s must hold %s, not format '%s' of %zd bytes", name, ELEM_NAME[t],
                     b->view.format ? b->view.format : "B", b->view.itemsize);
        PyBuffer_Release(&b->view);
        b->held = 0;
        return 0;
    }
    return 1;
}

/* get_array for objs[0:n] (types[i], names[i]; writable from `first_writable` on); 0, all released, on failure. */
static inline int get_arrays(PyObject **objs, buffer *b, const elem_type *types, const char *const *names, int n,
                             int first_writable) {
    for (int i = 0; i < n; i++) b[i].held = 0;
    for (int i = 0; i < n; i++)
        if (!get_array(objs[i], &b[i], types[i], i >= first_writable, names[i])) {
            release_all(b, n);
            return 0;
        }
    return 1;
}

/* ValueError unless the array `name` is `want` rows of `width` elements: shape (want,) when width is 1, else
 * (want, width) (want: (size_t)-1 for any number; *rows gets the count). Each dimension is checked, not just
 * the count of elements: a (3, 4) array is not four points. */
static inline int check_rows(const buffer *b, size_t width, size_t want, const char *name, size_t *rows) {
    const Py_buffer *v = &b->view;
    int ndim = width == 1 ? 1 : 2;
    size_t n = v->ndim >= 1 && v->shape ? (size_t)v->shape[0] : (size_t)(v->len / v->itemsize);
    if (v->ndim != ndim || (ndim == 2 && (size_t)v->shape[1] != width)) {
        if (ndim == 1)
            PyErr_Format(PyExc_ValueError, "%s must be one-dimensional, not of %d dimensions", name, v->ndim);
        else if (v->ndim == 2)
            PyErr_Format(PyExc_ValueError, "%s must have rows of %zu, not %zd", name, width, v->shape[1]);
        else
            PyErr_Format(PyExc_ValueError, "%s must have rows of %zu (2 dimensions), not %d dimensions", name,
                         width, v->ndim);
        return 0;
    }
    if (want != (size_t)-1 && n != want) {
        PyErr_Format(PyExc_ValueError, "%s must have %zu rows of %zu, not %zu", name, want, width, n);
        return 0;
    }
    if (rows) *rows = n;
    return 1;
}

/* ValueError unless arrays a and b share no memory (an output that is also an input, or another output). */
static inline int check_distinct_memory(const buffer *a, const buffer *b, const char *a_name, const char *b_name) {
    const char *a0 = (const char *)a->view.buf, *b0 = (const char *)b->view.buf;
    if (a->view.len > 0 && b->view.len > 0 && a0 < b0 + b->view.len && b0 < a0 + a->view.len) {
        PyErr_Format(PyExc_ValueError, "%s and %s must not share memory", a_name, b_name);
        return 0;
    }
    return 1;
}

/* ValueError unless every one of v[0:n] lies in [0, bound). */
static inline int check_indices(const int64_t *v, size_t n, int64_t bound, const char *name) {
    for (size_t i = 0; i < n; i++)
        if (v[i] < 0 || v[i] >= bound) {
            PyErr_Format(PyExc_ValueError, "%s holds %lld at %zu, outside 0 .. %lld", name, (long long)v[i], i,
                         (long long)bound - 1);
            return 0;
        }
    return 1;
}

#define AS(type, b) ((type *)(b).view.buf)
#define COUNT(type, b) ((size_t)((b).view.len / (Py_ssize_t)sizeof(type)))

/* ---------------------------------------------------------------- int64 -> int64 hash table */

typedef struct {
    int64_t *keys, *values; /* keys -1: empty slot (keys are never negative) */
    uint64_t mask;
} table;

static inline uint64_t table_slot(int64_t key, uint64_t mask) {
    return ((uint64_t)key * 0x9E3779B97F4A7C15ULL >> 20) & mask;
}

/* Room for `n` keys at load <= 1/2; 0 when out of memory. */
static inline int table_init(table *t, size_t n) {
    size_t size = 16;
    while (size < 2 * n) size *= 2;
    t->mask = size - 1;
    t->keys = malloc(size * sizeof(int64_t));
    t->values = malloc(size * sizeof(int64_t));
    if (!t->keys || !t->values) {
        free(t->keys), free(t->values);
        t->keys = t->values = NULL;
        return 0;
    }
    huge_pages(t->keys, size * sizeof(int64_t)), huge_pages(t->values, size * sizeof(int64_t));
    for (size_t i = 0; i < size; i++) t->keys[i] = -1;
    return 1;
}

static inline void table_free(table *t) {
    free(t->keys), free(t->values);
    t->keys = t->values = NULL;
}

/* The slot of `key`: holding it, or the empty slot where it would go. */
static inline uint64_t table_find(const table *t, int64_t key) {
    uint64_t s = table_slot(key, t->mask);
    while (t->keys[s] != key && t->keys[s] != -1) s = (s + 1) & t->mask;
    return s;
}

/* The value of `key`, or -1. */
static inline int64_t table_get(const table *t, int64_t key) {
    uint64_t s = table_find(t, key);
    return t->keys[s] == key ? t->values[s] : -1;
}

/* Insert `key` with `value` unless present; returns the value stored (the old one if present). */
static inline int64_t table_put(table *t, int64_t key, int64_t value) {
    uint64_t s = table_find(t, key);
    if (t->keys[s] != key) t->keys[s] = key, t->values[s] = value;
    return t->values[s];
}

#endif
