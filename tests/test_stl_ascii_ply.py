"""STL (binary, ASCII) and ASCII PLY read without trimesh, checked against trimesh (the oracle) and by hand."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from voxelize_cli import load
from voxelize_cli.errors import EmptyMeshError, ParseError
from voxelize_cli.io import ply as ply_read
from voxelize_cli.io.companions import ModelFiles
from voxelize_cli.io.trimesh_read import read_with_trimesh
from voxelize_cli.options import LoadOptions


def by_trimesh(path):
    return read_with_trimesh(path.read_bytes(), path.suffix[1:])


def assert_same(ours, theirs):
    np.testing.assert_array_equal(ours.vertices, theirs.vertices)
    np.testing.assert_array_equal(ours.faces, theirs.faces)
    if theirs.vertex_colors is None:
        assert ours.vertex_colors is None
    else:
        np.testing.assert_array_equal(ours.vertex_colors, theirs.vertex_colors)


def random_mesh(seed: int, n: int = 40) -> trimesh.Trimesh:
    rng = np.random.default_rng(seed)
    vertices = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-3, 4)
    faces = rng.integers(0, n, size=(2 * n, 3))
    return trimesh.Trimesh(vertices, faces, process=False)


# ---------------------------------------------------------------- STL


def test_binary_stl_by_hand(tmp_path):
    header = b"solid but really binary".ljust(80, b" ")  # many exporters start binary headers with 'solid'
    facet = struct.pack("<3f9fH", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 7)
    (tmp_path / "t.stl").write_bytes(header + struct.pack("<I", 1) + facet)
    mesh = load(tmp_path / "t.stl")
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])
    assert mesh.vertex_colors is None and mesh.uv is None


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("ascii", [False, True])
def test_stl_reads_as_trimesh_reads_it(tmp_path, seed, ascii):
    mesh = random_mesh(seed)
    path = tmp_path / "m.stl"
    path.write_bytes(trimesh.exchange.stl.export_stl_ascii(mesh).encode() if ascii
                     else trimesh.exchange.stl.export_stl(mesh))
    assert_same(load(path), by_trimesh(path))


def test_ascii_stl_with_several_solids_and_any_case(tmp_path):
    text = ("solid a\nfacet normal 0 0 1\nouter loop\nVERTEX 0 0 0\nvertex 1 0 0\nVertex 0 1 0\nendloop\nendfacet\n"
            "endsolid a\nsolid b\r\n facet normal 0 0 1\r\n  outer loop\r\n   vertex 0 0 1e1\r\n   vertex 1.5 0 1e1\r\n"
            "   vertex 0 -2 10\r\n  endloop\r\n endfacet\r\nendsolid b\r\n")
    (tmp_path / "s.stl").write_text(text)
    mesh = load(tmp_path / "s.stl")
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 10], [1.5, 0, 10],
                                                  [0, -2, 10]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [3, 4, 5]])


@pytest.mark.parametrize("content, words", [
    (b"solid x\nvertex 0 0 0\nvertex 1 0\nvertex 0 1 0\nendsolid\n", "t.stl:3: a 'vertex' line"),
    (b"solid x\nvertex 0 0 0\nvertex 1 0 zero\nvertex 0 1 0\nendsolid\n", "t.stl:3: a 'vertex' line"),
    (b"solid x\nvertex 0 0 0\nvertex 1 0 0\nendsolid\n", "2 vertices, not a multiple of 3"),
    (b"\x00" * 80 + struct.pack("<I", 2) + b"\x00" * 50, "not an STL file"),  # one facet short
    (b"\x00" * 40, "not an STL file"),
])
def test_bad_stl_is_a_one_line_error(tmp_path, content, words):
    (tmp_path / "t.stl").write_bytes(content)
    with pytest.raises(ParseError) as err:
        load(tmp_path / "t.stl")
    assert words in str(err.value) and "\n" not in str(err.value)


def test_an_empty_binary_stl_has_no_triangles(tmp_path):
    (tmp_path / "e.stl").write_bytes(b"\x00" * 80 + struct.pack("<I", 0))
    with pytest.raises(EmptyMeshError):
        load(tmp_path / "e.stl")


# ---------------------------------------------------------------- ASCII PLY


def ascii_ply(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None, kind: str = "float",
              number=repr) -> bytes:
    props = "".join(f"property {kind} {a}\n" for a in "xyz")
    if colors is not None:
        props += "".join(f"property uchar {c}\n" for c in ("red", "green", "blue", "alpha")[:colors.shape[1]])
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\n{props}element face {len(faces)}\n"
            "property list uchar int vertex_indices\nend_header\n")
    rows = [" ".join([number(float(x)) for x in v] + ([str(int(c)) for c in colors[i]] if colors is not None else []))
            for i, v in enumerate(vertices)]
    return (head + "\n".join(rows) + "\n" + "".join(f"{len(f)} {' '.join(map(str, f))}\n" for f in faces)).encode()


def test_ascii_ply_by_hand(tmp_path):
    # 0.1 as a float property is the float32 nearest 0.1, as trimesh casts it
    data = ascii_ply(np.array([[0.1, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]),
                     np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]]))
    (tmp_path / "a.ply").write_bytes(data)
    mesh = ply_read._fast_read(data)
    assert mesh is not None  # the compiled path, not trimesh
    np.testing.assert_array_equal(mesh.vertices, [[np.float32(0.1), 0, 0], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])
    np.testing.assert_array_equal(mesh.vertex_colors, [[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]])
    assert_same(load(tmp_path / "a.ply"), by_trimesh(tmp_path / "a.ply"))


def test_the_shared_ascii_ply_reads_as_trimesh_reads_it(models):
    path = models / "stanford_dragon" / "dragon_vrip_res4.ply"
    assert ply_read._fast_read(path.read_bytes()) is not None
    assert_same(load(path), by_trimesh(path))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10**6), kind=st.sampled_from(["float", "double"]),
       number=st.sampled_from([repr, "{:.6f}".format, "{:.3e}".format, "{:.9g}".format]),
       channels=st.sampled_from([0, 3, 4]))
def test_ascii_ply_reads_as_trimesh_reads_it(tmp_path, seed, kind, number, channels):
    mesh = random_mesh(seed, 30)
    rng = np.random.default_rng(seed)
    colors = rng.integers(0, 256, size=(30, channels)) if channels else None
    (tmp_path / "r.ply").write_bytes(ascii_ply(mesh.vertices, mesh.faces, colors, kind, number))
    assert_same(load(tmp_path / "r.ply"), by_trimesh(tmp_path / "r.ply"))


def test_a_short_ascii_ply_is_an_error_not_a_smaller_mesh():
    # a face fewer than the header declares (trimesh read such a file as if whole: issue 30)
    data = ascii_ply(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float), np.array([[0, 1, 2], [0, 2, 3]]))
    with pytest.raises(ParseError, match="truncated"):
        ply_read._fast_read(data[:-8])


@pytest.mark.parametrize("change", ["quads", "blank line", "nan", "fraction index"])
def test_unusual_ascii_ply_goes_to_trimesh(tmp_path, change):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2, 3]]) if change == "quads" else np.array([[0, 1, 2], [0, 2, 3]])
    data = ascii_ply(vertices, faces)
    if change == "blank line":
        data = data.replace(b"end_header\n", b"end_header\n\n")
    elif change == "nan":
        data = data.replace(b"1.0 1.0 0.0", b"1.0 nan 0.0")
    elif change == "fraction index":
        data = data.replace(b"3 0 2 3", b"3 0 2.5 3")
    assert ply_read._fast_read(data) is None
    (tmp_path / "u.ply").write_bytes(data)
    # the reader itself (load would also refuse the NaN)
    try:
        theirs = by_trimesh(tmp_path / "u.ply")
    except ParseError:
        with pytest.raises(ParseError):
            ply_read.read_ply(tmp_path / "u.ply", ModelFiles(tmp_path / "u.ply", LoadOptions()))
        return
    assert_same(ply_read.read_ply(tmp_path / "u.ply", ModelFiles(tmp_path / "u.ply", LoadOptions())), theirs)
