/*
 * Block colours: stratified samples of a piece, the colour sums of plain and textured pieces, the
 * bilinear texture sampler and its exact mean over a piece (shade_piece, which the surface pass uses too),
 * and the sRGB encoding of the means.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */

#define SHADE 5 /* a shaded piece's doubles: its area, then area x tint x the texture's mean (RGBA) */
typedef struct shade_source shade_source;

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
    /* A face whose uvs span no area maps each piece onto a segment, where a piece's texel polygon has only the
     * rounding's area: judged once for the face, so a tiny piece (whose own test that noise can pass) is
     * sampled as the rest of its face is. */
    const double du1 = (u1 - u0) * (double)view.width, du2 = (u2 - u0) * (double)view.width;
    const double dv1 = (v1 - v0) * (double)view.height, dv2 = (v2 - v0) * (double)view.height;
    const double spread = fabs(du1) + fabs(du2) + fabs(dv1) + fabs(dv2);
    if (!(fabs(du1 * dv2 - du2 * dv1) > 1e-9 * spread * spread)) {
        out[0] = -1;
        return;
    }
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

/* One call of accumulate_textured, its arguments checked: built once, then summed (`sum_textured`). */
typedef struct {
    const double *points, *vertex_colors, *shaded; /* vertex_colors: NULL without; shaded: NULL, shaded here */
    const int64_t *faces, *tri, *cells, *block;
    const uint8_t *use;                             /* NULL: every piece */
    double *sums, *weights;
    size_t pieces;
    shade_source source;
    double spacing;
    int64_t block_lo, block_hi, first_block;
} textured_call;

/* accumulate_textured's work, without the GIL; 0 when out of memory. */
static int sum_textured(const textured_call *call) {
    const double *pts = call->points, *vc = call->vertex_colors, *shaded = call->shaded, spacing = call->spacing;
    const int64_t *fcs = call->faces, *tris = call->tri, *cells = call->cells, *blocks = call->block;
    const int64_t block_lo = call->block_lo, block_hi = call->block_hi, first_block = call->first_block;
    const uint8_t *use = call->use;
    double *sums = call->sums, *weights = call->weights;
    const shade_source src = call->source;
    const size_t h = call->pieces;
    const int with_vc = vc != NULL;
    int ok = 1;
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
    return ok;
}

/*
 * accumulate_textured(points, faces, tri, cells, block, table, vertex_colors, use, shaded, sums (out),
 * weights (out), spacing, block_lo, block_hi, first_block): each textured piece's area x colour into its
 * block's sums, for the pieces of blocks block_lo .. block_hi - 1. table: the tuple of TABLE_ARRAYS arrays
 * that kernels.texture_table makes (face_material .. lut). use: (h,) 0 skips a piece, or empty: all. shaded:
 * (h, SHADE) each piece's `shade_piece` from the surface pass (the same table), or empty: shaded here. With
 * vertex colours every piece is sampled. cells: (k, 3) each block's cell, which a piece is clipped to again
 * where it is shaded or sampled here. The sums' row r is block first_block + r (as in accumulate_plain), and
 * every block of the range has a row.
 */
static PyObject *py_accumulate_textured(PyObject *self, PyObject *args) {
    enum { N = 5 + TABLE_ARRAYS + 5 };
    PyObject *objs[N], *table_obj;
    double spacing;
    long long block_lo, block_hi; /* only the pieces of blocks in [block_lo, block_hi): one thread's share */
    long long first_block;        /* the block of the sums' and weights' first row */
    if (!PyArg_ParseTuple(args, "OOOOOO!OOOOOdLLL", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &PyTuple_Type,
                          &table_obj, &objs[16], &objs[17], &objs[18], &objs[19], &objs[20], &spacing, &block_lo,
                          &block_hi, &first_block))
        return NULL;
    if (PyTuple_GET_SIZE(table_obj) != TABLE_ARRAYS) {
        PyErr_SetString(PyExc_ValueError, "the texture table is a tuple of 11 arrays");
        return NULL;
    }
    for (int i = 0; i < TABLE_ARRAYS; i++) objs[5 + i] = PyTuple_GET_ITEM(table_obj, i);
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
    const textured_call call = {
        .points = AS(double, b[0]), .vertex_colors = n_vc ? AS(double, *vc_b) : NULL,
        .shaded = n_shaded ? AS(double, *shaded_b) : NULL, .faces = AS(int64_t, b[1]), .tri = AS(int64_t, b[2]),
        .cells = AS(int64_t, b[3]), .block = AS(int64_t, b[4]), .use = n_use ? AS(uint8_t, *use_b) : NULL,
        .sums = AS(double, b[19]), .weights = AS(double, b[20]), .pieces = h,
        .source = source_of(table, AS(int64_t, b[1])), .spacing = spacing, .block_lo = block_lo,
        .block_hi = block_hi, .first_block = first_block};
    int ok;
    Py_BEGIN_ALLOW_THREADS;
    ok = sum_textured(&call);
    Py_END_ALLOW_THREADS;
    release_all(b, N);
    if (!ok) return PyErr_NoMemory();
    Py_RETURN_NONE;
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
