"""The compiled OBJ parser (voxelize_cli._parsers.parse_obj, behind io/obj.py).

Three oracles: hand-computed meshes; Python's own float() and int() for every number; and the pure-Python
reader voxelize used before (tests/oracles/obj_python.py), which must give the same `SourceMesh`, the same
warnings and the same errors on every shared model and on generated OBJ text.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles.obj_python import read_obj as python_read_obj

from voxelize_cli import _parsers
from voxelize_cli.errors import ParseError, VoxelizeWarning
from voxelize_cli.io.companions import ModelFiles
from voxelize_cli.io.obj import read_obj
from voxelize_cli.options import LoadOptions

OPTIONS = LoadOptions()
#: generated files per run (more for a longer search: VOXELIZE_OBJ_EXAMPLES=5000)
EXAMPLES = int(os.environ.get("VOXELIZE_OBJ_EXAMPLES", "400"))


def outcome(reader, path: Path):
    """What a reader makes of a file: ("mesh", mesh, warnings) or ("error", message, warnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = ("mesh", reader(path, ModelFiles(path, OPTIONS)))
        except ParseError as err:
            result = ("error", str(err))
    return (*result, [str(w.message) for w in caught if issubclass(w.category, VoxelizeWarning)])


def reading(path: Path) -> tuple[Path, ModelFiles]:
    """A reader's arguments for `path`."""
    return path, ModelFiles(path, OPTIONS)


def assert_same_mesh(a, b):
    for name in ("vertices", "faces", "uv", "vertex_colors", "face_material"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)  # NaN-aware, bit-exact otherwise
    assert len(a.materials) == len(b.materials)
    for m, n in zip(a.materials, b.materials):
        assert (m.name, m.wrap, m.texture_path) == (n.name, n.wrap, n.texture_path)
        np.testing.assert_array_equal(m.base_color, n.base_color)
        assert (m.texture is None) == (n.texture is None)
        if m.texture is not None:
            np.testing.assert_array_equal(m.texture, n.texture)


def assert_agrees_with_python_reader(path: Path):
    new, old = outcome(read_obj, path), outcome(python_read_obj, path)
    assert new[0] == old[0], (new[1], old[1])
    if new[0] == "mesh":
        assert_same_mesh(new[1], old[1])
    else:
        assert new[1] == old[1]
    assert new[2] == old[2]


def write(tmp_path: Path, text: str, name: str = "m.obj") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return path


# ---------------------------------------------------------------- hand-computed


def test_unwelds_by_position_uv_and_material_in_order_of_first_use(tmp_path):
    text = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
            "vt 0 0\nvt 1 0\nvt 1 1\n"
            "f 1/1 2/2 3/3\n"
            "f -4 -2 -1\n"        # relative to the 4 vertices so far: v1 v3 v4, no uv
            "usemtl red\n"
            "f 1/1 2/2 3/3\n")    # the same corners in another material: new vertices
    mesh = read_obj(*reading(write(tmp_path, text)))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    np.testing.assert_array_equal(mesh.vertices, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [1, 1, 0], [0, 1, 0],
                                                  [0, 0, 0], [1, 0, 0], [1, 1, 0]])
    # OBJ v is flipped to image convention; corners without a vt get (0, 0) before the flip
    np.testing.assert_array_equal(mesh.uv, [[0, 1], [1, 1], [1, 0], [0, 1], [0, 1], [0, 1], [0, 1], [1, 1], [1, 0]])
    np.testing.assert_array_equal(mesh.face_material, [0, 0, 1])
    assert [m.name for m in mesh.materials] == ["", "red"]


def test_quads_and_ngons_keep_the_file_order(tmp_path):
    # a triangle, a unit square (2 triangles), a regular pentagon (3), a triangle: 7 triangles in face order
    pent = "".join(f"v {np.cos(a):.6f} {np.sin(a):.6f} 5\n" for a in np.linspace(0, 2 * np.pi, 6)[:5])
    text = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n" + pent +
            "f 1 2 3\nf 1 2 3 4\nf 5 6 7 8 9\nf 2 3 4\n")
    mesh = read_obj(*reading(write(tmp_path, text)))
    assert len(mesh.faces) == 7
    z = mesh.vertices[mesh.faces][:, :, 2]
    np.testing.assert_array_equal(z.max(axis=1), [0, 0, 0, 5, 5, 5, 0])
    assert_agrees_with_python_reader(tmp_path / "m.obj")


