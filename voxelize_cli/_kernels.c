/*
 * Compiled inner loops of surface voxelization: triangle/cell overlap, exact clipping, cell keys,
 * stratified samples and colour sums. Called through voxelize_cli/voxelizers/kernels.py, which
 * checks dtypes and shapes and wraps the results as numpy arrays; here every array is a
 * C-contiguous buffer of float64 or int64.
 *
 * Everything works in grid units: a triangle's corners divided by the block size, so that cell k
 * is the closed cube [k - 0.5, k + 0.5]^3. The build turns off floating-point contraction
 * (-ffp-contract=off) and never uses fast-math: results are the same on every run and machine.
 * The loops release the GIL, so callers may run them on slices of the faces in threads.
 */
#include "_common.h"

#include <math.h>

#define MAX_POLY 12 /* a triangle clipped by a cube's 6 planes has at most 9 corners */

/* ---------------------------------------------------------------- geometry */

/* fmin and fmax without a call into libm (GCC makes one unless it may ignore NaN), with glibc's results:
 * a NaN operand yields the other, and of two equal operands (0 and -0) the second. */
static inline double min2(double a, double b) {
    double m = a < b ? a : b; /* minsd */
    return b != b ? a : m;
}
static inline double max2(double a, double b) {
    double m = a > b ? a : b; /* maxsd */
    return b != b ? a : m;
}
static inline double min3(double a, double b, double c) { return min2(min2(a, b), c); }
static inline double max3(double a, double b, double c) { return max2(max2(a, b), c); }

/* Whether projections p0..p2 lie wholly outside [-r, r] (NaN compares false: not separated). */
static inline int separated(double p0, double p1, double p2, double r) {
    double lo = p0 < p1 ? p0 : p1, hi = p0 < p1 ? p1 : p0;
    lo = p2 < lo ? p2 : lo;
    hi = p2 > hi ? p2 : hi;
    return lo > r || hi < -r;
}

/*
 * Separating-axis test (Akenine-Moeller) of a triangle, corners relative to the cell centre,
 * against the cube [-0.5, 0.5]^3. Touching counts as meeting. Axes: the 3 box normals, the 9
 * cross products of triangle edges with box axes, the triangle normal.
 */
static int triangle_meets_cell(const double v[3][3]) {
    const double h = 0.5;
    for (int a = 0; a < 3; a++)
        if (separated(v[0][a], v[1][a], v[2][a], h)) return 0;
    double e[3][3];
    for (int k = 0; k < 3; k++)
        for (int a = 0; a < 3; a++) e[k][a] = v[(k + 1) % 3][a] - v[k][a];
    for (int k = 0; k < 3; k++) {
        double ex = e[k][0], ey = e[k][1], ez = e[k][2];
        /* edge x X axis, edge x Y axis, edge x Z axis */
        if (separated(ez * v[0][1] - ey * v[0][2], ez * v[1][1] - ey * v[1][2], ez * v[2][1] - ey * v[2][2],
                      h * (fabs(ez) + fabs(ey))))
            return 0;
        if (separated(ex * v[0][2] - ez * v[0][0], ex * v[1][2] - ez * v[1][0], ex * v[2][2] - ez * v[2][0],
                      h * (fabs(ex) + fabs(ez))))
            return 0;
        if (separated(ey * v[0][0] - ex * v[0][1], ey * v[1][0] - ex * v[1][1], ey * v[2][0] - ex * v[2][1],
                      h * (fabs(ey) + fabs(ex))))
            return 0;
    }
    double nx = e[0][1] * e[1][2] - e[0][2] * e[1][1];
    double ny = e[0][2] * e[1][0] - e[0][0] * e[1][2];
    double nz = e[0][0] * e[1][1] - e[0][1] * e[1][0];
    /* Collinear corners (to a billionth): the "normal" is rounding noise and would separate at random;
     * a segment is judged by the axes above alone. */
    double n2 = nx * nx + ny * ny + nz * nz;
    double l0 = e[0][0] * e[0][0] + e[0][1] * e[0][1] + e[0][2] * e[0][2];
    double l1 = e[1][0] * e[1][0] + e[1][1] * e[1][1] + e[1][2] * e[1][2];
    if (n2 <= 1e-18 * l0 * l1) return 1;
    double d = nx * v[0][0] + ny * v[0][1] + nz * v[0][2];
    return fabs(d) <= h * (fabs(nx) + fabs(ny) + fabs(nz)); /* false for NaN */
}

/* The part of polygon (pos, bary: k corners, each with its barycentric (b1, b2)) where sign * (coordinate
 * `axis` - line) <= 0, into (dpos, dbary); returns its corner count (Sutherland-Hodgman: a corner on the line
 * is kept, and a crossing is put on the line exactly). */
static int clip_plane(const double (*pos)[3], const double (*bary)[2], int k, int axis, double line, double sign,
                      double (*dpos)[3], double (*dbary)[2]) {
    int m = 0;
    for (int i = 0; i < k; i++) {
        int j = i + 1 < k ? i + 1 : 0;
        double di = sign * (pos[i][axis] - line), dj = sign * (pos[j][axis] - line);
        if (di <= 0) {
            for (int c = 0; c < 3; c++) dpos[m][c] = pos[i][c];
            dbary[m][0] = bary[i][0], dbary[m][1] = bary[i][1];
            m++;
        }
        if ((di < 0 && 0 < dj) || (dj < 0 && 0 < di)) { /* the edge crosses the plane */
            double f = di / (di - dj);
            for (int c = 0; c < 3; c++) dpos[m][c] = pos[i][c] + f * (pos[j][c] - pos[i][c]);
            dbary[m][0] = bary[i][0] + f * (bary[j][0] - bary[i][0]);
            dbary[m][1] = bary[i][1] + f * (bary[j][1] - bary[i][1]);
            dpos[m][axis] = line;
            m++;
        }
    }
    return m;
}

/* A polygon and the two buffers that its cuts write to in turn: `pos`, `bary` point at where it is now
 * (the buffers, or a polygon that no cut has changed yet). */
typedef struct {
    const double (*pos)[3], (*bary)[2];
    int k;
    int next; /* the buffer the next cut writes to */
    double buf_pos[2][MAX_POLY][3], buf_bary[2][MAX_POLY][2];
} polygon;

/* p cut to the slab lo <= coordinate `axis` <= hi, skipping a side that no corner lies beyond (then nothing
 * is copied); p->k is 0 once nothing is left. */
static void clip_slab(polygon *p, int axis, double lo, double hi) {
    for (int side = 0; side < 2 && p->k > 0; side++) {
        double line = side == 0 ? hi : lo, sign = side == 0 ? 1.0 : -1.0; /* keep sign * (x - line) <= 0 */
        int outside = 0;
        for (int i = 0; i < p->k; i++) outside += sign * (p->pos[i][axis] - line) > 0;
        if (outside == 0) continue;
        if (outside == p->k) {
            p->k = 0;
            return;
        }
        int b = p->next;
        p->k = clip_plane(p->pos, p->bary, p->k, axis, line, sign, p->buf_pos[b], p->buf_bary[b]);
        p->pos = (const double (*)[3])p->buf_pos[b], p->bary = (const double (*)[2])p->buf_bary[b], p->next = 1 - b;
    }
}

/* The triangle's corners as a polygon: positions v, barycentrics (0, 0), (1, 0), (0, 1). */
static const double TRIANGLE_BARY[3][2] = {{0, 0}, {1, 0}, {0, 1}};

/* polygon `from` (not changed) as the start of p, to be cut further. */
static void polygon_from(polygon *p, const polygon *from) {
    p->pos = from->pos, p->bary = from->bary, p->k = from->k, p->next = 0;
}

/* Triangle v (corners relative to the cell centre) clipped to the cube [-0.5, 0.5]^3, x, then y, then z,
 * carrying barycentric (b1, b2): a piece as the colour pass cuts it again (piece_polygon). Returns the
 * corner count (0: nothing left). */
static int clip_to_cell(const double v[3][3], double pos[MAX_POLY][3], double bary[MAX_POLY][2]) {
    polygon p = {v, TRIANGLE_BARY, 3, 0};
    for (int axis = 0; axis < 3; axis++) clip_slab(&p, axis, -0.5, 0.5);
    memcpy(pos, p.pos, sizeof(double) * 3 * (size_t)p.k);
    memcpy(bary, p.bary, sizeof(double) * 2 * (size_t)p.k);
    return p.k;
}

static inline double triangle_area(const double *p0, const double *p1, const double *p2) {
    double ux = p1[0] - p0[0], uy = p1[1] - p0[1], uz = p1[2] - p0[2];
    double vx = p2[0] - p0[0], vy = p2[1] - p0[1], vz = p2[2] - p0[2];
    double cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
    return 0.5 * sqrt(cx * cx + cy * cy + cz * cz);
}

/* Area and barycentric centroid (b1, b2) of a clipped polygon of k corners. */
static double area_and_centroid(double pos[MAX_POLY][3], double bary[MAX_POLY][2], int k, double *b1, double *b2) {
    double total = 0, s1 = 0, s2 = 0;
    for (int i = 1; i < k - 1; i++) {
        double a = triangle_area(pos[0], pos[i], pos[i + 1]);
        total += a;
        s1 += a * (bary[0][0] + bary[i][0] + bary[i + 1][0]) / 3;
        s2 += a * (bary[0][1] + bary[i][1] + bary[i + 1][1]) / 3;
    }
    if (total > 0) {
        *b1 = s1 / total, *b2 = s2 / total;
        return total;
    }
    if (k > 0) { /* touching only: the mean of the corners */
        for (int i = 0; i < k; i++) s1 += bary[i][0] / k, s2 += bary[i][1] / k;
        *b1 = s1, *b2 = s2;
        return 0;
    }
    *b1 = *b2 = 1.0 / 3; /* the overlap test said touching, clipping lost it to rounding */
    return 0;
}

static inline int64_t pack(const int64_t cell[3], const int64_t origin[3], const int64_t dims[3]) {
    return ((cell[0] - origin[0]) * dims[1] + (cell[1] - origin[1])) * dims[2] + (cell[2] - origin[2]);
}

static inline void unpack(int64_t key, const int64_t origin[3], const int64_t dims[3], int64_t cell[3]) {
    cell[2] = key % dims[2] + origin[2];
    cell[1] = (key / dims[2]) % dims[1] + origin[1];
    cell[0] = key / (dims[1] * dims[2]) + origin[0];
}

static void corners(const double *points, const int64_t *faces, int64_t t, double out[3][3]) {
    for (int i = 0; i < 3; i++)
        for (int a = 0; a < 3; a++) out[i][a] = points[faces[3 * t + i] * 3 + a];
}

/* ValueError unless 0 <= start <= stop <= m. */
static int check_slice(Py_ssize_t start, Py_ssize_t stop, size_t m) {
    if (start < 0 || stop < start || (size_t)stop > m) {
        PyErr_Format(PyExc_ValueError, "start %zd and stop %zd must satisfy 0 <= start <= stop <= %zu faces", start,
                     stop, m);
        return 0;
    }
    return 1;
}

/* ValueError unless every key of v[0:n] lies in the frame of `dims`. */
static int check_keys(const int64_t *v, size_t n, const int64_t dims[3]) {
    double volume = (double)dims[0] * (double)dims[1] * (double)dims[2];
    for (size_t i = 0; i < n; i++)
        if (v[i] < 0 || (double)v[i] >= volume) {
            PyErr_Format(PyExc_ValueError, "key %lld at %zu lies outside the frame", (long long)v[i], i);
            return 0;
        }
    return 1;
}

/* The most cells a frame may hold: every packed key fits in 62 bits, so none overflows, and none is -1 (the
 * mark of an empty slot in a cache of keys). */
#define FRAME_MAX_VOLUME 0x1p62

/* A frame of cells from two tuples of 3 integers: dims each at least 1, holding at most FRAME_MAX_VOLUME
 * cells, and origin + dims within int64 (so every cell of the frame is countable); ValueError otherwise. */
static int parse_frame(PyObject *origin_obj, PyObject *dims_obj, int64_t origin[3], int64_t dims[3]) {
    if (!PyArg_ParseTuple(origin_obj, "LLL", &origin[0], &origin[1], &origin[2]) ||
        !PyArg_ParseTuple(dims_obj, "LLL", &dims[0], &dims[1], &dims[2]))
        return 0;
    double volume = 1;
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 1 || origin[a] > INT64_MAX - dims[a]) {
            PyErr_Format(PyExc_ValueError, "the frame's dims must be at least 1, and origin + dims within int64, "
                         "not origin %lld and dims %lld on axis %d", (long long)origin[a], (long long)dims[a], a);
            return 0;
        }
        volume *= (double)dims[a];
    }
    if (!(volume <= FRAME_MAX_VOLUME)) {
        PyErr_SetString(PyExc_ValueError, "the frame holds more than 2^62 cells: its keys would not fit");
        return 0;
    }
    return 1;
}

/* ---------------------------------------------------------------- surface_hits */

/* ValueError (0) unless a window of `rows` blocks from `first_block` lies in 0 .. 2^63 - 1. */
static int check_window(long long first_block, size_t rows) {
    if (first_block < 0 || (uint64_t)rows > (uint64_t)INT64_MAX - (uint64_t)first_block) {
        PyErr_Format(PyExc_ValueError, "first_block %lld must be at least 0, and the %zu blocks from it countable",
                     first_block, rows);
        return 0;
    }
    return 1;
}

/* What surface_hits records of each (triangle, cell) pair that meet; TEXTURED: CLIPPED and each piece's share
 * of its texture (`shade_piece`, with the sampler below). */
