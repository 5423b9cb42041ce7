/*
 * Compiled meshing of a block grid: the faces between a block and an empty cell ("culled"),
 * merged into rectangles of one colour ("greedy"), or shared into a closed 2-manifold
 * ("watertight"). Called through voxelize_cli/meshing/exposed.py.
 *
 * Coordinates are doubled integers: cell c has its centre at 2c and its corners at 2c +- 1, so
 * every face corner is an exact integer. Face directions are numbered as the cube template in
 * meshing/cubes.py: +X, -X, +Y, -Y, +Z, -Z, each with a frame (n, u, v) where u x v is the outward
 * normal, and corners go (-,-), (+,-), (+,+), (-,+) in (u, v): counter-clockwise from outside.
 */
#include "_common.h"

static const int FRAME[6][4] = {/* normal axis, u axis, v axis, sign */
                                {0, 1, 2, 1}, {0, 2, 1, -1}, {1, 2, 0, 1}, {1, 0, 2, -1}, {2, 0, 1, 1}, {2, 1, 0, -1}};

typedef struct {
    const int64_t *cells; /* (k, 3) */
    size_t k;
    int64_t origin[3], dims[3]; /* of the cells, with one cell of margin all round */
    uint64_t *bits;             /* occupancy, one bit a cell, where that is smaller than a hash table */
    table index;                /* packed cell -> block, otherwise */
} grid;

static inline int64_t pack(const grid *g, int64_t x, int64_t y, int64_t z) {
    return ((x - g->origin[0]) * g->dims[1] + (y - g->origin[1])) * g->dims[2] + (z - g->origin[2]);
}

/* Whether a block fills cell c. */
static inline int occupied(const grid *g, const int64_t c[3]) {
    for (int a = 0; a < 3; a++)
        if (c[a] < g->origin[a] || c[a] >= g->origin[a] + g->dims[a]) return 0;
    int64_t key = pack(g, c[0], c[1], c[2]);
    if (g->bits) return (int)((g->bits[key >> 6] >> (key & 63)) & 1);
    return table_get(&g->index, key) >= 0;
}

/* The most cells the grid (with its margin) may span: every packed key, the watertight lattice's too
 * (doubled coordinates, (2 d + 1) a side, 3 bits of sheet: under 102 x this), stays below 2^62, so no key
 * overflows and none is the hash table's empty mark (-1). */
#define GRID_MAX_VOLUME 0x1p55

typedef struct {
    grid *g;
    size_t ranges;
    int64_t (*lo)[3], (*hi)[3]; /* ranges: each range's bounds */
    int *repeated;              /* ranges */
} grid_job;

static inline size_t cell_range(const grid_job *j, size_t r) { return (size_t)((unsigned __int128)j->g->k * r / j->ranges); }

static void bound_range(void *context, size_t r) {
    grid_job *j = (grid_job *)context;
    const int64_t *cells = j->g->cells;
    size_t start = cell_range(j, r), end = cell_range(j, r + 1);
    for (int a = 0; a < 3; a++) {
        int64_t lo = start < end ? cells[3 * start + a] : INT64_MAX, hi = start < end ? lo : INT64_MIN;
        for (size_t i = start; i < end; i++) {
            lo = cells[3 * i + a] < lo ? cells[3 * i + a] : lo;
            hi = cells[3 * i + a] > hi ? cells[3 * i + a] : hi;
        }
        j->lo[r][a] = lo, j->hi[r][a] = hi;
    }
}

/* Range r's cells into the bitmap (bits of one word may come from several threads: atomic); a bit already
 * set is a repeated cell. */
static void mark_range(void *context, size_t r) {
    grid_job *j = (grid_job *)context;
    const grid *g = j->g;
    int repeated = 0;
    for (size_t i = cell_range(j, r); i < cell_range(j, r + 1); i++) {
        const int64_t *c = g->cells + 3 * i;
        int64_t key = pack(g, c[0], c[1], c[2]);
        uint64_t bit = (uint64_t)1 << (key & 63);
        repeated |= (__atomic_fetch_or(&g->bits[key >> 6], bit, __ATOMIC_RELAXED) & bit) != 0;
    }
    j->repeated[r] = repeated;
}

/* Index the cells: a bitmap of the grid when it takes no more memory than a hash table of the cells
 * (it is read in the cells' own order, so it streams through the cache), else the table. 0 when out of
 * memory, -1 when a cell is repeated, -2 when the cells span more than GRID_MAX_VOLUME. The bounds and the
 * bitmap are made on `threads` threads. */
static int grid_init(grid *g, const int64_t *cells, size_t k, int threads) {
    g->cells = cells;
    g->k = k;
    g->bits = NULL;
    g->index.keys = g->index.values = NULL;
    int64_t lo_of[MAX_THREADS][3], hi_of[MAX_THREADS][3];
    int repeated[MAX_THREADS];
    grid_job j = {g, (size_t)(threads < MAX_THREADS ? threads : MAX_THREADS), lo_of, hi_of, repeated};
    if (j.ranges < 1) j.ranges = 1;
    run_tasks(bound_range, &j, j.ranges, threads);
    double volume = 1;
    for (int a = 0; a < 3; a++) {
        int64_t lo = k ? cells[a] : 0, hi = lo;
        for (size_t r = 0; k && r < j.ranges; r++) {
            lo = lo_of[r][a] < lo ? lo_of[r][a] : lo;
            hi = hi_of[r][a] > hi ? hi_of[r][a] : hi;
        }
        /* in doubles first: hi - lo + 3 and the lattice's 2 hi + 1 must not overflow int64 */
        volume *= (double)hi - (double)lo + 3;
        if (!(volume <= GRID_MAX_VOLUME) || (double)lo < -0x1p61 || (double)hi > 0x1p61) return -2;
        g->origin[a] = lo - 1;
        g->dims[a] = hi - lo + 3;
    }
    double table_bytes = 16.0 * 2 * (double)(k + 16);
    if (volume / 8 <= table_bytes) {
        size_t words = (size_t)(volume / 64) + 1;
        g->bits = calloc(words, sizeof(uint64_t));
        if (!g->bits) return 0;
        huge_pages(g->bits, words * sizeof(uint64_t));
        run_tasks(mark_range, &j, j.ranges, threads);
        for (size_t r = 0; r < j.ranges; r++)
            if (repeated[r]) return -1;
        return 1;
    }
    if (!table_init(&g->index, k)) return 0;
    for (size_t i = 0; i < k; i++) {
        const int64_t *c = cells + 3 * i;
        if (table_put(&g->index, pack(g, c[0], c[1], c[2]), (int64_t)i) != (int64_t)i) return -1;
    }
    return 1;
}

static void grid_free(grid *g) {
    free(g->bits);
    g->bits = NULL;
    table_free(&g->index);
}

/* ---------------------------------------------------------------- exposed faces, sorted per plane */

typedef struct {
    uint64_t key;   /* (layer, v, u) packed, per direction */
    uint32_t color; /* of its block */
} face;

/* LSD radix sort by key, RADIX_BITS a pass (2048 buckets: the scatter stays within the cache), over
 * the bits that vary; stable, O(n). Sorts between a and tmp (n faces each) and returns the one that
 * holds the result; count has RADIX_BUCKETS entries. */
#define RADIX_BITS 11
#define RADIX_BUCKETS (1 << RADIX_BITS)
static face *radix_sort(face *a, face *tmp, size_t *count, size_t n) {
    uint64_t all = 0;
    for (size_t i = 0; i < n; i++) all |= a[i].key;
    for (int shift = 0; shift < 64 && (all >> shift); shift += RADIX_BITS) {
        memset(count, 0, RADIX_BUCKETS * sizeof(size_t));
        for (size_t i = 0; i < n; i++) count[(a[i].key >> shift) & (RADIX_BUCKETS - 1)]++;
        size_t sum = 0;
        for (size_t b = 0; b < RADIX_BUCKETS; b++) {
            size_t c = count[b];
            count[b] = sum;
            sum += c;
        }
        for (size_t i = 0; i < n; i++) tmp[count[(a[i].key >> shift) & (RADIX_BUCKETS - 1)]++] = a[i];
        face *t = a;
        a = tmp;
        tmp = t;
    }
    return a;
}

/* Working memory of the greedy mesher, allocated once for all six directions: fresh pages cost more
 * than the work on them (the kernel zeroes each one), and a buffer freed between directions is
 * returned to the system and faulted in again. */
typedef struct {
    face *faces, *tmp;     /* k + 1 each */
    size_t *count;         /* RADIX_BUCKETS */
    unsigned char *covered; /* k + 1 */
} scratch;

static int scratch_init(scratch *w, size_t k) {
    w->faces = malloc((k + 1) * sizeof(face));
    w->tmp = malloc((k + 1) * sizeof(face));
    w->count = malloc(RADIX_BUCKETS * sizeof(size_t));
    w->covered = malloc(k + 1);
    return w->faces && w->tmp && w->count && w->covered;
}

static void scratch_free(scratch *w) {
    free(w->faces), free(w->tmp), free(w->count), free(w->covered);
}

typedef struct {
    column corners; /* (q, 4, 3) int64 doubled coordinates, or float32 positions when scale > 0 */
    double scale;   /* > 0: corners are written as float32 (doubled coordinate x scale), as numpy rounds them */
    column dir;     /* (q,) uint8: face direction 0..5 */
    column color;   /* (q,) uint32: the packed colour of the quad's blocks */
} quads;

