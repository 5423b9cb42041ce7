/*
 * Helpers shared by the compiled modules: growable output columns handed to Python as bytearrays
 * (numpy wraps them without a copy), buffer-protocol access to numpy arrays, an int64 hash table.
 */
#ifndef VOXELIZE_COMMON_H
#define VOXELIZE_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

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
    return 1;
}

/* A bytearray holding the column's rows (numpy wraps it without a copy); frees the column. */
static inline PyObject *column_finish(column *c) {
    PyObject *out = PyByteArray_FromStringAndSize(c->data, (Py_ssize_t)(c->len * c->item));
    free(c->data);
    c->data = NULL;
    return out;
}

/* ---------------------------------------------------------------- buffers */

typedef struct {
    Py_buffer view;
    int held;
} buffer;

static inline int get_buffer(PyObject *obj, buffer *b, int writable) {
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0) return 0;
    b->held = 1;
    return 1;
}

static inline void release(buffer *b) {
    if (b->held) PyBuffer_Release(&b->view);
    b->held = 0;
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
