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

/* One job a file, compiled as one unit in this order (each file uses what the ones before it define), so
 * every helper stays static and inlined as before the split: the same machine code, the same results. */
#include "_kernels_geometry.h"
#include "_kernels_colors.c"
#include "_kernels_surface.c"
#include "_kernels_keys.c"
#include "_kernels_fill.c"
#include "_kernels_visibility.c"

#if defined(__GLIBC__)
#include <malloc.h>
#endif

/* fixed_mmap_threshold(bytes) -> bool: glibc's malloc serves every block of `bytes` or more by a mapping of its
 * own, given back when freed, and stops raising that threshold as blocks are freed (its default: up to 32 MiB).
 * With a raised threshold the blocks that worker threads freed stayed in the threads' arenas: the dragon at
 * 1024 peaked at 462 MiB on one thread and 676 MiB on sixteen, 438 and 458 MiB with 1 MiB fixed. False where
 * the C library is not glibc (nothing changes). */
static PyObject *py_fixed_mmap_threshold(PyObject *self, PyObject *args) {
    Py_ssize_t bytes;
    if (!PyArg_ParseTuple(args, "n", &bytes)) return NULL;
    if (bytes < 4096 || bytes > ((Py_ssize_t)32 << 20)) { /* glibc's own most, on 64 bits: 32 MiB */
        PyErr_SetString(PyExc_ValueError, "the threshold must lie in 4 KiB .. 32 MiB");
        return NULL;
    }
#if defined(__GLIBC__) && defined(M_MMAP_THRESHOLD)
    return PyBool_FromLong(mallopt(M_MMAP_THRESHOLD, (int)bytes) == 1);
#else
    Py_RETURN_FALSE;
#endif
}

/* ---------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"surface_hits", py_surface_hits, METH_VARARGS,
     "surface_hits(points, faces, start, stop, origin, dims, mode[, table]) -> (tri, key, area, centroid[, shade]) "
     "buffers; mode 0 keys only (some repeats dropped), 1 pieces, 2 clipped pieces, 3 clipped and shaded by the "
     "texture table (face_material, uv, skip, base, texels, offset, width, height, wrap_u, wrap_v, lut)"},
    {"sort_keys", py_sort_keys, METH_VARARGS, "sort_keys(values, out[, threads[, grain]]): out = np.sort(values) of int64 (radix), on threads of at least "
     "`grain` keys each"},
    {"order_keys", py_order_keys, METH_VARARGS,
     "order_keys(values, order_out[, threads[, grain]]): order = np.argsort(values, kind='stable') of int64 (radix)"},
    {"rank_keys", py_rank_keys, METH_VARARGS,
     "rank_keys(keys, unique_out, inverse_out, first_out[, threads[, grain]]) -> k: np.unique's values and "
     "inverse, first positions"},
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
    {"unpack_keys", py_unpack_keys, METH_VARARGS, "unpack_keys(keys, origin, dims, out[, threads[, grain]]): (n, 3) cells into out"},
    {"accumulate_textured", py_accumulate_textured, METH_VARARGS,
     "accumulate_textured(points, faces, tri, cells, block, table, vertex_colors, use, shaded, sums, weights, "
     "spacing, block_lo, block_hi, first_block); table: texture_table's tuple of 11 arrays"},
    {"encode_means", py_encode_means, METH_VARARGS,
     "encode_means(sums, weights, thresholds, out): sRGB bytes of sums / weights where weights > 0"},
    {"outside_faces", py_outside_faces, METH_VARARGS,
     "outside_faces(keys, dims, exposed_out[, threads]): the blocks' faces towards the outside, from a flood on "
     "bits (the flood on one thread, the rest on `threads`)"},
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
    {"fixed_mmap_threshold", py_fixed_mmap_threshold, METH_VARARGS,
     "fixed_mmap_threshold(bytes) -> bool: glibc maps every block of `bytes` or more on its own, returned when freed"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernels", "Compiled voxelization loops.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) {
    for (int i = 0; i < 256; i++) ALPHA[i] = i / 255.0;
    return owned_ready() ? PyModule_Create(&module) : NULL;
}
