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

/* Index the cells: a bitmap of the grid when it takes no more memory than a hash table of the cells
 * (it is read in the cells' own order, so it streams through the cache), else the table. 0 when out of
 * memory, -1 when a cell is repeated, -2 when the cells span more than GRID_MAX_VOLUME. */
static int grid_init(grid *g, const int64_t *cells, size_t k) {
    g->cells = cells;
    g->k = k;
    g->bits = NULL;
    g->index.keys = g->index.values = NULL;
    double volume = 1;
    for (int a = 0; a < 3; a++) {
        int64_t lo = k ? cells[a] : 0, hi = lo;
        for (size_t i = 0; i < k; i++) {
            lo = cells[3 * i + a] < lo ? cells[3 * i + a] : lo;
            hi = cells[3 * i + a] > hi ? cells[3 * i + a] : hi;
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
        for (size_t i = 0; i < k; i++) {
            const int64_t *c = cells + 3 * i;
            int64_t key = pack(g, c[0], c[1], c[2]);
            uint64_t bit = (uint64_t)1 << (key & 63);
            if (g->bits[key >> 6] & bit) return -1;
            g->bits[key >> 6] |= bit;
        }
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
    memset(covered, 0, n + 1);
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

static PyObject *py_block_faces(PyObject *self, PyObject *args) {
    PyObject *cells_obj, *colors_obj;
    int merge;
    double scale = 0;
    if (!PyArg_ParseTuple(args, "OOp|d", &cells_obj, &colors_obj, &merge, &scale)) return NULL;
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
    out.scale = scale;
    int ok = column_init(&out.corners, scale > 0 ? 48 : 96, k) & column_init(&out.dir, 1, k) &
             column_init(&out.color, 4, k);
    int status = 1;
    Py_BEGIN_ALLOW_THREADS;
    scratch w;
    ok = scratch_init(&w, k) & ok;
    status = ok ? grid_init(&g, AS(int64_t, cells), k) : 0;
    for (int d = 0; d < 6 && status == 1; d++) {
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

static PyObject *py_watertight_faces(PyObject *self, PyObject *args) {
    PyObject *cells_obj;
    if (!PyArg_ParseTuple(args, "O", &cells_obj)) return NULL;
    buffer cells;
    if (!get_array(cells_obj, &cells, I64, 0, "cells")) return NULL;
    size_t k;
    if (!check_rows(&cells, 3, (size_t)-1, "cells", &k)) {
        release(&cells);
        return NULL;
    }
    grid g;
    table vertex_ids = {0};
    column points, quad_verts, dirs, blocks, contacts;
    int ok = column_init(&points, 24, 4 * k) & column_init(&quad_verts, 32, 3 * k) & column_init(&dirs, 8, 3 * k) &
             column_init(&blocks, 8, 3 * k) & column_init(&contacts, 1, 3 * k);
    int status = 1;
    Py_BEGIN_ALLOW_THREADS;
    status = ok ? grid_init(&g, AS(int64_t, cells), k) : 0;
    if (status == 1 && !table_init(&vertex_ids, 6 * k)) status = 0;
    /* lattice points in doubled coordinates, relative to the grid, packed with 3 bits of sheet */
    int64_t lattice[3] = {0, 0, 0};
    if (status == 1)
        for (int a = 0; a < 3; a++) lattice[a] = 2 * g.dims[a] + 1;
    for (size_t i = 0; i < k && status == 1; i++) {
        const int64_t *cell = g.cells + 3 * i;
        for (int d = 0; d < 6 && status == 1; d++) {
            int nrm = FRAME[d][0], u = FRAME[d][1], v = FRAME[d][2], sign = FRAME[d][3];
            int64_t nb[3] = {cell[0], cell[1], cell[2]};
            nb[nrm] += sign;
            if (occupied(&g, nb)) continue;
            if (!column_reserve(&quad_verts, 1) || !column_reserve(&dirs, 1) || !column_reserve(&blocks, 1) ||
                !column_reserve(&contacts, 1)) {
                status = 0;
                break;
            }
            int64_t *qv = (int64_t *)quad_verts.data + 4 * quad_verts.len++;
            const int du[4] = {-1, 1, 1, -1}, dv[4] = {-1, -1, 1, 1};
            for (int corner = 0; corner < 4; corner++) {
                int64_t p[3];
                p[nrm] = 2 * cell[nrm] + sign, p[u] = 2 * cell[u] + du[corner], p[v] = 2 * cell[v] + dv[corner];
                /* the 8 cells around p: local bit a set for the cell on the + side along axis a */
                int mask = 0;
                for (int l = 0; l < 8; l++) {
                    int64_t c[3];
                    for (int a = 0; a < 3; a++) c[a] = (p[a] + (((l >> a) & 1) ? 1 : -1)) / 2;
                    if (occupied(&g, c)) mask |= 1 << l;
                }
                int local = 0;
                for (int a = 0; a < 3; a++) local |= (2 * cell[a] > p[a]) << a;
                int sheet = SHEET[mask][local][nrm];
                int64_t key = ((((p[0] - 2 * g.origin[0]) * lattice[1] + (p[1] - 2 * g.origin[1])) * lattice[2] +
                                (p[2] - 2 * g.origin[2]))
                               << 3) |
                              sheet;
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
            /* edge e (corner e to e + 1) is an edge contact when the cell beside the block across it is empty
               and the one beyond that, past the face, is a block: four faces share the edge */
            const int side_u[4] = {0, 1, 0, -1}, side_v[4] = {-1, 0, 1, 0};
            uint8_t contact = 0;
            for (int e = 0; e < 4; e++) {
                int64_t beside[3] = {cell[0], cell[1], cell[2]};
                beside[u] += side_u[e], beside[v] += side_v[e];
                if (occupied(&g, beside)) continue;
                beside[nrm] += sign;
                if (occupied(&g, beside)) contact |= (uint8_t)(1 << e);
            }
            ((uint8_t *)contacts.data)[contacts.len++] = contact;
            ((int64_t *)dirs.data)[dirs.len++] = d;
            ((int64_t *)blocks.data)[blocks.len++] = (int64_t)i;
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

/* weld_quads(positions (4 q, 3) uint32, keys (q,) uint32, order (m,) int64 or empty) -> (first, triangles)
 * buffers: the corners of the quads `order` names (each at most once, in that order; empty: every quad, as
 * they are) made one where the position (corner c of quad i is row 4 i + c, compared as bits) and the quad's
 * key (its colour, say) are equal. first: int64 (u,), the row of each distinct vertex's first occurrence, in
 * that order; triangles: uint32 (2 m, 3), each quad's two triangles, in that order, as distinct vertices. */
static PyObject *py_weld_quads(PyObject *self, PyObject *args) {
    PyObject *positions_obj, *keys_obj, *order_obj;
    if (!PyArg_ParseTuple(args, "OOO", &positions_obj, &keys_obj, &order_obj)) return NULL;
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
    size_t m = ordered ? ordered : q, corners = 4 * m; /* the quads welded, and their corners */
    /* seen: each distinct vertex's position bits and key, in order of first use: what a lookup compares with,
     * read where it was written lately (the quads come in slabs), not at its row among all the corners */
    column first, triangles, seen;
    int ok = column_init(&first, sizeof(int64_t), corners / 2 + 1) &
             column_init(&triangles, 3 * sizeof(uint32_t), 2 * m + 1) & column_init(&seen, 4 * sizeof(uint32_t), corners / 2 + 1);
    uint32_t *slots = NULL, *ids = NULL;
    Py_BEGIN_ALLOW_THREADS;
    size_t size = 16;
    while (size < corners + corners / 2) size *= 2; /* at most 2/3 full, should every corner be distinct */
    uint64_t mask = size - 1;
    if (ok) ok = (slots = malloc(size * sizeof(uint32_t))) != NULL && (ids = malloc(4 * sizeof(uint32_t))) != NULL;
    if (ok) {
        huge_pages(slots, size * sizeof(uint32_t));
        memset(slots, 0xFF, size * sizeof(uint32_t)); /* UINT32_MAX: empty */
        uint32_t *tri = (uint32_t *)triangles.data;
        /* Memory, not arithmetic, is the cost: the corners of the quad 2 AHEAD on are fetched, and the hash
         * slots of the one AHEAD on (whose corners came in by then), while this one is welded. */
        enum { AHEAD = 8 };
        for (size_t k = 0; k < m && ok; k++) {
            if (k + 2 * AHEAD < m) {
                size_t later = ordered ? (size_t)order[k + 2 * AHEAD] : k + 2 * AHEAD;
                __builtin_prefetch(pos + 12 * later), __builtin_prefetch(pos + 12 * later + 8);
                __builtin_prefetch(key + later);
            }
            if (k + AHEAD < m) {
                size_t ahead = ordered ? (size_t)order[k + AHEAD] : k + AHEAD;
                for (int c = 0; c < 4; c++)
                    __builtin_prefetch(slots + (corner_hash(pos + 3 * (4 * ahead + c), key[ahead]) & mask));
            }
            size_t quad = ordered ? (size_t)order[k] : k;
            for (int c = 0; c < 4 && ok; c++) {
                size_t row = 4 * quad + (size_t)c;
                const uint32_t *p = pos + 3 * row;
                uint64_t s = corner_hash(p, key[quad]) & mask;
                for (;;) {
                    uint32_t at = slots[s];
                    if (at == UINT32_MAX) { /* new: this row is its first occurrence */
                        if (!column_reserve(&first, 1) || !column_reserve(&seen, 1)) {
                            ok = 0;
                            break;
                        }
                        slots[s] = ids[c] = (uint32_t)first.len;
                        uint32_t *v = (uint32_t *)seen.data + 4 * seen.len++;
                        v[0] = p[0], v[1] = p[1], v[2] = p[2], v[3] = key[quad];
                        ((int64_t *)first.data)[first.len++] = (int64_t)row;
                        break;
                    }
                    const uint32_t *o = (const uint32_t *)seen.data + 4 * (size_t)at;
                    if (o[0] == p[0] && o[1] == p[1] && o[2] == p[2] && o[3] == key[quad]) {
                        ids[c] = at;
                        break;
                    }
                    s = (s + 1) & mask;
                }
            }
            for (int t = 0; t < 6; t++) tri[6 * k + (size_t)t] = ids[QUAD_CORNERS[t]];
        }
        triangles.len = 2 * m;
    }
    free(slots), free(ids), free(seen.data);
    Py_END_ALLOW_THREADS;
    release_all(b, 3);
    column *cols[2] = {&first, &triangles};
    return finish_columns(cols, 2, ok);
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
    uint32_t *stamp = NULL, *place = NULL; /* per vertex: the run (+ 1) that numbered it, and its place there */
    Py_BEGIN_ALLOW_THREADS;
    if (ok) ok = (stamp = calloc((size_t)vertices + 1, sizeof(uint32_t))) != NULL &&
                 (place = malloc(((size_t)vertices + 1) * sizeof(uint32_t))) != NULL;
    uint32_t run = 1;
    size_t in_run = 0;
    if (ok) ok = column_append_i64(&tb, 0) && column_append_i64(&vb, 0);
    uint16_t *out = ok ? (uint16_t *)local.data : NULL;
    for (size_t i = 0; i < t && ok; i++) {
        const uint32_t *v = tri + 3 * i;
        size_t fresh = 0; /* corners new to the run (a vertex named twice in a triangle counts once) */
        for (int c = 0; c < 3; c++)
            fresh += stamp[v[c]] != run && (c == 0 || v[c] != v[0]) && (c < 2 || v[c] != v[1]);
        if (in_run + fresh > (size_t)most) { /* this triangle starts the next run */
            ok = column_append_i64(&tb, (int64_t)i) && column_append_i64(&vb, (int64_t)ids.len);
            run++, in_run = 0;
        }
        for (int c = 0; c < 3 && ok; c++) {
            if (stamp[v[c]] != run) {
                if (!column_reserve(&ids, 1)) {
                    ok = 0;
                    break;
                }
                stamp[v[c]] = run, place[v[c]] = (uint32_t)in_run++;
                ((int64_t *)ids.data)[ids.len++] = v[c];
            }
            out[3 * i + (size_t)c] = (uint16_t)place[v[c]];
        }
    }
    if (ok) ok = column_append_i64(&tb, (int64_t)t) && column_append_i64(&vb, (int64_t)ids.len);
    local.len = t;
    free(stamp), free(place);
    Py_END_ALLOW_THREADS;
    release(&b);
    column *cols[4] = {&tb, &vb, &ids, &local};
    return finish_columns(cols, 4, ok);
}

static PyMethodDef methods[] = {
    {"block_faces", py_block_faces, METH_VARARGS,
     "block_faces(cells, colors_u32, merge[, scale]) -> (corners, dir_u8, color_u32) buffers: culled or greedy quads"},
    {"watertight_faces", py_watertight_faces, METH_VARARGS,
     "watertight_faces(cells) -> (points, quad_vertices, dir, block, contact) buffers: culled quads, shared "
     "vertices, and per quad the bits of its edges where blocks touch along an edge only"},
    {"weld_quads", py_weld_quads, METH_VARARGS,
     "weld_quads(positions_u32 (4 q, 3), keys_u32 (q,), order_i64 (q,) or empty) -> (first_i64, triangles_u32) "
     "buffers: corners with equal position bits and quad key made one, in order of first use"},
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
