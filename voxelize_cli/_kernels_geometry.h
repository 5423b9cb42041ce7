/*
 * Geometry in grid units that the kernels share: triangle/cell overlap, clipping to a cell, areas,
 * cell keys in a frame, and the checks of faces, slices and frames.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */
#ifndef VOXELIZE_KERNELS_GEOMETRY_H
#define VOXELIZE_KERNELS_GEOMETRY_H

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

#endif
