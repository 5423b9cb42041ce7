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

/* ---------------------------------------------------------------- the radix sort on threads
 *
 * The same passes, each on threads: the values are cut into consecutive ranges, each range counts its digits,
 * the counts give every (digit, range) its place (digit first, then range: stable), and each range moves its
 * values there. The result is the one-thread sort's, to the bit. */

#define KEYS_PER_RANGE 65536 /* the default grain: fewer keys than this a thread, fewer threads */

typedef struct {
    const int64_t *v;
    size_t n, ranges;
    int64_t lowest;
    uint64_t *key, *tmp, *src, *dst;
    int64_t *idx, *tmp_idx, *src_idx, *dst_idx; /* or NULL */
    size_t (*count)[RADIX_BUCKETS];              /* ranges: the digits' counts, then places, of a pass */
    int64_t *least;                              /* ranges */
    uint64_t *bits;                              /* ranges: the bits any value has */
    int shift;
} sort_job;

static inline size_t key_range(const sort_job *j, size_t r) { return (size_t)((unsigned __int128)j->n * r / j->ranges); }

static void least_in_range(void *context, size_t r) {
    sort_job *j = (sort_job *)context;
    size_t lo = key_range(j, r), hi = key_range(j, r + 1);
    j->least[r] = lo < hi ? least_of(j->v + lo, hi - lo) : INT64_MAX;
}

static void offset_range(void *context, size_t r) {
    sort_job *j = (sort_job *)context;
    uint64_t bits = 0;
    for (size_t i = key_range(j, r); i < key_range(j, r + 1); i++) {
        uint64_t x = (uint64_t)j->v[i] - (uint64_t)j->lowest;
        j->key[i] = x;
        if (j->idx) j->idx[i] = (int64_t)i;
        bits |= x;
    }
    j->bits[r] = bits;
}

static void count_range_digits(void *context, size_t r) {
    sort_job *j = (sort_job *)context;
    size_t *c = j->count[r];
    memset(c, 0, RADIX_BUCKETS * sizeof(size_t));
    for (size_t i = key_range(j, r); i < key_range(j, r + 1); i++) c[(j->src[i] >> j->shift) & (RADIX_BUCKETS - 1)]++;
}

static void move_range(void *context, size_t r) {
    sort_job *j = (sort_job *)context;
    size_t *c = j->count[r];
    for (size_t i = key_range(j, r); i < key_range(j, r + 1); i++) {
        size_t to = c[(j->src[i] >> j->shift) & (RADIX_BUCKETS - 1)]++;
        j->dst[to] = j->src[i];
        if (j->idx) j->dst_idx[to] = j->src_idx[i];
    }
}

static void copy_back_range(void *context, size_t r) {
    sort_job *j = (sort_job *)context;
    size_t lo = key_range(j, r), hi = key_range(j, r + 1);
    memcpy(j->key + lo, j->src + lo, (hi - lo) * sizeof(uint64_t));
    if (j->idx) memcpy(j->idx + lo, j->src_idx + lo, (hi - lo) * sizeof(int64_t));
}

/* radix_sort of v (its least found here) on `threads` threads; the least is returned. count: `threads` rows. */
static int64_t radix_sort_on_threads(const int64_t *v, size_t n, uint64_t *key, uint64_t *tmp, int64_t *idx,
                                     int64_t *tmp_idx, size_t (*count)[RADIX_BUCKETS], int64_t *least,
                                     uint64_t *bits, int threads) {
    sort_job j = {v, n, (size_t)threads, 0, key, tmp, key, tmp, idx, tmp_idx, idx, tmp_idx, count, least, bits, 0};
    run_tasks(least_in_range, &j, j.ranges, threads);
    j.lowest = INT64_MAX;
    for (size_t r = 0; r < j.ranges; r++) j.lowest = least[r] < j.lowest ? least[r] : j.lowest;
    run_tasks(offset_range, &j, j.ranges, threads);
    uint64_t range = 0;
    for (size_t r = 0; r < j.ranges; r++) range |= bits[r];
    for (int d = 0; d < RADIX_PASSES && (range >> (d * RADIX_BITS)) != 0; d++) {
        j.shift = d * RADIX_BITS;
        run_tasks(count_range_digits, &j, j.ranges, threads);
        size_t at = 0;
        int single = 0;
        for (int b = 0; b < RADIX_BUCKETS; b++) {
            size_t here = 0;
            for (size_t r = 0; r < j.ranges; r++) {
                size_t c = count[r][b];
                count[r][b] = at + here;
                here += c;
            }
            single |= here == n;
            at += here;
        }
        if (single) continue; /* every value has this digit: nothing moves */
        run_tasks(move_range, &j, j.ranges, threads);
        uint64_t *t = j.src;
        j.src = j.dst, j.dst = t;
        int64_t *ti = j.src_idx;
        j.src_idx = j.dst_idx, j.dst_idx = ti;
    }
    if (j.src != key) run_tasks(copy_back_range, &j, j.ranges, threads);
    return j.lowest;
}

