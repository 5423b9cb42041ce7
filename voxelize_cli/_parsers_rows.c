/* Part of _parsers.c: plain number lines, the fast path of ASCII PLY and STL. */

/* ---------------------------------------------------------------- plain number lines (ASCII PLY, STL) */

/* ascii_rows(data, offset, rows, width) -> ((rows, width) float64 block, offset after them) or None.
 * Reads `rows` lines from byte `offset`, each exactly `width` numbers separated by spaces or tabs, in the
 * fast grammar of read_float (correctly rounded). Anything else in those lines (another count, a blank
 * line, a character other than ASCII digits, signs, '.', 'e', spaces) gives None: the caller's general
 * reader decides then. Lines end at \n, \r\n or \r. */
static PyObject *py_ascii_rows(PyObject *self, PyObject *args) {
    Py_buffer data;
    Py_ssize_t offset, rows, width;
    if (!PyArg_ParseTuple(args, "y*nnn", &data, &offset, &rows, &width)) return NULL;
    if (offset < 0 || offset > data.len || rows < 0 || width < 1 || width > 64 ||
        (rows > 0 && (size_t)rows > SIZE_MAX / 8 / (size_t)width)) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "ascii_rows needs 0 <= offset <= len(data), rows >= 0, 1 <= width <= 64");
        return NULL;
    }
    /* every number takes at least 2 bytes with its separator: a claimed count beyond that cannot fit */
    if ((size_t)rows * (size_t)width > (size_t)(data.len - offset) / 2 + 1) {
        PyBuffer_Release(&data);
        Py_RETURN_NONE;
    }
    column out;
    if (!column_init(&out, (size_t)width * sizeof(double), (size_t)rows)) {
        PyBuffer_Release(&data);
        return PyErr_NoMemory();
    }
    const unsigned char *p = (const unsigned char *)data.buf + offset, *end = (const unsigned char *)data.buf + data.len;
    int simple = 1;
    Py_BEGIN_ALLOW_THREADS;
    double *row = (double *)out.data;
    for (Py_ssize_t r = 0; r < rows && simple; r++, row += width) {
        Py_ssize_t k = 0;
        while (p < end && *p != '\n' && *p != '\r') {
            while (p < end && (*p == ' ' || *p == '\t')) p++;
            if (p == end || *p == '\n' || *p == '\r') break;
            const unsigned char *q = p;
            while (q < end && ((*q >= '0' && *q <= '9') || *q == '-' || *q == '+' || *q == '.' || *q == 'e' ||
                               *q == 'E'))
                q++;
            if ((q < end && *q != ' ' && *q != '\t' && *q != '\n' && *q != '\r') || k == width) {
                simple = 0;
                break;
            }
            if (!fast_float(p, (size_t)(q - p), &row[k++])) { /* only the fast path: never Python */
                simple = 0;
                break;
            }
            p = q;
        }
        if (k != width) simple = 0;
        if (p < end) p += (*p == '\r' && p + 1 < end && p[1] == '\n') ? 2 : 1;
    }
    out.len = (size_t)rows;
    Py_END_ALLOW_THREADS;
    Py_ssize_t after = (Py_ssize_t)(p - (const unsigned char *)data.buf);
    PyBuffer_Release(&data);
    if (!simple) {
        free(out.data);
        Py_RETURN_NONE;
    }
    PyObject *block = column_finish(&out);
    return block ? Py_BuildValue("(Nn)", block, after) : NULL;
}

/* stl_vertices(data) -> (vertices as (n, 3) float64 block, n) or (error line, None): the numbers after
 * every `vertex` keyword (any case) of an ASCII STL, in file order. A `vertex` line without exactly three
 * numbers gives its line. */
static PyObject *py_stl_vertices(PyObject *self, PyObject *args) {
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*", &data)) return NULL;
    column out;
    if (!column_init(&out, 3 * sizeof(double), 1024)) {
        PyBuffer_Release(&data);
        return PyErr_NoMemory();
    }
    const unsigned char *p = data.buf, *end = p + data.len;
    int64_t line = 0, bad = 0, oom = 0;
    kept_error kept = {0};
    while (p < end && !bad && !oom) {
        const unsigned char *stop = p;
        while (stop < end && *stop != '\n' && *stop != '\r') stop++;
        line++;
        const unsigned char *key = skip_space(p, stop), *key_end = skip_token(key, stop);
        static const char word[] = "vertex";
        int is_vertex = key_end - key == 6;
        for (int i = 0; is_vertex && i < 6; i++) is_vertex = (key[i] | 0x20) == word[i];
        if (is_vertex) {
            const unsigned char *tok[MAX_TOKENS];
            size_t len[MAX_TOKENS];
            double v[3];
            int64_t count = tokens_of(key_end, stop, tok, len);
            if (count != 3) bad = line;
            for (int i = 0; i < 3 && !bad; i++) {
                int r = read_float(&kept, tok[i], len[i], &v[i]);
                if (r < 0) oom = 1;
                else if (r == 0) bad = line;
            }
            if (!bad && !oom) {
                if (!column_reserve(&out, 1)) oom = 1;
                else memcpy(out.data + 3 * sizeof(double) * out.len++, v, sizeof v);
            }
        }
        p = stop;
        if (p < end) p += (*p == '\r' && p + 1 < end && p[1] == '\n') ? 2 : 1;
    }
    PyBuffer_Release(&data);
    if (oom) {
        free(out.data);
        if (kept.type) PyErr_Restore(kept.type, kept.value, kept.traceback);
        else PyErr_NoMemory();
        return NULL;
    }
    if (bad) {
        free(out.data);
        return Py_BuildValue("(LO)", (long long)bad, Py_None);
    }
    Py_ssize_t n = (Py_ssize_t)out.len;
    PyObject *block = column_finish(&out);
    return block ? Py_BuildValue("(Nn)", block, n) : NULL;
}