static int emit_quad(quads *out, int d, int64_t layer, int64_t u0, int64_t u1, int64_t v0, int64_t v1, uint32_t color) {
    if (!column_reserve(&out->corners, 1) || !column_reserve(&out->dir, 1) || !column_reserve(&out->color, 1))
        return 0;
    int n = FRAME[d][0], u = FRAME[d][1], v = FRAME[d][2], sign = FRAME[d][3];
    const int64_t us[4] = {2 * u0 - 1, 2 * u1 + 1, 2 * u1 + 1, 2 * u0 - 1};
    const int64_t vs[4] = {2 * v0 - 1, 2 * v0 - 1, 2 * v1 + 1, 2 * v1 + 1};
    int64_t c[12];
    for (int i = 0; i < 4; i++) {
        c[3 * i + n] = 2 * layer + sign;
        c[3 * i + u] = us[i];
        c[3 * i + v] = vs[i];
    }
    if (out->scale > 0) { /* (corner * scale) in double, then the nearest float32: numpy's astype */
        float *pos = (float *)out->corners.data + 12 * out->corners.len++;
        for (int i = 0; i < 12; i++) pos[i] = (float)((double)c[i] * out->scale);
    } else {
        memcpy((int64_t *)out->corners.data + 12 * out->corners.len++, c, sizeof c);
    }
    ((uint8_t *)out->dir.data)[out->dir.len++] = (uint8_t)d;
    ((uint32_t *)out->color.data)[out->color.len++] = color;
    return 1;
}

/* Index of `key` in the sorted faces f[lo:n], or -1: galloping from lo, since the face sought (the
 * next row of a rectangle) lies a short way after the current one. */
static int64_t find_face(const face *f, size_t lo, size_t n, uint64_t key) {
    size_t step = 1, hi = lo;
    while (hi < n && f[hi].key < key) {
        lo = hi + 1;
        hi += step;
        step *= 2;
    }
    hi = hi < n ? hi + 1 : n;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (f[mid].key < key) lo = mid + 1;
        else hi = mid;
    }
    return lo < n && f[lo].key == key ? (int64_t)lo : -1;
}

/*
 * The classic greedy meshing of block games, on the sorted faces of one direction: the first
 * face not yet covered, in (plane, v, u) order, starts a rectangle; it grows along u over the
 * uncovered faces of its colour, then along v while the next row holds all of that span,
 * uncovered and of its colour. With merge = 0 every face is its own quad (culled).
 * A face's colour and cell come from the face itself (its colour, and its key decoded), not from
 * the block arrays: faces are in plane order, blocks in cell order, and reading those at random
 * would miss the cache on every face.
 */
static int greedy_direction(const grid *g, const face *f, size_t n, int d, int merge, unsigned char *covered,
                            quads *out) {
    int u = FRAME[d][1], v = FRAME[d][2], nrm = FRAME[d][0];
    uint64_t du = (uint64_t)g->dims[u], dv = (uint64_t)g->dims[v];
    memset(covered, 0, n); /* only [0, n): a thread's faces of other planes may follow at covered + n */
    int ok = 1;
    for (size_t i = 0; i < n && ok; i++) {
        if (covered[i]) continue;
        uint32_t color = f[i].color;
        uint64_t row = f[i].key / du, row_end = (row + 1) * du; /* row: (plane, v) */
        size_t w = 1;
        while (merge && i + w < n && f[i + w].key == f[i].key + w && f[i + w].key < row_end && !covered[i + w] &&
               f[i + w].color == color)
            w++;
        memset(covered + i, 1, w);
        uint64_t plane = row / dv, v_off = row - plane * dv, u_off = f[i].key - row * du;
        size_t h = 1;
        size_t next = i + w;
        while (merge && v_off + h < dv) { /* the next row of the same plane */
            uint64_t start = f[i].key + h * du;
            int64_t j = find_face(f, next, n, start);
            if (j < 0 || (size_t)j + w > n) break;
            size_t t = 0;
            while (t < w && f[j + t].key == start + t && !covered[j + t] && f[j + t].color == color) t++;
            if (t < w) break;
            memset(covered + j, 1, w);
            next = (size_t)j + w;
            h++;
        }
        int64_t c_n = (int64_t)plane + g->origin[nrm], c_u = (int64_t)u_off + g->origin[u],
                c_v = (int64_t)v_off + g->origin[v];
        ok = emit_quad(out, d, c_n, c_u, c_u + (int64_t)w - 1, c_v, c_v + (int64_t)h - 1, color);
    }
    return ok;
}

/* Exposed faces of direction d, sorted by (layer, v, u), in w->faces or w->tmp: *sorted says which;
 * returns their count. */
static size_t exposed_faces(const grid *g, int d, const uint32_t *colors, scratch *w, face **sorted) {
    int nrm = FRAME[d][0], u = FRAME[d][1], v = FRAME[d][2], sign = FRAME[d][3];
    face *f = w->faces;
    size_t m = 0;
    for (size_t i = 0; i < g->k; i++) {
        int64_t c[3] = {g->cells[3 * i], g->cells[3 * i + 1], g->cells[3 * i + 2]};
        c[nrm] += sign;
        if (occupied(g, c)) continue;
        const int64_t *b = g->cells + 3 * i;
        uint64_t key = ((uint64_t)(b[nrm] - g->origin[nrm]) * (uint64_t)g->dims[v] + (uint64_t)(b[v] - g->origin[v])) *
                           (uint64_t)g->dims[u] +
                       (uint64_t)(b[u] - g->origin[u]);
        f[m++] = (face){key, colors[i]};
    }
    *sorted = radix_sort(f, w->tmp, w->count, m);
    return m;
}

/* The result columns as a tuple; status 1 done, 0 out of memory, -1 a repeated cell, -2 too wide a span
 * (see grid_init). */
static PyObject *finish(column **cols, int n, int status) {
    if (status == -1) PyErr_SetString(PyExc_ValueError, "two blocks share a cell");
    if (status == -2) PyErr_SetString(PyExc_ValueError, "the cells span more than 2^55 cells of a grid");
    return finish_columns(cols, n, status == 1);
}

/* ---------------------------------------------------------------- the greedy mesher on threads
 *
 * One direction's faces on several threads, with the very quads of one thread: the cells are cut into
 * consecutive ranges, each range's exposed faces found in its own part of the face buffer and counted by
 * bucket (consecutive layers, LAYER_BUCKETS at most); the faces are then scattered into bucket order
 * (stable), groups of whole buckets are sorted and meshed as tasks, each into quads of its own, and these
 * are copied after each other in group order. Rectangles never leave their plane and a group holds whole
 * planes, so each group's quads are what one thread makes of those planes, in the same order; the keys of
 * a direction are distinct, so every sort of them gives one order. */

#define LAYER_BUCKETS 1024
#define CELLS_PER_RANGE 65536 /* the default grain: fewer cells than this a thread, fewer threads */

typedef struct {
    const grid *g;
    const uint32_t *colors;
    int d, merge;
    face *f, *tmp;
    unsigned char *covered;
    size_t ranges, buckets;
    uint64_t width;      /* layers a bucket */
    size_t *counts;      /* ranges x buckets: faces of each range in each bucket, then where they go in tmp */
    size_t *found;       /* ranges: the faces each range found */
    size_t groups;
    size_t *group_at;    /* groups + 1: where each group's faces start in bucket order */
    size_t *radix;       /* groups x RADIX_BUCKETS */
    quads *out;          /* groups: each group's quads */
    int *ok;             /* groups */
    size_t *quad_at;     /* groups: where each group's quads go in the result */
    quads *result;
} direction_job;

static inline size_t range_start(const direction_job *j, size_t r) {
    return (size_t)((unsigned __int128)j->g->k * r / j->ranges);
}

static void find_range_faces(void *context, size_t r) {
    direction_job *j = (direction_job *)context;
    const grid *g = j->g;
    int nrm = FRAME[j->d][0], u = FRAME[j->d][1], v = FRAME[j->d][2], sign = FRAME[j->d][3];
    size_t lo = range_start(j, r), hi = range_start(j, r + 1), m = lo;
    size_t *count = j->counts + r * j->buckets;
    for (size_t i = lo; i < hi; i++) {
        int64_t c[3] = {g->cells[3 * i], g->cells[3 * i + 1], g->cells[3 * i + 2]};
        c[nrm] += sign;
        if (occupied(g, c)) continue;
        const int64_t *b = g->cells + 3 * i;
        uint64_t layer = (uint64_t)(b[nrm] - g->origin[nrm]);
        uint64_t key = (layer * (uint64_t)g->dims[v] + (uint64_t)(b[v] - g->origin[v])) * (uint64_t)g->dims[u] +
                       (uint64_t)(b[u] - g->origin[u]);
        j->f[m++] = (face){key, j->colors[i]};
        count[layer / j->width]++;
    }
    j->found[r] = m - lo;
}

static void scatter_range_faces(void *context, size_t r) {
    direction_job *j = (direction_job *)context;
    const grid *g = j->g;
    uint64_t per_layer = (uint64_t)g->dims[FRAME[j->d][1]] * (uint64_t)g->dims[FRAME[j->d][2]];
    size_t lo = range_start(j, r), *at = j->counts + r * j->buckets;
    for (size_t i = lo; i < lo + j->found[r]; i++) j->tmp[at[j->f[i].key / per_layer / j->width]++] = j->f[i];
}

static void mesh_group(void *context, size_t gi) {
    direction_job *j = (direction_job *)context;
    size_t a = j->group_at[gi], n = j->group_at[gi + 1] - a;
    quads *out = j->out + gi;
    out->scale = j->result->scale;
    j->ok[gi] = column_init(&out->corners, j->result->corners.item, n / 2 + 1) &
                column_init(&out->dir, 1, n / 2 + 1) & column_init(&out->color, 4, n / 2 + 1);
    if (!j->ok[gi]) return;
    face *sorted = radix_sort(j->tmp + a, j->f + a, j->radix + gi * RADIX_BUCKETS, n);
    j->ok[gi] = greedy_direction(j->g, sorted, n, j->d, j->merge, j->covered + a, out);
}

