"""Every compiled entry point checks what it is given: wrong dtypes, short arrays and out-of-range indices
are a ValueError, never a silent misread or a crash (issue 13, item 7). Each call below is a valid call
with one thing broken."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli import _kernels, _meshing

ORIGIN, DIMS = (0, 0, 0), (4, 4, 4)
POINTS = np.array([[0.2, 0.2, 0.2], [2.5, 0.3, 0.1], [0.4, 2.6, 0.2]])
FACES = np.array([[0, 1, 2]], np.int64)


def read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def table_args(**changes):
    """A texture table for the one face: one material with a 1 x 1 white texture."""
    args = {"face_material": np.array([0], np.int64), "uv": np.zeros((3, 2)), "skip": np.zeros(1, np.uint8),
            "base": np.ones((1, 4)), "texels": np.full(4, 255, np.uint8), "offset": np.zeros(1, np.int64),
            "width": np.ones(1, np.int64), "height": np.ones(1, np.int64), "wrap_u": np.zeros(1, np.int64),
            "wrap_v": np.zeros(1, np.int64), "lut": np.linspace(0, 1, 256)}
    args.update(changes)
    return args


def surface_hits(points=POINTS, faces=FACES, start=0, stop=1, mode=2):
    return _kernels.surface_hits(points, faces, start, stop, ORIGIN, DIMS, mode)


def test_the_valid_calls_work():
    assert len(np.frombuffer(surface_hits()[1], np.int64)) > 0
    area, extent = _kernels.surface_measures(POINTS, FACES)
    assert area == pytest.approx(0.5 * np.linalg.norm(np.cross(POINTS[1] - POINTS[0], POINTS[2] - POINTS[0])))
    assert extent == pytest.approx(np.ptp(POINTS[FACES[0]], axis=0).max())
    sums, weights = np.zeros((2, 4)), np.zeros(2)
    _kernels.accumulate_plain(*plain_args(), sums, weights, 0)
    assert weights[1] == 1.0 and sums[1, 0] == 0.5
    sums, weights = np.zeros((2, 4)), np.zeros(2)
    _kernels.accumulate_plain(*plain_args(use=np.array([1, 0], np.uint8)), sums, weights, 0)  # piece 1 left out
    assert weights[1] == 0.0 and sums[1].tolist() == [0, 0, 0, 0]
    sums, weights = np.zeros((1, 4)), np.zeros(1)
    _kernels.accumulate_plain(*plain_args(), sums, weights, 1)  # a window of block 1 alone: row 0 is block 1
    assert weights.tolist() == [1.0] and sums[0].tolist() == [0.5, 0.5, 0.5, 1.0]
    sums, weights = np.zeros((3, 4)), np.zeros(3)
    _kernels.accumulate_plain(*plain_args(), sums, weights, 2)  # blocks 2 .. 4: no piece of theirs
    assert not weights.any() and not sums.any()


@pytest.mark.parametrize("call, words", [
    (lambda: surface_hits(points=POINTS.astype(np.float32)), "points must hold float64"),  # was read as float64
    (lambda: surface_hits(faces=FACES.astype(np.int32)), "faces must hold int64"),
    (lambda: surface_hits(points=POINTS.reshape(-1)[:8].copy()), "points must have rows of 3"),
    (lambda: surface_hits(faces=np.array([[0, 1, 5]], np.int64)), "faces holds 5"),
    (lambda: surface_hits(faces=np.array([[0, -1, 2]], np.int64)), "faces holds -1"),
    (lambda: surface_hits(stop=2), "stop"),
    (lambda: surface_hits(start=-1), "start"),
    (lambda: surface_hits(points=POINTS[::2]), "C-contiguous"),
    (lambda: surface_hits(mode=4), "mode"),
    (lambda: surface_hits(mode=3), "texture table"),  # shading needs a table
    (lambda: _kernels.surface_hits(POINTS, FACES, 0, 1, ORIGIN, DIMS, 2, tuple(table_args().values())),
     "texture table"),  # and only shading takes one
    (lambda: _kernels.surface_hits(POINTS, FACES, 0, 1, ORIGIN, DIMS, 3, tuple(table_args().values())[:10]),
     "texture table"),
    (lambda: _kernels.surface_hits(POINTS, FACES, 0, 1, ORIGIN, DIMS, 3,
                                   tuple(table_args(uv=np.zeros((2, 2))).values())), "uv must have 3 rows"),
    (lambda: _kernels.surface_hits(POINTS, FACES, 0, 1, ORIGIN, DIMS, 3,
                                   tuple(table_args(face_material=np.array([1], np.int64)).values())),
     "face_material holds 1"),
    (lambda: _kernels.surface_hits(POINTS, FACES, 0, 1, ORIGIN, DIMS, 3,
                                   tuple(table_args(width=np.full(1, 2, np.int64)).values())),
     "does not lie inside texels"),
    (lambda: _kernels.surface_measures(POINTS, np.array([[0, 1, 10**12]], np.int64)), "faces holds 1000000000000"),
    (lambda: _kernels.surface_measures(POINTS.astype(np.float32), FACES), "float64"),
    (lambda: _kernels.surface_measures(POINTS, [[0, 1, 2]]), "array"),
    (lambda: _kernels.edge_sums(FACES.astype(np.int32)), "faces must hold int64"),
    (lambda: _kernels.drop_repeats(np.zeros(3, np.int32)), "values must hold int64"),
    (lambda: _kernels.drop_repeats(np.zeros((2, 2), np.int64)), "one-dimensional"),
    (lambda: _kernels.drop_repeats(np.zeros(3, np.int64)[::2]), "C-contiguous"),
    (lambda: _kernels.drop_repeats(read_only(np.zeros(3, np.int64))), "writable"),
    (lambda: _kernels.edge_sums(np.arange(4, dtype=np.int64)), "faces must have rows of 3"),
    (lambda: _kernels.edge_sums(np.zeros((2, 6), np.int64)[:, ::2]), "C-contiguous"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_surface_hits_and_surface_measures(call, words):
    with pytest.raises(ValueError, match=words):
        call()


def plain_args(**changes):
    """accumulate_plain's inputs but for sums and weights: two pieces of one face, blocks 0 and 1."""
    args = {"tri": np.array([0, 0], np.int64), "block": np.array([0, 1], np.int64), "area": np.array([0.0, 1.0]),
            "centroid": np.full((2, 2), 1 / 3), "face_material": np.array([0], np.int64), "faces": FACES,
            "base": np.array([[0.5, 0.5, 0.5, 1.0]]), "skip": np.zeros(1, np.uint8),
            "vertex_colors": np.zeros((0, 4)), "use": np.zeros(0, np.uint8)}
    args.update(changes)
    return list(args.values())