enum { KEYS_ONLY = 0, PIECES = 1, CLIPPED = 2, TEXTURED = 3 };
#define SHADE 5 /* a shaded piece's doubles: its area, then area x tint x the texture's mean (RGBA) */
typedef struct shade_source shade_source;
static void shade_piece(const shade_source *src, int64_t t, double pos[MAX_POLY][3], double bary[MAX_POLY][2],
                        int k, double fan_area, double out[SHADE]);

/* KEYS_ONLY: a direct-mapped cache of 2^16 keys just written, to skip repeats (512 kB, within a core's L2
 * cache: the dragon at 1024 took 0.66 s with 2^14 keys, 0.55 s with 2^15, 0.54 s with 2^16) */
#define RECENT_BITS 16
#define RECENT_KEYS (1 << RECENT_BITS)

typedef struct {
    column tri, key, area, centroid, shade;
    int mode;
    int64_t *recent;             /* KEYS_ONLY's cache; NULL in the other modes */
    int64_t outside;             /* the first face found outside the frame (or not finite), or -1 */
    const shade_source *source;  /* TEXTURED's textures; NULL in the other modes */
} hits;

/* KEYS_ONLY: the cache slot of `key`, which holds it when it was written a moment ago. */
static inline int64_t *recent_slot(hits *h, int64_t key) {
    return &h->recent[((uint64_t)key * 0x9E3779B97F4A7C15ULL) >> (64 - RECENT_BITS)];
}

/* Append a piece: the key always; the triangle unless KEYS_ONLY (which also drops a key met a moment ago:
 * neighbouring triangles share cells, and only the distinct cells are wanted); the area and centroid when
 * CLIPPED or TEXTURED; the shade when TEXTURED. 0 when out of memory. */
static int add_hit(hits *h, int64_t t, int64_t key, double area, double b1, double b2, const double *shade) {
    if (h->mode == KEYS_ONLY) {
        int64_t *slot = recent_slot(h, key);
        if (*slot == key) return 1;
        *slot = key;
    }
    if (!column_reserve(&h->key, 1)) return 0;
    ((int64_t *)h->key.data)[h->key.len++] = key;
    if (h->mode == KEYS_ONLY) return 1;
    if (!column_reserve(&h->tri, 1)) return 0;
    ((int64_t *)h->tri.data)[h->tri.len++] = t;
    if (h->mode == PIECES) return 1;
    if (!column_reserve(&h->area, 1) || !column_reserve(&h->centroid, 1)) return 0;
    ((double *)h->area.data)[h->area.len++] = area;
    double *c = (double *)h->centroid.data + 2 * h->centroid.len++;
    c[0] = b1, c[1] = b2;
    if (h->mode != TEXTURED) return 1;
    if (!column_reserve(&h->shade, 1)) return 0;
    memcpy((double *)h->shade.data + SHADE * h->shade.len++, shade, SHADE * sizeof(double));
    return 1;
}

/* The v range [*vmin, *vmax] of the 2-D triangle p (p[i][0] = u, p[i][1] = v) over the strip
 * lo <= u <= hi (empty: *vmin > *vmax). The triangle is convex: the range comes from its corners inside
 * the strip and its edges' crossings of the strip's two sides. */
static void strip_range(const double p[3][2], double lo, double hi, double *vmin, double *vmax) {
    double a = INFINITY, b = -INFINITY;
    for (int i = 0; i < 3; i++) {
        if (lo <= p[i][0] && p[i][0] <= hi) a = min2(a, p[i][1]), b = max2(b, p[i][1]);
        const double *q = p[(i + 1) % 3];
        for (int side = 0; side < 2; side++) {
            double x = side ? hi : lo;
            if ((p[i][0] - x) * (q[0] - x) < 0) {
                double y = p[i][1] + (x - p[i][0]) / (q[0] - p[i][0]) * (q[1] - p[i][1]);
                a = min2(a, y), b = max2(b, y);
            }
        }
    }
    *vmin = a, *vmax = b;
}

/* The w range [*w0, *w1] of the segment p0 -> p1 over the column |u - cu| <= r, |v - cv| <= r
 * (Liang-Barsky clipping; empty: *w0 > *w1). Axes: u, v, w index the coordinates. */
static void segment_column_range(const double p0[3], const double p1[3], int u, int v, int w, double cu, double cv,
                                 double r, double *w0, double *w1) {
    double t0 = 0, t1 = 1;
    const int axes[2] = {u, v};
    const double centre[2] = {cu, cv};
    for (int k = 0; k < 2; k++) {
        double d = p1[axes[k]] - p0[axes[k]], lo = centre[k] - r - p0[axes[k]], hi = centre[k] + r - p0[axes[k]];
        if (d == 0) {
            if (lo > 0 || hi < 0) t0 = 1, t1 = 0;
        } else {
            double a = lo / d, b = hi / d;
            if (a > b) { double tmp = a; a = b; b = tmp; }
            t0 = max2(t0, a), t1 = min2(t1, b);
        }
    }
    if (t0 > t1) {
        *w0 = INFINITY, *w1 = -INFINITY;
        return;
    }
    double a = p0[w] + t0 * (p1[w] - p0[w]), b = p0[w] + t1 * (p1[w] - p0[w]);
    *w0 = min2(a, b), *w1 = max2(a, b);
}

/* Clamp a candidate index range: floor(x + 0.5) of [lo, hi] with a cell of margin either side (the
 * separating-axis test is the judge), inside [first, last]. */
static void candidate_range(double lo, double hi, int64_t first, int64_t last, int64_t *a, int64_t *b) {
    double x = floor(lo + 0.5) - 1, y = floor(hi + 0.5) + 1;
    *a = x > (double)first ? (int64_t)min2(x, (double)last + 1) : first;
    *b = y < (double)last ? (int64_t)max2(y, (double)first - 1) : last;
}

/* The axis w of triangle v's columns in find_hits: that of its normal's largest component, or where it is
 * degenerate (*degenerate: no normal to speak of, |n| < 1e-9 |e0|^2: the corners are collinear to within a
 * billionth of the edges, and the plane formula would divide by almost nothing) the longest extent of its
 * longest edge *e0 (the edge from corner e0), which gives few columns, each a short w range. */
static int column_axis(const double v[3][3], const double n[3], int *degenerate, int *e0) {
    int w = 0;
    if (fabs(n[1]) > fabs(n[w])) w = 1;
    if (fabs(n[2]) > fabs(n[w])) w = 2;
    double longest2 = 0, n2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    *e0 = 0;
    for (int i = 0; i < 3; i++) {
        const double *p = v[i], *q = v[(i + 1) % 3];
        double l2 = (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) + (q[2] - p[2]) * (q[2] - p[2]);
        if (l2 > longest2) longest2 = l2, *e0 = i;
    }
    *degenerate = !(n2 > 1e-18 * longest2 * longest2);
    if (*degenerate) {
        const double *p = v[*e0], *q = v[(*e0 + 1) % 3];
        w = 0;
        for (int k = 1; k < 3; k++)
            if (fabs(q[k] - p[k]) > fabs(q[w] - p[w])) w = k;
    }
    return w;
}

/* p: triangle v as a polygon in coordinates from cell lo (near: its corners' storage), where the cuts are of
 * small numbers, as in the cell's own coordinates. */
static void triangle_near(const double v[3][3], const int64_t lo[3], double near[3][3], polygon *p) {
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) near[i][k] = v[i][k] - (double)lo[k];
    p->pos = (const double (*)[3])near, p->bary = TRIANGLE_BARY, p->k = 3, p->next = 0;
}

/* The pieces of faces[start:stop]; 0 when out of memory. Runs without the GIL.
 *
 * The candidates of a triangle are bounded so that the work grows with its area and its length, not
 * with its box's area or volume: columns along the axis w of the largest normal component; per row of
 * columns only those under the triangle's projection; per column only the cells near its plane, or, for
 * a degenerate (collinear) triangle, near its longest edge, a segment. */
static int find_hits(const double *points, const int64_t *faces, int64_t start, int64_t stop, const int64_t origin[3],
                     const int64_t dims[3], hits *h) {
    int clip = h->mode == CLIPPED || h->mode == TEXTURED, shaded = h->mode == TEXTURED;
    double v[3][3], rel[3][3], pos[MAX_POLY][3], bary[MAX_POLY][2], flat[3][2], shade[SHADE], near[3][3];
    int64_t lo[3], hi[3], cell[3];
    polygon triangle, row, column, piece; /* the triangle, cut to a row of columns, to a column, to a cell */
    for (int64_t t = start; t < stop; t++) {
        corners(points, faces, t, v);
        for (int a = 0; a < 3; a++) {
            double low = floor(min3(v[0][a], v[1][a], v[2][a]) + 0.5), high = floor(max3(v[0][a], v[1][a], v[2][a]) + 0.5);
            /* every cell the face meets lies in the frame (NaN fails too): its keys are the frame's */
            if (!(low >= (double)origin[a] && high < (double)origin[a] + (double)dims[a]) ||
                !isfinite(v[0][a] + v[1][a] + v[2][a])) {
                h->outside = t;
                return 0;
            }
            lo[a] = (int64_t)low, hi[a] = (int64_t)high;
        }
        double ax = v[1][0] - v[0][0], ay = v[1][1] - v[0][1], az = v[1][2] - v[0][2];
        double bx = v[2][0] - v[1][0], by = v[2][1] - v[1][1], bz = v[2][2] - v[1][2];
        double normal[3] = {ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx};
        if (lo[0] == hi[0] && lo[1] == hi[1] && lo[2] == hi[2]) { /* inside one cell: one whole piece */
            double area = 0.5 * sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2]);
            if (shaded) { /* the shade of the piece as the clipped ones have it (here the clip cuts nothing) */
                for (int i = 0; i < 3; i++)
                    for (int k = 0; k < 3; k++) rel[i][k] = v[i][k] - (double)lo[k];
                shade_piece(h->source, t, pos, bary, clip_to_cell(rel, pos, bary), NAN, shade);
            }
            if (!add_hit(h, t, pack(lo, origin, dims), area, 1.0 / 3, 1.0 / 3, shade)) return 0;
            continue;
        }
        int degenerate, e0;
        const int w = column_axis(v, normal, &degenerate, &e0);
        int u = (w + 1) % 3, vv = (w + 2) % 3;
        double nw = normal[w], nu = normal[u], nv = normal[vv];
        double d = normal[0] * v[0][0] + normal[1] * v[0][1] + normal[2] * v[0][2];
        double spread = 0.5 * (fabs(nu) + fabs(nv)) / fabs(nw);
        for (int i = 0; i < 3; i++) flat[i][0] = v[i][u], flat[i][1] = v[i][vv];
        /* the pieces are cut from the triangle a row, a column, then a cell at a time (each cut shared by the
         * pieces it holds), in coordinates from cell lo: the colour pass's clip_to_cell gives the same polygon
         * but for rounding and the corner it starts at */
        if (clip) triangle_near(v, lo, near, &triangle);
        for (int64_t a = lo[u]; a <= hi[u]; a++) {
            int64_t b0 = lo[vv], b1 = hi[vv];
            if (b1 > b0) { /* only the columns under the triangle's projection onto this row */
                double vmin, vmax;
                strip_range(flat, (double)a - 0.5, (double)a + 0.5, &vmin, &vmax);
                if (!(vmin <= vmax)) continue;
                candidate_range(vmin, vmax, lo[vv], hi[vv], &b0, &b1);
            }
            if (clip) {
                polygon_from(&row, &triangle);
                clip_slab(&row, u, (double)(a - lo[u]) - 0.5, (double)(a - lo[u]) + 0.5);
            }
            for (int64_t b = b0; b <= b1; b++) {
                int64_t w0 = lo[w], w1 = hi[w];
                if (degenerate) {
                    double s0, s1;
                    segment_column_range(v[e0], v[(e0 + 1) % 3], u, vv, w, (double)a, (double)b, 0.5, &s0, &s1);
                    if (!(s0 <= s1)) continue;
                    candidate_range(s0, s1, lo[w], hi[w], &w0, &w1);
                } else {
                    double centre = (d - nu * (double)a - nv * (double)b) / nw; /* the plane over the column */
                    candidate_range(centre - spread, centre + spread, lo[w], hi[w], &w0, &w1);
                }
                cell[u] = a, cell[vv] = b;
                if (clip) {
                    polygon_from(&column, &row);
                    clip_slab(&column, vv, (double)(b - lo[vv]) - 0.5, (double)(b - lo[vv]) + 0.5);
                }
                for (int64_t c = w0; c <= w1; c++) {
                    cell[w] = c;
                    int64_t key = pack(cell, origin, dims);
                    /* KEYS_ONLY wants the set of cells: one a neighbour met a moment ago needs no test */
                    if (h->mode == KEYS_ONLY && *recent_slot(h, key) == key) continue;
                    for (int i = 0; i < 3; i++)
                        for (int k = 0; k < 3; k++) rel[i][k] = v[i][k] - (double)cell[k];
                    if (!triangle_meets_cell(rel)) continue;
                    double b1c = 1.0 / 3, b2c = 1.0 / 3, area = 0;
                    if (clip) {
                        polygon_from(&piece, &column);
                        clip_slab(&piece, w, (double)(c - lo[w]) - 0.5, (double)(c - lo[w]) + 0.5);
                        memcpy(pos, piece.pos, sizeof(double) * 3 * (size_t)piece.k);
                        memcpy(bary, piece.bary, sizeof(double) * 2 * (size_t)piece.k);
                        area = area_and_centroid(pos, bary, piece.k, &b1c, &b2c);
                        if (shaded) shade_piece(h->source, t, pos, bary, piece.k, area, shade);
                    }
                    if (!add_hit(h, t, key, area, b1c, b2c, shade)) return 0;
                }
            }
        }
    }
    return 1;
}

/* ---------------------------------------------------------------- stratified samples of a piece */