static void copy_group_quads(void *context, size_t gi) {
    direction_job *j = (direction_job *)context;
    column *from[3] = {&j->out[gi].corners, &j->out[gi].dir, &j->out[gi].color};
    column *to[3] = {&j->result->corners, &j->result->dir, &j->result->color};
    for (int c = 0; c < 3; c++) {
        memcpy(to[c]->data + (to[c]->len + j->quad_at[gi]) * to[c]->item, from[c]->data, from[c]->len * from[c]->item);
        free(from[c]->data);
        from[c]->data = NULL;
    }
}

/* The quads of direction d on `threads` threads (as greedy_direction on all its faces would make them),
 * appended to out; status as greedy_direction's (1 done, 0 out of memory). */
static int direction_on_threads(const grid *g, int d, const uint32_t *colors, int merge, scratch *w, int threads,
                                quads *out) {
    direction_job j = {g, colors, d, merge, w->faces, w->tmp, w->covered};
    uint64_t layers = (uint64_t)g->dims[FRAME[d][0]];
    j.width = (layers + LAYER_BUCKETS - 1) / LAYER_BUCKETS;
    j.buckets = (size_t)((layers + j.width - 1) / j.width);
    j.ranges = (size_t)threads;
    j.groups = 4 * (size_t)threads < j.buckets ? 4 * (size_t)threads : j.buckets;
    j.counts = calloc(j.ranges * j.buckets, sizeof(size_t));
    j.found = malloc(j.ranges * sizeof(size_t));
    j.group_at = malloc((j.groups + 1) * sizeof(size_t));
    j.radix = malloc(j.groups * RADIX_BUCKETS * sizeof(size_t));
    j.out = calloc(j.groups, sizeof(quads));
    j.ok = calloc(j.groups, sizeof(int));
    j.quad_at = malloc(j.groups * sizeof(size_t));
    j.result = out;
    int ok = j.counts && j.found && j.group_at && j.radix && j.out && j.ok && j.quad_at;
    if (ok) {
        run_tasks(find_range_faces, &j, j.ranges, threads);
        size_t n = 0, *bucket_faces = j.radix; /* the radix counts are free until the groups sort */
        for (size_t b = 0; b < j.buckets; b++) {
            bucket_faces[b] = 0;
            for (size_t r = 0; r < j.ranges; r++) {
                size_t c = j.counts[r * j.buckets + b];
                j.counts[r * j.buckets + b] = n + bucket_faces[b];
                bucket_faces[b] += c;
            }
            n += bucket_faces[b];
        }
        /* groups of whole buckets, of about n / groups faces each (some empty when one bucket is heavy) */
        size_t gi = 0, at = 0;
        j.group_at[0] = 0;
        for (size_t b = 0; b < j.buckets; b++) {
            at += bucket_faces[b];
            while (gi + 1 < j.groups && at >= (size_t)((unsigned __int128)n * (gi + 1) / j.groups))
                j.group_at[++gi] = at;
        }
        while (gi < j.groups) j.group_at[++gi] = n;
        run_tasks(scatter_range_faces, &j, j.ranges, threads);
        run_tasks(mesh_group, &j, j.groups, threads);
        size_t quads_made = 0;
        for (gi = 0; gi < j.groups; gi++) {
            ok &= j.ok[gi];
            j.quad_at[gi] = quads_made;
            quads_made += j.out[gi].dir.len;
        }
        ok = ok && column_reserve(&out->corners, quads_made) && column_reserve(&out->dir, quads_made) &&
             column_reserve(&out->color, quads_made);
        if (ok) {
            run_tasks(copy_group_quads, &j, j.groups, threads);
            out->corners.len += quads_made, out->dir.len += quads_made, out->color.len += quads_made;
        }
    }
    for (size_t gi = 0; j.out && gi < j.groups; gi++)
        free(j.out[gi].corners.data), free(j.out[gi].dir.data), free(j.out[gi].color.data);
    free(j.counts), free(j.found), free(j.group_at), free(j.radix), free(j.out), free(j.ok), free(j.quad_at);
    return ok;
}

static PyObject *py_block_faces(PyObject *self, PyObject *args) {
    PyObject *cells_obj, *colors_obj;
    int merge, threads = 1;
    double scale = 0;
    Py_ssize_t grain = CELLS_PER_RANGE;
    if (!PyArg_ParseTuple(args, "OOp|din", &cells_obj, &colors_obj, &merge, &scale, &threads, &grain) ||
        !check_threads(threads, grain, "block_faces"))
        return NULL;
    if (!(scale >= 0)) {
        PyErr_SetString(PyExc_ValueError, "scale must be >= 0 (0: integer corners)");
        return NULL;
    }
    PyObject *objs[2] = {cells_obj, colors_obj};
    static const elem_type types[2] = {I64, U32};
    static const char *const names[2] = {"cells", "colors"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 2)) return NULL;
    buffer cells = b[0], colors = b[1];
    grid g;
    quads out;
    size_t k;
    if (!check_rows(&cells, 3, (size_t)-1, "cells", &k) || !check_rows(&colors, 1, k, "colors", NULL)) {
        release_all(b, 2);
        return NULL;
    }
    threads = threads_for(k, threads, grain); /* at least `grain` each */
    out.scale = scale;
    int ok = column_init(&out.corners, scale > 0 ? 48 : 96, k) & column_init(&out.dir, 1, k) &
             column_init(&out.color, 4, k);
    int status = 1;
    Py_BEGIN_ALLOW_THREADS;
    scratch w;
    ok = scratch_init(&w, k) & ok;
    status = ok ? grid_init(&g, AS(int64_t, cells), k, threads) : 0;
    for (int d = 0; d < 6 && status == 1; d++) {
        if (threads > 1) {
            status = direction_on_threads(&g, d, AS(uint32_t, colors), merge, &w, threads, &out);
            continue;
        }
        face *f;
        size_t n = exposed_faces(&g, d, AS(uint32_t, colors), &w, &f);
        status = greedy_direction(&g, f, n, d, merge, w.covered, &out);
    }
    if (ok) grid_free(&g);
    scratch_free(&w);
    Py_END_ALLOW_THREADS;
    release_all(b, 2);
    column *cols[3] = {&out.corners, &out.dir, &out.color};
    return finish(cols, 3, status);
}

/* ---------------------------------------------------------------- watertight: shared, manifold vertices */

/*
 * SHEET[mask][l][n]: around a lattice point, with `mask` the occupancy of its 8 cells (bit l for
 * the cell at local offset l = x + 2y + 4z), the sheet (0..7) that the face of cell l towards
 * l ^ (1 << n) belongs to, or -1 when there is no such face. Faces are in one sheet when they
 * share an edge at the point that is manifold (two faces) or, where two blocks meet only along
 * the edge (four faces), when they bound the same block: such blocks get separate vertices.
 */
static signed char SHEET[256][8][3];

static int find_root(int *parent, int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
}

static void join(int *parent, int a, int b) {
    a = find_root(parent, a), b = find_root(parent, b);
    if (a != b) parent[a < b ? b : a] = a < b ? a : b;
}

static void build_sheets(void) {
    for (int mask = 0; mask < 256; mask++) {
        int parent[24];
        for (int i = 0; i < 24; i++) parent[i] = i;
#define OCC(l) ((mask >> (l)) & 1)
        for (int b = 0; b < 3; b++) {
            int a1 = (b + 1) % 3, a2 = (b + 2) % 3;
            for (int side = 0; side < 2; side++) {
                int base = side << b;
                int cyc[4] = {base, base ^ (1 << a1), base ^ (1 << a1) ^ (1 << a2), base ^ (1 << a2)};
                int across[4] = {a1, a2, a1, a2}; /* cyc[i] and cyc[i + 1] differ along across[i] */
                int faces[4], n = 0;
                for (int i = 0; i < 4; i++) {
                    int x = cyc[i], y = cyc[(i + 1) % 4];
                    if (OCC(x) != OCC(y)) faces[n++] = 3 * (OCC(x) ? x : y) + across[i];
                }
                if (n == 2) join(parent, faces[0], faces[1]);
                if (n == 4)
                    for (int i = 0; i < 4; i++)
                        if (OCC(cyc[i])) join(parent, 3 * cyc[i] + a1, 3 * cyc[i] + a2);
            }
        }
        int label[24], next = 0;
        for (int i = 0; i < 24; i++) label[i] = -1;
        for (int l = 0; l < 8; l++)
            for (int n = 0; n < 3; n++) {
                int is_face = OCC(l) && !OCC(l ^ (1 << n));
                if (!is_face) {
                    SHEET[mask][l][n] = -1;
                    continue;
                }
                int r = find_root(parent, 3 * l + n);
                if (label[r] < 0) label[r] = next++;
                SHEET[mask][l][n] = (signed char)label[r];
            }
#undef OCC
    }
}

/* The lattice point p (doubled coordinates) of corner `corner` of cell's face d, and its key: the point
 * relative to the grid, packed with 3 bits of its sheet among the faces around it. */
static int64_t corner_key(const grid *g, const int64_t lattice[3], const int64_t *cell, int d, int corner,
                          int64_t p[3]) {
    int nrm = FRAME[d][0], u = FRAME[d][1], v = FRAME[d][2], sign = FRAME[d][3];
    const int du[4] = {-1, 1, 1, -1}, dv[4] = {-1, -1, 1, 1};
    p[nrm] = 2 * cell[nrm] + sign, p[u] = 2 * cell[u] + du[corner], p[v] = 2 * cell[v] + dv[corner];
    /* the 8 cells around p: local bit a set for the cell on the + side along axis a */
    int mask = 0;
    for (int l = 0; l < 8; l++) {
        int64_t c[3];
        for (int a = 0; a < 3; a++) c[a] = (p[a] + (((l >> a) & 1) ? 1 : -1)) / 2;
        if (occupied(g, c)) mask |= 1 << l;
    }
    int local = 0;
    for (int a = 0; a < 3; a++) local |= (2 * cell[a] > p[a]) << a;
    int sheet = SHEET[mask][local][nrm];
    return ((((p[0] - 2 * g->origin[0]) * lattice[1] + (p[1] - 2 * g->origin[1])) * lattice[2] + (p[2] - 2 * g->origin[2]))
            << 3) |
           sheet;
}

