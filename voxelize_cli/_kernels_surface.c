/*
 * The surface pass: the (triangle, cell) pairs that meet, each clipped piece's area and centroid
 * (and its shade), and the measures that bound the work.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */
/* What surface_hits records of each (triangle, cell) pair that meet; TEXTURED: CLIPPED and each piece's share
 * of its texture (`shade_piece`, with the sampler below). */
enum { KEYS_ONLY = 0, PIECES = 1, CLIPPED = 2, TEXTURED = 3 };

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