@pytest.mark.parametrize("changes, words", [
    ({"block": np.array([0, -1], np.int64)}, "block holds -1"),  # one past the window is passed over
    ({"tri": np.array([0, 3], np.int64)}, "tri holds 3"),
    ({"face_material": np.array([2], np.int64)}, "face_material holds 2"),
    ({"area": np.array([1.0])}, "area must have 2 rows"),
    ({"centroid": np.zeros((2, 3))}, "centroid must have rows of 2, not 3"),
    ({"skip": np.zeros(1, bool)}, "skip must hold uint8"),
    ({"vertex_colors": np.ones((2, 4))}, "faces holds 2"),  # the face's corner 2 has no vertex colour
    ({"base": np.ones((1, 3))}, "base must have rows of 4"),
    ({"use": np.ones(3, np.uint8)}, "use must have 2 rows"),
    ({"use": np.ones(2, bool)}, "use must hold uint8"),
])
def test_accumulate_plain(changes, words):
    with pytest.raises(ValueError, match=words):
        _kernels.accumulate_plain(*plain_args(**changes), np.zeros((2, 4)), np.zeros(2), 0)


def test_accumulate_plain_outputs():
    with pytest.raises(ValueError, match="weights must have 2 rows"):
        _kernels.accumulate_plain(*plain_args(), np.zeros((2, 4)), np.zeros(3), 0)
    read_only = np.zeros(2)
    read_only.setflags(write=False)
    with pytest.raises(ValueError, match="writable"):
        _kernels.accumulate_plain(*plain_args(), np.zeros((2, 4)), read_only, 0)
    with pytest.raises(ValueError, match="first_block -1 must be at least 0"):
        _kernels.accumulate_plain(*plain_args(), np.zeros((2, 4)), np.zeros(2), -1)
    with pytest.raises(ValueError, match="the 2 blocks from it countable"):  # row 1's block would be 2^63
        _kernels.accumulate_plain(*plain_args(), np.zeros((2, 4)), np.zeros(2), 2**63 - 1)


