"""The binary PLY fast path against trimesh's reader, and its fall-backs."""

from __future__ import annotations

import numpy as np
import pytest

from voxelize_cli import load
from voxelize_cli.colors import rgba_bytes_to_linear
from voxelize_cli.errors import InputError
from voxelize_cli.io.ply import _fast_read

VERTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64)
FACES = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2]], np.int64)


def binary_ply(order="<", colors=None, counts=None, extra_vertex=(), count_type="uchar", index_type="int"):
    """A binary PLY written by hand from VERTS and FACES (optionally uchar RGB colours, odd face sizes)."""
    fmt = {"<": "binary_little_endian", ">": "binary_big_endian"}[order]
    props = [("x", "f4"), ("y", "f4"), ("z", "f4"), *extra_vertex]
    if colors is not None:
        props += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    names = {"f4": "float", "u1": "uchar", "f8": "double"}
    header = [f"format {fmt} 1.0", f"element vertex {len(VERTS)}"]
    header += [f"property {names[k]} {n}" for n, k in props]
    header += [f"element face {len(FACES)}", f"property list {count_type} {index_type} vertex_indices", "end_header"]
    vt = np.dtype([(n, order + k) for n, k in props])
    rows = np.zeros(len(VERTS), vt)
    for i, a in enumerate("xyz"):
        rows[a] = VERTS[:, i]
    if colors is not None:
        for i, c in enumerate(("red", "green", "blue")):
            rows[c] = colors[:, i]
    ct = {"uchar": "u1", "int": "i4"}[count_type]
    it = {"int": "i4", "uint": "u4", "ushort": "u2"}[index_type]
    ft = np.dtype([("n", order + ct), ("i", order + it, 3)])
    frows = np.zeros(len(FACES), ft)
    frows["n"] = 3 if counts is None else counts
    frows["i"] = FACES
    return ("ply\n" + "\n".join(header) + "\n").encode() + rows.tobytes() + frows.tobytes()


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("types", [("uchar", "int"), ("int", "uint"), ("uchar", "ushort")])
def test_binary_triangles_read_exactly(tmp_path, order, types):
    path = tmp_path / "m.ply"
    path.write_bytes(binary_ply(order, count_type=types[0], index_type=types[1],
                                extra_vertex=[("nx", "f4"), ("quality", "f8")]))
    mesh = load(path)
    np.testing.assert_array_equal(mesh.vertices, VERTS)
    np.testing.assert_array_equal(mesh.faces, FACES)
    assert mesh.vertex_colors is None


def test_vertex_colours_are_srgb_bytes_made_linear(tmp_path):
    colors = np.array([[255, 0, 0], [0, 128, 0], [0, 0, 255], [10, 20, 30]], np.uint8)
    path = tmp_path / "c.ply"
    path.write_bytes(binary_ply(colors=colors))
    mesh = load(path)
    rgba = np.column_stack([colors, np.full(4, 255, np.uint8)])
    np.testing.assert_allclose(mesh.vertex_colors, rgba_bytes_to_linear(rgba))
    # the same file through trimesh gives the same mesh
    from voxelize_cli.io.trimesh_read import read_with_trimesh
    other = read_with_trimesh(path.read_bytes(), "ply")
    np.testing.assert_array_equal(other.vertices, mesh.vertices)
    np.testing.assert_allclose(other.vertex_colors, mesh.vertex_colors)


def test_polygons_go_to_the_general_reader_and_ascii_triangles_are_read_here(tmp_path):
    quads = binary_ply(counts=[3, 4, 3])  # a 4 in the count column: not a triangle mesh
    assert _fast_read(quads) is None
    ascii_ply = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                 b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    mesh = _fast_read(ascii_ply)  # ASCII triangles: the compiled line reader (tests/test_stl_ascii_ply.py)
    assert mesh is not None and mesh.faces.tolist() == [[0, 1, 2]]
    path = tmp_path / "a.ply"
    path.write_bytes(ascii_ply)
    assert len(load(path).faces) == 1


def test_truncated_binary_file_is_a_clear_error(tmp_path):
    path = tmp_path / "t.ply"
    path.write_bytes(binary_ply()[:-7])
    with pytest.raises(InputError, match="t.ply"):
        load(path)


def test_not_a_ply_file(tmp_path):
    path = tmp_path / "n.ply"
    path.write_bytes(b"solid cube\n")
    with pytest.raises(InputError, match="not a PLY file"):
        load(path)
