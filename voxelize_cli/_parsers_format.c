/*
 * format_rows: lines of text from the rows of a numeric array, as Python's `line_format % tuple(row)` followed
 * by a newline makes them for each row (numpy's savetxt), on threads, each taking a range of rows.
 *
 * The line format may hold text, "%%" and conversions of the array's kind only: "%d" for int64, "%.Ng" and
 * "%.Nf" (0 <= N <= 17) for float64, one a column. C's printf rounds as Python does (both exactly, half to
 * even on the exact binary value); Python spells every NaN "nan" where C may write "-nan", so NaN is written
 * here. One conversion is not Python's: "%.Nt", a decimal of N places (N <= 17) as numpy makes it (the value's
 * magnitude times 10^N rounded half to even, in float64), without trailing zeros, without a point for a whole
 * number and without "-0" (3MF's coordinates); a value whose scaled magnitude is not below 2^62 (or is not
 * finite) is refused. Part of the _parsers module, built as one unit with the others: _parsers.c includes it.
 */

#define FORMAT_MAX_COLUMNS 64
#define ROWS_PER_FORMAT_RANGE 16384 /* fewer rows than this a thread: fewer threads */

typedef struct {
    char kind;      /* 'd', 'g', 'f' or 't' */
    int precision;  /* for g and f */
    size_t text_at; /* the text before this conversion: text[text_at .. next text_at) */
    size_t text_len;
} conversion;

typedef struct {
    char text[1024]; /* the literal parts, back to back ("%%" as '%') */
    conversion conv[FORMAT_MAX_COLUMNS];
    int columns;
    size_t tail_at, tail_len; /* the text after the last conversion */
} line_format;

/* Parse `fmt` for `columns` conversions of an array of `is_float` kind; 0 (with a ValueError) when it is not
 * such a format. */
static int parse_line_format(const char *fmt, size_t len, int columns, int is_float, line_format *out) {
    size_t at = 0, start = 0;
    int n = 0;
    if (columns < 1 || columns > FORMAT_MAX_COLUMNS) {
        PyErr_Format(PyExc_ValueError, "format_rows takes 1 to %d columns, not %d", FORMAT_MAX_COLUMNS, columns);
        return 0;
    }
    for (size_t i = 0; i < len;) {
        if (at + 1 >= sizeof out->text) {
            PyErr_SetString(PyExc_ValueError, "the line format is too long");
            return 0;
        }
        if (fmt[i] != '%') {
            out->text[at++] = fmt[i++];
            continue;
        }
        if (i + 1 < len && fmt[i + 1] == '%') {
            out->text[at++] = '%';
            i += 2;
            continue;
        }
        if (n == columns) {
            PyErr_Format(PyExc_ValueError, "the line format has more conversions than the %d columns", columns);
            return 0;
        }
        conversion *c = &out->conv[n];
        c->text_at = start, c->text_len = at - start;
        i++;
        if (i < len && fmt[i] == 'd') {
            c->kind = 'd', c->precision = 0;
            i++;
        } else if (i + 2 < len && fmt[i] == '.' && fmt[i + 1] >= '0' && fmt[i + 1] <= '9') {
            int precision = fmt[i + 1] - '0';
            i += 2;
            if (i < len && fmt[i] >= '0' && fmt[i] <= '9') precision = 10 * precision + (fmt[i++] - '0');
            if (precision > 17 || i >= len || (fmt[i] != 'g' && fmt[i] != 'f' && fmt[i] != 't')) {
                PyErr_SetString(PyExc_ValueError, "conversions are %d, %.Ng, %.Nf or %.Nt with N from 0 to 17");
                return 0;
            }
            c->kind = fmt[i++], c->precision = precision;
        } else {
            PyErr_SetString(PyExc_ValueError, "conversions are %d, %.Ng, %.Nf or %.Nt with N from 0 to 17");
            return 0;
        }
        if ((c->kind == 'd') == is_float) {
            PyErr_SetString(PyExc_ValueError, is_float ? "float64 rows take %.Ng, %.Nf or %.Nt conversions"
                                                        : "int64 rows take %d conversions");
            return 0;
        }
        start = at;
        n++;
    }
    if (n != columns) {
        PyErr_Format(PyExc_ValueError, "the line format has %d conversions for %d columns", n, columns);
        return 0;
    }
    out->columns = columns;
    out->tail_at = start, out->tail_len = at - start;
    return 1;
}

typedef struct {
    const line_format *f;
    const void *values; /* (rows, columns) float64 or int64 */
    int is_float;
    size_t rows, ranges;
    column *out; /* ranges: each range's text */
    int *ok;     /* ranges */
} format_job;

/* Append `len` bytes; 0 when out of memory. */
static inline int put_text(column *c, const char *s, size_t len) {
    if (!column_reserve(c, len)) return 0;
    memcpy(c->data + c->len, s, len);
    c->len += len;
    return 1;
}

/* The decimal digits of v (as "%lld" writes them) into out (at least 21 bytes); their count. */
static int integer_text(int64_t v, char *out) {
    char digits[20];
    int n = 0, len = 0;
    uint64_t u = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v; /* INT64_MIN too */
    do digits[n++] = (char)('0' + u % 10), u /= 10;
    while (u);
    if (v < 0) out[len++] = '-';
    while (n) out[len++] = digits[--n];
    out[len] = 0;
    return len;
}