/* What a radix sort needs besides its keys: the digit counts (RADIX_PASSES rows on one thread, a row a range
 * on several) and each range's least value and bits. */
typedef struct {
    size_t (*count)[RADIX_BUCKETS];
    int64_t *least;
    uint64_t *bits;
} sort_scratch;

static int sort_scratch_init(sort_scratch *s, int threads) {
    size_t rows = threads > RADIX_PASSES ? (size_t)threads : RADIX_PASSES;
    s->count = calloc(rows, sizeof *s->count);
    s->least = malloc((size_t)threads * sizeof(int64_t));
    s->bits = malloc((size_t)threads * sizeof(uint64_t));
    return s->count && s->least && s->bits;
}

static void sort_scratch_free(sort_scratch *s) { free(s->count), free(s->least), free(s->bits); }

/* How many threads sort n keys: `threads`, but at least `grain` keys each. */
static int key_threads(size_t n, int threads, Py_ssize_t grain) { return threads_for(n, threads, grain); }

typedef struct {
    int64_t *values;
    size_t n, ranges;
    int64_t add;
} add_job;

static void add_to_range(void *context, size_t r) {
    add_job *j = (add_job *)context;
    size_t lo = (size_t)((unsigned __int128)j->n * r / j->ranges), hi = (size_t)((unsigned __int128)j->n * (r + 1) / j->ranges);
    for (size_t i = lo; i < hi; i++) j->values[i] = (int64_t)((uint64_t)j->values[i] + (uint64_t)j->add);
}

/* values[:n] += add (mod 2^64) on `threads` threads. */
static void add_on_threads(int64_t *values, size_t n, int64_t add, int threads) {
    add_job j = {values, n, (size_t)threads, add};
    run_tasks(add_to_range, &j, j.ranges, threads);
}

