/* Part of _parsers.c (which includes it first): characters as Python's str.split() sees them, numbers as
 * float() and int() read them, copied text and interned names, shared by the parsers after it. */

/* ---------------------------------------------------------------- characters */

/* Byte classes: 1 an ASCII whitespace byte of Python's str.split() (lines never hold \n or \r), 2 the
 * first byte of a multi-byte UTF-8 whitespace character (maybe), 0 anything else. */
static const unsigned char BYTE_CLASS[256] = {
    ['\t'] = 1, ['\v'] = 1, ['\f'] = 1, [0x1c] = 1, [0x1d] = 1, [0x1e] = 1, [0x1f] = 1, [' '] = 1,
    [0xc2] = 2, [0xe1] = 2, [0xe2] = 2, [0xe3] = 2,
};

/* Bytes of the multi-byte whitespace character at p (0: none): NEL, NBSP, U+1680, U+2000-200A, U+2028,
 * U+2029, U+202F, U+205F, U+3000 in UTF-8. */
static int wide_space_len(const unsigned char *p, const unsigned char *end) {
    unsigned char c = *p;
    if (c == 0xc2) return p + 1 < end && (p[1] == 0x85 || p[1] == 0xa0) ? 2 : 0;
    if (p + 2 >= end) return 0;
    if (c == 0xe1) return p[1] == 0x9a && p[2] == 0x80 ? 3 : 0;
    if (c == 0xe3) return p[1] == 0x80 && p[2] == 0x80 ? 3 : 0;
    if (p[1] == 0x80) return (p[2] >= 0x80 && p[2] <= 0x8a) || p[2] == 0xa8 || p[2] == 0xa9 || p[2] == 0xaf ? 3 : 0;
    return p[1] == 0x81 && p[2] == 0x9f ? 3 : 0;
}

/* Bytes of the Python whitespace character at p (0: none). */
static inline int space_len(const unsigned char *p, const unsigned char *end) {
    unsigned char k = BYTE_CLASS[*p];
    return k == 1 ? 1 : (k == 2 ? wide_space_len(p, end) : 0);
}

static inline const unsigned char *skip_space(const unsigned char *p, const unsigned char *end) {
    int n;
    while (p < end && (n = space_len(p, end))) p += n;
    return p;
}

static inline const unsigned char *skip_token(const unsigned char *p, const unsigned char *end) {
    for (; p < end; p++) {
        unsigned char k = BYTE_CLASS[*p];
        if (k == 1 || (k == 2 && wide_space_len(p, end))) break;
    }
    return p;
}

/* The end of [p, end) with trailing whitespace removed. */
static const unsigned char *strip_end(const unsigned char *p, const unsigned char *end) {
    const unsigned char *last = p; /* just past the last non-space character */
    while (p < end) {
        int n = space_len(p, end);
        if (n) {
            p += n;
        } else {
            p++;
            last = p;
        }
    }
    return last;
}

/* ---------------------------------------------------------------- numbers */

static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                                 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* A Python error raised in a parsing thread, kept to be raised again by the caller. */
typedef struct {
    PyObject *type, *value, *traceback;
} kept_error;

/* With the GIL held: keep the current Python error (the first one only). */
static void keep_error(kept_error *kept) {
    if (!kept->type) PyErr_Fetch(&kept->type, &kept->value, &kept->traceback);
    else PyErr_Clear();
}

/* Python's float() (number = 1) or int() (number = 0) of the token, through Python itself, for the rare
 * tokens the fast paths leave (underscores, non-ASCII digits, inf/nan spellings, long mantissas). Takes
 * the GIL, so parsing threads may call it. 1 read, 0 refused (ValueError), -1 another error (kept). */
static int python_number(kept_error *kept, const unsigned char *s, size_t n, int number, PyObject **out) {
    PyGILState_STATE gil = PyGILState_Ensure();
    int r = 1;
    PyObject *text = PyUnicode_DecodeUTF8((const char *)s, (Py_ssize_t)n, "replace");
    *out = !text ? NULL : number ? PyFloat_FromString(text) : PyLong_FromUnicodeObject(text, 10);
    if (!*out) {
        if (text && PyErr_ExceptionMatches(PyExc_ValueError)) {
            PyErr_Clear();
            r = 0;
        } else {
            keep_error(kept);
            r = -1;
        }
    }
    Py_XDECREF(text);
    PyGILState_Release(gil);
    return r;
}