def test_vertex_colours_default_to_white_and_alpha_is_ignored(tmp_path):
    text = "v 0 0 0\nv 1 0 0 1 0 0\nv 0 1 0 0 0 1 0.5\nf 1 2 3\n"
    mesh = read_obj(*reading(write(tmp_path, text)))
    np.testing.assert_array_equal(mesh.vertex_colors, [[1, 1, 1, 1], [1, 0, 0, 1], [0, 0, 1, 1]])


def test_numbers_are_read_as_python_reads_them(tmp_path):
    tokens = ["0", "-0", "1.5", "-.25", "+3.", "1e3", "1E-3", "2.5e+2", "0.30000000000000004", "123456789012345678901",
              "1e400", "-1e400", "4.9e-324", "1e-400", "inf", "-Infinity", "1_000.5", "000123.000", "9007199254740993",
              "0.1234567890123456789012", "1" + "0" * 30, "0." + "0" * 30 + "1", "\u0663.5"]
    lines = "".join(f"v {tokens[i]} {tokens[(i + 1) % len(tokens)]} {tokens[(i + 2) % len(tokens)]}\n"
                    for i in range(len(tokens)))
    n = len(tokens)
    faces = "".join(f"f {i + 1} {(i + 1) % n + 1} {(i + 2) % n + 1}\n" for i in range(n))
    data = (lines + faces).encode("utf-8")
    result = _parsers.parse_obj(data, 10)
    assert result[0] is None
    positions = np.frombuffer(result[4][0], dtype=np.float64).reshape(-1, 3)
    expected = [[float(tokens[(i + k) % n]) for k in range(3)] for i in range(n)]
    np.testing.assert_array_equal(positions, expected)
    assert np.signbit(positions[1, 0])  # "-0" is -0.0


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, width=64),
       st.sampled_from(["{!r}", "{:.6f}", "{:.8f}", "{:e}", "{:.17g}", "{:.3E}", "{:.0f}"]))
def test_fast_float_path_is_correctly_rounded(value, form):
    token = form.format(value)
    data = f"v {token} {token} {token}\nf 1 1 1\n".encode()
    result = _parsers.parse_obj(data, 10)
    assert result[0] is None
    got = np.frombuffer(result[4][0], dtype=np.float64)[0]
    assert got == float(token) or (np.isnan(got) and np.isnan(float(token)))
    assert np.signbit(got) == np.signbit(float(token))