/* sort_keys(values (h,) int64, out (h,) int64): out = np.sort(values). */
static PyObject *py_sort_keys(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    int threads = 1;
    Py_ssize_t grain = KEYS_PER_RANGE;
    if (!PyArg_ParseTuple(args, "OO|in", &objs[0], &objs[1], &threads, &grain) ||
        !check_threads(threads, grain, "sort_keys"))
        return NULL;
    static const elem_type types[2] = {I64, I64};
    static const char *const names[2] = {"values", "out"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t n = COUNT(int64_t, b[0]);
    if (!check_rows(&b[1], 1, n, "out", NULL) || !check_distinct_memory(&b[0], &b[1], "values", "out")) {
        release_all(b, 2);
        return NULL;
    }
    threads = key_threads(n, threads, grain);
    uint64_t *tmp = malloc((n ? n : 1) * sizeof(uint64_t));
    sort_scratch sc;
    if (!(sort_scratch_init(&sc, threads) & (tmp != NULL))) {
        free(tmp), sort_scratch_free(&sc);
        release_all(b, 2);
        return PyErr_NoMemory();
    }
    const int64_t *v = AS(int64_t, b[0]);
    int64_t *out = AS(int64_t, b[1]);
    Py_BEGIN_ALLOW_THREADS;
    if (threads > 1) {
        int64_t low = radix_sort_on_threads(v, n, (uint64_t *)out, tmp, NULL, NULL, sc.count, sc.least, sc.bits, threads);
        add_on_threads(out, n, low, threads);
    } else {
        int64_t low = least_of(v, n);
        radix_sort(v, n, low, (uint64_t *)out, tmp, NULL, NULL, sc.count);
        for (size_t i = 0; i < n; i++) out[i] = (int64_t)((uint64_t)out[i] + (uint64_t)low);
    }
    Py_END_ALLOW_THREADS;
    free(tmp), sort_scratch_free(&sc);
    release_all(b, 2);
    Py_RETURN_NONE;
}

/* order_keys(values (n,) int64, order (n,) int64 out[, threads[, grain]]): order = np.argsort(values,
 * kind="stable"), from the radix sort carrying the positions. */
static PyObject *py_order_keys(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    int threads = 1;
    Py_ssize_t grain = KEYS_PER_RANGE;
    if (!PyArg_ParseTuple(args, "OO|in", &objs[0], &objs[1], &threads, &grain) ||
        !check_threads(threads, grain, "order_keys"))
        return NULL;
    static const elem_type types[2] = {I64, I64};
    static const char *const names[2] = {"values", "order"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t n = COUNT(int64_t, b[0]);
    if (!check_rows(&b[1], 1, n, "order", NULL) || !check_distinct_memory(&b[0], &b[1], "values", "order")) {
        release_all(b, 2);
        return NULL;
    }
    threads = key_threads(n, threads, grain);
    uint64_t *key = malloc((n ? n : 1) * sizeof(uint64_t)), *tmp = malloc((n ? n : 1) * sizeof(uint64_t));
    int64_t *tmp_idx = malloc((n ? n : 1) * sizeof(int64_t));
    sort_scratch sc;
    if (!(sort_scratch_init(&sc, threads) & (key != NULL) & (tmp != NULL) & (tmp_idx != NULL))) {
        free(key), free(tmp), free(tmp_idx), sort_scratch_free(&sc);
        release_all(b, 2);
        return PyErr_NoMemory();
    }
    const int64_t *v = AS(int64_t, b[0]);
    int64_t *order = AS(int64_t, b[1]);
    Py_BEGIN_ALLOW_THREADS;
    if (threads > 1) radix_sort_on_threads(v, n, key, tmp, order, tmp_idx, sc.count, sc.least, sc.bits, threads);
    else radix_sort(v, n, least_of(v, n), key, tmp, order, tmp_idx, sc.count);
    Py_END_ALLOW_THREADS;
    free(key), free(tmp), free(tmp_idx), sort_scratch_free(&sc);
    release_all(b, 2);
    Py_RETURN_NONE;
}

/* The ranks of sorted keys on threads (rank_keys' runs, in ranges): each range counts the runs that start
 * in it, then writes its runs' keys (plus low) and first positions to out_key and out_first from the place its
 * count gives, and each key's rank to inverse. */
typedef struct {
    const uint64_t *sorted;
    const int64_t *at;
    size_t n, ranges;
    int64_t low;
    size_t *runs; /* ranges: runs starting in each, then the ranks before it */
    int64_t *out_key, *out_first, *inverse, *unique, *first;
    size_t k;
} rank_job;

static inline size_t rank_range(const rank_job *j, size_t r, size_t n) {
    return (size_t)((unsigned __int128)n * r / j->ranges);
}

static void count_runs(void *context, size_t r) {
    rank_job *j = (rank_job *)context;
    size_t runs = 0;
    for (size_t i = rank_range(j, r, j->n); i < rank_range(j, r + 1, j->n); i++)
        runs += i == 0 || j->sorted[i] != j->sorted[i - 1];
    j->runs[r] = runs;
}

static void write_runs(void *context, size_t r) {
    rank_job *j = (rank_job *)context;
    size_t k = j->runs[r];
    for (size_t i = rank_range(j, r, j->n); i < rank_range(j, r + 1, j->n); i++) {
        if (i == 0 || j->sorted[i] != j->sorted[i - 1]) {
            j->out_key[k] = (int64_t)(j->sorted[i] + (uint64_t)j->low);
            j->out_first[k] = j->at[i];
            k++;
        }
        j->inverse[j->at[i]] = (int64_t)k - 1;
    }
}

static void copy_runs(void *context, size_t r) {
    rank_job *j = (rank_job *)context;
    size_t lo = rank_range(j, r, j->k), hi = rank_range(j, r + 1, j->k);
    memcpy(j->unique + lo, j->out_key + lo, (hi - lo) * sizeof(int64_t));
    memcpy(j->first + lo, j->out_first + lo, (hi - lo) * sizeof(int64_t));
}

static size_t rank_on_threads(int64_t *unique, int64_t *first, int64_t *inverse, size_t h, int64_t low, int64_t *tmp,
                              int64_t *tmp_idx, size_t *runs, int threads) {
    rank_job j = {(const uint64_t *)unique, first, h, (size_t)threads, low, runs, tmp, tmp_idx, inverse, unique, first, 0};
    run_tasks(count_runs, &j, j.ranges, threads);
    for (size_t r = 0; r < j.ranges; r++) {
        size_t here = runs[r];
        runs[r] = j.k;
        j.k += here;
    }
    run_tasks(write_runs, &j, j.ranges, threads);
    run_tasks(copy_runs, &j, j.ranges, threads);
    return j.k;
}

/*
 * rank_keys(keys (h,) int64, unique (h,) int64 out, inverse (h,) int64 out, first (h,) int64 out) -> k: the k
 * distinct keys in unique[:k], rising; inverse[i] the rank of keys[i] among them; first[:k] the least i of each
 * rank. np.unique with its inverse, and the first positions, from one stable radix sort.
 */
static PyObject *py_rank_keys(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    int threads = 1;
    Py_ssize_t grain = KEYS_PER_RANGE;
    if (!PyArg_ParseTuple(args, "OOOO|in", &objs[0], &objs[1], &objs[2], &objs[3], &threads, &grain) ||
        !check_threads(threads, grain, "rank_keys"))
        return NULL;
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
    threads = key_threads(h, threads, grain);
    uint64_t *tmp = malloc((h ? h : 1) * sizeof(uint64_t));
    int64_t *tmp_idx = malloc((h ? h : 1) * sizeof(int64_t));
    size_t *runs = malloc((size_t)threads * sizeof(size_t));
    sort_scratch sc;
    if (!(sort_scratch_init(&sc, threads) & (tmp != NULL) & (tmp_idx != NULL) & (runs != NULL))) {
        free(tmp), free(tmp_idx), free(runs), sort_scratch_free(&sc);
        release_all(b, 4);
        return PyErr_NoMemory();
    }
    const int64_t *keys = AS(int64_t, b[0]);
    int64_t *unique = AS(int64_t, b[1]), *inverse = AS(int64_t, b[2]), *first = AS(int64_t, b[3]);
    size_t k = 0;
    Py_BEGIN_ALLOW_THREADS;
    if (threads > 1) {
        int64_t low = radix_sort_on_threads(keys, h, (uint64_t *)unique, tmp, first, tmp_idx, sc.count, sc.least,
                                            sc.bits, threads);
        k = rank_on_threads(unique, first, inverse, h, low, (int64_t *)tmp, tmp_idx, runs, threads);
    } else {
        int64_t low = least_of(keys, h);
        radix_sort(keys, h, low, (uint64_t *)unique, tmp, first, tmp_idx, sc.count);
        /* runs of equal keys: the first of each (stable: its least position) is kept, in place (k <= i) */
        for (size_t i = 0; i < h; i++) {
            uint64_t x = (uint64_t)unique[i];
            int64_t at = first[i];
            if (k == 0 || x != (uint64_t)unique[k - 1]) unique[k] = (int64_t)x, first[k] = at, k++;
            inverse[at] = (int64_t)k - 1;
        }
        for (size_t r = 0; r < k; r++) unique[r] = (int64_t)((uint64_t)unique[r] + (uint64_t)low);
    }
    Py_END_ALLOW_THREADS;
    free(tmp), free(tmp_idx), free(runs), sort_scratch_free(&sc);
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

typedef struct {
    const int64_t *keys;
    int64_t *out;
    size_t n, ranges;
    const int64_t *origin, *dims;
} unpack_job;

/* Range r's keys unpacked: sorted keys come in runs of one column (x, y), where only z changes, with no
 * division; each range starts a run of its own, so the cells do not depend on the ranges. */
static void unpack_range(void *context, size_t r) {
    unpack_job *j = (unpack_job *)context;
    size_t lo = (size_t)((unsigned __int128)j->n * r / j->ranges), hi = (size_t)((unsigned __int128)j->n * (r + 1) / j->ranges);
    int64_t column_start = 0, x = 0, y = 0;
    for (size_t i = lo; i < hi; i++) {
        int64_t key = j->keys[i], *cell = j->out + 3 * i;
        if (i == lo || key < column_start || key - column_start >= j->dims[2]) {
            unpack(key, j->origin, j->dims, cell);
            column_start = key - (cell[2] - j->origin[2]), x = cell[0], y = cell[1];
            continue;
        }
        cell[0] = x, cell[1] = y, cell[2] = key - column_start + j->origin[2];
    }
}

/* unpack_keys(keys (n,) int64, origin, dims, out (n, 3) int64[, threads[, grain]]): the cells of packed keys,
 * as `unpack`. */
static PyObject *py_unpack_keys(PyObject *self, PyObject *args) {
    PyObject *keys_obj, *out_obj, *origin_obj, *dims_obj;
    int64_t origin[3], dims[3];
    int threads = 1;
    Py_ssize_t grain = KEYS_PER_RANGE;
    if (!PyArg_ParseTuple(args, "OO!O!O|in", &keys_obj, &PyTuple_Type, &origin_obj, &PyTuple_Type, &dims_obj, &out_obj,
                          &threads, &grain) ||
        !parse_frame(origin_obj, dims_obj, origin, dims) || !check_threads(threads, grain, "unpack_keys"))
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
    threads = key_threads(n, threads, grain);
    unpack_job j = {keys, out, n, (size_t)threads, origin, dims};
    Py_BEGIN_ALLOW_THREADS;
    run_tasks(unpack_range, &j, j.ranges, threads);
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