/* Edge e (corner e to e + 1) of cell's face d is an edge contact when the cell beside the block across it is
 * empty and the one beyond that, past the face, is a block: four faces share the edge. Bit e of the result. */
static uint8_t edge_contacts(const grid *g, const int64_t *cell, int d) {
    int nrm = FRAME[d][0], u = FRAME[d][1], v = FRAME[d][2], sign = FRAME[d][3];
    const int side_u[4] = {0, 1, 0, -1}, side_v[4] = {-1, 0, 1, 0};
    uint8_t contact = 0;
    for (int e = 0; e < 4; e++) {
        int64_t beside[3] = {cell[0], cell[1], cell[2]};
        beside[u] += side_u[e], beside[v] += side_v[e];
        if (occupied(g, beside)) continue;
        beside[nrm] += sign;
        if (occupied(g, beside)) contact |= (uint8_t)(1 << e);
    }
    return contact;
}

static inline int face_exposed(const grid *g, const int64_t *cell, int d) {
    int64_t nb[3] = {cell[0], cell[1], cell[2]};
    nb[FRAME[d][0]] += FRAME[d][3];
    return !occupied(g, nb);
}

/* ---------------------------------------------------------------- watertight faces on threads
 *
 * The same points and quads as one thread makes: the cells are cut into ranges at changes of x, so that a
 * range's lattice points can be another range's only on the plane between it and the range before. Each range
 * counts its quads, then writes them at its place (its corners numbered by first use within the range, in a
 * table of its own); a range's points on its lower plane that the range before has are that range's, the rest
 * are new, numbered after the new points of the ranges before it, in the range's order. That is the order of
 * first use over all the cells, as one table gives it. */

#define CELLS_PER_WATERTIGHT_RANGE 32768

typedef struct {
    const grid *g;
    int64_t lattice[3];
    size_t ranges;
    size_t *cell_at;   /* ranges + 1: each range's first cell (at a change of x) */
    size_t *quad_at;   /* ranges + 1: each range's first quad */
    table *tables;     /* ranges: lattice key -> the range's own number */
    column *points;    /* ranges: each own point (int64 x 3), in order of first use in the range */
    column *keys;      /* ranges: each own point's key */
    uint32_t **global; /* ranges: each own point's number in the whole */
    size_t *fresh;     /* ranges: points not the range before's, then the numbers before the range's */
    int64_t *quad_verts, *dirs, *blocks;
    uint8_t *contacts;
    int *ok;
} watertight_job;

static void count_range_quads(void *context, size_t r) {
    watertight_job *j = (watertight_job *)context;
    size_t n = 0;
    for (size_t i = j->cell_at[r]; i < j->cell_at[r + 1]; i++)
        for (int d = 0; d < 6; d++) n += face_exposed(j->g, j->g->cells + 3 * i, d);
    j->quad_at[r + 1] = n;
}

static void write_range_quads(void *context, size_t r) {
    watertight_job *j = (watertight_job *)context;
    const grid *g = j->g;
    size_t q = j->quad_at[r], cells = j->cell_at[r + 1] - j->cell_at[r];
    column *points = j->points + r, *keys = j->keys + r;
    int ok = table_init(j->tables + r, 6 * cells) && column_init(points, 24, 4 * cells + 1) &&
             column_init(keys, 8, 4 * cells + 1);
    for (size_t i = j->cell_at[r]; i < j->cell_at[r + 1] && ok; i++) {
        const int64_t *cell = g->cells + 3 * i;
        for (int d = 0; d < 6 && ok; d++) {
            if (!face_exposed(g, cell, d)) continue;
            for (int corner = 0; corner < 4 && ok; corner++) {
                int64_t p[3], key = corner_key(g, j->lattice, cell, d, corner, p);
                int64_t id = table_put(j->tables + r, key, (int64_t)points->len);
                if (id == (int64_t)points->len) {
                    if (!column_reserve(points, 1) || !column_reserve(keys, 1)) {
                        ok = 0;
                        break;
                    }
                    memcpy((int64_t *)points->data + 3 * points->len++, p, sizeof(p));
                    ((int64_t *)keys->data)[keys->len++] = key;
                }
                j->quad_verts[4 * q + (size_t)corner] = id;
            }
            j->contacts[q] = edge_contacts(g, cell, d);
            j->dirs[q] = d;
            j->blocks[q] = (int64_t)i;
            q++;
        }
    }
    j->ok[r] = ok;
}

/* Range r's points that the range before has (their keys are in its table): numbered as there, later. */
static void count_fresh_points(void *context, size_t r) {
    watertight_job *j = (watertight_job *)context;
    size_t n = j->points[r].len, fresh = 0;
    uint32_t *global = j->global[r] = malloc((n ? n : 1) * sizeof(uint32_t));
    if (!global) {
        j->ok[r] = 0;
        return;
    }
    const int64_t *keys = (const int64_t *)j->keys[r].data;
    for (size_t l = 0; l < n; l++) {
        int64_t before = r > 0 ? table_get(j->tables + r - 1, keys[l]) : -1;
        global[l] = before >= 0 ? UINT32_MAX : 0; /* UINT32_MAX: the range before's, to be looked up */
        fresh += before < 0;
    }
    j->fresh[r] = fresh;
}

/* Range r's own points numbered (its fresh ones after the ranges before's), its points copied into place. */
static void number_range_points(void *context, size_t r) {
    watertight_job *j = (watertight_job *)context;
    size_t n = j->points[r].len, next = j->fresh[r];
    uint32_t *global = j->global[r];
    const int64_t *p = (const int64_t *)j->points[r].data;
    int64_t *out = (int64_t *)j->points[j->ranges].data;
    for (size_t l = 0; l < n; l++) {
        if (global[l] == UINT32_MAX) continue;
        memcpy(out + 3 * next, p + 3 * l, 3 * sizeof(int64_t));
        global[l] = (uint32_t)next++;
    }
}

/* Range r's quads renumbered: own fresh points from its numbers, the others from the range before's. */
static void renumber_range_quads(void *context, size_t r) {
    watertight_job *j = (watertight_job *)context;
    const uint32_t *global = j->global[r];
    const int64_t *keys = (const int64_t *)j->keys[r].data;
    for (size_t c = 4 * j->quad_at[r]; c < 4 * j->quad_at[r + 1]; c++) {
        int64_t l = j->quad_verts[c];
        uint32_t id = global[l];
        if (id == UINT32_MAX) id = j->global[r - 1][table_get(j->tables + r - 1, keys[l])];
        j->quad_verts[c] = id;
    }
}

/* The watertight faces on `threads` threads into the five columns (as the one-thread loop fills them). */
static int watertight_on_threads(const grid *g, const int64_t lattice[3], int threads, column *points,
                                 column *quad_verts, column *dirs, column *blocks, column *contacts) {
    size_t k = g->k, ranges = 4 * (size_t)threads;
    watertight_job j = {g, {lattice[0], lattice[1], lattice[2]}, 0};
    j.cell_at = malloc((ranges + 1) * sizeof(size_t));
    j.quad_at = calloc(ranges + 1, sizeof(size_t));
    j.tables = calloc(ranges, sizeof(table));
    j.points = calloc(ranges + 1, sizeof(column)); /* the last: all the points */
    j.keys = calloc(ranges, sizeof(column));
    j.global = calloc(ranges, sizeof(uint32_t *));
    j.fresh = malloc(ranges * sizeof(size_t));
    j.ok = calloc(ranges, sizeof(int));
    int ok = j.cell_at && j.quad_at && j.tables && j.points && j.keys && j.global && j.fresh && j.ok;
    if (ok) { /* ranges of about k / ranges cells, each starting where x changes (none empty) */
        size_t n = 0;
        j.cell_at[0] = 0;
        for (size_t r = 1; r < ranges; r++) {
            size_t at = k * r / ranges;
            if (at <= j.cell_at[n]) continue;
            while (at < k && g->cells[3 * at] == g->cells[3 * (at - 1)]) at++;
            if (at < k && at > j.cell_at[n]) j.cell_at[++n] = at;
        }
        j.cell_at[++n] = k;
        j.ranges = n;
        run_tasks(count_range_quads, &j, j.ranges, threads);
        for (size_t r = 0; r < j.ranges; r++) j.quad_at[r + 1] += j.quad_at[r];
        size_t q = j.quad_at[j.ranges];
        ok = column_reserve(quad_verts, q) && column_reserve(dirs, q) && column_reserve(blocks, q) &&
             column_reserve(contacts, q);
        if (ok) {
            j.quad_verts = (int64_t *)quad_verts->data, j.dirs = (int64_t *)dirs->data;
            j.blocks = (int64_t *)blocks->data, j.contacts = (uint8_t *)contacts->data;
            run_tasks(write_range_quads, &j, j.ranges, threads);
            for (size_t r = 0; r < j.ranges; r++) ok &= j.ok[r];
        }
        if (ok) {
            run_tasks(count_fresh_points, &j, j.ranges, threads);
            size_t total = 0;
            for (size_t r = 0; r < j.ranges; r++) {
                ok &= j.ok[r];
                size_t fresh = j.fresh[r];
                j.fresh[r] = total;
                total += fresh;
            }
            ok = ok && total < UINT32_MAX && column_reserve(points, total);
            if (ok) {
                j.points[j.ranges] = *points;
                run_tasks(number_range_points, &j, j.ranges, threads);
                run_tasks(renumber_range_quads, &j, j.ranges, threads);
                points->len = total;
                quad_verts->len = dirs->len = blocks->len = contacts->len = q;
            }
        }
    }
    for (size_t r = 0; j.tables && r < j.ranges; r++) table_free(j.tables + r);
    for (size_t r = 0; j.points && r < j.ranges; r++) free(j.points[r].data);
    for (size_t r = 0; j.keys && r < j.ranges; r++) free(j.keys[r].data);
    for (size_t r = 0; j.global && r < j.ranges; r++) free(j.global[r]);
    free(j.cell_at), free(j.quad_at), free(j.tables), free(j.points), free(j.keys), free(j.global), free(j.fresh);
    free(j.ok);
    return ok;
}

