"""Every thread count gives the same bytes: the compiled stages that cut their work for threads, by hand and
as properties (hypothesis) against their one-thread results, with the grain (the least work a thread takes)
at 1 so that small inputs are cut as big ones are; and whole conversions at 1, 2, 3 and 7 threads."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli import _meshing

THREADS = (2, 3, 7, 16)


def faces_at(cells: np.ndarray, colors: np.ndarray, merge: bool, threads: int, grain: int = 1) -> tuple[bytes, ...]:
    return tuple(bytes(b) for b in _meshing.block_faces(cells, colors, merge, 0.5, threads, grain))


def test_a_slab_of_blocks_meshes_alike_on_threads():
    # a 5 x 4 x 3 box of one colour but for one block: greedy gives each side one rectangle, the odd block
    # splitting the sides it touches; by hand, 6 rectangles for the box and the odd block's own faces
    cells = np.array([(x, y, z) for x in range(5) for y in range(4) for z in range(3)], np.int64)
    colors = np.zeros(len(cells), np.uint32)
    positions, dirs, _ = faces_at(cells, colors, True, 1)
    assert sorted(np.frombuffer(dirs, np.uint8)) == [0, 1, 2, 3, 4, 5]  # six sides, one rectangle each
    colors[0] = 7  # the corner block (0, 0, 0) in another colour: each of its 3 exposed faces is its own quad,
    _, dirs, _ = faces_at(cells, colors, True, 1)  # and each of the 3 sides it is on becomes 2 rectangles
    assert len(dirs) == 6 + 3 + 3
    for threads in THREADS:
        assert faces_at(cells, colors, True, threads) == faces_at(cells, colors, True, 1)
        assert faces_at(cells, colors, False, threads) == faces_at(cells, colors, False, 1)


@settings(max_examples=150, deadline=None)
@given(st.sets(st.tuples(st.integers(-3, 3), st.integers(-2, 2), st.integers(-3, 3)), min_size=1, max_size=120),
       st.data())
def test_block_faces_are_the_same_on_any_number_of_threads(cells, data):
    cells = np.array(sorted(cells), np.int64)  # surface mode gives cells in (x, y, z) order; any order works
    if data.draw(st.booleans()):
        cells = cells[np.array(data.draw(st.permutations(range(len(cells)))))]
    colors = np.array(data.draw(st.lists(st.integers(0, 2), min_size=len(cells), max_size=len(cells))), np.uint32)
    merge = data.draw(st.booleans())
    one = faces_at(cells, colors, merge, 1)
    for threads in THREADS:
        assert faces_at(cells, colors, merge, threads) == one


@settings(max_examples=150, deadline=None)
@given(st.sets(st.tuples(st.integers(-3, 3), st.integers(-2, 2), st.integers(-3, 3)), min_size=1, max_size=150))
def test_watertight_faces_are_the_same_on_any_number_of_threads(cells):
    cells = np.array(sorted(cells), np.int64)  # in (x, y, z) order, as the modes give them
    one = [bytes(b) for b in _meshing.watertight_faces(cells, 1)]
    for threads in THREADS:
        assert [bytes(b) for b in _meshing.watertight_faces(cells, threads, 1)] == one


def test_watertight_faces_by_hand_on_threads():
    # two blocks that touch along an edge only, and a third far along x: three cubes' faces (18 quads); the
    # edge's two blocks get a vertex each at either end of it (the sheets), so 8 + 8 + 8 points
    cells = np.array([[0, 0, 0], [1, 1, 0], [5, 0, 0]], np.int64)
    for threads in (1, *THREADS):
        points, quads, dirs, _, contact = (np.frombuffer(b, dtype) for b, dtype in
                                           zip(_meshing.watertight_faces(cells, threads, 1),
                                               (np.int64, np.int64, np.int64, np.int64, np.uint8)))
        assert len(quads) == 18 * 4 and len(points) == 24 * 3
        assert np.count_nonzero(contact) == 4  # the four faces along the shared edge
    unsorted = cells[::-1].copy()  # out of x order: one thread, the same as without threads
    assert [bytes(b) for b in _meshing.watertight_faces(unsorted, 4, 1)] == \
        [bytes(b) for b in _meshing.watertight_faces(unsorted)]


def weld_at(positions, keys, order, threads: int, grain: int = 1) -> tuple[np.ndarray, np.ndarray]:
    first, triangles = _meshing.weld_quads(positions, keys, order, threads, grain)
    return np.frombuffer(first, np.int64), np.frombuffer(triangles, np.uint32)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)), min_size=4, max_size=200),
       st.data())
def test_weld_quads_is_the_same_on_any_number_of_threads(points, data):
    q = len(points) // 4
    positions = np.array(points[:4 * q], np.uint32).reshape(-1, 3)
    keys = np.array(data.draw(st.lists(st.integers(0, 1), min_size=q, max_size=q)), np.uint32)
    some = data.draw(st.permutations(range(q)))[:data.draw(st.integers(1, q))]
    order = np.array(some, np.int64) if data.draw(st.booleans()) else np.zeros(0, np.int64)
    first, triangles = weld_at(positions, keys, order, 1)
    for threads in (*THREADS, 32):  # consecutive ranges up to 16 threads, parts from 17
        f, t = weld_at(positions, keys, order, threads)
        assert f.tolist() == first.tolist() and t.tolist() == triangles.tolist()


#: float32 values whose bits the weld tells apart where their values do not (0.0 and -0.0) or never compare
#: as floats (NaN): two or three threads skip a range whose bounds a vertex lies outside, as floats
SPECIAL_FLOATS = np.array([0.0, -0.0, 1.0, -1.0, 2.5, np.inf, -np.inf, np.nan], np.float32).view(np.uint32).tolist()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(*[st.sampled_from(SPECIAL_FLOATS)] * 3), min_size=8, max_size=160), st.integers(2, 5))
def test_weld_quads_on_threads_compares_bits_not_values(points, threads):
    q = len(points) // 4
    positions = np.array(points[:4 * q], np.uint32).reshape(-1, 3)
    keys = np.zeros(q, np.uint32)
    first, triangles = weld_at(positions, keys, np.zeros(0, np.int64), threads)
    rows = [tuple(row) for row in positions.tolist()]
    expected = [i for i, row in enumerate(rows) if row not in rows[:i]]  # by hand: first occurrences as bits
    assert first.tolist() == expected
    corner = [4 * quad + c for quad in range(q) for c in (0, 1, 2, 0, 2, 3)]
    assert [rows[first[v]] for v in triangles] == [rows[c] for c in corner]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2), st.sampled_from([0, 7, 2**31])), max_size=200),
       st.sampled_from((1, *THREADS)))
def test_number_rows_numbers_equal_rows_by_first_occurrence(rows, threads):
    table = np.array(rows, np.uint32).reshape(-1, 3)
    ids = np.empty(len(table), np.uint32)
    (first,) = _meshing.number_rows(table, ids, threads, 1)
    seen: dict = {}
    expected = [seen.setdefault(row, len(seen)) for row in rows]  # by hand: the number of its first occurrence
    assert ids.tolist() == expected
    assert np.frombuffer(first, np.int64).tolist() == [rows.index(row) for row in seen]


def test_number_rows_checks_what_it_is_given():
    rows = np.zeros((4, 3), np.uint32)
    for args, words in [((rows, np.empty(3, np.uint32)), "ids must have 4 rows"),
                        ((rows.astype(np.float32), np.empty(4, np.uint32)), "rows must hold uint32"),
                        ((rows, rows[:, 0]), "C-contiguous"), ((rows, np.empty(4, np.uint32), 0), "threads"),
                        ((np.zeros((4, 2), np.uint32), np.empty(4, np.uint32)), "rows of 3")]:
        with pytest.raises(ValueError, match=words):
            _meshing.number_rows(*args)


def test_weld_of_shared_corners_by_hand_on_threads():
    # four unit quads in a row along x, all of one key: 10 distinct corners (5 x 2), numbered as first met
    quads = [[(x, 0, 0), (x + 1, 0, 0), (x + 1, 1, 0), (x, 1, 0)] for x in range(4)]
    positions = np.array(quads, np.uint32).reshape(-1, 3)
    keys = np.zeros(4, np.uint32)
    for threads in (1, *THREADS):
        first, triangles = weld_at(positions, keys, np.zeros(0, np.int64), threads)
        assert first.tolist() == [0, 1, 2, 3, 5, 6, 9, 10, 13, 14]
        assert triangles.reshape(-1, 3)[2:4].tolist() == [[1, 4, 5], [1, 5, 2]]  # quad 1: corners 1, 4, 5, 2


@pytest.mark.parametrize("call", [
    lambda: _meshing.block_faces(np.zeros((1, 3), np.int64), np.zeros(1, np.uint32), True, 0.5, 0),
    lambda: _meshing.block_faces(np.zeros((1, 3), np.int64), np.zeros(1, np.uint32), True, 0.5, 2, 0),
    lambda: _meshing.weld_quads(np.zeros((4, 3), np.uint32), np.zeros(1, np.uint32), np.zeros(0, np.int64), 0),
    lambda: _meshing.weld_quads(np.zeros((4, 3), np.uint32), np.zeros(1, np.uint32), np.zeros(0, np.int64), 2, 0),
])
def test_thread_counts_and_grains_are_checked(call):
    with pytest.raises(ValueError, match="threads"):
        call()


SAMPLES = Path(__file__).resolve().parent.parent / "samples"
CONVERSIONS = [("glb", {}), ("glb", {"mesh": "culled"}), ("glb", {"watertight": True}), ("glb", {"mode": "shader"}),
               ("glb", {"mode": "solid"}), ("glb", {"quantize": True})]


@pytest.fixture
def small_grains(monkeypatch):
    """The meshers', the weld's and the key sorts' grains at a few blocks, so that a sample is cut as a big model
    is."""
    from voxelize_cli import gather
    from voxelize_cli.io.gltf import layout
    from voxelize_cli.meshing import exposed
    from voxelize_cli.voxelizers import grid, kernels

    monkeypatch.setattr(exposed, "GRAIN_CELLS", 64)
    monkeypatch.setattr(layout, "WELD_GRAIN_QUADS", 16)
    monkeypatch.setattr(grid, "GRAIN_KEYS", 64)
    monkeypatch.setattr(kernels, "GRAIN_KEYS", 64)
    monkeypatch.setattr(gather, "GRAIN_ROWS", 16)


@pytest.mark.parametrize("extension, options", CONVERSIONS + [(f, {}) for f in
                                                              ("gltf", "ply", "obj", "stl", "3mf", "vox", "binvox",
                                                               "npz")])
def test_conversions_are_byte_identical_on_1_2_3_and_7_threads(tmp_path, monkeypatch, small_grains, extension,
                                                              options):
    from voxelize_cli.api import convert
    from voxelize_cli.errors import VoxelizeWarning

    outputs = []
    for threads in ("1", "2", "3", "7"):
        monkeypatch.setenv("VOXELIZE_THREADS", threads)
        folder = tmp_path / threads
        folder.mkdir()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VoxelizeWarning)  # .vox: the globe's colours reduced to 255
            report = convert(SAMPLES / "globe.glb", folder / f"globe.{extension}", resolution=40, **options)
        assert report.blocks >= 7 * 64  # every thread count cuts the mesher's work
        outputs.append({p.name: p.read_bytes() for p in sorted(folder.iterdir())})
    assert len(outputs[0]) >= 1
    for other in outputs[1:]:
        assert other == outputs[0]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(-2**62, 2**62) | st.integers(0, 40), max_size=300), st.sampled_from(THREADS))
def test_the_key_sorts_are_pythons_on_any_number_of_threads(values, threads):
    from voxelize_cli import _kernels

    keys = np.array(values, np.int64)
    out = np.empty_like(keys)
    _kernels.sort_keys(keys, out, threads, 1)
    assert out.tolist() == sorted(values)
    unique, inverse, first = (np.empty(len(keys), np.int64) for _ in range(3))
    k = _kernels.rank_keys(keys, unique, inverse, first, threads, 1)
    expected = sorted(set(values))
    assert unique[:k].tolist() == expected
    assert [expected[r] for r in inverse] == values
    assert first[:k].tolist() == [values.index(v) for v in expected]  # each key's first place
    order = np.empty(len(keys), np.int64)
    _kernels.order_keys(keys, order, threads, 1)
    assert order.tolist() == sorted(range(len(values)), key=lambda i: values[i])  # stable: ties by position


@settings(max_examples=100, deadline=None)
@given(st.sets(st.tuples(st.integers(-4, 4), st.integers(0, 3), st.integers(-5, 5)), max_size=100),
       st.sampled_from(THREADS))
def test_cells_unpack_alike_on_any_number_of_threads(cells, threads):
    from voxelize_cli import _kernels

    origin, dims = (-5, -1, -6), (11, 6, 13)
    cells = sorted(cells)
    keys = np.array([((x - origin[0]) * dims[1] + (y - origin[1])) * dims[2] + (z - origin[2]) for x, y, z in cells],
                    np.int64)
    out = np.empty((len(keys), 3), np.int64)
    _kernels.unpack_keys(keys, origin, dims, out, threads, 1)
    assert out.tolist() == [list(c) for c in cells]


def test_outside_faces_are_the_same_on_any_number_of_threads():
    # two hollow 100^3 shells (a cube's surface: 58,808 blocks each; a range takes at least 65,536 keys), one
    # above the other: only the faces on the cubes' own sides face the outside, on every thread count
    from voxelize_cli import _kernels
    from voxelize_cli.voxelizers import visibility
    from voxelize_cli.voxelizers.grid import padded_frame

    side = np.arange(100)
    x, y, z = np.meshgrid(side, side, side, indexing="ij")
    on_shell = (np.minimum.reduce([x, y, z, 99 - x, 99 - y, 99 - z]) == 0)
    cells = np.column_stack([x[on_shell], y[on_shell], z[on_shell]]).astype(np.int64)
    cells = np.concatenate([cells, cells + [0, 0, 200]])  # two shells: 117,616 blocks, two ranges' worth
    origin, dims = padded_frame(cells)
    keys = visibility._keys(cells, origin, dims)
    order = np.argsort(keys)  # in (x, y, z) order
    cells, keys = cells[order], keys[order]
    results = []
    for threads in (1, *THREADS):
        exposed = np.zeros(len(cells), np.uint8)
        _kernels.outside_faces(keys, tuple(int(d) for d in dims), exposed, threads)
        results.append(exposed)
    # by hand: a shell block's faces towards the outside are those on the cube's own sides: x = 0 shows -x, ...
    lo, hi = cells % 200 == 0, cells % 200 == 99
    expected = sum((lo[:, a].astype(np.uint8) << (2 * a)) | (hi[:, a].astype(np.uint8) << (2 * a + 1)) for a in range(3))
    assert (results[0] == expected).all()
    for other in results[1:]:
        assert (other == results[0]).all()


def test_the_threads_option_gives_the_same_bytes_and_refuses_zero(tmp_path, small_grains, capsys):
    from voxelize_cli.cli import main

    outputs = []
    for threads in ("1", "3"):
        out = tmp_path / f"globe{threads}.glb"
        assert main([str(SAMPLES / "globe.glb"), "-o", str(out), "--resolution", "40", "--threads", threads, "-q"]) == 0
        outputs.append(out.read_bytes())
    assert outputs[0] == outputs[1]
    capsys.readouterr()
    assert main([str(SAMPLES / "globe.glb"), "-o", str(tmp_path / "x.glb"), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err
    assert not (tmp_path / "x.glb").exists()


def test_a_conversion_runs_on_the_threads_it_is_given(tmp_path, monkeypatch):
    # what the stages ask for is the run's number, not the environment's, and only within the run
    from voxelize_cli import _meshing, convert
    from voxelize_cli.threads import run_threads, worker_threads

    monkeypatch.setenv("VOXELIZE_THREADS", "5")
    seen = []
    original = _meshing.block_faces
    monkeypatch.setattr(_meshing, "block_faces", lambda *a: seen.append(a[4]) or original(*a))
    convert(SAMPLES / "crate.obj", tmp_path / "crate.glb", resolution=8, threads=3)
    convert(SAMPLES / "crate.obj", tmp_path / "crate.glb", resolution=8)
    assert seen == [3, 5]
    with run_threads(2):
        assert worker_threads() == 2
    assert worker_threads() == 5
    with pytest.raises(ValueError, match="at least 1"):
        with run_threads(0):
            pass


def savetxt(values: np.ndarray, fmt: str) -> bytes:
    """What numpy's savetxt writes of the rows (each ``fmt % tuple(row)`` and a newline), as Python formats
    them, for any line format (savetxt itself refuses a "%%")."""
    return "".join(fmt % tuple(row) + "\n" for row in values.tolist()).encode("ascii")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True, width=32),
                          st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12),
                          st.floats(allow_nan=False, allow_infinity=False)), max_size=60),
       st.sampled_from(["v %.9g %.9g %.9g", "v %.17g %.17g %.17g", "vn %.6g %.6g %.6g", "x %.0g %.1g %.2g%%"]),
       st.sampled_from((1, *THREADS)))
def test_format_rows_writes_what_savetxt_writes(rows, fmt, threads):
    from voxelize_cli import _parsers

    values = np.array(rows, np.float64).reshape(-1, 3)
    assert _parsers.format_rows(values, fmt, threads) == savetxt(values, fmt)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-2**63, 2**63 - 1), st.integers(0, 10**6)), max_size=60),
       st.sampled_from((1, *THREADS)))
def test_format_rows_writes_integers_as_savetxt(rows, threads):
    from voxelize_cli import _parsers

    values = np.array(rows, np.int64).reshape(-1, 2)
    assert _parsers.format_rows(values, "f %d/%d", threads) == savetxt(values, "f %d/%d")
    uv = np.abs(values[:, :1].astype(np.float64)) / 2**63
    assert _parsers.format_rows(np.hstack([uv, uv]), "vt %.6f %.6f", threads) == savetxt(np.hstack([uv, uv]),
                                                                                       "vt %.6f %.6f")


def test_format_rows_on_threads_by_hand_and_its_checks():
    import io

    from voxelize_cli import _parsers

    values = np.arange(40000 * 3, dtype=np.float64).reshape(-1, 3) / 8  # ranges of 16,384 rows: three threads
    text = _parsers.format_rows(values, "v %.9g %.9g %.9g", 3)
    assert text.startswith(b"v 0 0.125 0.25\nv 0.375 0.5 0.625\n") and text.endswith(b"v 14999.625 14999.75 14999.875\n")
    assert text == _parsers.format_rows(values, "v %.9g %.9g %.9g", 1)
    written = io.StringIO()
    np.savetxt(written, values, fmt="v %.9g %.9g %.9g")  # numpy's own, as the OBJ writer used it
    assert text == written.getvalue().encode("ascii")
    for fmt, words in [("v %.9g %.9g", "2 conversions for 3"), ("v %d %d %d", "float64 rows take"),
                       ("v %s %s %s", "conversions are"), ("v %.18g %g %g", "conversions are"),
                       ("v %.9g %.9g %.9g %.9g", "more conversions")]:
        with pytest.raises(ValueError, match=words):
            _parsers.format_rows(values, fmt)
    with pytest.raises(ValueError, match="int64 rows take"):
        _parsers.format_rows(np.zeros((2, 1), np.int64), "%.3f")
    with pytest.raises(ValueError, match="float64 or int64"):
        _parsers.format_rows(np.zeros((2, 1), np.float32), "%.3f")
    with pytest.raises(ValueError, match="float64 or int64"):
        _parsers.format_rows(np.zeros(3), "%.3f")
    with pytest.raises(ValueError, match="C-contiguous"):
        _parsers.format_rows(values[:, ::2], "%.3f %.3f")
    with pytest.raises(ValueError, match="threads"):
        _parsers.format_rows(values, "v %.9g %.9g %.9g", 0)


def test_a_huge_thread_count_starts_at_most_the_work_and_max_threads():
    # the caller's number never sizes the buffers: 2^31 - 1 threads asked for, a grain of one item
    from voxelize_cli import _kernels

    cells = np.array([(x, y, z) for x in range(6) for y in range(5) for z in range(5)], np.int64)
    colors = np.zeros(len(cells), np.uint32)
    assert faces_at(cells, colors, True, 2**31 - 1) == faces_at(cells, colors, True, 1)
    assert [bytes(b) for b in _meshing.watertight_faces(cells, 2**31 - 1, 1)] == \
        [bytes(b) for b in _meshing.watertight_faces(cells)]
    keys = np.arange(5000, 0, -1, dtype=np.int64)
    out = np.empty_like(keys)
    _kernels.sort_keys(keys, out, 2**31 - 1, 1)
    assert out.tolist() == list(range(1, 5001))
