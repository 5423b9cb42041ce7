/*
 * Cell keys: radix sort and ranking of int64 keys, repeats dropped, cells unpacked, edge sums of a
 * mesh, and a counting sort by group.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */
/* ---------------------------------------------------------------- drop_repeats */

/* drop_repeats(values (n,) int64, writable) -> count: values[:count] becomes the values with each run of
 * equal neighbours cut to its first (of sorted values: the distinct ones), in place. */
static PyObject *py_drop_repeats(PyObject *self, PyObject *args) {
    PyObject *obj;
    if (!PyArg_ParseTuple(args, "O", &obj)) return NULL;
    buffer b;
    if (!get_array(obj, &b, I64, 1, "values")) return NULL;
    if (b.view.ndim != 1) {
        PyErr_Format(PyExc_ValueError, "values must be one-dimensional, not of %d dimensions", b.view.ndim);
        release(&b);
        return NULL;
    }
    int64_t *v = AS(int64_t, b);
    size_t n = COUNT(int64_t, b), kept = n ? 1 : 0;
    Py_BEGIN_ALLOW_THREADS;
    for (size_t i = 1; i < n; i++)
        if (v[i] != v[kept - 1]) v[kept++] = v[i];
    Py_END_ALLOW_THREADS;
    release(&b);
    return PyLong_FromSize_t(kept);
}

/* ---------------------------------------------------------------- radix sort of int64 keys */

/* LSD radix sort, RADIX_BITS a pass: three passes sort cell keys of up to 2^33, as numpy's sort could not in
 * the time (Spot at 512: its 907k piece keys in 53 ms). */
#define RADIX_BITS 11
#define RADIX_BUCKETS (1 << RADIX_BITS)
#define RADIX_PASSES 6 /* 64 bits */

/*
 * Sort the n values v - lowest (lowest: their least, so that every difference fits in uint64) into key,
 * stably, carrying each one's index along when idx is given (NULL: not). Scratch: tmp (n keys) and, with
 * idx, tmp_idx (n indices) and count (RADIX_PASSES x RADIX_BUCKETS, zeroed); the result ends in key and idx
 * (idx[i]: the position in v of key[i]). Each pass orders by one digit; a digit that every value shares moves
 * nothing and is passed over.
 */
static void radix_sort(const int64_t *v, size_t n, int64_t lowest, uint64_t *key, uint64_t *tmp, int64_t *idx,
                       int64_t *tmp_idx, size_t (*count)[RADIX_BUCKETS]) {
    uint64_t range = 0;
    for (size_t i = 0; i < n; i++) {
        uint64_t x = (uint64_t)v[i] - (uint64_t)lowest;
        key[i] = x;
        if (idx) idx[i] = (int64_t)i;
        range |= x;
        for (int d = 0; d < RADIX_PASSES; d++) count[d][(x >> (d * RADIX_BITS)) & (RADIX_BUCKETS - 1)]++;
    }
    uint64_t *src = key, *dst = tmp;
    int64_t *src_idx = idx, *dst_idx = tmp_idx;
    for (int d = 0; d < RADIX_PASSES && (range >> (d * RADIX_BITS)) != 0; d++) {
        size_t *c = count[d], at = 0;
        int shift = d * RADIX_BITS, single = 0;
        for (int b = 0; b < RADIX_BUCKETS; b++) {
            size_t here = c[b];
            single |= here == n;
            c[b] = at, at += here; /* each bucket's first position */
        }
        if (single) continue;
        for (size_t i = 0; i < n; i++) {
            size_t to = c[(src[i] >> shift) & (RADIX_BUCKETS - 1)]++;
            dst[to] = src[i];
            if (idx) dst_idx[to] = src_idx[i];
        }
        uint64_t *t = src;
        src = dst, dst = t;
        int64_t *ti = src_idx;
        src_idx = dst_idx, dst_idx = ti;
    }
    if (src != key) {
        memcpy(key, src, n * sizeof(uint64_t));
        if (idx) memcpy(idx, src_idx, n * sizeof(int64_t));
    }
}

static int64_t least_of(const int64_t *v, size_t n) {
    int64_t low = n ? v[0] : 0;
    for (size_t i = 1; i < n; i++) low = v[i] < low ? v[i] : low;
    return low;
}