static PyObject *py_watertight_faces(PyObject *self, PyObject *args) {
    PyObject *cells_obj;
    int threads = 1;
    Py_ssize_t grain = CELLS_PER_WATERTIGHT_RANGE;
    if (!PyArg_ParseTuple(args, "O|in", &cells_obj, &threads, &grain) || !check_threads(threads, grain, "watertight_faces"))
        return NULL;
    buffer cells;
    if (!get_array(cells_obj, &cells, I64, 0, "cells")) return NULL;
    size_t k;
    if (!check_rows(&cells, 3, (size_t)-1, "cells", &k)) {
        release(&cells);
        return NULL;
    }
    threads = threads_for(k, threads, grain); /* at least `grain` each */
    if (threads > 1) { /* ranges at changes of x: the cells must come in x order (the surface and solid modes') */
        const int64_t *c = AS(int64_t, cells);
        for (size_t i = 1; i < k && threads > 1; i++)
            if (c[3 * i] < c[3 * (i - 1)]) threads = 1;
    }
    grid g;
    table vertex_ids = {0};
    column points, quad_verts, dirs, blocks, contacts;
    int ok = column_init(&points, 24, 4 * k) & column_init(&quad_verts, 32, 3 * k) & column_init(&dirs, 8, 3 * k) &
             column_init(&blocks, 8, 3 * k) & column_init(&contacts, 1, 3 * k);
    int status = 1;
    Py_BEGIN_ALLOW_THREADS;
    status = ok ? grid_init(&g, AS(int64_t, cells), k, threads) : 0;
    /* lattice points in doubled coordinates, relative to the grid, packed with 3 bits of sheet */
    int64_t lattice[3] = {0, 0, 0};
    if (status == 1)
        for (int a = 0; a < 3; a++) lattice[a] = 2 * g.dims[a] + 1;
    if (status == 1 && threads > 1) {
        status = watertight_on_threads(&g, lattice, threads, &points, &quad_verts, &dirs, &blocks, &contacts);
    } else {
        if (status == 1 && !table_init(&vertex_ids, 6 * k)) status = 0;
        for (size_t i = 0; i < k && status == 1; i++) {
            const int64_t *cell = g.cells + 3 * i;
            for (int d = 0; d < 6 && status == 1; d++) {
                if (!face_exposed(&g, cell, d)) continue;
                if (!column_reserve(&quad_verts, 1) || !column_reserve(&dirs, 1) || !column_reserve(&blocks, 1) ||
                    !column_reserve(&contacts, 1)) {
                    status = 0;
                    break;
                }
                int64_t *qv = (int64_t *)quad_verts.data + 4 * quad_verts.len++;
                for (int corner = 0; corner < 4; corner++) {
                    int64_t p[3], key = corner_key(&g, lattice, cell, d, corner, p);
                    int64_t id = table_put(&vertex_ids, key, (int64_t)points.len);
                    if (id == (int64_t)points.len) {
                        if (!column_reserve(&points, 1)) {
                            status = 0;
                            break;
                        }
                        memcpy((int64_t *)points.data + 3 * points.len++, p, sizeof(p));
                    }
                    qv[corner] = id;
                }
                ((uint8_t *)contacts.data)[contacts.len++] = edge_contacts(&g, cell, d);
                ((int64_t *)dirs.data)[dirs.len++] = d;
                ((int64_t *)blocks.data)[blocks.len++] = (int64_t)i;
            }
        }
    }
    table_free(&vertex_ids);
    if (ok) grid_free(&g);
    Py_END_ALLOW_THREADS;
    release(&cells);
    column *cols[5] = {&points, &quad_verts, &dirs, &blocks, &contacts};
    return finish(cols, 5, status);
}

/* ---------------------------------------------------------------- glTF layout: shared vertices, pieces */

static inline uint64_t corner_hash(const uint32_t *p, uint32_t key) {
    uint64_t h = ((uint64_t)p[0] << 32 | p[1]) * 0x9E3779B97F4A7C15ULL;
    h ^= ((uint64_t)p[2] << 32 | key) + 0x632BE59BD9B4E019ULL + (h << 6) + (h >> 2);
    h *= 0xC2B2AE3D27D4EB4FULL;
    return h ^ (h >> 29);
}

static const int QUAD_CORNERS[6] = {0, 1, 2, 0, 2, 3}; /* data.QUAD_TRIANGLES (the writer tests compare them) */

/* ---------------------------------------------------------------- the weld on threads
 *
 * The same vertices, in the same order, as the weld below makes on one thread. The corners, in the order of
 * the quads welded (corner s is corner s % 4 of the s / 4-th quad), are sent by their hash into WELD_PARTS
 * parts, in order, each with its position bits and key: equal corners meet in one part, and a part is small
 * enough for its table to stay in the cache. Each part is welded on its own, as a task: every corner learns
 * the first corner equal to it. A vertex's number is then the count of first corners before its own (a sum
 * over the corners in ranges, on threads), and a quad's triangles and the vertices' first rows follow. */

#define WELD_PART_BITS 6
#define WELD_PARTS (1 << WELD_PART_BITS)
#define QUADS_PER_WELD_RANGE 16384 /* the default grain: fewer quads than this a thread, fewer threads */
/* The parts move every corner twice more than the one-thread weld, whose table lookups are fetched ahead,
 * so fewer threads than this weld consecutive ranges (`weld_in_ranges`; the same result). Spot at 512, CPU
 * seconds of all threads at 2 / 4 / 8 / 16 threads (on two cores): parts 69 / 139 / 133 / 157 ms, ranges
 * 70 / 67 / 104 / 131 ms (one thread: 84). */
#define WELD_MIN_THREADS 17

typedef struct {
    uint32_t p[3], key;
    uint32_t s; /* the corner's place in the order */
} weld_corner;

typedef struct {
    const uint32_t *pos, *key; /* key: NULL for none (0) */
    const int64_t *order; /* or NULL: the quads as they are */
    size_t m;             /* quads welded (or rows, with per = 1) */
    size_t per;           /* corners an item: 4 (quads, each with its key) or 1 (rows, numbered: ids) */
    size_t ranges;        /* consecutive ranges of quads, one task each */
    size_t *counts;       /* ranges x WELD_PARTS: corners of each range in each part, then where they go */
    size_t part_at[WELD_PARTS + 1];
    weld_corner *parted;  /* 4 m: the corners by part, in order within each */
    uint32_t *first;      /* 4 m: the first corner equal to each */
    uint32_t *number;     /* 4 m: for a first corner, its vertex's number */
    size_t *firsts;       /* ranges: the first corners in each range, then the numbers before the range */
    int *ok;              /* parts */
    column first_rows, triangles; /* triangles: per = 4; per = 1 writes each row's number to ids */
    uint32_t *ids;
} weld_job;

static inline size_t weld_range_start(const weld_job *j, size_t r) {
    return (size_t)((unsigned __int128)j->m * r / j->ranges);
}

static inline size_t quad_at(const weld_job *j, size_t k) { return j->order ? (size_t)j->order[k] : k; }

static inline uint32_t weld_part(uint64_t h) { return (uint32_t)(h >> (64 - WELD_PART_BITS)); }

static inline uint32_t key_of(const weld_job *j, size_t item) { return j->key ? j->key[item] : 0; }

/* The corners of the quad WELD_AHEAD places on, fetched while this one is read: in slab order the quads come
 * from all over the mesh, and memory, not arithmetic, is the cost. */
#define WELD_AHEAD 16
static inline void fetch_quad_ahead(const weld_job *j, size_t k, size_t end) {
    if (!j->order || k + WELD_AHEAD >= end) return;
    size_t later = (size_t)j->order[k + WELD_AHEAD];
    __builtin_prefetch(j->pos + 3 * j->per * later), __builtin_prefetch(j->pos + 3 * j->per * later + 8);
    if (j->key) __builtin_prefetch(j->key + later);
}

static void count_weld_parts(void *context, size_t r) {
    weld_job *j = (weld_job *)context;
    size_t *count = j->counts + r * WELD_PARTS, end = weld_range_start(j, r + 1);
    for (size_t k = weld_range_start(j, r); k < end; k++) {
        fetch_quad_ahead(j, k, end);
        size_t quad = quad_at(j, k);
        for (size_t c = 0; c < j->per; c++) count[weld_part(corner_hash(j->pos + 3 * (j->per * quad + c), key_of(j, quad)))]++;
    }
}

static void scatter_weld_parts(void *context, size_t r) {
    weld_job *j = (weld_job *)context;
    size_t *at = j->counts + r * WELD_PARTS, end = weld_range_start(j, r + 1);
    for (size_t k = weld_range_start(j, r); k < end; k++) {
        fetch_quad_ahead(j, k, end);
        size_t quad = quad_at(j, k);
        uint32_t key = key_of(j, quad);
        for (size_t c = 0; c < j->per; c++) {
            const uint32_t *p = j->pos + 3 * (j->per * quad + c);
            j->parted[at[weld_part(corner_hash(p, key))]++] = (weld_corner){{p[0], p[1], p[2]}, key, (uint32_t)(j->per * k + c)};
        }
    }
}