def test_skipped_faces_are_warned_about_then_counted(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n" + "f 1 2\n" * 150
    with pytest.warns(VoxelizeWarning) as caught:
        read_obj(*reading(write(tmp_path, text)))
    messages = [str(w.message) for w in caught]
    assert messages[0] == "line 5: a face with 2 corner(s) was skipped"
    assert messages[99] == "line 104: a face with 2 corner(s) was skipped"
    assert messages[100] == "50 more faces with fewer than 3 corners were skipped"
    assert len(messages) == 101


# ---------------------------------------------------------------- errors, each with its line


@pytest.mark.parametrize("body, message", [
    ("v 1 2\n", "m.obj:1: a 'v' line has 2 numbers (expected 3 or 4 or 6 or 7)"),
    ("v 1 2 3 4 5\n", "m.obj:1: a 'v' line has 5 numbers (expected 3 or 4 or 6 or 7)"),
    ("v 1 2 3\nvt 1 2 3 4\n", "m.obj:2: a 'vt' line has 4 numbers (expected 1 or 2 or 3)"),
    ("v 1 2 3\nv 1 2 x3 \n", "m.obj:2: cannot read the numbers of this 'v' line: '1 2 x3'"),
    ("v 1 2 3\nvt 0.5 1e\n", "m.obj:2: cannot read the numbers of this 'vt' line: '0.5 1e'"),
    ("v 1 2 3\nf 1 1 a/2\n", "m.obj:2: cannot read the face corner 'a/2'"),
    ("v 1 2 3\nf 1 1 1/b\n", "m.obj:2: cannot read the face corner '1/b'"),
    ("v 1 2 3\nf 1 1 0\n", "m.obj:2: vertex index 0 is not valid (OBJ indices start at 1)"),
    ("v 1 2 3\nvt 0 0\nf 1/1 1/0 1/1\n", "m.obj:3: texture coordinate index 0 is not valid (OBJ indices start at 1)"),
    ("v 1 2 3\nf 1 1 99999999999999999999\n",
     "m.obj:2: vertex index 99999999999999999999 is far beyond any real model; the file is corrupt"),
    ("v 1 2 3\nf 1 1 -4611686018427387905\n",
     "m.obj:2: vertex index -4611686018427387905 is far beyond any real model; the file is corrupt"),
    ("v 1 2 3\nv 1 2 3\nf 1 2 3\n", "m.obj:3: a face refers to vertex 3 (counting from 1) but only 2 are defined; "
                                    "the file is corrupt, re-export it"),
    ("v 1 2 3\nf 1 1 -2\n", "m.obj:2: a face refers to vertex 0 (counting from 1) but only 1 are defined; "
                            "the file is corrupt, re-export it"),
    ("v 1 2 3\nvt 0 0\nf 1/1 1/1 1/2\n", "m.obj:3: a face refers to texture coordinate 2 (counting from 1) but only "
                                         "1 are defined; the file is corrupt, re-export it"),
    ("v 1 \\\n2\n", "m.obj:2: a 'v' line has 2 numbers (expected 3 or 4 or 6 or 7)"),
    ("v 1 2 3\r\nv 1\rv 1 2 3\n", "m.obj:2: a 'v' line has 1 numbers (expected 3 or 4 or 6 or 7)"),
    ("v 1 2 3\n# f 1 1 9\nv 1 2 3 # 4\nf 1 \\\n 2 \\\n 9\n",
     "m.obj:6: a face refers to vertex 9 (counting from 1) but only 2 are defined; the file is corrupt, re-export it"),
])
def test_errors_name_the_line(tmp_path, body, message):
    path = write(tmp_path, body)
    with pytest.raises(ParseError) as err:
        read_obj(*reading(path))
    assert str(err.value) == f"{path.parent / message}"
    assert_agrees_with_python_reader(path)


def test_parser_checks_its_arguments():
    with pytest.raises(TypeError):
        _parsers.parse_obj("v 1 2 3", 10)  # text, not bytes
    with pytest.raises(ValueError):
        _parsers.parse_obj(b"v 1 2 3", -1)


# ---------------------------------------------------------------- the old reader as the oracle


def test_every_shared_obj_reads_as_the_python_reader_read_it(models):
    paths = sorted(models.rglob("*.obj"))
    assert len(paths) >= 12
    for path in paths:
        assert_agrees_with_python_reader(path)


NUMBERS = st.one_of(
    st.integers(-1000, 1000).map(str),
    st.floats(-1e6, 1e6, allow_nan=False).map(lambda x: f"{x:.6f}"),
    st.floats(allow_nan=False, allow_infinity=True).map(repr),
    st.sampled_from(["nan", "-0", "1e-5", ".5", "5.", "1_0", "x", "1e", "", "0x10"]),
)
SPACE = st.sampled_from([" ", "  ", "\t", " \x0c", "\u00a0", " \x1f"])
INDEX = st.integers(-12, 12).map(str) | st.sampled_from(["", "a", "+2", "99999999999999999999999"])


@st.composite
def corner(draw):
    form = draw(st.sampled_from(["{v}", "{v}/{t}", "{v}//{n}", "{v}/{t}/{n}", "{v}/", "{v}/{t}/{n}/x"]))
    return form.format(v=draw(INDEX), t=draw(INDEX), n=draw(INDEX))


@st.composite
def obj_line(draw):
    sp = draw(SPACE)
    kind = draw(st.sampled_from(["v3", "v3", "v6", "v4", "v7", "vt", "f", "f", "f", "usemtl", "mtllib", "junk", "blank",
                                 "comment", "vbad"]))
    if kind.startswith("v") and kind[1:].isdigit():
        return "v" + sp + sp.join(draw(st.lists(NUMBERS, min_size=int(kind[1]), max_size=int(kind[1]))))
    if kind == "vbad":
        return "v" + sp + sp.join(draw(st.lists(NUMBERS, min_size=0, max_size=9)))
    if kind == "vt":
        return "vt" + sp + sp.join(draw(st.lists(NUMBERS, min_size=1, max_size=3)))
    if kind == "f":
        return "f" + sp + sp.join(draw(st.lists(corner(), min_size=2, max_size=7)))
    if kind == "usemtl":
        return "usemtl" + sp + draw(st.sampled_from(["a", "b", "b ", "c d", ""]))
    if kind == "mtllib":
        return "mtllib" + sp + draw(st.sampled_from(["none.mtl", "x.mtl y.mtl", ""]))
    if kind == "junk":
        return draw(st.sampled_from(["vn 0 0 1", "g group", "o thing", "s 1", "l 1 2", "vp 1", "F 1 2 3", "V 1 2 3"]))
    if kind == "comment":
        return "# " + draw(st.sampled_from(["f 1 2 3", "v 1", "usemtl z"]))
    return draw(st.sampled_from(["", " ", "\t"]))


@st.composite
def obj_text(draw):
    # mostly valid geometry first, so that many files parse; then anything
    n = draw(st.integers(3, 8))
    head = [f"v {i % 3} {i // 3} {i * 0.5}" for i in range(n)] + [f"vt {i * 0.25} {1 - i * 0.125}" for i in range(4)]
    lines = head + draw(st.lists(obj_line(), max_size=25))
    ends = draw(st.sampled_from(["\n", "\r\n", "\r", "mixed"]))
    out = []
    for i, line in enumerate(lines):
        if draw(st.integers(0, 20)) == 0:
            line += draw(st.sampled_from([" \\", "\\"]))  # a continuation
        if draw(st.integers(0, 15)) == 0:
            line += " # comment f 1 2 3"
        out.append(line + (["\n", "\r\n", "\r"][i % 3] if ends == "mixed" else ends))
    return "".join(out)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(text=obj_text())
def test_generated_obj_text_reads_as_the_python_reader_read_it(tmp_path, text):
    assert_agrees_with_python_reader(write(tmp_path, text))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_arbitrary_bytes_read_as_the_python_reader_read_them(tmp_path, data):
    path = tmp_path / "b.obj"
    path.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n" + data + b"\nf 1 2 3\n")
    assert_agrees_with_python_reader(path)


def parsed(data: bytes, threads: int, min_chunk: int = 1) -> tuple:
    """parse_obj's answer with its buffers as bytes, comparable with ==."""
    result = _parsers.parse_obj(data, 10, threads, min_chunk)
    if result[0] is not None:
        return result
    return (*result[:4], [bytes(b) for b in result[4]], *result[5:])


@settings(max_examples=EXAMPLES, deadline=None)
@given(text=obj_text(), threads=st.integers(2, 5))
def test_chunks_in_threads_parse_as_one_pass(text, threads):
    # min_chunk=1 cuts even tiny files into as many chunks as there are lines that do not continue
    data = text.encode("utf-8")
    assert parsed(data, threads) == parsed(data, 1)


def test_chunks_carry_materials_relative_indices_and_line_numbers():
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 1\nusemtl a\n"
    body = "f 1/1 2/2 3/1\n" * 50 + "f -3/-2 -2/-1 -1/-1\n" * 50 + "v 5 5 5\nf -1 -2 -3\nusemtl b\nf 1 2 3\n" * 20
    data = (head + body + "f 1 2 99\n").encode()
    one, four = parsed(data, 1), parsed(data, 4)
    assert four == one and one[0][0] == "range" and one[0][1] == data.count(b"\n")
    ok = (head + body).encode()
    assert parsed(ok, 4) == parsed(ok, 1)


@pytest.mark.parametrize("threads", [2, 3, 64])
def test_columns_made_by_a_later_chunk_fill_the_earlier_ones(threads):
    # colours and texture coordinates first appear halfway: the chunks before made no such column, and their
    # rows read white and NO_TEXTURE (`pass` reads the same lines in one pass); four chunks a thread
    plain = "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\nf -1 -2 -3\n" * 40
    late = "v 0 0 1 0.5 0.25 0.125\nvt 0.5 0.5\nusemtl m\n" + "f 1/1 2/1 4/1\nf -1/-1 -2/-1 -3/-1\n" * 40
    data = (plain + late + plain.replace("v 0 ", "v 2 ")).encode()
    one, many = parsed(data, 1), parsed(data, threads)
    assert one[0] is None and many == one
    colors = np.frombuffer(one[4][1], np.float64).reshape(-1, 3)
    assert colors[:3].tolist() == [[1.0] * 3] * 3 and colors[3].tolist() == [0.5, 0.25, 0.125]
    materials = np.frombuffer(one[4][5], np.int32)
    assert one[5][materials[0]] == b"" and one[5][materials[-1]] == b"m"  # the later `plain` keeps material m


# ---------------------------------------------------------------- polygons


@st.composite
def polygon_batch(draw):
    """k-gons of every kind: convex and not, planar and warped, in any plane, either winding, degenerate."""
    k = draw(st.integers(5, 8))
    m = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=(m, k)), axis=1)
    radius = np.where(rng.random((m, 1)) < 0.5, 1.0, rng.uniform(0.3, 1.5, size=(m, k)))
    z = np.where(rng.random((m, 1)) < 0.5, 0.0, rng.normal(size=(m, k)) * 0.2)
    pts = np.stack([radius * np.cos(angles), radius * np.sin(angles), z], axis=2)
    if draw(st.booleans()):
        pts = np.round(pts * 4) / 4  # collinear and repeated corners
    axes = draw(st.permutations([0, 1, 2]))
    pts = pts[:, :, axes] * draw(st.sampled_from([1e-6, 1.0, 1e6]))
    winding = draw(st.sampled_from(["as drawn", "reversed", "mixed"]))
    if winding == "reversed":
        pts = pts[:, ::-1]
    elif winding == "mixed":  # both windings in one batch
        pts = np.where((rng.random(m) < 0.5)[:, None, None], pts[:, ::-1], pts)
    if draw(st.booleans()):
        pts[0] = pts[0, :1]  # a polygon with no area
    return pts.reshape(-1, 3), np.arange(m * k).reshape(m, k)