def textured_args(**changes):
    """accumulate_textured's inputs: one face, one material with a 1 x 1 texture, one piece in block 0; six
    blocks, all of the piece's cell (the first that the surface pass finds)."""
    key = int(np.frombuffer(surface_hits()[1], np.int64)[0])
    cell = [key // (DIMS[1] * DIMS[2]), key // DIMS[2] % DIMS[1], key % DIMS[2]]  # ORIGIN is 0
    args = {"points": POINTS, "faces": FACES, "tri": np.array([0], np.int64), "cells": np.array([cell] * 6, np.int64),
            "block": np.array([0], np.int64), "vertex_colors": np.zeros((0, 4)), "use": np.zeros(0, np.uint8),
            "shaded": np.zeros((0, 5))}
    table = table_args(**{name: value for name, value in changes.items() if name not in args})
    args.update({name: value for name, value in changes.items() if name in args})
    values = list(args.values())
    return [*values[:5], tuple(table.values()), *values[5:]]


def accumulate_textured(block_lo=0, block_hi=1, k=1, first_block=0, **changes):
    sums, weights = np.zeros((k, 4)), np.zeros(k)
    _kernels.accumulate_textured(*textured_args(**changes), sums, weights, 0.25, block_lo, block_hi, first_block)
    return sums, weights


def test_accumulate_textured_valid():
    sums, weights = accumulate_textured()
    assert weights[0] > 0 and sums[0] == pytest.approx(weights[0])  # white texels, white material
    block_3 = {"block": np.array([3], np.int64)}
    windowed = accumulate_textured(3, 4, 1, 3, **block_3)  # the sums of block 3 alone: row 0
    assert windowed[0].tolist() == sums.tolist() and windowed[1].tolist() == weights.tolist()
    assert not accumulate_textured(4, 6, 2, 4, **block_3)[1].any()  # blocks 4 and 5: the piece is passed over
    with pytest.raises(ValueError, match=r"the blocks \[2, 4\) are not all among the 1 from first_block 3"):
        accumulate_textured(2, 4, 1, 3, **block_3)
    with pytest.raises(ValueError, match="first_block -1"):
        accumulate_textured(0, 0, 1, -1)


@pytest.mark.parametrize("changes, words", [
    ({"block": np.array([-5], np.int64)}, "block holds -5"),
    ({"block": np.array([6], np.int64)}, "block holds 6"),  # six cells
    ({"cells": np.zeros((5, 2), np.int64)}, "cells must have rows of 3"),
    ({"uv": np.zeros((2, 2))}, "uv must have 3 rows"),
    ({"texels": np.zeros(3, np.uint8)}, "does not lie inside texels"),
    ({"width": np.full(1, 2, np.int64)}, "does not lie inside texels"),
    ({"wrap_u": np.full(1, 7, np.int64)}, "wrap_u holds 7"),
    ({"lut": np.zeros(255)}, "lut must have 256 rows"),
    ({"points": POINTS.astype(np.float32)}, "float64"),
    ({"faces": np.array([[0, 1, 3]], np.int64)}, "faces holds 3"),
    ({"use": np.ones(2, np.uint8)}, "use must have 1 rows"),
    ({"use": np.ones(1, bool)}, "use must hold uint8"),
    ({"shaded": np.zeros((2, 5))}, "shaded must have 1 rows of 5"),
    ({"shaded": np.zeros((1, 5)), "vertex_colors": np.ones((3, 4))}, "no vertex colours"),
])
def test_accumulate_textured(changes, words):
    with pytest.raises(ValueError, match=words):
        accumulate_textured(**changes)
    with pytest.raises(ValueError, match=r"the blocks \[0, 2\) are not all among the 1 from first_block 0"):
        accumulate_textured(block_hi=2)


def test_accumulate_textured_use():
    """A piece that `use` leaves out adds nothing."""
    sums, weights = accumulate_textured(use=np.zeros(1, np.uint8))
    assert weights[0] == 0 and (sums == 0).all()
    assert accumulate_textured(use=np.ones(1, np.uint8))[1][0] > 0


def visibility_args(**changes):
    """piece_visibility's inputs: one face, one piece of area 1/2 in block 0 (cell (0, 0, 0)), exposed above."""
    args = {"points": POINTS, "faces": FACES, "tri": np.array([0], np.int64), "area": np.array([0.5]),
            "centroid": np.full((1, 2), 1 / 3), "cells": np.zeros((1, 3), np.int64), "exposed": np.full(1, 32, np.uint8),
            "order": np.zeros(1, np.int64), "start": np.array([0, 1], np.int64), "visible": np.zeros(1, np.uint8)}
    args.update(changes)
    return list(args.values())


@pytest.mark.parametrize("changes, words", [
    ({"tri": np.array([1], np.int64)}, "tri holds 1"),
    ({"order": np.array([1], np.int64)}, "order holds 1"),
    ({"start": np.array([0, 2], np.int64)}, "start must rise"),
    ({"start": np.array([1, 0], np.int64)}, "start must rise"),
    ({"start": np.zeros(3, np.int64)}, "start must have 2 rows"),
    ({"exposed": np.zeros(2, np.uint8)}, "exposed must have 1 rows"),
    ({"centroid": np.zeros((1, 3))}, "centroid must have rows of 2, not 3"),
    ({"cells": np.zeros((1, 2), np.int64)}, "cells must have rows of 3"),
    ({"visible": np.zeros(1, bool)}, "visible must hold uint8"),
])
def test_piece_visibility(changes, words):
    visible = visibility_args()[-1]
    _kernels.piece_visibility(*visibility_args(visible=visible), 0, 1)  # valid: the lone piece is seen
    assert visible[0] == 1
    with pytest.raises(ValueError, match=words):
        _kernels.piece_visibility(*visibility_args(**changes), 0, 1)
    with pytest.raises(ValueError, match="block range"):
        _kernels.piece_visibility(*visibility_args(), 0, 2)


def test_piece_samples_rank_keys_sort_keys_unpack_keys():
    key = np.frombuffer(surface_hits()[1], np.int64).copy()
    tri, block, cells = np.zeros(len(key), np.int64), np.arange(len(key)), np.zeros((len(key), 3), np.int64)
    _kernels.piece_samples(POINTS, FACES, tri, block, cells, 0.5)  # valid
    with pytest.raises(ValueError, match="tri holds 1"):
        _kernels.piece_samples(POINTS, FACES, tri + 1, block, cells, 0.5)
    with pytest.raises(ValueError, match="block must have"):
        _kernels.piece_samples(POINTS, FACES, tri, block[:-1], cells, 0.5)
    with pytest.raises(ValueError, match=f"block holds {len(key)}"):
        _kernels.piece_samples(POINTS, FACES, tri, block + 1, cells, 0.5)
    with pytest.raises(ValueError, match="cells must have rows of 3"):
        _kernels.piece_samples(POINTS, FACES, tri, block, np.zeros(3 * len(key) + 1, np.int64), 0.5)
    outs = [np.empty(len(key), np.int64) for _ in range(3)]
    assert _kernels.rank_keys(key, *outs) == len(np.unique(key))  # valid
    with pytest.raises(ValueError, match="inverse must have"):
        _kernels.rank_keys(key, outs[0], outs[1][:-1], outs[2])
    with pytest.raises(ValueError, match="int64"):
        _kernels.rank_keys(key.astype(np.float64), *outs)
    with pytest.raises(ValueError, match="writable"):
        _kernels.rank_keys(key, outs[0], outs[1], read_only(np.empty(len(key), np.int64)))
    with pytest.raises(ValueError, match="keys and first must not share memory"):
        _kernels.rank_keys(key, outs[0], outs[1], key)
    with pytest.raises(ValueError, match="unique and inverse must not share memory"):
        _kernels.rank_keys(key, outs[0], outs[0], outs[2])
    _kernels.sort_keys(key, outs[0])  # valid
    with pytest.raises(ValueError, match="out must have"):
        _kernels.sort_keys(key, outs[0][:-1])
    with pytest.raises(ValueError, match="values and out must not share memory"):
        _kernels.sort_keys(key, key)
    with pytest.raises(ValueError, match="out must have"):
        _kernels.unpack_keys(key, ORIGIN, DIMS, np.empty((len(key), 2), np.int64))


def test_meshing_entry_points():
    cells = np.array([[0, 0, 0], [1, 0, 0]], np.int64)
    colors = np.zeros(2, np.uint32)
    _meshing.block_faces(cells, colors, True)  # valid
    _meshing.watertight_faces(cells)
    with pytest.raises(ValueError, match="colors must have 2 rows"):
        _meshing.block_faces(cells, colors[:1], True)
    with pytest.raises(ValueError, match="colors must hold uint32"):
        _meshing.block_faces(cells, np.zeros((2, 4), np.uint8), True)
    with pytest.raises(ValueError, match="cells must hold int64"):
        _meshing.block_faces(cells.astype(np.float64), colors, True)
    with pytest.raises(ValueError, match="cells must have rows of 3"):
        _meshing.watertight_faces(np.zeros(4, np.int64))


def test_group_by():
    with pytest.raises(ValueError, match="group holds 3"):
        _kernels.group_by(np.array([3], np.int64), np.zeros(3, np.int64), np.zeros(1, np.int64))
    with pytest.raises(ValueError, match="start must have at least one row"):
        _kernels.group_by(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    with pytest.raises(ValueError, match="order must have 1 rows"):
        _kernels.group_by(np.zeros(1, np.int64), np.zeros(2, np.int64), np.zeros(2, np.int64))


@pytest.mark.parametrize("keys, dims, exposed, words", [
    (np.array([13, 13], np.int64), (3, 3, 3), np.zeros(2, np.uint8), "must rise"),
    (np.array([14, 13], np.int64), (3, 3, 3), np.zeros(2, np.uint8), "must rise"),
    (np.array([0], np.int64), (3, 3, 3), np.zeros(1, np.uint8), "margin"),   # a block on the margin
    (np.array([27], np.int64), (3, 3, 3), np.zeros(1, np.uint8), "margin"),  # past the box
    (np.array([-1], np.int64), (3, 3, 3), np.zeros(1, np.uint8), "margin"),
    (np.array([13], np.int64), (3, 3, 2), np.zeros(1, np.uint8), "at least 3"),
    (np.array([13], np.int64), (3, 3, 3), np.zeros(2, np.uint8), "exposed must have 1 rows"),
    (np.array([13], np.int32), (3, 3, 3), np.zeros(1, np.uint8), "keys must hold int64"),
    (np.array([13], np.int64), (3, 3), np.zeros(1, np.uint8), "dims must be 3"),
    (np.array([13], np.int64), (3, 3, 3), read_only(np.zeros(1, np.uint8)), "writable"),
])
def test_outside_faces_checks_what_it_is_given(keys, dims, exposed, words):
    with pytest.raises(ValueError, match=words):
        _kernels.outside_faces(keys, dims, exposed)


def test_outside_faces_of_one_block():
    exposed = np.zeros(1, np.uint8)
    _kernels.outside_faces(np.array([13], np.int64), (3, 3, 3), exposed)  # the centre of a 3^3 box
    assert exposed[0] == 0b111111


@pytest.mark.parametrize("points, words", [
    (np.zeros((3, 4)), "points must have rows of 3, not 4"),  # not four points: its rows are of four
    (np.zeros(12), r"points must have rows of 3 \(2 dimensions\), not 1 dimensions"),
    (np.zeros((1, 3, 3)), r"points must have rows of 3 \(2 dimensions\), not 3 dimensions"),
])
def test_each_dimension_is_checked_not_just_the_count(points, words):
    with pytest.raises(ValueError, match=words):
        _kernels.surface_measures(points, FACES)
    with pytest.raises(ValueError, match="area must be one-dimensional, not of 2 dimensions"):
        _kernels.accumulate_plain(*plain_args(area=np.ones((2, 1))), np.zeros((2, 4)), np.zeros(2), 2)


@pytest.mark.parametrize("far", [[2**40] * 3, [2**62, 0, 0], [2**63 - 1, 0, 0]])
def test_the_meshers_refuse_cells_spread_wider_than_their_keys_hold(far):
    cells = np.array([[0, 0, 0], far], np.int64)
    with pytest.raises(ValueError, match="span more than 2\\^55 cells"):
        _meshing.block_faces(cells, np.zeros(2, np.uint32), False)
    with pytest.raises(ValueError, match="span more than 2\\^55 cells"):
        _meshing.watertight_faces(cells)
    with pytest.raises(ValueError, match="span more than 2\\^55 cells"):
        _meshing.block_faces(np.array([[-2**63, 0, 0], [0, 0, 0]], np.int64), np.zeros(2, np.uint32), True)


def test_two_blocks_far_apart_within_the_span_are_two_cubes():
    # (2^18 + 3)^3 < 2^55 cells: the widest grid the keys hold has room for them; each block is alone, so
    # its six faces are exposed: 12 quads, culled and greedy alike; watertight: 12 quads on 16 points
    cells = np.array([[0, 0, 0], [2**18, 2**18, 2**18]], np.int64)
    for merge in (False, True):
        _, dirs, _ = _meshing.block_faces(cells, np.zeros(2, np.uint32), merge)
        assert sorted(np.frombuffer(dirs, np.uint8)) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]
    points, quads, *_ = _meshing.watertight_faces(cells)
    assert len(np.frombuffer(points, np.int64)) == 16 * 3 and len(np.frombuffer(quads, np.int64)) == 12 * 4


FAR = POINTS + [10.0, 0.0, 0.0]  # cells x = 10 .. 13: past the 4 x 4 x 4 frame


@pytest.mark.parametrize("points, origin, dims, words", [
    (FAR, ORIGIN, DIMS, "face 0 lies outside the frame"),  # its keys would be another frame's cells
    (POINTS - [1.0, 0.0, 0.0], ORIGIN, DIMS, "face 0 lies outside the frame"),  # below the origin
    (np.where(np.eye(3, dtype=bool), np.nan, POINTS), ORIGIN, DIMS, "face 0 lies outside the frame.*not finite"),
    (POINTS, ORIGIN, (0, 4, 4), "dims must be at least 1"),
    (POINTS, ORIGIN, (-1, 4, 4), "dims must be at least 1"),
    (POINTS, (2**63 - 2, 0, 0), DIMS, "origin \\+ dims within int64"),
    (POINTS, ORIGIN, (2**62, 2, 2), "more than 2\\^62 cells"),
])
def test_surface_hits_takes_only_faces_inside_a_frame_that_fits(points, origin, dims, words):
    for mode in (0, 2):
        with pytest.raises(ValueError, match=words):
            _kernels.surface_hits(points, FACES, 0, 1, origin, dims, mode)


def test_a_frame_that_holds_the_face_gives_its_cells():
    # the triangle spans cells x 10 .. 13 (corners at 10.2, 12.5), y 0 .. 3, z 0: in the frame from x = 9
    tri, key, *_ = _kernels.surface_hits(FAR, FACES, 0, 1, (9, 0, 0), (5, 4, 4), 0)
    cells = np.empty((len(np.frombuffer(key, np.int64)), 3), np.int64)
    _kernels.unpack_keys(np.frombuffer(key, np.int64).copy(), (9, 0, 0), (5, 4, 4), cells)
    assert cells[:, 0].min() == 10 and cells[:, 0].max() == 13 and (cells[:, 2] == 0).all()
    with pytest.raises(ValueError, match="dims must be at least 1"):
        _kernels.unpack_keys(np.zeros(1, np.int64), ORIGIN, (4, 0, 4), np.empty((1, 3), np.int64))


NO_ORDER = np.zeros(0, np.int64)


@pytest.mark.parametrize("args, words", [
    ((np.zeros((4, 3), np.float32), np.zeros(1, np.uint32), NO_ORDER), "positions must hold uint32"),
    ((np.zeros((4, 2), np.uint32), np.zeros(1, np.uint32), NO_ORDER), "rows of 3"),
    ((np.zeros(12, np.uint32), np.zeros(1, np.uint32), NO_ORDER), "rows of 3"),
    ((np.zeros((4, 3), np.uint32), np.zeros((1, 1), np.uint32), NO_ORDER), "one-dimensional"),
    ((np.zeros((4, 3), np.uint32), np.zeros(2, np.uint32), NO_ORDER), "4 positions a key"),
    ((np.zeros((6, 3), np.uint32), np.zeros(1, np.uint32), NO_ORDER), "4 positions a key"),
    ((np.zeros((4, 3), np.uint32), np.zeros(1, np.int64), NO_ORDER), "keys must hold uint32"),
    ((np.zeros((8, 3), np.uint32)[::2], np.zeros(1, np.uint32), NO_ORDER), "C-contiguous"),
    ((np.zeros((8, 3), np.uint32), np.zeros(2, np.uint32), np.array([0, 1, 0])), "an order of at most every quad"),
    ((np.zeros((8, 3), np.uint32), np.zeros(2, np.uint32), np.array([0, 2])), "order holds 2 at 1"),
    ((np.zeros((8, 3), np.uint32), np.zeros(2, np.uint32), np.array([1, 1])), "each quad at most once"),
    ((np.zeros((8, 3), np.uint32), np.zeros(2, np.uint32), np.array([0, 1], np.int32)), "order must hold int64"),
])
def test_weld_quads_checks_what_it_is_given(args, words):
    with pytest.raises(ValueError, match=words):
        _meshing.weld_quads(*args)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 2), st.integers(0, 2), st.integers(0, 2)), min_size=4, max_size=60),
       st.data())