typedef struct {
    double *b1, *b2, *w; /* barycentric (b1, b2) in the face, and the area each sample weighs */
    size_t len, cap;
} pattern;

static int pattern_reserve(pattern *pt, size_t more) {
    if (pt->len + more <= pt->cap) return 1;
    size_t cap = pt->cap ? pt->cap : 64;
    while (cap < pt->len + more) cap *= 2;
    double *b1 = realloc(pt->b1, cap * sizeof(double)), *b2 = b1 ? realloc(pt->b2, cap * sizeof(double)) : NULL;
    double *w = b2 ? realloc(pt->w, cap * sizeof(double)) : NULL;
    if (b1) pt->b1 = b1;
    if (b2) pt->b2 = b2;
    if (w) pt->w = w;
    if (!w) return 0;
    pt->cap = cap;
    return 1;
}

#define MAX_SPLIT 16 /* block colours: at most 16 x 16 samples per fan triangle of a piece */

/*
 * The samples of face t clipped to the cell of `key`: each fan triangle of the clipped polygon is
 * split into n*n equal sub-triangles (n = ceil(longest edge / spacing), at most max_split) and sampled at
 * their centroids ("up" ones at ((i + 1/3) / n, (j + 1/3) / n), "down" ones 1/3 further), each weighing
 * its sub-triangle's area. Replaces pt's contents; 0 when out of memory.
 */
/* Face t clipped to `cell` (positions relative to the cell centre, with barycentric (b1, b2)); returns the
 * corner count. */
static int piece_polygon(const double *points, const int64_t *faces, int64_t t, const int64_t cell[3],
                         double pos[MAX_POLY][3], double bary[MAX_POLY][2]) {
    double v[3][3];
    corners(points, faces, t, v);
    for (int i = 0; i < 3; i++)
        for (int a = 0; a < 3; a++) v[i][a] -= (double)cell[a];
    return clip_to_cell(v, pos, bary);
}

static int piece_pattern(const double *points, const int64_t *faces, int64_t t, const int64_t cell[3], double spacing,
                         double max_split, pattern *pt) {
    double pos[MAX_POLY][3], bary[MAX_POLY][2];
    int k = piece_polygon(points, faces, t, cell, pos, bary);
    pt->len = 0;
    for (int f = 1; f < k - 1; f++) {
        double area = triangle_area(pos[0], pos[f], pos[f + 1]);
        if (!(area > 0)) continue;
        int ends[3][2] = {{0, f}, {f, f + 1}, {f + 1, 0}};
        double longest = 0;
        for (int e = 0; e < 3; e++) {
            const double *a = pos[ends[e][0]], *b = pos[ends[e][1]];
            double dx = b[0] - a[0], dy = b[1] - a[1], dz = b[2] - a[2];
            longest = max2(longest, sqrt(dx * dx + dy * dy + dz * dz));
        }
        double split = ceil(longest / spacing);
        int64_t n = split < 1 ? 1 : split > max_split ? (int64_t)max_split : (int64_t)split; /* NaN: 1 */
        if (!pattern_reserve(pt, (size_t)(n * n))) return 0;
        double w = area / (double)(n * n);
        for (int64_t i = 0; i < n; i++)
            for (int64_t j = 0; j < n - i; j++)
                for (int down = 0; down < 2; down++) {
                    if (down && i + j > n - 2) continue;
                    double shift = down ? 2.0 / 3 : 1.0 / 3;
                    double s1 = ((double)i + shift) / (double)n, s2 = ((double)j + shift) / (double)n;
                    double s0 = 1.0 - s1 - s2; /* the fan triangle's corners are polygon corners 0, f, f + 1 */
                    pt->b1[pt->len] = s0 * bary[0][0] + s1 * bary[f][0] + s2 * bary[f + 1][0];
                    pt->b2[pt->len] = s0 * bary[0][1] + s1 * bary[f][1] + s2 * bary[f + 1][1];
                    pt->w[pt->len++] = w;
                }
    }
    return 1;
}

/* ---------------------------------------------------------------- piece_samples */

static PyObject *py_piece_samples(PyObject *self, PyObject *args) {
    PyObject *objs[5];
    double spacing;
    if (!PyArg_ParseTuple(args, "OOOOOd", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &spacing)) return NULL;
    if (!(spacing > 0)) {
        PyErr_SetString(PyExc_ValueError, "spacing must be positive");
        return NULL;
    }
    static const elem_type types[5] = {F64, I64, I64, I64, I64};
    static const char *const names[5] = {"points", "faces", "tri", "block", "cells"};
    buffer b[5];
    if (!get_arrays(objs, b, types, names, 5, 5)) return NULL;
    size_t h = COUNT(int64_t, b[2]), n, m, k;
    if (!check_rows(&b[0], 3, (size_t)-1, "points", &n) || !check_rows(&b[1], 3, (size_t)-1, "faces", &m) ||
        !check_rows(&b[3], 1, h, "block", NULL) || !check_rows(&b[4], 3, (size_t)-1, "cells", &k) ||
        !check_indices(AS(int64_t, b[1]), 3 * m, (int64_t)n, "faces") ||
        !check_indices(AS(int64_t, b[2]), h, (int64_t)m, "tri") ||
        !check_indices(AS(int64_t, b[3]), h, (int64_t)k, "block")) {
        release_all(b, 5);
        return NULL;
    }
    column piece, bary_out, weight;
    int ok = column_init(&piece, 8, 8 * h) & column_init(&bary_out, 24, 8 * h) & column_init(&weight, 8, 8 * h);
    const double *pts = AS(double, b[0]);
    const int64_t *fcs = AS(int64_t, b[1]), *tris = AS(int64_t, b[2]), *blocks = AS(int64_t, b[3]),
                  *cells = AS(int64_t, b[4]);
    Py_BEGIN_ALLOW_THREADS;
    pattern pt = {0};
    for (size_t p = 0; p < h && ok; p++) {
        ok = piece_pattern(pts, fcs, tris[p], cells + 3 * blocks[p], spacing, 1024, &pt);
        if (!ok || !column_reserve(&piece, pt.len) || !column_reserve(&bary_out, pt.len) ||
            !column_reserve(&weight, pt.len)) {
            ok = 0;
            break;
        }
        for (size_t i = 0; i < pt.len; i++) {
            ((int64_t *)piece.data)[piece.len++] = (int64_t)p;
            double *out = (double *)bary_out.data + 3 * bary_out.len++;
            out[0] = 1.0 - pt.b1[i] - pt.b2[i], out[1] = pt.b1[i], out[2] = pt.b2[i];
            ((double *)weight.data)[weight.len++] = pt.w[i];
        }
    }
    free(pt.b1), free(pt.b2), free(pt.w);
    Py_END_ALLOW_THREADS;
    release_all(b, 5);
    column *cols[3] = {&piece, &bary_out, &weight};
    return finish_columns(cols, 3, ok);
}

/* ---------------------------------------------------------------- accumulate_plain */

/*
 * accumulate_plain(tri, block, area, centroid, face_material, faces, base, skip, vertex_colors, use, sums (out),
 * weights (out), first_block): each untextured piece's area x colour at its centroid into its block's sums. The
 * sums and weights hold the blocks first_block .. first_block + len(weights) - 1 (row r: block first_block + r);
 * the pieces of other blocks are passed over, so the blocks can be summed a window at a time.
 */