/* "%.Nt" of x into out (at least 40 bytes): its length, or -1 when |x| 10^N is not below 2^62 or not finite. */
static int trimmed_decimal(double x, int places, char *out) {
    static const double POWERS[18] = {1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13,
                                      1e14, 1e15, 1e16, 1e17};
    double scaled = nearbyint(fabs(x) * POWERS[places]); /* numpy's round: half to even */
    if (!(scaled < 0x1p62)) return -1;                   /* NaN fails too */
    int64_t fixed = (int64_t)scaled, power = 1;
    for (int i = 0; i < places; i++) power *= 10;
    int64_t whole = fixed / power, fraction = fixed % power;
    int n = 0;
    if (x < 0 && fixed > 0) out[n++] = '-';
    n += integer_text(whole, out + n);
    if (fraction > 0) {
        char digits[18];
        for (int i = places - 1; i >= 0; i--) digits[i] = (char)('0' + fraction % 10), fraction /= 10;
        int last = places - 1;
        while (digits[last] == '0') last--;
        out[n++] = '.';
        memcpy(out + n, digits, (size_t)last + 1);
        n += last + 1;
        out[n] = 0;
    }
    return n;
}

static void format_range(void *context, size_t r) {
    format_job *j = (format_job *)context;
    const line_format *f = j->f;
    size_t lo = (size_t)((unsigned __int128)j->rows * r / j->ranges), hi = (size_t)((unsigned __int128)j->rows * (r + 1) / j->ranges);
    column *out = j->out + r;
    int ok = column_init(out, 1, (hi - lo) * (size_t)(16 * f->columns) + 64);
    char number[400]; /* %.17f of 1.8e308: 309 digits, a point and 17 more */
    for (size_t i = lo; i < hi && ok; i++) {
        for (int k = 0; k < f->columns && ok; k++) {
            const conversion *c = &f->conv[k];
            ok = put_text(out, f->text + c->text_at, c->text_len);
            int n;
            if (!j->is_float) {
                n = integer_text(((const int64_t *)j->values)[i * (size_t)f->columns + (size_t)k], number);
            } else {
                double x = ((const double *)j->values)[i * (size_t)f->columns + (size_t)k];
                if (c->kind == 't') {
                    n = trimmed_decimal(x, c->precision, number);
                    if (n < 0) {
                        j->ok[r] = -1; /* a value this conversion refuses */
                        return;
                    }
                } else if (isnan(x)) {
                    n = snprintf(number, sizeof number, "nan");
                } else {
                    n = snprintf(number, sizeof number, c->kind == 'g' ? "%.*g" : "%.*f", c->precision, x);
                }
            }
            ok = ok && n > 0 && (size_t)n < sizeof number && put_text(out, number, (size_t)n);
        }
        ok = ok && put_text(out, f->text + f->tail_at, f->tail_len) && put_text(out, "\n", 1);
    }
    j->ok[r] = ok;
}

/* format_rows(values (n, c) float64 or int64, line_format str[, threads]) -> bytes */
static PyObject *py_format_rows(PyObject *self, PyObject *args) {
    PyObject *values_obj;
    const char *fmt;
    Py_ssize_t fmt_len;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "Os#|i", &values_obj, &fmt, &fmt_len, &threads) ||
        !check_threads(threads, 1, "format_rows"))
        return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(values_obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "values must be a C-contiguous float64 or int64 array");
        return NULL;
    }
    int is_float = view.format && (strcmp(view.format, "d") == 0 || strcmp(view.format, "<d") == 0);
    int is_int = view.format && view.itemsize == 8 &&
                 (strcmp(view.format, "q") == 0 || strcmp(view.format, "<q") == 0 || strcmp(view.format, "l") == 0 ||
                  strcmp(view.format, "<l") == 0);
    if (!(is_float || is_int) || view.itemsize != 8 || view.ndim != 2 || view.shape[1] > FORMAT_MAX_COLUMNS) {
        PyErr_Format(PyExc_ValueError, "values must be (n, c) float64 or int64 with c <= %d, not of %d dimensions "
                     "and format %s", FORMAT_MAX_COLUMNS, view.ndim, view.format ? view.format : "?");
        PyBuffer_Release(&view);
        return NULL;
    }
    line_format f;
    if (!parse_line_format(fmt, (size_t)fmt_len, (int)view.shape[1], is_float, &f)) {
        PyBuffer_Release(&view);
        return NULL;
    }
    size_t rows = (size_t)view.shape[0];
    threads = threads_for(rows, threads, ROWS_PER_FORMAT_RANGE);
    size_t ranges = (size_t)threads * (threads > 1 ? 4 : 1);
    column *parts = calloc(ranges, sizeof(column));
    int *ok = calloc(ranges, sizeof(int));
    if (!parts || !ok) {
        free(parts), free(ok);
        PyBuffer_Release(&view);
        return PyErr_NoMemory();
    }
    format_job j = {&f, view.buf, is_float, rows, ranges, parts, ok};
    Py_BEGIN_ALLOW_THREADS;
    run_tasks(format_range, &j, ranges, threads);
    Py_END_ALLOW_THREADS;
    PyBuffer_Release(&view);
    size_t total = 0;
    int all = 1, refused = 0;
    for (size_t r = 0; r < ranges; r++) all &= ok[r] == 1, refused |= ok[r] == -1, total += parts[r].len;
    if (refused) PyErr_SetString(PyExc_ValueError, "%.Nt takes finite values below 2^62 / 10^N");
    PyObject *result = all ? PyBytes_FromStringAndSize(NULL, (Py_ssize_t)total) : NULL;
    if (result) {
        char *at = PyBytes_AS_STRING(result);
        for (size_t r = 0; r < ranges; r++) memcpy(at, parts[r].data, parts[r].len), at += parts[r].len;
    }
    for (size_t r = 0; r < ranges; r++) free(parts[r].data);
    free(parts), free(ok);
    if (!result && !PyErr_Occurred()) PyErr_NoMemory();
    return result;
}