def test_weld_quads_makes_equal_corners_one_in_order_of_first_use(points, data):
    q = len(points) // 4
    positions = np.array(points[:4 * q], np.uint32).reshape(-1, 3)
    keys = np.array(data.draw(st.lists(st.integers(0, 1), min_size=q, max_size=q)), np.uint32)
    some = data.draw(st.permutations(range(q)))[:data.draw(st.integers(1, q))]  # a part of the quads, or all
    order = np.array(some, np.int64) if data.draw(st.booleans()) else NO_ORDER
    first, triangles = _meshing.weld_quads(positions, keys, order)
    first, triangles = np.frombuffer(first, np.int64), np.frombuffer(triangles, np.uint32).reshape(-1, 3)
    quads = order.tolist() if len(order) else list(range(q))
    rows = [4 * quad + c for quad in quads for c in range(4)]  # the corners in the order they are met
    key_of = {row: (*map(int, positions[row]), int(keys[row // 4])) for row in rows}
    expected_first = [row for i, row in enumerate(rows) if key_of[row] not in [key_of[r] for r in rows[:i]]]
    assert first.tolist() == expected_first  # by hand: first occurrences, in the order met
    corner = [row for quad in quads for c in (0, 1, 2, 0, 2, 3) for row in [4 * quad + c]]
    assert [key_of[first[v]] for v in triangles.reshape(-1)] == [key_of[row] for row in corner]


@pytest.mark.parametrize("args, words", [
    ((np.zeros((1, 3), np.uint32), 0, 3), "index 0 .. -1, not 0"),
    ((np.array([[0, 1, 5]], np.uint32), 5, 3), "index 0 .. 4, not 5"),
    ((np.zeros((1, 3), np.uint32), 1, 2), "3 <= most <= 65536"),
    ((np.zeros((1, 3), np.uint32), 1, 65537), "3 <= most <= 65536"),
    ((np.zeros((1, 3), np.uint32), -1, 3), "0 <= vertices"),
    ((np.zeros((1, 3), np.int64), 1, 3), "triangles must hold uint32"),
    ((np.zeros((1, 2), np.uint32), 1, 3), "rows of 3"),
])
def test_cut_pieces_checks_what_it_is_given(args, words):
    with pytest.raises(ValueError, match=words):
        _meshing.cut_pieces(*args)


def test_cut_pieces_by_hand():
    # a strip of 4 triangles on vertices 0..5, at most 4 vertices a run: (0 1 2) (1 2 3) fill the first run's 4;
    # (2 3 4) would make 5: a new run, then (3 4 5) fits (2 3 4 5)
    triangles = np.array([[0, 1, 2], [1, 2, 3], [2, 3, 4], [3, 4, 5]], np.uint32)
    runs, starts, vertices, local = (np.frombuffer(a, t) for a, t in zip(_meshing.cut_pieces(triangles, 6, 4),
                                                                        (np.int64, np.int64, np.int64, np.uint16)))
    assert runs.tolist() == [0, 2, 4] and starts.tolist() == [0, 4, 8]
    assert vertices.tolist() == [0, 1, 2, 3, 2, 3, 4, 5]
    assert local.reshape(-1, 3).tolist() == [[0, 1, 2], [1, 2, 3], [0, 1, 2], [1, 2, 3]]


@settings(max_examples=200, deadline=None)
@given(st.integers(3, 12), st.lists(st.tuples(*[st.integers(0, 30)] * 3), max_size=80))
def test_cut_pieces_keeps_every_triangle_in_runs_of_few_vertices(most, rows):
    triangles = np.array(rows, np.uint32).reshape(-1, 3)
    runs, starts, vertices, local = (np.frombuffer(a, t) for a, t in zip(_meshing.cut_pieces(triangles, 31, most),
                                                                        (np.int64, np.int64, np.int64, np.uint16)))
    local = local.reshape(-1, 3)
    assert runs[0] == 0 and runs[-1] == len(triangles) and (np.diff(runs) > 0).all() or len(triangles) == 0
    for r in range(len(runs) - 1):
        used = vertices[starts[r]:starts[r + 1]]
        assert len(used) <= most and len(set(used.tolist())) == len(used)
        np.testing.assert_array_equal(used[local[runs[r]:runs[r + 1]]], triangles[runs[r]:runs[r + 1]])
        if r + 1 < len(runs) - 1:  # a run ends only where the next triangle would not fit
            nxt = set(triangles[runs[r + 1]].tolist())
            assert len(set(used.tolist()) | nxt) > most


@pytest.mark.parametrize("size", [0, -1, 4095, (32 << 20) + 1, 2**62])
def test_fixed_mmap_threshold_refuses_what_glibc_would_not_take(size):
    with pytest.raises((ValueError, OverflowError), match="4 KiB .. 32 MiB|too large"):
        _kernels.fixed_mmap_threshold(size)
