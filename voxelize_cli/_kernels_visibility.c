/*
 * Which pieces are seen from outside through their block's exposed faces.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */
/* ---------------------------------------------------------------- piece_visibility */

/* Does triangle v hide the point c, looking from c along axis a in direction s (+1 or -1) as far as the
 * plane x_a = face? The line through c along a meets the triangle at depth d (edges inclusive): it hides c
 * when d lies ahead of c (by more than eps) and not past the face. An edge-on triangle hides nothing. */
static int hides(const double *v, const double c[3], int a, double s, double face, double eps) {
    int u = (a + 1) % 3, w = (a + 2) % 3;
    double e1u = v[3 + u] - v[u], e1w = v[3 + w] - v[w], e2u = v[6 + u] - v[u], e2w = v[6 + w] - v[w];
    double det = e1u * e2w - e2u * e1w;
    if (det == 0) return 0;
    double pu = c[u] - v[u], pw = c[w] - v[w];
    double b1 = (pu * e2w - e2u * pw) / det, b2 = (e1u * pw - pu * e1w) / det, b0 = 1.0 - b1 - b2;
    if (b0 < 0 || b1 < 0 || b2 < 0) return 0;
    double d = b0 * v[a] + b1 * v[3 + a] + b2 * v[6 + a];
    return s * (d - c[a]) > eps && s * (face - d) >= -eps;
}

/* One thread's working memory for piece_visibility: per piece of the block its triangle (9), box (lo 3,
 * hi 3), centroid (3) and normal (3); the pieces binned on a grid across one axis's faces (CSR). */
#define PIECE_DOUBLES 21
#define MAX_BINS 32 /* per side of the bin grid */
typedef struct {
    double *piece;
    size_t room;
    int64_t *bin_start, *items;
    size_t item_room;
    int side;           /* bins per side: 1 for a few pieces */
    double lo_u, lo_w;  /* the cell's corner across the faces */
    int u, w;
} scratch;

static int scratch_reserve(scratch *sc, size_t count) {
    if (count <= sc->room) return 1;
    size_t room = 2 * count;
    double *piece = realloc(sc->piece, room * PIECE_DOUBLES * sizeof(double));
    if (!piece) return 0;
    sc->piece = piece;
    sc->room = room;
    return 1;
}

static inline int bin_index(const scratch *sc, double x) { /* x across the cell (0 .. 1) to a bin, clamped */
    double at = floor(x * sc->side);
    return !(at >= 0) ? 0 : (at >= sc->side ? sc->side - 1 : (int)at); /* NaN to bin 0: never cast */
}

static inline int64_t bin_of(const scratch *sc, double cu, double cw) {
    return (int64_t)bin_index(sc, cu - sc->lo_u) * sc->side + bin_index(sc, cw - sc->lo_w);
}

/* Bin the block's pieces of area > 0 by their boxes across the faces of axis a (a piece in every bin its box
 * meets); a block of few pieces gets one bin. 0 when out of memory. */
static int bin_pieces(scratch *sc, int64_t count, const double *area, const int64_t *order, const int64_t *cell,
                      int a) {
    int side = 1;
    while (side < MAX_BINS && (int64_t)side * side * 16 < count) side *= 2; /* about 16 pieces a bin */
    sc->side = side, sc->u = (a + 1) % 3, sc->w = (a + 2) % 3;
    sc->lo_u = (double)cell[sc->u] - 0.5, sc->lo_w = (double)cell[sc->w] - 0.5;
    size_t bins = (size_t)side * side;
    int64_t *bin_start = realloc(sc->bin_start, (bins + 1) * sizeof(int64_t));
    if (!bin_start) return 0;
    sc->bin_start = bin_start;
    memset(bin_start, 0, (bins + 1) * sizeof(int64_t));
    for (int pass = 0; pass < 2; pass++) { /* count, then fill */
        for (int64_t i = 0; i < count; i++) {
            if (!(area[order[i]] > 0)) continue;
            const double *q = sc->piece + PIECE_DOUBLES * i;
            int u0 = bin_index(sc, q[9 + sc->u] - sc->lo_u), u1 = bin_index(sc, q[12 + sc->u] - sc->lo_u);
            int w0 = bin_index(sc, q[9 + sc->w] - sc->lo_w), w1 = bin_index(sc, q[12 + sc->w] - sc->lo_w);
            for (int bu = u0; bu <= u1; bu++)
                for (int bw = w0; bw <= w1; bw++) {
                    if (pass == 0) bin_start[bu * side + bw + 1]++;
                    else sc->items[bin_start[bu * side + bw]++] = i;
                }
        }
        if (pass == 0) {
            for (size_t e = 1; e <= bins; e++) bin_start[e] += bin_start[e - 1];
            size_t total = (size_t)bin_start[bins];
            if (total > sc->item_room) {
                int64_t *items = realloc(sc->items, (2 * total + 1) * sizeof(int64_t));
                if (!items) return 0;
                sc->items = items;
                sc->item_room = 2 * total + 1;
            }
        }
    }
    /* the fill moved each bin's start to its end, the next bin's start: shift back */
    for (size_t e = bins; e > 0; e--) bin_start[e] = bin_start[e - 1];
    bin_start[0] = 0;
    return 1;
}