@settings(max_examples=EXAMPLES, deadline=None)
@given(batch=polygon_batch())
def test_batched_polygons_triangulate_as_one_by_one(batch):
    from voxelize_cli.io.triangulate import triangulate_polygon, triangulate_polygons

    positions, polygons = batch
    want = np.concatenate([triangulate_polygon(positions, p) for p in polygons])  # mapbox-earcut, one each
    np.testing.assert_array_equal(triangulate_polygons(positions, polygons), want)


def test_regular_polygons_take_the_batched_path():
    from voxelize_cli.io import triangulate

    k = 6
    angles = np.linspace(0, 2 * np.pi, k + 1)[:k]
    positions = np.c_[np.cos(angles), np.sin(angles), np.zeros(k)]
    got = triangulate.triangulate_polygons(positions, np.arange(k)[None])
    # earcut's ears of a convex hexagon linked forward: from the last corner on, each next one
    assert got.tolist() == [[4, 5, 0], [4, 0, 1], [4, 1, 2], [4, 2, 3]]
    assert got.tolist() == triangulate.triangulate_polygon(positions, np.arange(k)).tolist()


def huge_face(tmp_path, n: int, star: bool) -> Path:
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    radius = np.where(np.arange(n) % 2, 1.0, 0.5) if star else np.ones(n)
    lines = [f"v {r * np.cos(a):.7f} {r * np.sin(a):.7f} 0\n" for r, a in zip(radius, angles)]
    return write(tmp_path, "".join(lines) + "f " + " ".join(map(str, range(1, n + 1))) + "\n", "big.obj")