static PyObject *py_accumulate_plain(PyObject *self, PyObject *args) {
    PyObject *objs[12];
    long long first_block;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOL", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                          &objs[6], &objs[7], &objs[8], &objs[9], &objs[10], &objs[11], &first_block))
        return NULL;
    static const elem_type types[12] = {I64, I64, F64, F64, I64, I64, F64, U8, F64, U8, F64, F64};
    static const char *const names[12] = {"tri", "block", "area", "centroid", "face_material", "faces", "base", "skip",
                                          "vertex_colors", "use", "sums", "weights"};
    buffer b[12];
    if (!get_arrays(objs, b, types, names, 12, 10)) return NULL;
    size_t h = COUNT(int64_t, b[0]), m, n_mat, k, n_vc, n_use = COUNT(uint8_t, b[9]);
    if (!check_rows(&b[1], 1, h, "block", NULL) || !check_rows(&b[2], 1, h, "area", NULL) ||
        !check_rows(&b[3], 2, h, "centroid", NULL) || !check_rows(&b[5], 3, (size_t)-1, "faces", &m) ||
        !check_rows(&b[4], 1, m, "face_material", NULL) || !check_rows(&b[6], 4, (size_t)-1, "base", &n_mat) ||
        !check_rows(&b[7], 1, n_mat, "skip", NULL) || !check_rows(&b[8], 4, (size_t)-1, "vertex_colors", &n_vc) ||
        (n_use != 0 && !check_rows(&b[9], 1, h, "use", NULL)) ||
        !check_rows(&b[10], 4, (size_t)-1, "sums", &k) || !check_rows(&b[11], 1, k, "weights", NULL) ||
        !check_window(first_block, k) ||
        !check_indices(AS(int64_t, b[0]), h, (int64_t)m, "tri") ||
        !check_indices(AS(int64_t, b[1]), h, INT64_MAX, "block") ||
        !check_indices(AS(int64_t, b[4]), m, (int64_t)n_mat, "face_material") ||
        (n_vc > 0 && !check_indices(AS(int64_t, b[5]), 3 * m, (int64_t)n_vc, "faces"))) {
        release_all(b, 12);
        return NULL;
    }
    const int64_t *tri = AS(int64_t, b[0]), *block = AS(int64_t, b[1]), *face_material = AS(int64_t, b[4]),
                  *faces = AS(int64_t, b[5]);
    const double *area = AS(double, b[2]), *centroid = AS(double, b[3]), *base = AS(double, b[6]),
                 *vc = AS(double, b[8]);
    const uint8_t *skip = AS(uint8_t, b[7]), *use = n_use ? AS(uint8_t, b[9]) : NULL;
    double *sums = AS(double, b[10]), *weights = AS(double, b[11]);
    int with_vc = n_vc > 0;
    const uint64_t rows = (uint64_t)k;
    Py_BEGIN_ALLOW_THREADS;
    for (size_t p = 0; p < h; p++) {
        uint64_t row = (uint64_t)(block[p] - first_block); /* below the window: wraps past rows */
        if (row >= rows) continue;
        int64_t t = tri[p], mat = face_material[t];
        if (skip[mat] || (use && !use[p])) continue;
        double a = area[p], b1 = centroid[2 * p], b2 = centroid[2 * p + 1], b0 = 1.0 - b1 - b2;
        weights[row] += a;
        for (int c = 0; c < 4; c++) {
            double color = base[4 * mat + c];
            if (with_vc)
                color *= b0 * vc[4 * faces[3 * t] + c] + b1 * vc[4 * faces[3 * t + 1] + c] +
                         b2 * vc[4 * faces[3 * t + 2] + c];
            sums[4 * row + c] += a * color;
        }
    }
    Py_END_ALLOW_THREADS;
    release_all(b, 12);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- accumulate_textured */

typedef struct {
    const uint8_t *texels; /* all textures, one after another, RGBA rows from the top */
    const int64_t *offset, *width, *height, *wrap_u, *wrap_v; /* per material; wrap 0 repeat, 1 clamp, 2 mirror */
    const double *lut;     /* sRGB byte -> linear */
} texture_table;

static double ALPHA[256]; /* byte / 255.0, filled when the module loads */

/* The sample spacing (grid units) for face t in material m: `spacing`, or finer where the face's texture
 * has more texels per grid unit along an edge: a sample every two texels, so that with bilinear filtering
 * every texel the piece covers weighs in (a thin stripe or a small detail is not missed); the split of a
 * piece stays bounded (MAX_SPLIT). */
static double texel_spacing(const texture_table *tt, int64_t m, const double *points, const int64_t *f,
                            const double *uv, double spacing) {
    double density = 0, w = (double)tt->width[m], h = (double)tt->height[m];
    for (int e = 0; e < 3; e++) {
        const double *p = points + 3 * f[e], *q = points + 3 * f[(e + 1) % 3];
        double length = sqrt((q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) + (q[2] - p[2]) * (q[2] - p[2]));
        double du = (uv[2 * f[(e + 1) % 3]] - uv[2 * f[e]]) * w, dv = (uv[2 * f[(e + 1) % 3] + 1] - uv[2 * f[e] + 1]) * h;
        double texels = sqrt(du * du + dv * dv);
        if (length > 0 && isfinite(texels)) density = max2(density, texels / length);
    }
    return density * spacing > 2 ? 2 / density : spacing;
}

static inline int64_t wrap_index(int64_t i, int64_t size, int64_t mode) {
    if (i >= 0 && i < size) return i; /* inside: every mode agrees */
    if (mode == 1) return i < 0 ? 0 : (i >= size ? size - 1 : i);
    if (mode == 2) {
        int64_t j = ((i % (2 * size)) + 2 * size) % (2 * size);
        return j >= size ? 2 * size - 1 - j : j;
    }
    return ((i % size) + size) % size;
}

#if defined(__GNUC__) || defined(__clang__)
#define ALWAYS_INLINE inline __attribute__((always_inline)) /* the sampler, in the accumulation loop */
#define PREFETCH_WRITE(address) __builtin_prefetch((address), 1)
#else
#define ALWAYS_INLINE inline
#define PREFETCH_WRITE(address) ((void)0)
#endif
/* how many pieces ahead a loop that adds into blocks in no useful order asks for the block's memory: the
 * blocks' sums are tens of megabytes, and each piece's are a cache miss otherwise */
#define PREFETCH_AHEAD 16

/* One material's texture as the sampler reads it. */
typedef struct {
    const uint8_t *texels;
    int64_t width, height, wrap_u, wrap_v;
    const double *lut;
} texture_view;

static texture_view view_of(const texture_table *tt, int64_t m) {
    texture_view t = {tt->texels + tt->offset[m], tt->width[m], tt->height[m], tt->wrap_u[m], tt->wrap_v[m], tt->lut};
    return t;
}

/* x clamped to [-2^40, 2^40] (x is not NaN): as min2(max2(x, -2^40), 2^40). */
static inline double clamp_texel(double x) {
    return x < -1099511627776.0 ? -1099511627776.0 : x > 1099511627776.0 ? 1099511627776.0 : x;
}

/* floor(x) of a clamped x, without a call into libm (x86-64 has no rounding instruction before SSE4.1): the
 * integer part, less one below a negative fraction. -0.0 gives 0.0, which samples alike. */
static inline double floor_texel(double x) {
    double t = (double)(int64_t)x;
    return t > x ? t - 1 : t;
}

/* The four texels around texel cell (i, j), the square between the centres of texels i, i + 1 across and
 * j, j + 1 down, after the wrap modes: q[0] (i, j), q[1] (i + 1, j), q[2] (i, j + 1), q[3] (i + 1, j + 1). */
static ALWAYS_INLINE void cell_texels(const texture_view *t, int64_t i, int64_t j, const uint8_t *q[4]) {
    int64_t w = t->width, h = t->height;
    int64_t xa = wrap_index(i, w, t->wrap_u), xb = wrap_index(i + 1, w, t->wrap_u);
    int64_t ya = wrap_index(j, h, t->wrap_v), yb = wrap_index(j + 1, h, t->wrap_v);
    q[0] = t->texels + 4 * (ya * w + xa), q[1] = t->texels + 4 * (ya * w + xb);
    q[2] = t->texels + 4 * (yb * w + xa), q[3] = t->texels + 4 * (yb * w + xb);
}

/* Bilinear sample of a texture at uv (image convention), filtered in linear light: as
 * color.sample_bilinear does it. */
static ALWAYS_INLINE void sample_view(const texture_view *t, double u, double v, double out[4]) {
    if (!isfinite(u)) u = 0;
    if (!isfinite(v)) v = 0;
    double x = clamp_texel(u * (double)t->width - 0.5), y = clamp_texel(v * (double)t->height - 0.5);
    double x0 = floor_texel(x), y0 = floor_texel(y), fx = x - x0, fy = y - y0;
    const uint8_t *q[4];
    cell_texels(t, (int64_t)x0, (int64_t)y0, q);
    const uint8_t *t00 = q[0], *t01 = q[1], *t10 = q[2], *t11 = q[3];
    const double gx = 1 - fx, gy = 1 - fy, *lut = t->lut;
    for (int c = 0; c < 3; c++) {
        double top = lut[t00[c]] * gx + lut[t01[c]] * fx, bottom = lut[t10[c]] * gx + lut[t11[c]] * fx;
        out[c] = top * gy + bottom * fy;
    }
    double top = ALPHA[t00[3]] * gx + ALPHA[t01[3]] * fx, bottom = ALPHA[t10[3]] * gx + ALPHA[t11[3]] * fx;
    out[3] = top * gy + bottom * fy; /* alpha is linear: byte / 255 */
}

/* ---------------------------------------------------------------- exact means of the bilinear texture */

#define MAX_TEXEL_POLY 16    /* a piece has at most 9 corners (MAX_POLY); exact_mean takes up to this many */
#define MAX_TEXEL_CELLS 256  /* a piece over more texel cells is sampled (2 texels apart) instead */

/* Signed integrals of 1, x, y and x y over polygon q (k corners), x and y measured from (ox, oy): Green's
 * theorem over its edges. */
static void polygon_moments(const double (*q)[2], int k, double ox, double oy, double out[4]) {
    double a = 0, mx = 0, my = 0, mxy = 0;
    for (int i = 0; i < k; i++) {
        int j = i + 1 < k ? i + 1 : 0;
        double x0 = q[i][0] - ox, y0 = q[i][1] - oy, x1 = q[j][0] - ox, y1 = q[j][1] - oy;
        double c = x0 * y1 - x1 * y0;
        a += c, mx += (x0 + x1) * c, my += (y0 + y1) * c;
        mxy += (x0 * y1 + 2 * x0 * y0 + 2 * x1 * y1 + x1 * y0) * c;
    }
    out[0] = a / 2, out[1] = mx / 6, out[2] = my / 6, out[3] = mxy / 24;
}

/* The texels of cell (i, j), weighted by moments mo (the integrals of 1, X, Y and X Y over a region of the
 * cell, X = x - i and Y = y - j), into sum (RGBA) and mo[0] into *area. */
static ALWAYS_INLINE void add_cell_moments(const texture_view *t, double i, double j, const double mo[4],
                                           double sum[4], double *area) {
    const uint8_t *q[4];
    cell_texels(t, (int64_t)i, (int64_t)j, q);
    for (int c = 0; c < 4; c++) {
        const double *scale = c < 3 ? t->lut : ALPHA; /* alpha is linear: byte / 255 */
        double f00 = scale[q[0][c]], f01 = scale[q[1][c]], f10 = scale[q[2][c]], f11 = scale[q[3][c]];
        sum[c] += f00 * mo[0] + (f01 - f00) * mo[1] + (f10 - f00) * mo[2] + (f00 - f01 - f10 + f11) * mo[3];
    }
    *area += mo[0];
}

/* mean = sum / area, 1; or 0 where the polygon has no area in texture space (corners that share a uv, a
 * mapping onto a line): the sum is rounding, so the sampler takes it; measured against the extent (x and y
 * spans added), which a line has too. */
static int mean_of(const double sum[4], double area, double extent, double mean[4]) {
    if (!(fabs(area) > 1e-9 * extent * extent)) return 0;
    for (int c = 0; c < 4; c++) mean[c] = sum[c] / area;
    return 1;
}

/* What the edges of a polygon leave in one texel cell of its box (exact_mean): mo, the integrals along the
 * edges' parts in the cell of (X, X^2 / 2, X Y, X^2 Y / 2) dY (X = x - i, Y = y - j), and a and b, those of
 * dY and Y dY, which every cell to its left in the row owes (see exact_mean). */
typedef struct {
    double mo[4], a, b;
} cell_terms;

/* The part (xa, ya) - (xb, yb) of an edge, inside texel cell (i, j), into its terms (the integrals of
 * polynomials along a line: exact; Simpson's rule for the cubic one). */
static ALWAYS_INLINE void add_edge_part(cell_terms *cell, double i, double j, double xa, double ya, double xb,
                                        double yb) {
    double Xa = xa - i, Ya = ya - j, Xb = xb - i, Yb = yb - j, Xm = 0.5 * (Xa + Xb), Ym = 0.5 * (Ya + Yb);
    double dY = Yb - Ya, sixth = dY * (1.0 / 6);
    cell->mo[0] += dY * Xm;
    cell->mo[1] += sixth * (Xa * Xa + Xa * Xb + Xb * Xb);
    cell->mo[2] += sixth * (Xa * (2 * Ya + Yb) + Xb * (Ya + 2 * Yb));
    cell->mo[3] += 0.5 * sixth * (Xa * Xa * Ya + 4 * Xm * Xm * Ym + Xb * Xb * Yb);
    cell->a += dY, cell->b += dY * Ym;
}

/* i clamped to 0 .. n - 1: a cell of exact_mean's box (the cells an edge walks lie inside but for rounding). */
static inline int64_t box_index(int64_t i, int64_t n) { return i < 0 ? 0 : i >= n ? n - 1 : i; }

/* [*lo, *hi] widened to take cells a .. b (either way round): an edge's parts in one row, which lie in the
 * cells from the one it enters by to the one it leaves by (it moves one way along x). */
static inline void widen(int64_t *lo, int64_t *hi, int64_t a, int64_t b) {
    if (a > b) {
        int64_t c = a;
        a = b, b = c;
    }
    *lo = a < *lo ? a : *lo, *hi = b > *hi ? b : *hi;
}

/* Edge (x0, y0) - (x1, y1) cut where it crosses the lines x = integer and y = integer, each part's terms into
 * its cell of the box: nx x ny cells from (i0, j0), row by row in terms; each row's first and last cell that
 * a part reaches widened in lo, hi. */
static void add_edge(cell_terms *terms, double i0, double j0, int64_t nx, int64_t ny, double x0, double y0,
                     double x1, double y1, int64_t *lo, int64_t *hi) {
    double dx = x1 - x0, dy = y1 - y0;
    if (dy == 0) return; /* dY = 0 along it: no terms */
    double sx = dx > 0 ? 1 : -1, sy = dy > 0 ? 1 : -1;
    /* the cell of the first part (left of, or below, the line that a corner lies on where the edge goes that
     * way), and the next line each way that the edge may cross */
    double ci = floor_texel(x0), cj = floor_texel(y0);
    if (dx < 0 && ci == x0) ci -= 1;
    if (dy < 0 && cj == y0) cj -= 1;
    double lx = dx > 0 ? ci + 1 : ci, ly = dy > 0 ? cj + 1 : cj, xa = x0, ya = y0;
    /* the cells from the box's corner, as they step (ui, uj), and clamped into it (i, row) */
    int64_t ui = (int64_t)(ci - i0), uj = (int64_t)(cj - j0), step_i = dx > 0 ? 1 : -1, step_j = dy > 0 ? 1 : -1;
    int64_t row = box_index(uj, ny), first = box_index(ui, nx), i = first;
    /* where along the edge (0 .. 1) it crosses lx and ly, worked out again only when that line moves on */
    int cross_x = dx > 0 ? lx < x1 : dx < 0 && lx > x1, cross_y = dy > 0 ? ly < y1 : ly > y1;
    double tx = cross_x ? (lx - x0) / dx : INFINITY, ty = cross_y ? (ly - y0) / dy : INFINITY;
    for (int64_t step = 0; step <= nx + ny; step++) { /* at most nx + ny - 2 lines are crossed */
        double xb = x1, yb = y1;
        int step_x = cross_x && tx <= ty, step_y = cross_y && ty <= tx;
        if (step_x) xb = lx, yb = step_y ? ly : y0 + tx * dy;
        else if (step_y) xb = x0 + ty * dx, yb = ly;
        add_edge_part(terms + row * nx + i, i0 + (double)i, j0 + (double)row, xa, ya, xb, yb);
        if (!step_x && !step_y) break;
        xa = xb, ya = yb;
        if (step_y) widen(lo + row, hi + row, first, i); /* leaving the row */
        if (step_x) {
            lx += sx, ui += step_i, i = box_index(ui, nx);
            cross_x = dx > 0 ? lx < x1 : lx > x1;
            tx = cross_x ? (lx - x0) / dx : INFINITY;
        }
        if (step_y) {
            ly += sy, uj += step_j, row = box_index(uj, ny), first = i;
            cross_y = dy > 0 ? ly < y1 : ly > y1;
            ty = cross_y ? (ly - y0) / dy : INFINITY;
        }
    }
    widen(lo + row, hi + row, first, i);
}

/*
 * The mean over polygon p (k corners, in texel coordinates x = u w - 0.5, y = v h - 0.5) of the field that
 * sample_view evaluates, computed exactly: in each texel cell [i, i + 1] x [j, j + 1] the field f is bilinear
 * in (X, Y) = (x - i, y - j). By Green's theorem the integral of f over p is that of F dy around it, with
 * F(x, y) the integral of f(s, y) over s from the box's left side to x. In a cell, F is the cell's own part
 * (the integral over s from i to x: the edge terms' moments) plus what the whole cells to its left in the row
 * add, each of them linear in Y: so each cell's texels are weighted once, by its own edges' moments plus the
 * a and b of every edge part to its right in the row (a sweep from the right). Cells inside the polygon have
 * only the sweep's weights, which are those of the whole cell. Returns 0, leaving `mean`, where this does not
 * apply: a coordinate not finite or past 2^40 (the sampler's clamp), more than MAX_TEXEL_CELLS cells, or no
 * area in texture space (a degenerate mapping).
 */
static int exact_mean(const texture_view *t, const double (*p)[2], int k, double mean[4]) {
    if (k < 3 || k > MAX_TEXEL_POLY) return 0;
    double xmin = p[0][0], xmax = p[0][0], ymin = p[0][1], ymax = p[0][1];
    for (int i = 0; i < k; i++) {
        if (!(fabs(p[i][0]) < 1099511627776.0 && fabs(p[i][1]) < 1099511627776.0)) return 0; /* NaN too */
        xmin = min2(xmin, p[i][0]), xmax = max2(xmax, p[i][0]);
        ymin = min2(ymin, p[i][1]), ymax = max2(ymax, p[i][1]);
    }
    double i0 = floor_texel(xmin), i1 = floor_texel(xmax), j0 = floor_texel(ymin), j1 = floor_texel(ymax);
    if ((i1 - i0 + 1) * (j1 - j0 + 1) > MAX_TEXEL_CELLS) return 0;
    double sum[4] = {0, 0, 0, 0}, area = 0;
    if (i0 == i1 && j0 == j1) { /* inside one texel cell (most pieces at a fine grid): its moments */
        double mo[4];
        polygon_moments(p, k, i0, j0, mo);
        add_cell_moments(t, i0, j0, mo, sum, &area);
        return mean_of(sum, area, (xmax - xmin) + (ymax - ymin), mean);
    }
    int64_t nx = (int64_t)(i1 - i0) + 1, ny = (int64_t)(j1 - j0) + 1, lo[MAX_TEXEL_CELLS], hi[MAX_TEXEL_CELLS];
    cell_terms terms[MAX_TEXEL_CELLS];
    memset(terms, 0, sizeof(cell_terms) * (size_t)(nx * ny));
    for (int64_t j = 0; j < ny; j++) lo[j] = nx, hi[j] = -1;
    for (int v = 0; v < k; v++) {
        const double *c = p[v], *d = p[v + 1 < k ? v + 1 : 0];
        add_edge(terms, i0, j0, nx, ny, c[0], c[1], d[0], d[1], lo, hi);
    }
    for (int64_t j = 0; j < ny; j++) {
        /* left of a row's first edge part, the parts' a and b add to 0 (the edges enter and leave the row) */
        double a = 0, b = 0;
        for (int64_t i = hi[j]; i >= lo[j]; i--) {
            const cell_terms *cell = terms + j * nx + i;
            double mo[4] = {cell->mo[0] + a, cell->mo[1] + 0.5 * a, cell->mo[2] + b, cell->mo[3] + 0.5 * b};
            add_cell_moments(t, i0 + (double)i, j0 + (double)j, mo, sum, &area);
            a += cell->a, b += cell->b;
        }
    }
    return mean_of(sum, area, (xmax - xmin) + (ymax - ymin), mean);
}

/* A texture table's arrays, in this order: face_material (m,), uv (n, 2), skip (materials,) uint8, base
 * (materials, 4), texels, offset, width, height, wrap_u, wrap_v (materials,) and lut (256,). */
#define TABLE_ARRAYS 11
static const elem_type TABLE_TYPES[TABLE_ARRAYS] = {I64, F64, U8, F64, U8, I64, I64, I64, I64, I64, F64};
static const char *const TABLE_NAMES[TABLE_ARRAYS] = {"face_material", "uv", "skip", "base", "texels", "offset",
                                                      "width", "height", "wrap_u", "wrap_v", "lut"};

/* ValueError (0) unless the table's arrays fit n points and m faces and each texture lies inside texels;
 * *n_mat gets the materials. */
static int check_table(const buffer *b, size_t n, size_t m, size_t *n_mat) {
    int valid = check_rows(&b[0], 1, m, "face_material", NULL) && check_rows(&b[1], 2, n, "uv", NULL) &&
                check_rows(&b[3], 4, (size_t)-1, "base", n_mat) && check_rows(&b[2], 1, *n_mat, "skip", NULL) &&
                check_rows(&b[5], 1, *n_mat, "offset", NULL) && check_rows(&b[6], 1, *n_mat, "width", NULL) &&
                check_rows(&b[7], 1, *n_mat, "height", NULL) && check_rows(&b[8], 1, *n_mat, "wrap_u", NULL) &&
                check_rows(&b[9], 1, *n_mat, "wrap_v", NULL) && check_rows(&b[10], 1, 256, "lut", NULL) &&
                check_indices(AS(int64_t, b[0]), m, (int64_t)*n_mat, "face_material") &&
                check_indices(AS(int64_t, b[8]), *n_mat, 3, "wrap_u") &&
                check_indices(AS(int64_t, b[9]), *n_mat, 3, "wrap_v");
    for (size_t i = 0; valid && i < *n_mat; i++) { /* each texture lies inside `texels` */
        int64_t off = AS(int64_t, b[5])[i], w = AS(int64_t, b[6])[i], ht = AS(int64_t, b[7])[i];
        if (off < 0 || w < 1 || ht < 1 || (double)off + 4.0 * (double)w * (double)ht > (double)b[4].view.len) {
            PyErr_Format(PyExc_ValueError, "texture %zu (offset %lld, %lld x %lld) does not lie inside texels", i,
                         (long long)off, (long long)w, (long long)ht);
            valid = 0;
        }
    }
    return valid;
}

struct shade_source {
    texture_table tt;
    const double *uv, *base;
    const int64_t *faces, *material;
    const uint8_t *skip;
};

static shade_source source_of(const buffer *table, const int64_t *faces) {
    shade_source src = {{AS(uint8_t, table[4]), AS(int64_t, table[5]), AS(int64_t, table[6]), AS(int64_t, table[7]),
                         AS(int64_t, table[8]), AS(int64_t, table[9]), AS(double, table[10])},
                        AS(double, table[1]), AS(double, table[3]), faces, AS(int64_t, table[0]),
                        AS(uint8_t, table[2])};
    return src;
}

/* The texture's share of a piece of face t (pos, bary: its k corners, as find_hits or clip_to_cell cut them): out[0] its area (its
 * fan triangles of area, as the samples weigh them), out[1 .. 4] area x tint x the texture's exact mean over
 * it. out[0] is 0 for a piece of no area, which adds nothing, and for a material that samples no texture;
 * -1 where the exact mean does not apply (`exact_mean`) and the piece is to be sampled. fan_area: that area
 * where the caller has it (area_and_centroid's sum of the same fan), else NAN. */
static void shade_piece(const shade_source *src, int64_t t, double pos[MAX_POLY][3], double bary[MAX_POLY][2],
                        int k, double fan_area, double out[SHADE]) {
    int64_t m = src->material[t];
    const int64_t *f = src->faces + 3 * t;
    double texel[MAX_POLY][2], mean[4], area = fan_area;
    for (int c = 0; c < SHADE; c++) out[c] = 0;
    if (src->skip[m]) return;
    if (isnan(area)) { /* not given: the same sum (a fan triangle's area is never below 0; NaN ones left out) */
        area = 0;
        for (int c = 1; c < k - 1; c++) {
            double a = triangle_area(pos[0], pos[c], pos[c + 1]);
            if (a > 0) area += a;
        }
    }
    if (!(area > 0)) return;
    const texture_view view = view_of(&src->tt, m);
    const double *uv = src->uv;
    const double u0 = uv[2 * f[0]], u1 = uv[2 * f[1]], u2 = uv[2 * f[2]];
    const double v0 = uv[2 * f[0] + 1], v1 = uv[2 * f[1] + 1], v2 = uv[2 * f[2] + 1];
    for (int c = 0; c < k; c++) {
        double b1 = bary[c][0], b2 = bary[c][1], b0 = 1.0 - b1 - b2;
        texel[c][0] = (b0 * u0 + b1 * u1 + b2 * u2) * (double)view.width - 0.5;
        texel[c][1] = (b0 * v0 + b1 * v1 + b2 * v2) * (double)view.height - 0.5;
    }
    if (!exact_mean(&view, (const double (*)[2])texel, k, mean)) {
        out[0] = -1;
        return;
    }
    const double *tint = src->base + 4 * m;
    out[0] = area;
    for (int c = 0; c < 4; c++) out[1 + c] = area * (tint[c] * mean[c]);
}

/*
 * accumulate_textured(points, faces, tri, cells, block, <the table: face_material .. lut>, vertex_colors, use,
 * shaded, sums (out), weights (out), spacing, block_lo, block_hi, first_block): each textured
 * piece's area x colour into its block's sums, for the pieces of blocks block_lo .. block_hi - 1. use: (h,) 0
 * skips a piece, or empty: all. shaded: (h, SHADE) each piece's `shade_piece` from the surface pass (the same
 * table), or empty: shaded here. With vertex colours every piece is sampled. cells: (k, 3) each block's
 * cell, which a piece is clipped to again where it is shaded or sampled here. The sums' row r is block
 * first_block + r (as in accumulate_plain), and every block of the range has a row.
 */
static PyObject *py_accumulate_textured(PyObject *self, PyObject *args) {
    enum { N = 5 + TABLE_ARRAYS + 5 };
    PyObject *objs[N];
    double spacing;
    long long block_lo, block_hi; /* only the pieces of blocks in [block_lo, block_hi): one thread's share */
    long long first_block;        /* the block of the sums' and weights' first row */
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOOOOdLLL", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                          &objs[5], &objs[6], &objs[7], &objs[8], &objs[9], &objs[10], &objs[11], &objs[12], &objs[13],
                          &objs[14], &objs[15], &objs[16], &objs[17], &objs[18], &objs[19], &objs[20], &spacing,
                          &block_lo, &block_hi, &first_block))
        return NULL;
    if (!(spacing > 0)) {
        PyErr_SetString(PyExc_ValueError, "spacing must be positive");
        return NULL;
    }
    if (block_lo < 0 || block_hi < block_lo) {
        PyErr_SetString(PyExc_ValueError, "the block range must satisfy 0 <= lo <= hi");
        return NULL;
    }
    elem_type types[N] = {F64, I64, I64, I64, I64};
    const char *names[N] = {"points", "faces", "tri", "cells", "block"};
    for (int i = 0; i < TABLE_ARRAYS; i++) types[5 + i] = TABLE_TYPES[i], names[5 + i] = TABLE_NAMES[i];
    const elem_type rest[5] = {F64, U8, F64, F64, F64};
    const char *const rest_names[5] = {"vertex_colors", "use", "shaded", "sums", "weights"};
    for (int i = 0; i < 5; i++) types[5 + TABLE_ARRAYS + i] = rest[i], names[5 + TABLE_ARRAYS + i] = rest_names[i];
    buffer b[N];
    if (!get_arrays(objs, b, types, names, N, N - 2)) return NULL;
    const buffer *table = b + 5, *vc_b = b + 16, *use_b = b + 17, *shaded_b = b + 18;
    size_t n, m, h = COUNT(int64_t, b[2]), n_mat, n_vc, k, n_cells, n_use = COUNT(uint8_t, *use_b),
                 n_shaded = COUNT(double, *shaded_b);
    int valid = check_rows(&b[0], 3, (size_t)-1, "points", &n) && check_rows(&b[1], 3, (size_t)-1, "faces", &m) &&
                check_rows(&b[3], 3, (size_t)-1, "cells", &n_cells) && check_rows(&b[4], 1, h, "block", NULL) &&
                check_table(table, n, m, &n_mat) && check_rows(vc_b, 4, (size_t)-1, "vertex_colors", &n_vc) &&
                (n_vc == 0 || check_rows(vc_b, 4, n, "vertex_colors", NULL)) &&
                (n_use == 0 || check_rows(use_b, 1, h, "use", NULL)) &&
                (n_shaded == 0 || check_rows(shaded_b, SHADE, h, "shaded", NULL)) &&
                check_rows(&b[19], 4, (size_t)-1, "sums", &k) && check_rows(&b[20], 1, k, "weights", NULL) &&
                check_indices(AS(int64_t, b[1]), 3 * m, (int64_t)n, "faces") &&
                check_indices(AS(int64_t, b[2]), h, (int64_t)m, "tri") && check_window(first_block, k) &&
                check_indices(AS(int64_t, b[4]), h, (int64_t)n_cells, "block");
    if (valid && n_shaded && n_vc) {
        PyErr_SetString(PyExc_ValueError, "shaded pieces take no vertex colours (those pieces are sampled)");
        valid = 0;
    }
    if (valid && (block_lo < first_block || (uint64_t)(block_hi - first_block) > (uint64_t)k)) {
        PyErr_Format(PyExc_ValueError, "the blocks [%lld, %lld) are not all among the %zu from first_block %lld",
                     block_lo, block_hi, k, first_block);
        valid = 0;
    }
    if (!valid) {
        release_all(b, N);
        return NULL;
    }
    const double *pts = AS(double, b[0]), *vc = AS(double, *vc_b);
    const int64_t *fcs = AS(int64_t, b[1]), *tris = AS(int64_t, b[2]), *cells = AS(int64_t, b[3]),
                  *blocks = AS(int64_t, b[4]);
    const shade_source src = source_of(table, fcs);
    const uint8_t *use = n_use ? AS(uint8_t, *use_b) : NULL;
    const double *shaded = n_shaded ? AS(double, *shaded_b) : NULL;
    double *sums = AS(double, b[19]), *weights = AS(double, b[20]);
    int with_vc = n_vc > 0;
    int ok = 1;
    Py_BEGIN_ALLOW_THREADS;
    pattern pt = {0};
    double color[4];
    for (size_t p = 0; p < h && ok; p++) {
        if (p + PREFETCH_AHEAD < h) {
            int64_t ahead = blocks[p + PREFETCH_AHEAD];
            if (ahead >= block_lo && ahead < block_hi)
                PREFETCH_WRITE(sums + 4 * (ahead - first_block)), PREFETCH_WRITE(weights + (ahead - first_block));
        }
        int64_t t = tris[p], m, blk = blocks[p];
        if (blk < block_lo || blk >= block_hi) continue;
        m = src.material[t];
        if (src.skip[m] || (use && !use[p])) continue;
        const int64_t *cell = cells + 3 * blk;
        blk -= first_block; /* its row */
        const int64_t *f = fcs + 3 * t;
        const texture_view view = view_of(&src.tt, m);
        if (!with_vc) { /* the texture's exact mean over the piece, where it applies (vertex colours: sampled) */
            double pos[MAX_POLY][3], bary[MAX_POLY][2], own[SHADE];
            const double *shade = shaded ? shaded + SHADE * p : own;
            if (!shaded) shade_piece(&src, t, pos, bary, piece_polygon(pts, fcs, t, cell, pos, bary), NAN, own);
            if (shade[0] > 0) {
                for (int c = 0; c < 4; c++) sums[4 * blk + c] += shade[1 + c];
                weights[blk] += shade[0];
                continue;
            }
            if (!(shade[0] < 0)) continue; /* touching only: no samples either */
        }
        const double *uv = src.uv, *tint = src.base + 4 * m;
        const double u0 = uv[2 * f[0]], u1 = uv[2 * f[1]], u2 = uv[2 * f[2]];
        const double v0 = uv[2 * f[0] + 1], v1 = uv[2 * f[1] + 1], v2 = uv[2 * f[2] + 1];
        double step = texel_spacing(&src.tt, m, pts, f, uv, spacing);
        if (!(ok = piece_pattern(pts, fcs, t, cell, step, MAX_SPLIT, &pt))) break;
        /* the block's sums in registers while its piece adds to them: the same additions in the same order */
        double sum[4] = {sums[4 * blk], sums[4 * blk + 1], sums[4 * blk + 2], sums[4 * blk + 3]}, weight = weights[blk];
        for (size_t i = 0; i < pt.len; i++) {
            double b1 = pt.b1[i], b2 = pt.b2[i], b0 = 1.0 - b1 - b2, w = pt.w[i];
            sample_view(&view, b0 * u0 + b1 * u1 + b2 * u2, b0 * v0 + b1 * v1 + b2 * v2, color);
            weight += w;
            for (int c = 0; c < 4; c++) {
                double value = tint[c] * color[c];
                if (with_vc) value *= b0 * vc[4 * f[0] + c] + b1 * vc[4 * f[1] + c] + b2 * vc[4 * f[2] + c];
                sum[c] += w * value;
            }
        }
        for (int c = 0; c < 4; c++) sums[4 * blk + c] = sum[c];
        weights[blk] = weight;
    }
    free(pt.b1), free(pt.b2), free(pt.w);
    Py_END_ALLOW_THREADS;
    release_all(b, N);
    if (!ok) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- surface_hits */