/*
 * piece_visibility(points, faces, tri, area, centroid, cells, exposed, order, start, visible (out), block_lo,
 * block_hi): which pieces of each block are seen from outside. A piece (area > 0) is visible when the segment
 * from its centroid to one of its block's exposed faces (bit 2a: the face at -a, bit 2a + 1: at +a) crosses no
 * other piece's triangle of the same block (whatever could hide it from the empty cell beyond that face lies
 * in the block), and the piece does not lie edge-on to that face (its normal has an a component). A block with no exposed face, or none of whose pieces is seen, counts all its pieces visible
 * (the caller colours the first kind from its neighbours). order[start[j]:start[j + 1]]: block j's pieces.
 */
static PyObject *py_piece_visibility(PyObject *self, PyObject *args) {
    PyObject *objs[10];
    long long block_lo, block_hi;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOLL", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                          &objs[6], &objs[7], &objs[8], &objs[9], &block_lo, &block_hi))
        return NULL;
    static const elem_type types[10] = {F64, I64, I64, F64, F64, I64, U8, I64, I64, U8};
    static const char *const names[10] = {"points", "faces", "tri", "area", "centroid", "cells", "exposed",
                                          "order", "start", "visible"};
    buffer b[10];
    if (!get_arrays(objs, b, types, names, 10, 9)) return NULL;
    size_t n, m, h = COUNT(int64_t, b[2]), k;
    int valid = check_rows(&b[0], 3, (size_t)-1, "points", &n) && check_rows(&b[1], 3, (size_t)-1, "faces", &m) &&
                check_rows(&b[3], 1, h, "area", NULL) && check_rows(&b[4], 2, h, "centroid", NULL) &&
                check_rows(&b[5], 3, (size_t)-1, "cells", &k) && check_rows(&b[6], 1, k, "exposed", NULL) &&
                check_rows(&b[7], 1, h, "order", NULL) && check_rows(&b[8], 1, k + 1, "start", NULL) &&
                check_rows(&b[9], 1, h, "visible", NULL) &&
                check_indices(AS(int64_t, b[1]), 3 * m, (int64_t)n, "faces") &&
                check_indices(AS(int64_t, b[2]), h, (int64_t)m, "tri") &&
                check_indices(AS(int64_t, b[7]), h, (int64_t)h, "order");
    const int64_t *start = AS(int64_t, b[8]);
    for (size_t j = 0; valid && j < k; j++)
        if (start[j] < 0 || start[j + 1] < start[j] || (size_t)start[j + 1] > h) {
            PyErr_Format(PyExc_ValueError, "start must rise from 0 to at most %zu (block %zu)", h, j);
            valid = 0;
        }
    if (valid && (block_lo < 0 || block_hi < block_lo || (size_t)block_hi > k)) {
        PyErr_Format(PyExc_ValueError, "the block range [%lld, %lld) must lie in [0, %zu]", block_lo, block_hi, k);
        valid = 0;
    }
    if (!valid) {
        release_all(b, 10);
        return NULL;
    }
    const double *pts = AS(double, b[0]), *area = AS(double, b[3]), *centroid = AS(double, b[4]);
    const int64_t *fcs = AS(int64_t, b[1]), *tri = AS(int64_t, b[2]), *cells = AS(int64_t, b[5]),
                  *order = AS(int64_t, b[7]);
    const uint8_t *exposed = AS(uint8_t, b[6]);
    uint8_t *visible = AS(uint8_t, b[9]);
    int ok = 1;
    Py_BEGIN_ALLOW_THREADS;
    scratch sc = {0};
    for (int64_t j = block_lo; j < block_hi && ok; j++) {
        int64_t p0 = start[j], p1 = start[j + 1], count = p1 - p0;
        if (exposed[j] == 0 || count == 1) { /* one piece counts whether it is seen or not (see above) */
            for (int64_t i = p0; i < p1; i++) visible[order[i]] = 1;
            continue;
        }
        if (!(ok = scratch_reserve(&sc, (size_t)count))) break;
        for (int64_t i = 0; i < count; i++) {
            int64_t p = order[p0 + i];
            double *v = sc.piece + PIECE_DOUBLES * i, b1 = centroid[2 * p], b2 = centroid[2 * p + 1], b0 = 1 - b1 - b2;
            visible[p] = 0;
            for (int c = 0; c < 3; c++)
                for (int a = 0; a < 3; a++) v[3 * c + a] = pts[3 * fcs[3 * tri[p] + c] + a];
            for (int a = 0; a < 3; a++) {
                int u = (a + 1) % 3, w = (a + 2) % 3;
                v[9 + a] = min3(v[a], v[3 + a], v[6 + a]), v[12 + a] = max3(v[a], v[3 + a], v[6 + a]);
                v[15 + a] = b0 * v[a] + b1 * v[3 + a] + b2 * v[6 + a];
                v[18 + a] = (v[3 + u] - v[u]) * (v[6 + w] - v[w]) - (v[3 + w] - v[w]) * (v[6 + u] - v[u]);
            }
        }
        for (int a = 0; a < 3 && ok; a++) {
            if (!(exposed[j] >> (2 * a) & 3)) continue;
            /* the pieces of the block that could hide a point, binned by where their boxes fall across the
               face (a many-piece block asks only the pieces of its bin: near-linear, not quadratic) */
            if (!(ok = bin_pieces(&sc, count, area, order + p0, cells + 3 * j, a))) break;
            int u = (a + 1) % 3, w = (a + 2) % 3;
            for (int64_t i = 0; i < count; i++) {
                int64_t p = order[p0 + i];
                const double *v = sc.piece + PIECE_DOUBLES * i, *c = v + 15, *normal = v + 18;
                if (visible[p] || !(area[p] > 0) ||
                    fabs(normal[a]) <= 1e-12 * (fabs(normal[0]) + fabs(normal[1]) + fabs(normal[2])))
                    continue; /* seen already, or touching only, or edge-on to both faces of this axis: unseen */
                int64_t bin = bin_of(&sc, c[u], c[w]), lo = sc.bin_start[bin], hi = sc.bin_start[bin + 1];
                for (int side = 0; side < 2 && !visible[p]; side++) {
                    if (!(exposed[j] >> (2 * a + side) & 1)) continue;
                    double s = side ? 1.0 : -1.0, face = (double)cells[3 * j + a] + 0.5 * s;
                    double eps = 1e-9 * (1.0 + fabs(c[a]));
                    int hidden = 0;
                    for (int64_t e = lo; e < hi && !hidden; e++) {
                        int64_t i2 = sc.items[e];
                        const double *q = sc.piece + PIECE_DOUBLES * i2;
                        if (i2 == i || c[u] < q[9 + u] || c[u] > q[12 + u] || c[w] < q[9 + w] || c[w] > q[12 + w] ||
                            (s > 0 ? q[12 + a] <= c[a] : q[9 + a] >= c[a]))
                            continue; /* its box misses the segment */
                        hidden = hides(q, c, a, s, face, eps);
                    }
                    visible[p] = !hidden;
                }
            }
        }
        int seen = 0;
        for (int64_t i = p0; i < p1; i++) seen |= visible[order[i]];
        if (!seen)
            for (int64_t i = p0; i < p1; i++) visible[order[i]] = 1;
    }
    free(sc.piece), free(sc.bin_start), free(sc.items);
    Py_END_ALLOW_THREADS;
    release_all(b, 10);
    if (!ok) return PyErr_NoMemory();
    Py_RETURN_NONE;
}