/* Part t welded: each of its corners' first equal corner (the part holds them in order). */
static void weld_part_task(void *context, size_t t) {
    weld_job *j = (weld_job *)context;
    const weld_corner *w = j->parted + j->part_at[t];
    size_t n = j->part_at[t + 1] - j->part_at[t], size = 16;
    while (size < n + n / 2) size *= 2;
    uint64_t mask = size - 1;
    uint32_t *slots = malloc(size * sizeof(uint32_t)); /* the place in the part of a first corner */
    j->ok[t] = slots != NULL;
    if (!slots) return;
    memset(slots, 0xFF, size * sizeof(uint32_t));
    for (size_t i = 0; i < n; i++) {
        uint64_t s = corner_hash(w[i].p, w[i].key) & mask;
        for (;;) {
            uint32_t at = slots[s];
            if (at == UINT32_MAX) {
                slots[s] = (uint32_t)i;
                j->first[w[i].s] = w[i].s;
                break;
            }
            const weld_corner *o = w + at;
            if (o->p[0] == w[i].p[0] && o->p[1] == w[i].p[1] && o->p[2] == w[i].p[2] && o->key == w[i].key) {
                j->first[w[i].s] = o->s;
                break;
            }
            s = (s + 1) & mask;
        }
    }
    free(slots);
}

static void count_firsts(void *context, size_t r) {
    weld_job *j = (weld_job *)context;
    size_t n = 0;
    for (size_t s = j->per * weld_range_start(j, r); s < j->per * weld_range_start(j, r + 1); s++) n += j->first[s] == s;
    j->firsts[r] = n;
}

/* The first corners of range r numbered, their rows written. */
static void number_firsts(void *context, size_t r) {
    weld_job *j = (weld_job *)context;
    uint32_t next = (uint32_t)j->firsts[r];
    int64_t *rows = (int64_t *)j->first_rows.data;
    for (size_t k = weld_range_start(j, r); k < weld_range_start(j, r + 1); k++)
        for (size_t c = 0; c < j->per; c++) {
            size_t s = j->per * k + c;
            if (j->first[s] != s) continue;
            rows[next] = (int64_t)(j->per * quad_at(j, k) + c);
            j->number[s] = next++;
        }
}

/* Range r's triangles (or rows' numbers): each corner's vertex is its first corner's number. */
static void weld_triangles(void *context, size_t r) {
    weld_job *j = (weld_job *)context;
    uint32_t *tri = (uint32_t *)j->triangles.data;
    if (j->per == 1) {
        for (size_t k = weld_range_start(j, r); k < weld_range_start(j, r + 1); k++) j->ids[k] = j->number[j->first[k]];
        return;
    }
    for (size_t k = weld_range_start(j, r); k < weld_range_start(j, r + 1); k++) {
        uint32_t ids[4];
        for (size_t c = 0; c < 4; c++) {
            ids[c] = j->number[j->first[4 * k + c]];
        }
        for (int t = 0; t < 6; t++) tri[6 * k + (size_t)t] = ids[QUAD_CORNERS[t]];
    }
}

static int weld_on_threads(weld_job *j, int threads) {
    j->ranges = 4 * (size_t)threads;
    size_t corners = j->per * j->m;
    j->counts = calloc(j->ranges * WELD_PARTS, sizeof(size_t));
    j->firsts = malloc(j->ranges * sizeof(size_t));
    j->ok = malloc(WELD_PARTS * sizeof(int));
    j->parted = malloc(corners * sizeof(weld_corner));
    j->first = malloc(corners * sizeof(uint32_t));
    j->number = NULL;
    int ok = j->counts && j->firsts && j->ok && j->parted && j->first &&
             (j->per == 1 || column_init(&j->triangles, 3 * sizeof(uint32_t), 2 * j->m + 1));
    if (ok) {
        huge_pages(j->parted, corners * sizeof(weld_corner));
        huge_pages(j->first, corners * sizeof(uint32_t));
        run_tasks(count_weld_parts, j, j->ranges, threads);
        size_t at = 0;
        for (size_t t = 0; t < WELD_PARTS; t++) {
            j->part_at[t] = at;
            for (size_t r = 0; r < j->ranges; r++) {
                size_t c = j->counts[r * WELD_PARTS + t];
                j->counts[r * WELD_PARTS + t] = at;
                at += c;
            }
        }
        j->part_at[WELD_PARTS] = at;
        run_tasks(scatter_weld_parts, j, j->ranges, threads);
        run_tasks(weld_part_task, j, WELD_PARTS, threads);
        for (size_t t = 0; t < WELD_PARTS; t++) ok &= j->ok[t];
        free(j->parted);
        j->parted = NULL;
        ok = (j->number = malloc(corners * sizeof(uint32_t))) != NULL;
    }
    if (ok) {
        run_tasks(count_firsts, j, j->ranges, threads);
        size_t total = 0;
        for (size_t r = 0; r < j->ranges; r++) {
            size_t n = j->firsts[r];
            j->firsts[r] = total;
            total += n;
        }
        ok = column_init(&j->first_rows, sizeof(int64_t), total + 1);
        if (ok) {
            j->first_rows.len = total;
            run_tasks(number_firsts, j, j->ranges, threads);
            run_tasks(weld_triangles, j, j->ranges, threads);
            if (j->per == 4) j->triangles.len = 2 * j->m;
        }
    }
    free(j->counts), free(j->firsts), free(j->ok), free(j->parted), free(j->first), free(j->number);
    if (!ok) {
        free(j->first_rows.data), free(j->triangles.data);
        j->first_rows.data = j->triangles.data = NULL;
    }
    return ok;
}

/* ---------------------------------------------------------------- the weld of consecutive ranges
 *
 * With few threads the parts above cost more than they share out (every corner moved twice more), so two or
 * three threads weld consecutive ranges of the quads instead, each as one thread does (`weld_range`: its own
 * table, its vertices numbered in order of first use within it). A vertex of range r is then looked up in
 * the tables of ranges 0 .. r - 1: found, it is the copy in the first range that has it; not found, it is
 * new, and the new vertices are numbered range after range, each range's in its own order: the numbers of
 * the one-thread weld. Quads in slab order share few corners across ranges: a vertex outside a range's
 * bounds is not looked up there. */

typedef struct {
    column first, seen; /* the range's vertices: first row (int64), position bits and key (4 x uint32) */
    uint32_t *slots;    /* the range's table: each slot a vertex of the range (UINT32_MAX: empty) */
    uint64_t mask;
    float low[3], high[3]; /* the bounds of its vertices' positions (as floats; NaN in none) */
    uint64_t *found;    /* ranges after the first: each vertex's first copy (range << 32 | vertex), or ~0: new */
    uint32_t *number;   /* ranges after the first: each vertex's number */
    int ok;
} weld_range_out;

/* The table and columns of a range of m quads, made by the thread that starts the weld: made by the threads
 * that weld, blocks of this size came from arenas of their own and stayed there (Spot at 512: 22 MiB more
 * at the peak on two threads than on one). 0 when out of memory. */
static int weld_range_init(weld_range_out *o, size_t m) {
    size_t corners = 4 * m, size = 16;
    while (size < corners + corners / 2) size *= 2; /* at most 2/3 full, should every corner be distinct */
    o->mask = size - 1;
    if (!column_init(&o->first, sizeof(int64_t), corners / 2 + 1) || !column_init(&o->seen, 4 * sizeof(uint32_t), corners / 2 + 1) ||
        !(o->slots = malloc(size * sizeof(uint32_t))))
        return 0;
    huge_pages(o->slots, size * sizeof(uint32_t));
    return 1;
}

/* The slot of range o's table where the vertex of position bits p and `key` is, or the empty slot where it
 * would go: linear probing from its hash (the table is at most 2/3 full). */
static inline uint64_t range_slot(const weld_range_out *o, const uint32_t *p, uint32_t key) {
    const uint32_t *seen = (const uint32_t *)o->seen.data;
    uint64_t s = corner_hash(p, key) & o->mask;
    for (uint32_t at; (at = o->slots[s]) != UINT32_MAX; s = (s + 1) & o->mask) {
        const uint32_t *w = seen + 4 * (size_t)at;
        if (w[0] == p[0] && w[1] == p[1] && w[2] == p[2] && w[3] == key) break;
    }
    return s;
}

/* Whether position f lies outside range o's bounds (then no vertex of o has it; a NaN never lies outside). */
static inline int outside_range(const weld_range_out *o, const float f[3]) {
    return f[0] < o->low[0] || f[0] > o->high[0] || f[1] < o->low[1] || f[1] > o->high[1] || f[2] < o->low[2] ||
           f[2] > o->high[2];
}

/* Quads k0 .. k1 of the order (every quad: order NULL) welded as one thread does, into `o` (made by
 * `weld_range_init` for k1 - k0 quads) and their triangles into tri (the rows of those quads), as vertices
 * of the range. 0 when out of memory. */
static int weld_range(const uint32_t *pos, const uint32_t *key, const int64_t *order, size_t k0, size_t k1,
                      uint32_t *tri, weld_range_out *o) {
    uint64_t mask = o->mask;
    uint32_t *slots = o->slots, ids[4];
    for (int a = 0; a < 3; a++) o->low[a] = INFINITY, o->high[a] = -INFINITY;
    memset(slots, 0xFF, (mask + 1) * sizeof(uint32_t)); /* UINT32_MAX: empty */
    /* Memory, not arithmetic, is the cost: the corners of the quad 2 AHEAD on are fetched, and the hash slots
     * of the one AHEAD on (whose corners came in by then), while this one is welded. */
    enum { AHEAD = 8 };
    for (size_t k = k0; k < k1; k++) {
        if (k + 2 * AHEAD < k1) {
            size_t later = order ? (size_t)order[k + 2 * AHEAD] : k + 2 * AHEAD;
            __builtin_prefetch(pos + 12 * later), __builtin_prefetch(pos + 12 * later + 8);
            __builtin_prefetch(key + later);
        }
        if (k + AHEAD < k1) {
            size_t ahead = order ? (size_t)order[k + AHEAD] : k + AHEAD;
            for (int c = 0; c < 4; c++) __builtin_prefetch(slots + (corner_hash(pos + 3 * (4 * ahead + c), key[ahead]) & mask));
        }
        size_t quad = order ? (size_t)order[k] : k;
        for (int c = 0; c < 4; c++) {
            size_t row = 4 * quad + (size_t)c;
            const uint32_t *p = pos + 3 * row;
            uint64_t s = range_slot(o, p, key[quad]);
            if (slots[s] != UINT32_MAX) {
                ids[c] = slots[s];
                continue;
            }
            /* new: this row is its first occurrence */
            if (!column_reserve(&o->first, 1) || !column_reserve(&o->seen, 1)) return 0;
            slots[s] = ids[c] = (uint32_t)o->first.len;
            uint32_t *v = (uint32_t *)o->seen.data + 4 * o->seen.len++;
            v[0] = p[0], v[1] = p[1], v[2] = p[2], v[3] = key[quad];
            ((int64_t *)o->first.data)[o->first.len++] = (int64_t)row;
            float f[3];
            memcpy(f, p, sizeof f);
            for (int a = 0; a < 3; a++) {
                if (f[a] < o->low[a]) o->low[a] = f[a];
                if (f[a] > o->high[a]) o->high[a] = f[a];
            }
        }
        for (int t = 0; t < 6; t++) tri[6 * k + (size_t)t] = ids[QUAD_CORNERS[t]];
    }
    return 1;
}