static PyObject *py_surface_hits(PyObject *self, PyObject *args) {
    PyObject *points_obj, *faces_obj, *origin_obj, *dims_obj, *table_obj = NULL;
    Py_ssize_t start, stop;
    int mode;
    int64_t origin[3], dims[3];
    if (!PyArg_ParseTuple(args, "OOnnO!O!i|O!", &points_obj, &faces_obj, &start, &stop, &PyTuple_Type, &origin_obj,
                          &PyTuple_Type, &dims_obj, &mode, &PyTuple_Type, &table_obj) ||
        !parse_frame(origin_obj, dims_obj, origin, dims))
        return NULL;
    if (mode != KEYS_ONLY && mode != PIECES && mode != CLIPPED && mode != TEXTURED) {
        PyErr_SetString(PyExc_ValueError,
                        "mode must be 0 (keys only), 1 (pieces), 2 (clipped pieces) or 3 (clipped and shaded)");
        return NULL;
    }
    if ((mode == TEXTURED) != (table_obj != NULL) ||
        (table_obj && PyTuple_GET_SIZE(table_obj) != TABLE_ARRAYS)) {
        PyErr_SetString(PyExc_ValueError, "mode 3, and only it, takes a texture table of 11 arrays");
        return NULL;
    }
    enum { N = 2 + TABLE_ARRAYS };
    PyObject *objs[N] = {points_obj, faces_obj};
    elem_type types[N] = {F64, I64};
    const char *names[N] = {"points", "faces"};
    int arrays = table_obj ? N : 2;
    for (int i = 2; i < arrays; i++)
        objs[i] = PyTuple_GET_ITEM(table_obj, i - 2), types[i] = TABLE_TYPES[i - 2], names[i] = TABLE_NAMES[i - 2];
    buffer b[N];
    if (!get_arrays(objs, b, types, names, arrays, arrays)) return NULL;
    const buffer points = b[0], faces = b[1];
    size_t n, m, n_mat;
    if (!check_rows(&points, 3, (size_t)-1, "points", &n) || !check_rows(&faces, 3, (size_t)-1, "faces", &m) ||
        !check_slice(start, stop, m) ||
        !check_indices(AS(int64_t, faces) + 3 * start, 3 * (size_t)(stop - start), (int64_t)n, "faces") ||
        (table_obj && !check_table(b + 2, n, m, &n_mat))) {
        release_all(b, arrays);
        return NULL;
    }
    shade_source source;
    hits found = {0}, *h = &found;
    h->mode = mode;
    h->outside = -1;
    if (table_obj) {
        source = source_of(b + 2, AS(int64_t, faces));
        h->source = &source;
    }
    if (mode == KEYS_ONLY) {
        h->recent = malloc(RECENT_KEYS * sizeof(int64_t));
        if (!h->recent) {
            release_all(b, arrays);
            return PyErr_NoMemory();
        }
        for (int i = 0; i < RECENT_KEYS; i++) h->recent[i] = -1; /* keys are never negative */
    }
    size_t guess = 2 * (size_t)(stop - start), with = mode >= CLIPPED ? guess : 0;
    int ok = column_init(&h->tri, 8, mode == KEYS_ONLY ? 0 : guess) & column_init(&h->key, 8, guess) &
             column_init(&h->area, 8, with) & column_init(&h->centroid, 16, with) &
             column_init(&h->shade, SHADE * sizeof(double), mode == TEXTURED ? guess : 0);
    if (ok) {
        Py_BEGIN_ALLOW_THREADS;
        ok = find_hits(AS(double, points), AS(int64_t, faces), start, stop, origin, dims, h);
        Py_END_ALLOW_THREADS;
    }
    release_all(b, arrays);
    if (h->outside >= 0)
        PyErr_Format(PyExc_ValueError, "face %lld lies outside the frame of cells, or is not finite",
                     (long long)h->outside);
    column *cols[5] = {&h->tri, &h->key, &h->area, &h->centroid, &h->shade};
    PyObject *out = finish_columns(cols, mode == TEXTURED ? 5 : 4, ok);
    free(h->recent);
    return out;
}

