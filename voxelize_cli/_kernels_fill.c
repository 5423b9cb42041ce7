/*
 * Solid mode's fill: the flood of the outside, the blocks' outside faces, the enclosed runs of
 * cells and their merge with the surface.
 *
 * Part of the _kernels module, built as one unit with the others: _kernels.c includes it (see there).
 */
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

/* outside_faces' work before and after the flood, in ranges of the blocks on threads: the keys checked, the
 * blocks marked, each block's exposed faces read off the flooded grid. */
typedef struct {
    const int64_t *keys;
    size_t k, ranges;
    const int64_t *dims;
    bit_grid *g;
    uint8_t *exposed;
    size_t *bad; /* ranges: the first key out of order or on the margin, or k */
} outside_job;

#define OUTSIDE_KEYS_PER_RANGE 65536

static inline size_t outside_range(const outside_job *j, size_t r) {
    return (size_t)((unsigned __int128)j->k * r / j->ranges);
}

static void check_outside_keys(void *context, size_t r) {
    outside_job *j = (outside_job *)context;
    const int64_t *keys = j->keys, *dims = j->dims;
    const int64_t nz = dims[2], dy = dims[2], dx = dims[1] * dims[2], cells = dims[0] * dx;
    j->bad[r] = j->k;
    for (size_t i = outside_range(j, r); i < outside_range(j, r + 1); i++) {
        int64_t key = keys[i], x = key / dx, y = key / dy % dims[1], z = key % nz;
        if (key < 0 || key >= cells || (i > 0 && key <= keys[i - 1]) || x < 1 || x > dims[0] - 2 || y < 1 ||
            y > dims[1] - 2 || z < 1 || z > nz - 2) {
            j->bad[r] = i;
            return;
        }
    }
}

static void mark_blocks(void *context, size_t r) { /* words shared by two ranges: atomic */
    outside_job *j = (outside_job *)context;
    for (size_t i = outside_range(j, r); i < outside_range(j, r + 1); i++)
        __atomic_fetch_or(&j->g->block[j->keys[i] >> 6], 1ULL << (j->keys[i] & 63), __ATOMIC_RELAXED);
}

static void read_exposed(void *context, size_t r) {
    outside_job *j = (outside_job *)context;
    const int64_t step[3] = {j->dims[1] * j->dims[2], j->dims[2], 1};
    const uint64_t *outside = j->g->outside;
    for (size_t i = outside_range(j, r); i < outside_range(j, r + 1); i++) {
        uint8_t e = 0;
        for (int a = 0; a < 3; a++) {
            e |= (uint8_t)(bit_at(outside, j->keys[i] - step[a]) << (2 * a));
            e |= (uint8_t)(bit_at(outside, j->keys[i] + step[a]) << (2 * a + 1));
        }
        j->exposed[i] = e;
    }
}

static PyObject *py_outside_faces(PyObject *self, PyObject *args) {
    PyObject *keys_obj, *dims_obj, *out_obj;
    int threads = 1;
    if (!PyArg_ParseTuple(args, "OO!O|i", &keys_obj, &PyTuple_Type, &dims_obj, &out_obj, &threads) ||
        !check_threads(threads, 1, "outside_faces"))
        return NULL;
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
    if (!check_rows(&b[1], 1, k, "exposed", NULL)) {
        release_all(b, 2);
        return NULL;
    }
    threads = threads_for(k, threads, OUTSIDE_KEYS_PER_RANGE);
    size_t bad[MAX_THREADS];
    bit_grid g = {NULL, NULL};
    outside_job j = {keys, k, (size_t)threads, dims, &g, AS(uint8_t, b[1]), bad};
    Py_BEGIN_ALLOW_THREADS; /* rising, and off the margin: every neighbour lies in the box */
    run_tasks(check_outside_keys, &j, j.ranges, threads);
    Py_END_ALLOW_THREADS;
    for (size_t r = 0; r < j.ranges; r++)
        if (bad[r] < k) {
            PyErr_Format(PyExc_ValueError, "keys must rise and lie off the box's margin (key %lld at %zu)",
                         (long long)keys[bad[r]], bad[r]);
            release_all(b, 2);
            return NULL;
        }
    size_t words = (size_t)((cells + 63) >> 6);
    g.block = zeroed_map(words * sizeof(uint64_t)), g.outside = zeroed_map(words * sizeof(uint64_t));
    column s = {0}; /* flat indices of seed cells: a stack */
    int ok = g.block && g.outside && column_init(&s, sizeof(int64_t), 4096);
    Py_BEGIN_ALLOW_THREADS;
    if (ok) {
        run_tasks(mark_blocks, &j, j.ranges, threads);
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
    if (ok) run_tasks(read_exposed, &j, j.ranges, threads);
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