/* sort_keys(values (h,) int64, out (h,) int64): out = np.sort(values). */
static PyObject *py_sort_keys(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1])) return NULL;
    static const elem_type types[2] = {I64, I64};
    static const char *const names[2] = {"values", "out"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t n = COUNT(int64_t, b[0]);
    if (!check_rows(&b[1], 1, n, "out", NULL) || !check_distinct_memory(&b[0], &b[1], "values", "out")) {
        release_all(b, 2);
        return NULL;
    }
    uint64_t *tmp = malloc((n ? n : 1) * sizeof(uint64_t));
    size_t (*count)[RADIX_BUCKETS] = calloc(RADIX_PASSES, sizeof *count);
    if (!tmp || !count) {
        free(tmp), free(count);
        release_all(b, 2);
        return PyErr_NoMemory();
    }
    const int64_t *v = AS(int64_t, b[0]);
    int64_t *out = AS(int64_t, b[1]);
    Py_BEGIN_ALLOW_THREADS;
    int64_t low = least_of(v, n);
    radix_sort(v, n, low, (uint64_t *)out, tmp, NULL, NULL, count);
    for (size_t i = 0; i < n; i++) out[i] = (int64_t)((uint64_t)out[i] + (uint64_t)low);
    Py_END_ALLOW_THREADS;
    free(tmp), free(count);
    release_all(b, 2);
    Py_RETURN_NONE;
}

/*
 * rank_keys(keys (h,) int64, unique (h,) int64 out, inverse (h,) int64 out, first (h,) int64 out) -> k: the k
 * distinct keys in unique[:k], rising; inverse[i] the rank of keys[i] among them; first[:k] the least i of each
 * rank. np.unique with its inverse, and the first positions, from one stable radix sort.
 */
static PyObject *py_rank_keys(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    if (!PyArg_ParseTuple(args, "OOOO", &objs[0], &objs[1], &objs[2], &objs[3])) return NULL;
    static const elem_type types[4] = {I64, I64, I64, I64};
    static const char *const names[4] = {"keys", "unique", "inverse", "first"};
    buffer b[4];
    if (!get_arrays(objs, b, types, names, 4, 1)) return NULL;
    size_t h = COUNT(int64_t, b[0]);
    int valid = check_rows(&b[1], 1, h, "unique", NULL) && check_rows(&b[2], 1, h, "inverse", NULL) &&
                check_rows(&b[3], 1, h, "first", NULL);
    for (int i = 0; valid && i < 4; i++)
        for (int j = i + 1; valid && j < 4; j++) valid = check_distinct_memory(&b[i], &b[j], names[i], names[j]);
    if (!valid) {
        release_all(b, 4);
        return NULL;
    }
    uint64_t *tmp = malloc((h ? h : 1) * sizeof(uint64_t));
    int64_t *tmp_idx = malloc((h ? h : 1) * sizeof(int64_t));
    size_t (*count)[RADIX_BUCKETS] = calloc(RADIX_PASSES, sizeof *count);
    if (!tmp || !tmp_idx || !count) {
        free(tmp), free(tmp_idx), free(count);
        release_all(b, 4);
        return PyErr_NoMemory();
    }
    const int64_t *keys = AS(int64_t, b[0]);
    int64_t *unique = AS(int64_t, b[1]), *inverse = AS(int64_t, b[2]), *first = AS(int64_t, b[3]);
    size_t k = 0;
    Py_BEGIN_ALLOW_THREADS;
    int64_t low = least_of(keys, h);
    radix_sort(keys, h, low, (uint64_t *)unique, tmp, first, tmp_idx, count);
    /* runs of equal keys: the first of each (stable: its least position) is kept, in place (k <= i) */
    for (size_t i = 0; i < h; i++) {
        uint64_t x = (uint64_t)unique[i];
        int64_t at = first[i];
        if (k == 0 || x != (uint64_t)unique[k - 1]) unique[k] = (int64_t)x, first[k] = at, k++;
        inverse[at] = (int64_t)k - 1;
    }
    for (size_t r = 0; r < k; r++) unique[r] = (int64_t)((uint64_t)unique[r] + (uint64_t)low);
    Py_END_ALLOW_THREADS;
    free(tmp), free(tmp_idx), free(count);
    release_all(b, 4);
    return PyLong_FromSize_t(k);
}

/* ---------------------------------------------------------------- edge_sums */

/* A mixing hash of the directed edge a -> b (multiply, xor, shift: a -> b and b -> a hash apart). */
static inline uint64_t edge_hash(int64_t a, int64_t b) {
    uint64_t h = ((uint64_t)a * 0x9E3779B97F4A7C15ULL) ^ (uint64_t)b;
    h *= 0xBF58476D1CE4E5B9ULL;
    return h ^ (h >> 31);
}

/* edge_sums(faces (m, 3) int64) -> (forward, reversed): the sums (mod 2^64) of `edge_hash` over every
 * face's directed edges a -> b, b -> c, c -> a, and over the reversed ones b -> a, c -> b, a -> c. */