/* ---------------------------------------------------------------- encode_means */

/* Buckets of [0, 1] for srgb_byte: bucket b holds [b / ENCODE_BUCKETS, (b + 1) / ENCODE_BUCKETS) (x times a power
 * of two is exact, so the bucket of x is exact), and one more holds 1. sRGB rises at most 12.92 x 255 bytes a
 * unit, so a bucket spans at most one threshold or two. */
#define ENCODE_BUCKETS 4096

/* start[b]: how many of the rising thresholds lie at or below bucket b's least value. */
static void bucket_starts(const double *thresholds, int start[ENCODE_BUCKETS + 1]) {
    int count = 0;
    for (int b = 0; b <= ENCODE_BUCKETS; b++) {
        double least = (double)b / ENCODE_BUCKETS;
        while (count < 255 && thresholds[count] <= least) count++;
        start[b] = count;
    }
}

/* The byte of a linear value in [0, 1]: how many of the 255 rising thresholds it reaches (thresholds[b - 1]:
 * the least value whose sRGB byte is b, found from colors.linear_to_srgb, so the bytes are that rule's),
 * counted on from its bucket's start. */
static inline uint8_t srgb_byte(const double *thresholds, const int *start, double x) {
    int count = start[(int)(x * ENCODE_BUCKETS)];
    while (count < 255 && thresholds[count] <= x) count++;
    return (uint8_t)count;
}

/*
 * encode_means(sums (k, 4), weights (k,), thresholds (255,), out (k, 4) uint8): each block of weight > 0 gets
 * the sRGB bytes of its mean linear colour sums / weight (colors.linear_to_rgba_bytes, without its temporary
 * arrays): colour channels through the thresholds, alpha rounded from [0, 1]; NaN reads as 0. Blocks of no
 * weight are left alone.
 */
static PyObject *py_encode_means(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    if (!PyArg_ParseTuple(args, "OOOO", &objs[0], &objs[1], &objs[2], &objs[3])) return NULL;
    static const elem_type types[4] = {F64, F64, F64, U8};
    static const char *const names[4] = {"sums", "weights", "thresholds", "out"};
    buffer b[4];
    if (!get_arrays(objs, b, types, names, 4, 3)) return NULL;
    size_t k;
    int valid = check_rows(&b[0], 4, (size_t)-1, "sums", &k) && check_rows(&b[1], 1, k, "weights", NULL) &&
                check_rows(&b[2], 1, 255, "thresholds", NULL) && check_rows(&b[3], 4, k, "out", NULL);
    const double *thresholds = AS(double, b[2]);
    for (int i = 1; valid && i < 255; i++)
        if (!(thresholds[i - 1] < thresholds[i])) {
            PyErr_Format(PyExc_ValueError, "thresholds must rise (at %d)", i);
            valid = 0;
        }
    if (!valid) {
        release_all(b, 4);
        return NULL;
    }
    const double *sums = AS(double, b[0]), *weights = AS(double, b[1]);
    uint8_t *out = AS(uint8_t, b[3]);
    int start[ENCODE_BUCKETS + 1];
    bucket_starts(thresholds, start);
    Py_BEGIN_ALLOW_THREADS;
    for (size_t j = 0; j < k; j++) {
        double w = weights[j];
        if (!(w > 0)) continue;
        for (int c = 0; c < 4; c++) {
            double x = sums[4 * j + c] / w;
            x = x != x ? 0 : x < 0 ? 0 : x > 1 ? 1 : x;
            out[4 * j + c] = c < 3 ? srgb_byte(thresholds, start, x) : (uint8_t)rint(x * 255.0);
        }
    }
    Py_END_ALLOW_THREADS;
    release_all(b, 4);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- sample_bilinear */

/* sample_bilinear(texels (h, w, 4) uint8, width, height, wrap_u, wrap_v, uv (n, 2) float64, lut (256,) float64,
 * out (n, 4) float64): `sample_view` at every uv, the sampler of every production path. */
static PyObject *py_sample_bilinear(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    long long width, height, wrap_u, wrap_v;
    if (!PyArg_ParseTuple(args, "OLLLLOOO", &objs[0], &width, &height, &wrap_u, &wrap_v, &objs[1], &objs[2], &objs[3]))
        return NULL;
    static const elem_type types[4] = {U8, F64, F64, F64};
    static const char *const names[4] = {"texels", "uv", "lut", "out"};
    buffer b[4];
    if (!get_arrays(objs, b, types, names, 4, 3)) return NULL;
    size_t n;
    if (width < 1 || height < 1 || wrap_u < 0 || wrap_u > 2 || wrap_v < 0 || wrap_v > 2 ||
        (double)b[0].view.len != 4.0 * (double)width * (double)height) {
        PyErr_SetString(PyExc_ValueError, "sample_bilinear needs width x height x 4 texels and wrap modes 0..2");
        release_all(b, 4);
        return NULL;
    }
    if (!check_rows(&b[1], 2, (size_t)-1, "uv", &n) || !check_rows(&b[2], 1, 256, "lut", NULL) ||
        !check_rows(&b[3], 4, n, "out", NULL)) {
        release_all(b, 4);
        return NULL;
    }
    const int64_t zero = 0, w = width, h = height, wu = wrap_u, wv = wrap_v;
    texture_table tt = {AS(uint8_t, b[0]), &zero, &w, &h, &wu, &wv, AS(double, b[2])};
    const double *uv = AS(double, b[1]);
    double *out = AS(double, b[3]);
    Py_BEGIN_ALLOW_THREADS;
    const texture_view view = view_of(&tt, 0);
    for (size_t i = 0; i < n; i++) sample_view(&view, uv[2 * i], uv[2 * i + 1], out + 4 * i);
    Py_END_ALLOW_THREADS;
    release_all(b, 4);
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- surface_measures */

/* surface_measures(points, faces) -> (total area, total extent): the sum of the faces' areas and of their
 * bounding boxes' longest sides; together they bound the cells a surface pass looks at. */

static PyObject *py_surface_measures(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1])) return NULL;
    static const elem_type types[2] = {F64, I64};
    static const char *const names[2] = {"points", "faces"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 2)) return NULL;
    size_t n, m;
    if (!check_rows(&b[0], 3, (size_t)-1, "points", &n) || !check_rows(&b[1], 3, (size_t)-1, "faces", &m) ||
        !check_indices(AS(int64_t, b[1]), 3 * m, (int64_t)n, "faces")) {
        release_all(b, 2);
        return NULL;
    }
    const double *pts = AS(double, b[0]);
    const int64_t *fcs = AS(int64_t, b[1]);
    double total = 0, extent = 0;
    Py_BEGIN_ALLOW_THREADS;
    for (size_t t = 0; t < m; t++) {
        const double *p0 = pts + 3 * fcs[3 * t], *p1 = pts + 3 * fcs[3 * t + 1], *p2 = pts + 3 * fcs[3 * t + 2];
        total += triangle_area(p0, p1, p2);
        double side = 0;
        for (int a = 0; a < 3; a++) side = max2(side, max3(p0[a], p1[a], p2[a]) - min3(p0[a], p1[a], p2[a]));
        extent += side;
    }
    Py_END_ALLOW_THREADS;
    release_all(b, 2);
    return Py_BuildValue("(dd)", total, extent);
}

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

/* ---------------------------------------------------------------- flood_outside */

/*
 * flood_outside(grid (X, Y, Z) uint8, dims) -> int: every empty cell (0) that 6-connected empty cells join
 * to cell (0, 0, 0) becomes 2 ("outside"); returns how many did. Cells that are not 0 or 2 are walls.
 * A scanline fill: runs along z (contiguous in memory) are filled whole, and each run seeds the runs
 * of empty cells beside it in the four neighbouring rows. Memory: the grid and a stack of runs.
 */
/* Runs along a row, eight cells a step where they can: the first cell in [z, end) of r that is not empty
 * (`skip_empty`) or that is empty (`skip_walls`), else end; and the first cell of the run of empty cells that
 * ends just before z, down to `begin` (`empty_before`). */
static inline int has_zero_byte(uint64_t w) {
    return ((w - 0x0101010101010101ULL) & ~w & 0x8080808080808080ULL) != 0;
}

static inline int64_t skip_empty(const uint8_t *r, int64_t z, int64_t end) {
    for (uint64_t w; z + 8 <= end; z += 8) {
        memcpy(&w, r + z, 8);
        if (w) break;
    }
    while (z < end && r[z] == 0) z++;
    return z;
}

static inline int64_t skip_walls(const uint8_t *r, int64_t z, int64_t end) {
    for (uint64_t w; z + 8 <= end; z += 8) {
        memcpy(&w, r + z, 8);
        if (has_zero_byte(w)) break;
    }
    while (z < end && r[z] != 0) z++;
    return z;
}