def test_a_huge_convex_face_is_a_fan(tmp_path):
    started = time.process_time()
    mesh = read_obj(*reading(huge_face(tmp_path, 150_000, star=False)))
    assert len(mesh.faces) == 149_998 and (mesh.faces[:, 0] == mesh.faces[0, 0]).all()
    t = mesh.triangles
    area = 0.5 * np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])[:, 2].sum()
    assert area == pytest.approx(np.pi, rel=1e-6)  # the circle, counter-clockwise: every triangle faces +z
    assert time.process_time() - started < 30  # ear clipping it took minutes at a million corners


def test_a_huge_concave_face_is_refused_in_one_line(tmp_path):
    with pytest.raises(ParseError, match="a concave face with 150,000 corners: voxelize ear-clips faces of up to "
                                         "100,000 corners"):
        read_obj(*reading(huge_face(tmp_path, 150_000, star=True)))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from([b"mtllib", b" ", b"\t", b"\n", b"\r\n", b"\r", b"\\", b"a.mtl", b"b c.mtl", b"#",
                                 b"v 1 2 3", b"f 1 2 x", b"xmtllib", b"mtllib\n", b"\xff", b"\xc2\xa0"]),
                max_size=24))
def test_the_libraries_bundled_are_the_libraries_the_parser_reads(parts):
    # obj_libraries walks the lines as parse_obj does; where parse_obj stops at a bad line, the libraries it
    # names are the first of obj_libraries' (which reads on: a file that fails needs no more)
    from voxelize_cli import _parsers

    data = b"".join(parts)
    for cap in (0, 1, 2, 64):
        read = [raw for _, raw in _parsers.parse_obj(data, cap)[3]][:cap]
        bundled = _parsers.obj_libraries(data, cap)
        assert bundled[:len(read)] == read and len(bundled) <= cap
        if _parsers.parse_obj(data, cap)[0] is None:
            assert bundled == read