static void weld_range_free(weld_range_out *o) {
    free(o->first.data), free(o->seen.data), free(o->slots), free(o->found), free(o->number);
    memset(o, 0, sizeof *o);
}

#define WELD_RANGE_PARTS 4 /* lookup tasks a range after the first, per thread */

typedef struct {
    const uint32_t *pos, *key;
    const int64_t *order;
    size_t m, ranges, parts; /* parts: tasks a range after the first */
    uint32_t *tri;
    weld_range_out *out;
    size_t *fresh; /* (ranges x parts): the new vertices of each part, then the number of its first */
    int64_t *first_rows;
} range_weld_job;

static inline size_t share(size_t n, size_t i, size_t of) { return (size_t)((unsigned __int128)n * i / of); }

static void weld_range_task(void *context, size_t r) {
    range_weld_job *j = (range_weld_job *)context;
    weld_range_out *o = &j->out[r];
    o->ok = weld_range(j->pos, j->key, j->order, share(j->m, r, j->ranges), share(j->m, r + 1, j->ranges), j->tri, o);
}

/* Task t: part t % parts of range 1 + t / parts, its vertices looked up in the ranges before; new ones counted. */
static void find_earlier_copies(void *context, size_t t) {
    range_weld_job *j = (range_weld_job *)context;
    size_t r = 1 + t / j->parts, part = t % j->parts, fresh = 0;
    weld_range_out *o = &j->out[r];
    const uint32_t *seen = (const uint32_t *)o->seen.data;
    for (size_t i = share(o->first.len, part, j->parts); i < share(o->first.len, part + 1, j->parts); i++) {
        const uint32_t *v = seen + 4 * i;
        uint64_t found = UINT64_MAX;
        float f[3];
        memcpy(f, v, sizeof f);
        for (size_t e = 0; e < r && found == UINT64_MAX; e++) {
            const weld_range_out *earlier = &j->out[e];
            if (outside_range(earlier, f)) continue; /* slab order: most vertices are outside the ranges before */
            uint32_t at = earlier->slots[range_slot(earlier, v, v[3])];
            if (at != UINT32_MAX) found = (uint64_t)e << 32 | at;
        }
        o->found[i] = found;
        fresh += found == UINT64_MAX;
    }
    j->fresh[t] = fresh;
}

/* Task t (as above): the part's new vertices numbered from j->fresh[t], their first rows written. */
static void number_new_copies(void *context, size_t t) {
    range_weld_job *j = (range_weld_job *)context;
    size_t r = 1 + t / j->parts, part = t % j->parts, next = j->fresh[t];
    weld_range_out *o = &j->out[r];
    for (size_t i = share(o->first.len, part, j->parts); i < share(o->first.len, part + 1, j->parts); i++)
        if (o->found[i] == UINT64_MAX) {
            o->number[i] = (uint32_t)next;
            j->first_rows[next++] = ((const int64_t *)o->first.data)[i];
        }
}

/* Task t (as above): the part's other vertices take their first copy's number (range 0's are its own). */
static void number_old_copies(void *context, size_t t) {
    range_weld_job *j = (range_weld_job *)context;
    size_t r = 1 + t / j->parts, part = t % j->parts;
    weld_range_out *o = &j->out[r];
    for (size_t i = share(o->first.len, part, j->parts); i < share(o->first.len, part + 1, j->parts); i++) {
        uint64_t found = o->found[i];
        if (found == UINT64_MAX) continue;
        size_t e = (size_t)(found >> 32);
        uint32_t at = (uint32_t)found;
        o->number[i] = e == 0 ? at : j->out[e].number[at];
    }
}

/* Task t (as above): the part's quads' triangles from the range's vertices to the numbers. */
static void renumber_range_triangles(void *context, size_t t) {
    range_weld_job *j = (range_weld_job *)context;
    size_t r = 1 + t / j->parts, part = t % j->parts;
    size_t k0 = share(j->m, r, j->ranges), n = share(j->m, r + 1, j->ranges) - k0;
    const uint32_t *number = j->out[r].number;
    for (size_t k = k0 + share(n, part, j->parts); k < k0 + share(n, part + 1, j->parts); k++)
        for (int c = 0; c < 6; c++) j->tri[6 * k + (size_t)c] = number[j->tri[6 * k + (size_t)c]];
}

/* The quads welded in `ranges` consecutive ranges on `threads` threads: first rows into *first (a new
 * column), triangles into tri (2 m rows). 0 when out of memory. */
static int weld_in_ranges(const uint32_t *pos, const uint32_t *key, const int64_t *order, size_t m, uint32_t *tri,
                          int threads, column *first) {
    size_t ranges = (size_t)threads, parts = WELD_RANGE_PARTS * (size_t)threads;
    range_weld_job j = {pos, key, order, m, ranges, parts, tri};
    j.out = calloc(ranges, sizeof(weld_range_out));
    j.fresh = calloc((ranges - 1) * parts, sizeof(size_t));
    int ok = j.out && j.fresh;
    for (size_t r = 0; ok && r < ranges; r++) ok = weld_range_init(&j.out[r], share(m, r + 1, ranges) - share(m, r, ranges));
    if (ok) {
        run_tasks(weld_range_task, &j, ranges, threads);
        for (size_t r = 0; r < ranges; r++) ok &= j.out[r].ok;
    }
    for (size_t r = 1; ok && r < ranges; r++) {
        weld_range_out *o = &j.out[r];
        ok = (o->found = malloc((o->first.len + 1) * sizeof(uint64_t))) && (o->number = malloc((o->first.len + 1) * sizeof(uint32_t)));
    }
    if (ok) {
        size_t tasks = (ranges - 1) * parts, total = j.out[0].first.len;
        run_tasks(find_earlier_copies, &j, tasks, threads);
        for (size_t t = 0; t < tasks; t++) {
            size_t n = j.fresh[t];
            j.fresh[t] = total;
            total += n;
        }
        ok = column_init(first, sizeof(int64_t), total + 1);
        if (ok) {
            j.first_rows = (int64_t *)first->data;
            first->len = total;
            memcpy(j.first_rows, j.out[0].first.data, j.out[0].first.len * sizeof(int64_t));
            run_tasks(number_new_copies, &j, tasks, threads);
            run_tasks(number_old_copies, &j, tasks, threads);
            run_tasks(renumber_range_triangles, &j, tasks, threads);
        }
    }
    for (size_t r = 0; j.out && r < ranges; r++) weld_range_free(&j.out[r]);
    free(j.out), free(j.fresh);
    return ok;
}

/* weld_quads(positions (4 q, 3) uint32, keys (q,) uint32, order (m,) int64 or empty) -> (first, triangles)
 * buffers: the corners of the quads `order` names (each at most once, in that order; empty: every quad, as
 * they are) made one where the position (corner c of quad i is row 4 i + c, compared as bits) and the quad's
 * key (its colour, say) are equal. first: int64 (u,), the row of each distinct vertex's first occurrence, in
 * that order; triangles: uint32 (2 m, 3), each quad's two triangles, in that order, as distinct vertices. */