static PyObject *py_edge_sums(PyObject *self, PyObject *args) {
    PyObject *objs[1];
    if (!PyArg_ParseTuple(args, "O", &objs[0])) return NULL;
    static const elem_type types[1] = {I64};
    static const char *const names[1] = {"faces"};
    buffer b[1];
    if (!get_arrays(objs, b, types, names, 1, 1)) return NULL;
    size_t m;
    if (!check_rows(&b[0], 3, (size_t)-1, "faces", &m)) {
        release_all(b, 1);
        return NULL;
    }
    const int64_t *f = AS(int64_t, b[0]);
    uint64_t forward = 0, reversed = 0;
    Py_BEGIN_ALLOW_THREADS;
    for (size_t t = 0; t < m; t++) {
        int64_t a = f[3 * t], c1 = f[3 * t + 1], c2 = f[3 * t + 2];
        forward += edge_hash(a, c1) + edge_hash(c1, c2) + edge_hash(c2, a);
        reversed += edge_hash(c1, a) + edge_hash(c2, c1) + edge_hash(a, c2);
    }
    Py_END_ALLOW_THREADS;
    release_all(b, 1);
    return Py_BuildValue("(KK)", (unsigned long long)forward, (unsigned long long)reversed);
}

/* ---------------------------------------------------------------- unpack_keys */

/* unpack_keys(keys (n,) int64, origin, dims, out (n, 3) int64): the cells of packed keys, as `unpack`. */
static PyObject *py_unpack_keys(PyObject *self, PyObject *args) {
    PyObject *keys_obj, *out_obj, *origin_obj, *dims_obj;
    int64_t origin[3], dims[3];
    if (!PyArg_ParseTuple(args, "OO!O!O", &keys_obj, &PyTuple_Type, &origin_obj, &PyTuple_Type, &dims_obj, &out_obj) ||
        !parse_frame(origin_obj, dims_obj, origin, dims))
        return NULL;
    PyObject *objs[2] = {keys_obj, out_obj};
    static const elem_type types[2] = {I64, I64};
    static const char *const names[2] = {"keys", "out"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t n = COUNT(int64_t, b[0]);
    if (!check_rows(&b[1], 3, n, "out", NULL)) {
        release_all(b, 2);
        return NULL;
    }
    const int64_t *keys = AS(int64_t, b[0]);
    int64_t *out = AS(int64_t, b[1]);
    if (!check_keys(keys, n, dims)) {
        release_all(b, 2);
        return NULL;
    }
    Py_BEGIN_ALLOW_THREADS;
    /* Sorted keys come in runs of one column (x, y): within it only z changes, with no division. */
    int64_t column_start = 0, x = 0, y = 0;
    for (size_t i = 0; i < n; i++) {
        int64_t key = keys[i], *cell = out + 3 * i;
        if (i == 0 || key < column_start || key - column_start >= dims[2]) {
            unpack(key, origin, dims, cell);
            column_start = key - (cell[2] - origin[2]), x = cell[0], y = cell[1];
            continue;
        }
        cell[0] = x, cell[1] = y, cell[2] = key - column_start + origin[2];
    }
    Py_END_ALLOW_THREADS;
    release_all(b, 2);
    Py_RETURN_NONE;
}


/* ---------------------------------------------------------------- group_by */

/* group_by(group (h,) int64 in [0, k), start (k + 1,) int64 out, order (h,) int64 out): a counting sort, so
 * that order[start[j]:start[j + 1]] lists, rising, the i with group[i] == j (np.argsort(kind="stable")
 * in one pass). */
static PyObject *py_group_by(PyObject *self, PyObject *args) {
    PyObject *objs[3];
    if (!PyArg_ParseTuple(args, "OOO", &objs[0], &objs[1], &objs[2])) return NULL;
    static const elem_type types[3] = {I64, I64, I64};
    static const char *const names[3] = {"group", "start", "order"};
    buffer b[3];
    if (!get_arrays(objs, b, types, names, 3, 1)) return NULL;
    size_t h = COUNT(int64_t, b[0]), k1;
    if (!check_rows(&b[1], 1, (size_t)-1, "start", &k1) || !check_rows(&b[2], 1, h, "order", NULL) || k1 < 1 ||
        !check_indices(AS(int64_t, b[0]), h, (int64_t)k1 - 1, "group")) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "start must have at least one row");
        release_all(b, 3);
        return NULL;
    }
    const int64_t *group = AS(int64_t, b[0]);
    int64_t *start = AS(int64_t, b[1]), *order = AS(int64_t, b[2]);
    Py_BEGIN_ALLOW_THREADS;
    memset(start, 0, k1 * sizeof(int64_t));
    for (size_t i = 0; i < h; i++) start[group[i] + 1]++;
    for (size_t j = 1; j < k1; j++) start[j] += start[j - 1];
    for (size_t i = 0; i < h; i++) order[start[group[i]]++] = (int64_t)i; /* start[j] ends at start[j + 1] */
    for (size_t j = k1 - 1; j > 0; j--) start[j] = start[j - 1];
    start[0] = 0;
    Py_END_ALLOW_THREADS;
    release_all(b, 3);
    Py_RETURN_NONE;
}
