/*
 * Compiled text-format parsers (and `format_rows`, text lines from numbers, for the writers). `parse_obj` reads a Wavefront OBJ file's geometry in one pass over its
 * bytes (the MTL libraries, textures and triangulation stay in Python: voxelize_cli/io/obj.py).
 *
 * It reproduces the Python reader it replaces, statement for statement: universal newlines, `\`
 * continuation lines, `#` comments, Python's whitespace (str.split() with no argument, so also
 * \x1c-\x1f and the Unicode spaces in their UTF-8 form), numbers as Python's float() and int() read
 * them (a strict fast path, correctly rounded; anything else goes to float()/int() themselves), negative
 * indices relative to the vertices defined so far, and forward references checked once the file is read.
 * Corners are unwelded into one output vertex per distinct (position, texture coordinate, material), in
 * order of first use, with a hash table instead of a sort.
 */
#include "_common.h"

#include <math.h>
#include <pthread.h>

/* One job a file, compiled as one unit in this order (each uses what the ones before it define), so every
 * helper stays static and inlined as before the split. */
#include "_parsers_text.h"
#include "_parsers_obj.c"
#include "_parsers_rows.c"
#include "_parsers_format.c"

/* ---------------------------------------------------------------- module */

static PyMethodDef methods[] = {
    {"parse_obj", py_parse_obj, METH_VARARGS,
     "parse_obj(data: bytes, max_libraries, threads=1, min_chunk=1 MiB) -> (error, skipped_count, skipped, "
     "libraries) or (None, skipped_count, skipped, libraries, columns, materials, has_colors)"},
    {"obj_libraries", py_obj_libraries, METH_VARARGS,
     "obj_libraries(data: bytes, max_libraries) -> [name: bytes, ...], the MTL libraries parse_obj names"},
    {"ascii_rows", py_ascii_rows, METH_VARARGS,
     "ascii_rows(data, offset, rows, width) -> ((rows, width) float64 block, offset after) or None"},
    {"stl_vertices", py_stl_vertices, METH_VARARGS,
     "stl_vertices(data) -> ((n, 3) float64 block, n) or (bad line, None)"},
    {"format_rows", py_format_rows, METH_VARARGS,
     "format_rows(values (n, c) float64 or int64, line_format[, threads]) -> bytes: each row as "
     "line_format % tuple(row) and a newline (numpy's savetxt), on threads"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_parsers", "Compiled text-format parsers.", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__parsers(void) { return owned_ready() ? PyModule_Create(&module) : NULL; }