static inline int64_t empty_before(const uint8_t *r, int64_t z, int64_t begin) {
    for (uint64_t w; z - 8 >= begin; z -= 8) {
        memcpy(&w, r + z - 8, 8);
        if (w) break;
    }
    while (z > begin && r[z - 1] == 0) z--;
    return z;
}

/* Push the start of every run of empty cells of row `row` (flat index of its z = 0) within [z0, z1]. */
static int seed_row(column *s, const uint8_t *g, int64_t row, int64_t z0, int64_t z1) {
    const uint8_t *r = g + row;
    for (int64_t z = skip_walls(r, z0, z1 + 1); z <= z1; z = skip_walls(r, z, z1 + 1)) {
        if (!column_append_i64(s, row + z)) return 0;
        z = skip_empty(r, z, z1 + 1);
    }
    return 1;
}

/* A grid's dims from a tuple of 3 integers, each at least `least` (ValueError `message` otherwise); 0 on error. */
static int parse_grid_dims(PyObject *dims_obj, int64_t least, const char *message, int64_t dims[3]) {
    if (PyTuple_GET_SIZE(dims_obj) != 3) {
        PyErr_SetString(PyExc_ValueError, "dims must be 3 integers");
        return 0;
    }
    for (int a = 0; a < 3; a++) {
        dims[a] = PyLong_AsLongLong(PyTuple_GET_ITEM(dims_obj, a));
        if (dims[a] == -1 && PyErr_Occurred()) return 0;
        if (dims[a] < least) {
            PyErr_SetString(PyExc_ValueError, message);
            return 0;
        }
    }
    return 1;
}

static PyObject *py_flood_outside(PyObject *self, PyObject *args) {
    PyObject *grid_obj, *dims_obj;
    if (!PyArg_ParseTuple(args, "OO!", &grid_obj, &PyTuple_Type, &dims_obj)) return NULL;
    int64_t dims[3];
    if (!parse_grid_dims(dims_obj, 1, "dims must be positive", dims)) return NULL;
    buffer grid;
    if (!get_array(grid_obj, &grid, U8, 1, "grid")) return NULL;
    if ((double)grid.view.len != (double)dims[0] * (double)dims[1] * (double)dims[2]) {
        release(&grid);
        PyErr_SetString(PyExc_ValueError, "flood_outside takes a C-contiguous uint8 grid of the given dims");
        return NULL;
    }
    uint8_t *g = AS(uint8_t, grid);
    const int64_t dy = dims[2], dx = dims[1] * dims[2], nz = dims[2];
    column s; /* flat indices of seed cells: a stack */
    int64_t filled = 0;
    int ok = column_init(&s, sizeof(int64_t), 4096);
    Py_BEGIN_ALLOW_THREADS;
    if (ok && g[0] == 0) ok = column_append_i64(&s, 0);
    while (ok && s.len) {
        int64_t at = ((int64_t *)s.data)[--s.len];
        if (g[at] != 0) continue; /* filled since it was pushed */
        int64_t x = at / dx, y = (at - x * dx) / dy, row = at - at % nz, z0 = at % nz, z1 = z0;
        z0 = empty_before(g + row, z0, 0);
        z1 = skip_empty(g + row, z1 + 1, nz) - 1;
        memset(g + row + z0, 2, (size_t)(z1 - z0 + 1));
        filled += z1 - z0 + 1;
        if (x > 0) ok = ok && seed_row(&s, g, row - dx, z0, z1);
        if (x + 1 < dims[0]) ok = ok && seed_row(&s, g, row + dx, z0, z1);
        if (y > 0) ok = ok && seed_row(&s, g, row - dy, z0, z1);
        if (y + 1 < dims[1]) ok = ok && seed_row(&s, g, row + dy, z0, z1);
    }
    free(s.data);
    Py_END_ALLOW_THREADS;
    release(&grid);
    if (!ok) return PyErr_NoMemory();
    return PyLong_FromLongLong(filled);
}

/* ---------------------------------------------------------------- outside_faces */

/*
 * outside_faces(keys (k,) int64, dims, exposed (k,) uint8 out): flood_outside on a grid of bits, for the
 * blocks' exposed faces. keys: strictly rising row-major keys (x slowest) of the blocks in a box of dims that
 * has an empty cell of margin all round (so cell 0 is outside and every neighbour has a key). Bit 2a of
 * exposed[i]: the neighbour of block i towards -a is outside (6-connected empty cells lead to cell 0), bit
 * 2a + 1: towards +a. Two bits a cell (block, outside) instead of flood_outside's byte: a quarter of the
 * memory, and rows are read 64 cells a step.
 */
typedef struct {
    uint64_t *block, *outside;
} bit_grid;

static inline int bit_at(const uint64_t *bits, int64_t i) { return (int)(bits[i >> 6] >> (i & 63) & 1); }

/* The first cell of [i, end) that is a block or outside (`taken`: 1) or neither (0), else end. */
static int64_t next_cell(const bit_grid *g, int64_t i, int64_t end, int taken) {
    while (i < end) {
        int64_t word = i >> 6;
        uint64_t bits = g->block[word] | g->outside[word];
        if (!taken) bits = ~bits;
        bits >>= (i & 63);
        if (bits) {
            int64_t at = i + __builtin_ctzll(bits);
            return at < end ? at : end;
        }
        i = (word + 1) << 6;
    }
    return end;
}

/* The first cell of the run of free cells (neither a block nor outside) that ends just before i, down to
 * begin. */
static int64_t free_run_start(const bit_grid *g, int64_t i, int64_t begin) {
    while (i > begin) {
        int64_t last = i - 1, word = last >> 6;
        uint64_t taken = (g->block[word] | g->outside[word]) << (63 - (last & 63)); /* cells <= last, at the top */
        if (taken) {
            int64_t at = last - __builtin_clzll(taken) + 1; /* just after the last taken cell */
            return at > begin ? at : begin;
        }
        i = word << 6;
    }
    return begin;
}

static void set_run(uint64_t *bits, int64_t a, int64_t b) { /* cells [a, b] */
    int64_t wa = a >> 6, wb = b >> 6;
    uint64_t first = ~0ULL << (a & 63), last = ~0ULL >> (63 - (b & 63));
    if (wa == wb) {
        bits[wa] |= first & last;
        return;
    }
    bits[wa] |= first;
    for (int64_t w = wa + 1; w < wb; w++) bits[w] = ~0ULL;
    bits[wb] |= last;
}

/* Push the start of every run of free cells of the row starting at flat index `row`, within [z0, z1]. */
static int seed_bits(column *s, const bit_grid *g, int64_t row, int64_t z0, int64_t z1) {
    int64_t end = row + z1 + 1;
    for (int64_t i = next_cell(g, row + z0, end, 0); i < end; i = next_cell(g, i, end, 0)) {
        if (!column_append_i64(s, i)) return 0;
        i = next_cell(g, i, end, 1);
    }
    return 1;
}

static PyObject *py_outside_faces(PyObject *self, PyObject *args) {
    PyObject *keys_obj, *dims_obj, *out_obj;
    if (!PyArg_ParseTuple(args, "OO!O", &keys_obj, &PyTuple_Type, &dims_obj, &out_obj)) return NULL;
    int64_t dims[3];
    if (!parse_grid_dims(dims_obj, 3, "dims must be at least 3 (the blocks and a margin of one cell)", dims))
        return NULL;
    if ((double)dims[0] * (double)dims[1] * (double)dims[2] > 9.0e15) {
        PyErr_SetString(PyExc_ValueError, "the box holds too many cells for a grid of bits");
        return NULL;
    }
    PyObject *objs[2] = {keys_obj, out_obj};
    static const elem_type types[2] = {I64, U8};
    static const char *const names[2] = {"keys", "exposed"};
    buffer b[2];
    if (!get_arrays(objs, b, types, names, 2, 1)) return NULL;
    size_t k = COUNT(int64_t, b[0]);
    const int64_t *keys = AS(int64_t, b[0]);
    const int64_t nz = dims[2], dy = dims[2], dx = dims[1] * dims[2], cells = dims[0] * dx;
    int valid = check_rows(&b[1], 1, k, "exposed", NULL);
    for (size_t i = 0; valid && i < k; i++) { /* rising, and off the margin: every neighbour lies in the box */
        int64_t key = keys[i], x = key / dx, y = key / dy % dims[1], z = key % nz;
        if (key < 0 || key >= cells || (i > 0 && key <= keys[i - 1]) || x < 1 || x > dims[0] - 2 || y < 1 ||
            y > dims[1] - 2 || z < 1 || z > nz - 2) {
            PyErr_Format(PyExc_ValueError, "keys must rise and lie off the box's margin (key %lld at %zu)",
                         (long long)key, i);
            valid = 0;
        }
    }
    if (!valid) {
        release_all(b, 2);
        return NULL;
    }
    uint8_t *exposed = AS(uint8_t, b[1]);
    size_t words = (size_t)((cells + 63) >> 6);
    bit_grid g = {zeroed_map(words * sizeof(uint64_t)), zeroed_map(words * sizeof(uint64_t))};
    column s = {0}; /* flat indices of seed cells: a stack */
    int ok = g.block && g.outside && column_init(&s, sizeof(int64_t), 4096);
    Py_BEGIN_ALLOW_THREADS;
    if (ok) {
        for (size_t i = 0; i < k; i++) g.block[keys[i] >> 6] |= 1ULL << (keys[i] & 63);
        ok = column_append_i64(&s, 0); /* cell 0 lies in the margin */
    }
    while (ok && s.len) {
        int64_t at = ((int64_t *)s.data)[--s.len];
        if (bit_at(g.block, at) || bit_at(g.outside, at)) continue; /* filled since it was pushed */
        int64_t x = at / dx, y = (at - x * dx) / dy, row = at - at % nz;
        int64_t z0 = free_run_start(&g, at, row) - row, z1 = next_cell(&g, at, row + nz, 1) - row - 1;
        set_run(g.outside, row + z0, row + z1);
        if (x > 0) ok = ok && seed_bits(&s, &g, row - dx, z0, z1);
        if (x + 1 < dims[0]) ok = ok && seed_bits(&s, &g, row + dx, z0, z1);
        if (y > 0) ok = ok && seed_bits(&s, &g, row - dy, z0, z1);
        if (y + 1 < dims[1]) ok = ok && seed_bits(&s, &g, row + dy, z0, z1);
    }
    if (ok) {
        const int64_t step[3] = {dx, dy, 1};
        for (size_t i = 0; i < k; i++) {
            uint8_t e = 0;
            for (int a = 0; a < 3; a++) {
                e |= (uint8_t)(bit_at(g.outside, keys[i] - step[a]) << (2 * a));
                e |= (uint8_t)(bit_at(g.outside, keys[i] + step[a]) << (2 * a + 1));
            }
            exposed[i] = e;
        }
    }
    zeroed_unmap(g.block, words * sizeof(uint64_t)), zeroed_unmap(g.outside, words * sizeof(uint64_t)), free(s.data);
    Py_END_ALLOW_THREADS;
    release_all(b, 2);
    if (!ok) return PyErr_NoMemory();
    Py_RETURN_NONE;
}

/* ---------------------------------------------------------------- interior_runs, solid_cells */

/*
 * The cells that a set of cells encloses, found from the cells alone: what flood_outside fills, with memory
 * that grows with the cells, not with their bounding box (a box of 10^9 cells around a shell of 10^6).
 *
 * The cells (k, 3) int64, strictly rising in (x, y, z) order, fall into columns of equal (x, y). Each column
 * splits z into gaps between consecutive cells; the gap below its first cell and the one above its last lead
 * out, and so does every cell of a column without cells. A gap joins the gaps of the four neighbouring
 * columns whose z ranges meet its own (6-connectivity: a face joins (x, y, z) to (x +- 1, y, z) and
 * (x, y +- 1, z)). The enclosed cells are those of the gaps that no chain of joins leads out of
 * (union-find). The gap just below cell i of a column (i not its first) is node i; node k is the outside.
 */
#define COORD_LIMIT ((int64_t)1 << 62) /* |coordinate| below this: z - 1 and z + 1 cannot overflow */

typedef int32_t gap_id; /* a gap's node: half the memory of int64, so more of the forest stays in cache */

static gap_id uf_find(gap_id *parent, gap_id a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]]; /* path halving */
    return a;
}

/* Join the sets of a and b under the later of their roots (the outside, the last node, stays a root): every
 * parent is its node or a later one. */
static void uf_join(gap_id *parent, gap_id a, gap_id b, gap_id outside) {
    a = uf_find(parent, a), b = uf_find(parent, b);
    if (a == b) return;
    if (a == outside || (b != outside && b < a)) parent[b] = a; /* the outside stays a root */
    else parent[a] = b;
}

/* Gap g (0 .. m) of the column of cells [b, b + m): its z range and node. */
static inline void column_gap(const int64_t *cells, int64_t b, int64_t m, int64_t g, int64_t outside, int64_t *lo,
                              int64_t *hi, int64_t *node) {
    *lo = g == 0 ? INT64_MIN : cells[3 * (b + g - 1) + 2] + 1;
    *hi = g == m ? INT64_MAX : cells[3 * (b + g) + 2] - 1;
    *node = g == 0 || g == m ? outside : b + g;
}

/* Join the gaps of two columns whose z ranges meet: both lists rise, so one sweep finds every meeting. */
static void join_columns(const int64_t *cells, gap_id *parent, gap_id outside, int64_t b1, int64_t m1, int64_t b2,
                         int64_t m2) {
    int64_t i = 0, j = 0, lo1, hi1, n1, lo2, hi2, n2;
    column_gap(cells, b1, m1, 0, outside, &lo1, &hi1, &n1);
    column_gap(cells, b2, m2, 0, outside, &lo2, &hi2, &n2);
    for (;;) {
        if (lo1 <= hi1 && lo2 <= hi2 && lo1 <= hi2 && lo2 <= hi1) uf_join(parent, (gap_id)n1, (gap_id)n2, outside);
        int next1 = hi1 <= hi2, next2 = hi2 <= hi1;
        if (next1 && ++i > m1) break;
        if (next2 && ++j > m2) break;
        if (next1) column_gap(cells, b1, m1, i, outside, &lo1, &hi1, &n1);
        if (next2) column_gap(cells, b2, m2, j, outside, &lo2, &hi2, &n2);
    }
}