static int python_float(kept_error *kept, const unsigned char *s, size_t n, double *out) {
    PyObject *value;
    int r = python_number(kept, s, n, 1, &value);
    if (r == 1) {
        PyGILState_STATE gil = PyGILState_Ensure();
        *out = PyFloat_AS_DOUBLE(value);
        Py_DECREF(value);
        PyGILState_Release(gil);
    }
    return r;
}

/* The fast path of float(): [sign] digits [. digits] [e [sign] digits] with at most 19 significant digits
 * whose value and power of ten are exact in a double (Clinger), so the quotient or product is the correctly
 * rounded result, as float() gives it. 1 read, 0 not of that form. */
static int fast_float(const unsigned char *s, size_t n, double *out) {
    const unsigned char *p = s, *end = s + n;
    int negative = 0;
    if (p < end && (*p == '+' || *p == '-')) negative = *p++ == '-';
    uint64_t mantissa = 0;
    int digits = 0, any = 0, exponent = 0;
    while (p < end && *p == '0') p++, any = 1;
    while (p < end && *p >= '0' && *p <= '9') {
        if (digits < 19) mantissa = mantissa * 10 + (uint64_t)(*p - '0');
        else exponent++;
        digits++, any = 1, p++;
    }
    if (p < end && *p == '.') {
        p++;
        if (!digits)
            while (p < end && *p == '0') p++, exponent--, any = 1;
        while (p < end && *p >= '0' && *p <= '9') {
            if (digits < 19) mantissa = mantissa * 10 + (uint64_t)(*p - '0'), exponent--;
            digits++, any = 1, p++;
        }
    }
    if (any && p < end && (*p == 'e' || *p == 'E')) {
        p++;
        int eneg = 0, e = 0, edigits = 0;
        if (p < end && (*p == '+' || *p == '-')) eneg = *p++ == '-';
        while (p < end && *p >= '0' && *p <= '9') {
            if (e < 100000) e = e * 10 + (*p - '0');
            edigits++, p++;
        }
        if (!edigits) any = 0; /* "1e": not a number (float() agrees) */
        exponent += eneg ? -e : e;
    }
    if (!any || p != end || digits > 19 || mantissa > (1ULL << 53) || exponent < -22 || exponent > 22) return 0;
    double v = (double)mantissa;
    v = exponent < 0 ? v / POW10[-exponent] : v * POW10[exponent];
    *out = negative ? -v : v;
    return 1;
}

/* float() of the token [s, s + n): 1 read, 0 not a number, -1 Python error (kept). */
static int read_float(kept_error *kept, const unsigned char *s, size_t n, double *out) {
    return fast_float(s, n, out) ? 1 : python_float(kept, s, n, out);
}

/* Python's int() of the token through Python: as python_number, *out saturated to +-(2^63 - 1) with
 * *huge set when beyond int64. */
static int python_int(kept_error *kept, const unsigned char *s, size_t n, int64_t *out, int *huge) {
    PyObject *value;
    int r = python_number(kept, s, n, 0, &value);
    if (r == 1) {
        PyGILState_STATE gil = PyGILState_Ensure();
        int overflow = 0;
        long long v = PyLong_AsLongLongAndOverflow(value, &overflow);
        Py_DECREF(value);
        PyGILState_Release(gil);
        if (overflow) v = overflow > 0 ? INT64_MAX : -INT64_MAX;
        *huge = overflow != 0;
        *out = v;
    }
    return r;
}

/* int() of the token: [sign] ASCII digits fast, anything else through Python. */
static int read_int(kept_error *kept, const unsigned char *s, size_t n, int64_t *out, int *huge) {
    const unsigned char *p = s, *end = s + n;
    int negative = 0;
    *huge = 0;
    if (p < end && (*p == '+' || *p == '-')) negative = *p++ == '-';
    if (p == end) return python_int(kept, s, n, out, huge);
    uint64_t v = 0;
    while (p < end && *p >= '0' && *p <= '9') {
        if (v > (UINT64_MAX - 9) / 10) return python_int(kept, s, n, out, huge);
        v = v * 10 + (uint64_t)(*p++ - '0');
    }
    if (p != end || v > (uint64_t)INT64_MAX) return python_int(kept, s, n, out, huge);
    *out = negative ? -(int64_t)v : (int64_t)v;
    return 1;
}