static PyObject *py_weld_quads(PyObject *self, PyObject *args) {
    PyObject *positions_obj, *keys_obj, *order_obj;
    int threads = 1;
    Py_ssize_t grain = QUADS_PER_WELD_RANGE;
    if (!PyArg_ParseTuple(args, "OOO|in", &positions_obj, &keys_obj, &order_obj, &threads, &grain) ||
        !check_threads(threads, grain, "weld_quads"))
        return NULL;
    PyObject *objs[3] = {positions_obj, keys_obj, order_obj};
    static const elem_type types[3] = {U32, U32, I64};
    static const char *const names[3] = {"positions", "keys", "order"};
    buffer b[3];
    if (!get_arrays(objs, b, types, names, 3, 3)) return NULL;
    size_t n, q, ordered;
    if (!check_rows(&b[0], 3, (size_t)-1, "positions", &n) || !check_rows(&b[1], 1, (size_t)-1, "keys", &q) ||
        !check_rows(&b[2], 1, (size_t)-1, "order", &ordered)) {
        release_all(b, 3);
        return NULL;
    }
    if (n != 4 * q || ordered > q || n >= UINT32_MAX) {
        PyErr_Format(PyExc_ValueError, "weld_quads takes 4 positions a key (%zu positions, %zu keys), an order of "
                     "at most every quad (%zu), and fewer than 2^32 - 1 positions", n, q, ordered);
        release_all(b, 3);
        return NULL;
    }
    const int64_t *order = AS(int64_t, b[2]);
    if (ordered && !check_indices(order, ordered, (int64_t)q, "order")) {
        release_all(b, 3);
        return NULL;
    }
    if (ordered) { /* each quad at most once: a repeated one would be welded twice */
        unsigned char *seen = calloc(q, 1);
        int repeated = 0;
        for (size_t k = 0; seen && k < ordered && !repeated; k++) repeated = seen[order[k]]++;
        if (!seen || repeated) {
            free(seen);
            if (repeated) PyErr_SetString(PyExc_ValueError, "order must name each quad at most once");
            else PyErr_NoMemory();
            release_all(b, 3);
            return NULL;
        }
        free(seen);
    }
    const uint32_t *pos = AS(uint32_t, b[0]), *key = AS(uint32_t, b[1]);
    size_t m = ordered ? ordered : q; /* the quads welded */
    threads = threads_for(m, threads, grain); /* at least `grain` each */
    if (threads >= WELD_MIN_THREADS) {
        weld_job j = {pos, key, ordered ? order : NULL, m, 4};
        PyObject *result = NULL;
        int welded;
        Py_BEGIN_ALLOW_THREADS;
        welded = weld_on_threads(&j, threads);
        Py_END_ALLOW_THREADS;
        release_all(b, 3);
        column *cols[2] = {&j.first_rows, &j.triangles};
        result = finish_columns(cols, 2, welded);
        return result;
    }
    /* two or three threads: consecutive ranges; one: the whole as one range (its vertices are the numbers) */
    column first = {0}, triangles;
    int ok = column_init(&triangles, 3 * sizeof(uint32_t), 2 * m + 1);
    Py_BEGIN_ALLOW_THREADS;
    if (ok && threads > 1) ok = weld_in_ranges(pos, key, ordered ? order : NULL, m, (uint32_t *)triangles.data, threads, &first);
    else if (ok) {
        weld_range_out whole = {0};
        ok = weld_range_init(&whole, m) && weld_range(pos, key, ordered ? order : NULL, 0, m, (uint32_t *)triangles.data, &whole);
        first = whole.first, whole.first.data = NULL;
        weld_range_free(&whole);
    }
    if (ok) triangles.len = 2 * m;
    Py_END_ALLOW_THREADS;
    release_all(b, 3);
    if (!ok) free(first.data), first.data = NULL;
    column *cols[2] = {&first, &triangles};
    return finish_columns(cols, 2, ok);
}

/* number_rows(rows (n, 3) uint32, ids (n,) uint32 out[, threads[, grain]]) -> first: rows equal as bits
 * numbered in order of first occurrence (ids[i]: row i's number; first (u,) int64: each number's first row),
 * by the weld's parts on threads (one thread: the same work in one task). */
static PyObject *py_number_rows(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    int threads = 1;
    Py_ssize_t grain = QUADS_PER_WELD_RANGE * 4;
    if (!PyArg_ParseTuple(args, "OO|in", &objs[0], &objs[1], &threads, &grain) || !check_threads(threads, grain, "number_rows"))
        return NULL;
    static const elem_type types[2] = {U32, U32};
    static const char *const names[2] = {"rows", "ids"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t n;
    if (!check_rows(&b[0], 3, (size_t)-1, "rows", &n) || !check_rows(&b[1], 1, n, "ids", NULL) ||
        !check_distinct_memory(&b[0], &b[1], "rows", "ids")) {
        release_all(b, 2);
        return NULL;
    }
    if (n >= UINT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "number_rows takes fewer than 2^32 - 1 rows");
        release_all(b, 2);
        return NULL;
    }
    threads = threads_for(n, threads, grain); /* at least `grain` each */
    weld_job j = {AS(uint32_t, b[0]), NULL, NULL, n, 1};
    j.ids = AS(uint32_t, b[1]);
    int ok;
    Py_BEGIN_ALLOW_THREADS;
    ok = weld_on_threads(&j, threads);
    Py_END_ALLOW_THREADS;
    release_all(b, 2);
    free(j.triangles.data);
    if (!ok) {
        free(j.first_rows.data);
        return PyErr_NoMemory();
    }
    column *cols[1] = {&j.first_rows};
    return finish_columns(cols, 1, 1);
}

/* cut_pieces(triangles (t, 3) uint32, vertices, most) -> (triangle_bounds, vertex_bounds, vertices, local)
 * buffers: the triangles cut, in order, into runs that use at most `most` vertices each (a run ends before
 * the triangle that would bring more). Run r is triangles triangle_bounds[r] .. triangle_bounds[r + 1]
 * (int64, r + 2 entries), on its vertices vertex_ids[vertex_bounds[r] .. vertex_bounds[r + 1]] (int64, in
 * order of first use in the run); local: uint16 (t, 3), each corner's place among its run's vertices. */
static PyObject *py_cut_pieces(PyObject *self, PyObject *args) {
    PyObject *triangles_obj;
    Py_ssize_t vertices, most;
    if (!PyArg_ParseTuple(args, "Onn", &triangles_obj, &vertices, &most)) return NULL;
    if (vertices < 0 || vertices >= (Py_ssize_t)UINT32_MAX || most < 3 || most > 65536) {
        PyErr_SetString(PyExc_ValueError, "cut_pieces needs 0 <= vertices < 2^32 - 1 and 3 <= most <= 65536");
        return NULL;
    }
    buffer b;
    if (!get_array(triangles_obj, &b, U32, 0, "triangles")) return NULL;
    size_t t;
    if (!check_rows(&b, 3, (size_t)-1, "triangles", &t)) {
        release(&b);
        return NULL;
    }
    const uint32_t *tri = AS(uint32_t, b);
    for (size_t i = 0; i < 3 * t; i++)
        if (tri[i] >= (uint32_t)vertices) {
            PyErr_Format(PyExc_ValueError, "triangles must index 0 .. %zd, not %u", vertices - 1, tri[i]);
            release(&b);
            return NULL;
        }
    column tb, vb, ids, local;
    int ok = column_init(&tb, sizeof(int64_t), 64) & column_init(&vb, sizeof(int64_t), 64) &
             column_init(&ids, sizeof(int64_t), (size_t)vertices + 16) & column_init(&local, 3 * sizeof(uint16_t), t + 1);
    /* per vertex: the run (+ 1) that numbered it and its place there, side by side (one cache line, not two) */
    typedef struct {
        uint32_t run, place;
    } vertex_mark;
    vertex_mark *mark = NULL;
    Py_BEGIN_ALLOW_THREADS;
    if (ok) ok = (mark = calloc((size_t)vertices + 1, sizeof(vertex_mark))) != NULL;
    uint32_t run = 1;
    size_t in_run = 0;
    if (ok) ok = column_append_i64(&tb, 0) && column_append_i64(&vb, 0);
    uint16_t *out = ok ? (uint16_t *)local.data : NULL;
    for (size_t i = 0; i < t && ok; i++) {
        const uint32_t a = tri[3 * i], b = tri[3 * i + 1], c = tri[3 * i + 2];
        vertex_mark *ma = mark + a, *mb = mark + b, *mc = mark + c;
        /* corners new to the run (a vertex named twice in a triangle counts once) */
        size_t fresh = (ma->run != run) + (mb->run != run && b != a) + (mc->run != run && c != a && c != b);
        if (in_run + fresh > (size_t)most) { /* this triangle starts the next run */
            ok = column_append_i64(&tb, (int64_t)i) && column_append_i64(&vb, (int64_t)ids.len);
            run++, in_run = 0;
        }
        if (fresh && !(ok = ok && column_reserve(&ids, 3))) break;
        vertex_mark *m3[3] = {ma, mb, mc};
        const uint32_t v3[3] = {a, b, c};
        for (int k = 0; k < 3; k++) {
            vertex_mark *m = m3[k];
            if (m->run != run) {
                m->run = run, m->place = (uint32_t)in_run++;
                ((int64_t *)ids.data)[ids.len++] = v3[k];
            }
            out[3 * i + (size_t)k] = (uint16_t)m->place;
        }
    }
    if (ok) ok = column_append_i64(&tb, (int64_t)t) && column_append_i64(&vb, (int64_t)ids.len);
    local.len = t;
    free(mark);
    Py_END_ALLOW_THREADS;
    release(&b);
    column *cols[4] = {&tb, &vb, &ids, &local};
    return finish_columns(cols, 4, ok);
}

static PyMethodDef methods[] = {
    {"block_faces", py_block_faces, METH_VARARGS,
     "block_faces(cells, colors_u32, merge[, scale[, threads[, grain]]]) -> (corners, dir_u8, color_u32) buffers: "
     "culled or greedy quads, the same for any number of threads (each takes at least `grain` cells)"},
    {"watertight_faces", py_watertight_faces, METH_VARARGS,
     "watertight_faces(cells[, threads[, grain]]) -> (points, quad_vertices, dir, block, contact) buffers: culled "
     "quads, shared vertices, and per quad the bits of its edges where blocks touch along an edge only; the same "
     "for any number of threads (each takes at least `grain` cells; cells out of x order take one)"},
    {"weld_quads", py_weld_quads, METH_VARARGS,
     "weld_quads(positions_u32 (4 q, 3), keys_u32 (q,), order_i64 (q,) or empty[, threads[, grain]]) -> (first_i64, "
     "triangles_u32) buffers: corners with equal position bits and quad key made one, in order of first use, the "
     "same for any number of threads (each takes at least `grain` quads)"},
    {"number_rows", py_number_rows, METH_VARARGS,
     "number_rows(rows_u32 (n, 3), ids_u32_out (n,)[, threads[, grain]]) -> (first_i64,): rows equal as bits "
     "numbered in order of first occurrence, the same for any number of threads"},
    {"cut_pieces", py_cut_pieces, METH_VARARGS,
     "cut_pieces(triangles_u32 (t, 3), vertices, most) -> (triangle_bounds_i64, vertex_bounds_i64, vertices_i64, "
     "local_u16) buffers: runs of triangles of at most `most` vertices each"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_meshing", "Compiled block meshing.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__meshing(void) {
    build_sheets();
    return owned_ready() ? PyModule_Create(&module) : NULL;
}