/* -1, 0 or 1 as column (x, y) of cell a compares with (x + dx, y + dy) of cell b. */
static inline int compare_column(const int64_t *cells, int64_t a, int64_t b, int64_t dx, int64_t dy) {
    int64_t ax = cells[3 * a], ay = cells[3 * a + 1], bx = cells[3 * b] + dx, by = cells[3 * b + 1] + dy;
    return ax < bx ? -1 : ax > bx ? 1 : ay < by ? -1 : ay > by ? 1 : 0;
}

/* Whether cell p (x, y, z) comes before cell c in (x, y, z) order. */
static inline int cell_before(const int64_t *p, const int64_t *c) {
    return p[0] < c[0] || (p[0] == c[0] && (p[1] < c[1] || (p[1] == c[1] && p[2] < c[2])));
}

/* ValueError unless the cells are strictly rising in (x, y, z) order with every coordinate in range. With
 * `start` (room for k + 1), also the first cell of each column of equal (x, y), then k, in the same pass over
 * the cells (which are past the caches' size: each pass costs); `columns` gets their number. */
static int check_rising_cells(const int64_t *cells, size_t k, const char *name, int64_t *start, int64_t *columns) {
    int64_t found = 0;
    for (size_t i = 0; i < k; i++) {
        const int64_t *c = cells + 3 * i;
        for (int a = 0; a < 3; a++)
            if (c[a] <= -COORD_LIMIT || c[a] >= COORD_LIMIT) {
                PyErr_Format(PyExc_ValueError, "%s row %zu holds %lld, outside +-2^62", name, i, (long long)c[a]);
                return 0;
            }
        if (i > 0 && !cell_before(c - 3, c)) {
            PyErr_Format(PyExc_ValueError, "%s must rise strictly in (x, y, z) order; row %zu does not", name, i);
            return 0;
        }
        if (start && (i == 0 || c[0] != c[-3] || c[1] != c[-2])) start[found++] = (int64_t)i;
    }
    if (start) start[found] = (int64_t)k, *columns = found;
    return 1;
}

static PyObject *py_interior_runs(PyObject *self, PyObject *args) {
    PyObject *cells_obj;
    if (!PyArg_ParseTuple(args, "O", &cells_obj)) return NULL;
    buffer b;
    size_t k;
    if (!get_array(cells_obj, &b, I64, 0, "cells")) return NULL;
    if (!check_rows(&b, 3, (size_t)-1, "cells", &k)) {
        release(&b);
        return NULL;
    }
    if (k >= (size_t)INT32_MAX) { /* 48 GB of cells: past any machine this runs on, and past a gap_id */
        release(&b);
        PyErr_Format(PyExc_ValueError, "interior_runs takes fewer than 2^31 - 1 cells, not %zu", k);
        return NULL;
    }
    const int64_t *cells = AS(int64_t, b);
    const int64_t n = (int64_t)k, outside = n;
    int64_t *start = malloc(((size_t)n + 1) * sizeof(int64_t)); /* first cell of each column, and n */
    int64_t columns = 0;
    if (!start) {
        release(&b);
        return PyErr_NoMemory();
    }
    if (!check_rising_cells(cells, k, "cells", start, &columns)) {
        free(start);
        release(&b);
        return NULL;
    }
    gap_id *parent = malloc(((size_t)n + 1) * sizeof(gap_id));
    column runs = {0};
    int ok = parent && column_init(&runs, 4 * sizeof(int64_t), 64);
    Py_BEGIN_ALLOW_THREADS;
    if (ok) {
        for (int64_t i = 0; i <= n; i++) parent[i] = (gap_id)i;
        int64_t plus_x = 0, minus_x = 0; /* columns (x + 1, y) and (x - 1, y): both only move forward */
        for (int64_t c = 0; c < columns; c++) {
            int64_t b0 = start[c], m = start[c + 1] - b0;
            while (plus_x < columns && compare_column(cells, start[plus_x], b0, 1, 0) < 0) plus_x++;
            while (minus_x < columns && compare_column(cells, start[minus_x], b0, -1, 0) < 0) minus_x++;
            int has_px = plus_x < columns && compare_column(cells, start[plus_x], b0, 1, 0) == 0;
            int has_mx = minus_x < columns && compare_column(cells, start[minus_x], b0, -1, 0) == 0;
            int has_py = c + 1 < columns && compare_column(cells, start[c + 1], b0, 0, 1) == 0;
            int has_my = c > 0 && compare_column(cells, start[c - 1], b0, 0, -1) == 0;
            if (!(has_px && has_mx && has_py && has_my)) /* a neighbour column without cells: all of it is out */
                for (int64_t g = 1; g < m; g++) uf_join(parent, (gap_id)(b0 + g), (gap_id)outside, (gap_id)outside);
            if (has_px) join_columns(cells, parent, (gap_id)outside, b0, m, start[plus_x], start[plus_x + 1] - start[plus_x]);
            if (has_py) join_columns(cells, parent, (gap_id)outside, b0, m, start[c + 1], start[c + 2] - start[c + 1]);
        }
        /* Every node's parent is the node or a later one (uf_join makes the later root the parent), so one
         * sweep from the end points each node at its root: no chains to chase, in memory order, below. */
        for (int64_t i = n; i >= 0; i--) parent[i] = parent[parent[i]];
        const gap_id out_root = parent[outside];
        for (int64_t c = 0; c < columns && ok; c++)
            for (int64_t g = 1, b0 = start[c], m = start[c + 1] - b0; g < m && ok; g++) {
                int64_t lo = cells[3 * (b0 + g - 1) + 2] + 1, hi = cells[3 * (b0 + g) + 2] - 1;
                if (lo > hi || parent[b0 + g] == out_root) continue;
                if (!(ok = column_reserve(&runs, 1))) break;
                int64_t *r = (int64_t *)runs.data + 4 * runs.len++;
                r[0] = cells[3 * b0], r[1] = cells[3 * b0 + 1], r[2] = lo, r[3] = hi;
            }
    }
    Py_END_ALLOW_THREADS;
    free(parent), free(start);
    release(&b);
    if (!ok) {
        if (runs.data) free(runs.data);
        return PyErr_NoMemory();
    }
    return column_finish(&runs);
}

/* solid_cells(cells (k, 3) int64, runs (r, 4) int64, out (k + cells of the runs, 3) int64): the cells and the
 * cells of the runs (x, y, z_first, z_last), merged in (x, y, z) order; both rise, and no run meets a cell. */
static PyObject *py_solid_cells(PyObject *self, PyObject *args) {
    PyObject *objs[3];
    if (!PyArg_ParseTuple(args, "OOO", &objs[0], &objs[1], &objs[2])) return NULL;
    static const elem_type types[3] = {I64, I64, I64};
    static const char *const names[3] = {"cells", "runs", "out"};
    buffer b[3];
    if (!get_arrays(objs, b, types, names, 3, 2)) return NULL;
    size_t k, r, total;
    int valid = check_rows(&b[0], 3, (size_t)-1, "cells", &k) && check_rows(&b[1], 4, (size_t)-1, "runs", &r) &&
                check_rows(&b[2], 3, (size_t)-1, "out", &total) && check_rising_cells(AS(int64_t, b[0]), k, "cells", NULL, NULL);
    const int64_t *runs = AS(int64_t, b[1]);
    double want = (double)k;
    for (size_t i = 0; valid && i < r; i++) {
        const int64_t *q = runs + 4 * i;
        if (q[0] <= -COORD_LIMIT || q[0] >= COORD_LIMIT || q[1] <= -COORD_LIMIT || q[1] >= COORD_LIMIT ||
            q[2] <= -COORD_LIMIT || q[3] >= COORD_LIMIT || q[2] > q[3]) {
            PyErr_Format(PyExc_ValueError, "runs row %zu is not a run (x, y, z_first <= z_last) within +-2^62", i);
            valid = 0;
        }
        want += (double)(q[3] - q[2]) + 1;
    }
    if (valid && want != (double)total) {
        PyErr_Format(PyExc_ValueError, "out has %zu rows; the cells and runs make %.0f", total, want);
        valid = 0;
    }
    if (!valid) {
        release_all(b, 3);
        return NULL;
    }
    const int64_t *cells = AS(int64_t, b[0]);
    int64_t *out = AS(int64_t, b[2]);
    size_t i = 0, j = 0, o = 0;
    int rising = 1;
    Py_BEGIN_ALLOW_THREADS;
    while (i < k || j < r) {
        const int64_t *c = i < k ? cells + 3 * i : NULL, *q = j < r ? runs + 4 * j : NULL;
        int run_first = q && (!c || cell_before(q, c)); /* a run's first cell: (x, y, z_first) */
        if (run_first) {
            for (int64_t z = q[2]; z <= q[3]; z++, o++) out[3 * o] = q[0], out[3 * o + 1] = q[1], out[3 * o + 2] = z;
            j++;
        } else {
            out[3 * o] = c[0], out[3 * o + 1] = c[1], out[3 * o + 2] = c[2], o++;
            i++;
        }
    }
    for (size_t a = 1; a < o && rising; a++) /* a run that overlaps a cell or another run shows here */
        rising = cell_before(out + 3 * (a - 1), out + 3 * a);
    Py_END_ALLOW_THREADS;
    release_all(b, 3);
    if (!rising) {
        PyErr_SetString(PyExc_ValueError, "a run meets a cell or another run: the merge does not rise");
        return NULL;
    }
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
    return at < 0 ? 0 : (at >= sc->side ? sc->side - 1 : (int)at);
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

/* ---------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"surface_hits", py_surface_hits, METH_VARARGS,
     "surface_hits(points, faces, start, stop, origin, dims, mode[, table]) -> (tri, key, area, centroid[, shade]) "
     "buffers; mode 0 keys only (some repeats dropped), 1 pieces, 2 clipped pieces, 3 clipped and shaded by the "
     "texture table (face_material, uv, skip, base, texels, offset, width, height, wrap_u, wrap_v, lut)"},
    {"sort_keys", py_sort_keys, METH_VARARGS, "sort_keys(values, out): out = np.sort(values) of int64 (radix)"},
    {"rank_keys", py_rank_keys, METH_VARARGS,
     "rank_keys(keys, unique_out, inverse_out, first_out) -> k: np.unique's values and inverse, first positions"},
    {"piece_samples", py_piece_samples, METH_VARARGS,
     "piece_samples(points, faces, tri, block, cells, spacing) -> (piece, bary, weight) buffers"},
    {"accumulate_plain", py_accumulate_plain, METH_VARARGS,
     "accumulate_plain(tri, block, area, centroid, face_material, faces, base, skip, vertex_colors, use, sums, "
     "weights, first_block)"},
    {"surface_measures", py_surface_measures, METH_VARARGS, "surface_measures(points, faces) -> (area, extent)"},
    {"drop_repeats", py_drop_repeats, METH_VARARGS,
     "drop_repeats(values) -> count: values[:count] holds the first of each run of equal neighbours, in place"},
    {"edge_sums", py_edge_sums, METH_VARARGS,
     "edge_sums(faces) -> (forward, reversed): hash sums mod 2^64 of the directed edges and of the reversed ones"},
    {"sample_bilinear", py_sample_bilinear, METH_VARARGS,
     "sample_bilinear(texels, width, height, wrap_u, wrap_v, uv, lut, out): bilinear samples in linear light"},
    {"unpack_keys", py_unpack_keys, METH_VARARGS, "unpack_keys(keys, origin, dims, out): (n, 3) cells into out"},
    {"accumulate_textured", py_accumulate_textured, METH_VARARGS,
     "accumulate_textured(points, faces, tri, cells, block, face_material, uv, skip, base, texels, offset, width, "
     "height, wrap_u, wrap_v, lut, vertex_colors, use, shaded, sums, weights, spacing, block_lo, block_hi, "
     "first_block)"},
    {"encode_means", py_encode_means, METH_VARARGS,
     "encode_means(sums, weights, thresholds, out): sRGB bytes of sums / weights where weights > 0"},
    {"outside_faces", py_outside_faces, METH_VARARGS,
     "outside_faces(keys, dims, exposed_out): the blocks' faces towards the outside, from a flood on bits"},
    {"join", py_join, METH_VARARGS, "join(first, rest) -> first, with the memory of the blocks in rest appended"},
    {"group_by", py_group_by, METH_VARARGS, "group_by(group, start_out, order_out): a counting sort"},
    {"piece_visibility", py_piece_visibility, METH_VARARGS,
     "piece_visibility(points, faces, tri, area, centroid, cells, exposed, order, start, visible, block_lo, block_hi)"},
    {"flood_outside", py_flood_outside, METH_VARARGS,
     "flood_outside(grid_u8, dims) -> int: empty cells (0) joined to cell (0, 0, 0) become 2; their count"},
    {"interior_runs", py_interior_runs, METH_VARARGS,
     "interior_runs(cells) -> runs buffer: the enclosed empty cells as (x, y, z_first, z_last) rows, rising"},
    {"solid_cells", py_solid_cells, METH_VARARGS,
     "solid_cells(cells, runs, out): the cells and the runs' cells merged into out, in (x, y, z) order"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels", "Compiled voxelization loops.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) {
    for (int i = 0; i < 256; i++) ALPHA[i] = i / 255.0;
    return owned_ready() ? PyModule_Create(&module) : NULL;
}