/* ---------------------------------------------------------------- copied text */

typedef struct {
    char *data; /* NULL: none */
    size_t len;
} text;

static int text_copy(text *t, const unsigned char *p, size_t n) {
    t->data = malloc(n + 1);
    if (!t->data) return 0;
    memcpy(t->data, p, n);
    t->len = n;
    return 1;
}

static void text_free(text *t) {
    free(t->data);
    t->data = NULL;
}

/* ---------------------------------------------------------------- interned names */

/* Distinct byte strings in order of first appearance, found again through a hash table. */
typedef struct {
    column bytes;   /* the names, end to end */
    column offsets; /* int64 start of name i; name i ends where i + 1 starts (or at bytes.len) */
    int64_t *slots; /* name index + 1, 0 empty */
    size_t mask;
} names;

static int names_init(names *t) {
    t->slots = calloc(64, sizeof(int64_t));
    t->mask = 63;
    if (!column_init(&t->bytes, 1, 256) || !column_init(&t->offsets, sizeof(int64_t), 16) || !t->slots) return 0;
    return 1;
}

static void names_free(names *t) {
    free(t->bytes.data), free(t->offsets.data), free(t->slots);
    t->bytes.data = t->offsets.data = NULL, t->slots = NULL;
}

static inline size_t names_count(const names *t) { return t->offsets.len; }

static inline void name_at(const names *t, size_t i, const char **s, size_t *n) {
    int64_t start = ((int64_t *)t->offsets.data)[i];
    int64_t stop = i + 1 < t->offsets.len ? ((int64_t *)t->offsets.data)[i + 1] : (int64_t)t->bytes.len;
    *s = t->bytes.data + start, *n = (size_t)(stop - start);
}

static inline uint64_t hash_bytes(const unsigned char *s, size_t n) {
    uint64_t h = 1469598103934665603ULL;
    for (size_t i = 0; i < n; i++) h = (h ^ s[i]) * 1099511628211ULL;
    return h;
}

/* The index of the name [s, s + n), added if new; -1 when out of memory. */
static int64_t names_put(names *t, const unsigned char *s, size_t n) {
    size_t slot = hash_bytes(s, n) & t->mask;
    while (t->slots[slot]) {
        const char *have;
        size_t len;
        name_at(t, (size_t)(t->slots[slot] - 1), &have, &len);
        if (len == n && memcmp(have, s, n) == 0) return t->slots[slot] - 1;
        slot = (slot + 1) & t->mask;
    }
    if (!column_reserve(&t->bytes, n + 1) || !column_reserve(&t->offsets, 1)) return -1;
    int64_t index = (int64_t)t->offsets.len;
    ((int64_t *)t->offsets.data)[t->offsets.len++] = (int64_t)t->bytes.len;
    memcpy(t->bytes.data + t->bytes.len, s, n);
    t->bytes.len += n;
    t->slots[slot] = index + 1;
    if (2 * names_count(t) > t->mask) { /* grow to keep the load under 1/2 */
        size_t mask = 2 * t->mask + 1;
        int64_t *slots = calloc(mask + 1, sizeof(int64_t));
        if (!slots) return -1;
        for (size_t i = 0; i < names_count(t); i++) {
            const char *have;
            size_t len;
            name_at(t, i, &have, &len);
            size_t k = hash_bytes((const unsigned char *)have, len) & mask;
            while (slots[k]) k = (k + 1) & mask;
            slots[k] = (int64_t)i + 1;
        }
        free(t->slots);
        t->slots = slots, t->mask = mask;
    }
    return index;
}

static PyObject *names_list(const names *t) {
    PyObject *out = PyList_New((Py_ssize_t)names_count(t));
    for (size_t i = 0; out && i < names_count(t); i++) {
        const char *s;
        size_t n;
        name_at(t, i, &s, &n);
        PyObject *item = PyBytes_FromStringAndSize(s, (Py_ssize_t)n);
        if (!item) Py_CLEAR(out);
        else PyList_SET_ITEM(out, (Py_ssize_t)i, item);
    }
    return out;
}
