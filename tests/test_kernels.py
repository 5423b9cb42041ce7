"""The compiled kernels against independent references: clipped areas and centroids, keys, threads."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from voxelize_cli import _kernels
from voxelize_cli.data import Material, SourceMesh
from voxelize_cli.options import GridOptions
from voxelize_cli.voxelizers import color_kernels, kernels, surface
from voxelize_cli.voxelizers.block_colors import shade_table


def clip_polygon(tri, cell):
    """Reference Sutherland-Hodgman clip of a triangle to the cube of `cell` (grid units), in Python."""
    poly = [np.asarray(p, dtype=np.float64) for p in tri]
    for axis, sign in itertools.product(range(3), (1, -1)):
        limit = cell[axis] + 0.5 * sign
        inside = [sign * (p[axis] - limit) <= 0 for p in poly]
        out = []
        for i, cur in enumerate(poly):
            prev, prev_in = poly[i - 1], inside[i - 1]
            if inside[i] != prev_in:
                t = (limit - prev[axis]) / (cur[axis] - prev[axis])
                out.append(prev + t * (cur - prev))
            if inside[i]:
                out.append(cur)
        poly = out
        if not poly:
            break
    return poly


def polygon_area_centroid(poly):
    if len(poly) < 3:
        return 0.0, None
    areas = [0.5 * np.linalg.norm(np.cross(poly[i] - poly[0], poly[i + 1] - poly[0])) for i in range(1, len(poly) - 1)]
    cents = [(poly[0] + poly[i] + poly[i + 1]) / 3 for i in range(1, len(poly) - 1)]
    total = sum(areas)
    return total, (sum(a * c for a, c in zip(areas, cents)) / total if total > 0 else None)


coord = st.floats(-4, 4, allow_nan=False, width=64)
point = st.tuples(coord, coord, coord)


@settings(max_examples=200, deadline=None)
@given(st.tuples(point, point, point))
def test_pieces_match_reference_clipping(tri):
    points = np.array(tri, dtype=np.float64)
    faces = np.array([[0, 1, 2]])
    origin, dims = surface.grid_frame(points)
    t, key, area, centroid = kernels.surface_hits(points, faces, origin, dims)
    full = 0.5 * np.linalg.norm(np.cross(points[1] - points[0], points[2] - points[0]))
    assert np.isclose(area.sum(), full, rtol=1e-9, atol=1e-12)  # the pieces tile the triangle
    cells = np.stack(np.unravel_index(key, dims), axis=1) + origin
    for cell, a, b in zip(cells, area, centroid):
        ref_area, ref_centroid = polygon_area_centroid(clip_polygon(points, cell))
        assert np.isclose(a, ref_area, rtol=1e-7, atol=1e-9)
        if full > 1e-9 and a > 1e-6 * full and ref_centroid is not None:  # a centroid is defined
            got = (1 - b[0] - b[1]) * points[0] + b[0] * points[1] + b[1] * points[2]
            np.testing.assert_allclose(got, ref_centroid, atol=1e-7)
            assert (np.abs(got - cell) <= 0.5 + 1e-9).all()


def test_rank_keys_ranks_and_first_positions():
    keys = np.array([7, 3, 7, 10, 3, 3, 42], np.int64)
    unique, inverse, first = kernels.rank_keys(keys)
    np.testing.assert_array_equal(unique, [3, 7, 10, 42])
    np.testing.assert_array_equal(inverse, [1, 0, 1, 2, 0, 0, 3])
    np.testing.assert_array_equal(first, [1, 0, 3, 6])


@given(st.lists(st.integers(-2**63, 2**63 - 1) | st.integers(-3, 3) | st.integers(0, 1 << 40), max_size=300))
@settings(max_examples=200, deadline=None)
def test_rank_keys_and_sort_keys_against_numpy(values):
    """The radix sorts against numpy over the whole int64 range (up to six passes of 11 bits), small ranges
    (passes over digits that every key shares) and repeats (first positions: the stable order's)."""
    keys = np.array(values, np.int64)
    unique, inverse, first = kernels.rank_keys(keys)
    want, want_inverse = np.unique(keys, return_inverse=True)
    np.testing.assert_array_equal(unique, want)
    np.testing.assert_array_equal(inverse, want_inverse.ravel())
    np.testing.assert_array_equal(first, [values.index(v) for v in want.tolist()])
    out = np.empty_like(keys)
    _kernels.sort_keys(keys, out)
    np.testing.assert_array_equal(out, np.sort(keys))


def test_a_unit_cube_has_area_six_and_twelve_unit_sides():
    box = trimesh.creation.box()
    assert np.allclose(kernels.surface_measures(box.vertices, box.faces), (6.0, 12.0))


def test_vertex_colours_average_exactly_at_the_centroid():
    # one triangle inside cell 0 with red, green and blue corners: the mean colour is (1/3, 1/3, 1/3)
    # linear, which is sRGB 1.055 * (1/3)^(1/2.4) - 0.055 = 0.6105 -> byte 156
    verts = np.array([[-0.4, -0.4, 0.1], [0.4, -0.4, 0.1], [-0.4, 0.4, 0.1]])
    mesh = SourceMesh(vertices=verts, faces=np.array([[0, 1, 2]]), uv=None,
                      vertex_colors=np.array([[1.0, 0, 0, 1], [0, 1.0, 0, 1], [0, 0, 1.0, 1]]),
                      face_material=np.zeros(1, np.int32), materials=(Material(name="", base_color=np.ones(4)),))
    blocks = surface.voxelize_surface(mesh, GridOptions(block_size=1.0))
    assert blocks.cells.tolist() == [[0, 0, 0]]
    assert blocks.colors.tolist() == [[156, 156, 156, 255]]


def test_threads_do_not_change_the_result(monkeypatch):
    sphere = trimesh.creation.icosphere(subdivisions=6)  # 81,920 faces: split over threads
    colors = np.column_stack([np.abs(sphere.vertices), np.ones(len(sphere.vertices))])
    mesh = SourceMesh(vertices=sphere.vertices, faces=sphere.faces, uv=None, vertex_colors=colors,
                      face_material=np.zeros(len(sphere.faces), np.int32),
                      materials=(Material(name="", base_color=np.ones(4)),))
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("VOXELIZE_THREADS", threads)
        results.append(surface.voxelize_surface(mesh, GridOptions(block_size=0.02)))
    for other in results[1:]:
        np.testing.assert_array_equal(other.cells, results[0].cells)
        np.testing.assert_array_equal(other.colors, results[0].colors)


def _segments(lengths):
    """Degenerate faces along x, one a length: no area, so `face_cells` estimates 3 x length + 1 cells."""
    points, faces = [], []
    for i, length in enumerate(lengths):
        points += [[0, i, 0], [length, i, 0], [length / 2, i, 0]]
        faces.append([3 * i, 3 * i + 1, 3 * i + 2])
    return np.array(points, np.float64), np.array(faces, np.int64)


def test_slices_hold_equal_estimated_cells():
    points, faces = _segments([3333] * 8)  # 10,000 cells each, 80,000 in all
    np.testing.assert_array_equal(surface.face_cells(points, faces), [10000.0] * 8)
    assert surface.slice_bounds(points, faces, 1).tolist() == [0, 8]
    assert surface.slice_bounds(points, faces, 2).tolist() == list(range(9))  # 8 slices of 10,000
    # 70,000 + 10,000: seven of the eight targets fall in the first face, so two slices, one face each
    points, faces = _segments([23333, 3333])
    assert surface.slice_bounds(points, faces, 2).tolist() == [0, 1, 2]
    points, faces = _segments([333] * 4)  # 4,000 cells: less than a thread's worth
    assert surface.slice_bounds(points, faces, 2).tolist() == [0, 4]
    assert surface.slice_bounds(np.zeros((0, 3)), np.zeros((0, 3), np.int64), 2).tolist() == [0, 0]
    points, faces = _segments([np.inf, 1])  # a face past float64 weighs 2^62
    assert surface.face_cells(points, faces).tolist() == [2.0**62, 4.0]
    many = np.zeros((70000, 3), np.int64)  # past the weighed faces: equal numbers of faces
    assert surface.slice_bounds(np.zeros((1, 3)), many, 2).tolist() == [8750 * i for i in range(9)]


def _texels_table(uv, width, height, skip=0):
    """The first eight arrays of a `color_kernels.texture_table` of one material, as `face_texels` reads them (no texels)."""
    m = len(uv) // 3
    return (np.zeros(m, np.int64), np.asarray(uv, np.float64), np.array([skip], np.uint8), np.ones((1, 4)),
            np.zeros(0, np.uint8), np.zeros(1, np.int64), np.array([width]), np.array([height]))


def test_slices_weigh_the_texels_that_shading_cuts():
    points, faces = _segments([3333] * 8)  # 10,000 cells each
    uv = np.zeros((24, 2))
    uv[:3] = [[0, 0], [1, 0], [0, 1]]  # face 0: half the texture; the others map to a point
    table = _texels_table(uv, 400, 800)  # face 0: 160,000 texels, 0.3 x 160,000 = 48,000 cells more
    np.testing.assert_array_equal(color_kernels.face_texels(table, faces), [160000.0] + [0.0] * 7)
    assert color_kernels.face_texels(_texels_table(uv, 400, 800, skip=1), faces).tolist() == [0.0] * 8
    np.testing.assert_allclose(surface.face_work(points, faces, table), [58000.0] + [10000.0] * 7)
    # 128,000 in all, eight targets 16,000 apart against the running sums 58,000, 68,000, ... 128,000
    assert surface.slice_bounds(points, faces, 2, table).tolist() == [0, 1, 3, 4, 6, 8]
    assert surface.slice_bounds(points, faces, 2).tolist() == list(range(9))  # no table: cells alone
    # a huge texture counts at most 256 texels a cell (such a piece is sampled, not cut); infinite ones too
    np.testing.assert_allclose(surface.face_work(points, faces, _texels_table(uv, 1 << 20, 1 << 20))[0],
                               10000 + 0.3 * 256 * 10000)
    uv[1] = [np.inf, 0]
    assert color_kernels.face_texels(table, faces)[0] == 2.0**62


def test_few_large_faces_split_over_threads_alike(monkeypatch):
    box = trimesh.creation.box()  # 12 faces of 1,250 cells each at 0.02, textured: split by their work
    rng = np.random.default_rng(5)
    texture = rng.integers(0, 256, (64, 64, 4), dtype=np.uint8)
    uv = np.column_stack([box.vertices[:, 0] + box.vertices[:, 2], box.vertices[:, 1] - box.vertices[:, 2]]) + 0.5
    mesh = SourceMesh(vertices=box.vertices, faces=box.faces, uv=uv, vertex_colors=None,
                      face_material=np.zeros(len(box.faces), np.int32),
                      materials=(Material("t", np.ones(4), texture, ("repeat", "repeat")),))
    table = shade_table(mesh, GridOptions(block_size=0.02))
    assert table is not None and len(surface.slice_bounds(box.vertices / 0.02, box.faces, 2, table)) > 2
    results = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("VOXELIZE_THREADS", threads)
        results.append(surface.voxelize_surface(mesh, GridOptions(block_size=0.02)))
    # the faces lie at +-25 in grid units, through the centres of cells -25 .. 25: a shell one cell thick
    assert len(results[0].cells) == 51**3 - 49**3
    for other in results[1:]:
        np.testing.assert_array_equal(other.cells, results[0].cells)
        np.testing.assert_array_equal(other.colors, results[0].colors)


def _raw_hits(mesh, start, stop):
    points = np.ascontiguousarray(mesh.vertices / 0.05)
    origin, dims = surface.grid_frame(points)
    return kernels.surface_hits_raw(points, np.ascontiguousarray(mesh.faces, np.int64), origin, dims, start, stop, True)


@pytest.mark.parametrize("threads", [1, 2])
def test_join_appends_the_slices_in_order_and_empties_them(threads):
    sphere = trimesh.creation.icosphere(subdivisions=3)  # 1,280 faces
    whole = [bytes(memoryview(column)) for column in _raw_hits(sphere, 0, 1280)]
    parts = [_raw_hits(sphere, a, b) for a, b in ((0, 100), (100, 100), (100, 900), (900, 1280))]
    joined = kernels.join_hits(parts, threads)
    assert [bytes(memoryview(column)) for column in joined] == whole
    assert all(memoryview(column).nbytes == 0 for part in parts[1:] for column in part)


def test_join_refuses_what_it_cannot_append_safely():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    a, b = _raw_hits(sphere, 0, 40)[1], _raw_hits(sphere, 40, 80)[1]
    with pytest.raises(ValueError, match="distinct"):
        _kernels.join(a, [b, b])  # twice: the first copy would have emptied it
    with pytest.raises(ValueError, match="distinct"):
        _kernels.join(a, [a])
    with pytest.raises(ValueError, match="distinct"):
        _kernels.join(a, [np.zeros(3)])
    view = np.frombuffer(b, np.int64)
    with pytest.raises(ValueError, match="distinct"):
        _kernels.join(a, [b])  # viewed: its memory must stay
    with pytest.raises(ValueError, match="viewed"):
        _kernels.join(b, [a])
    del view
    before = bytes(memoryview(a)) + bytes(memoryview(b))
    assert bytes(memoryview(_kernels.join(a, [b]))) == before


def test_flat_colour_shortcut_equals_the_general_path():
    from voxelize_cli.voxelizers.block_colors import block_colors, uniform_color
    sphere = trimesh.creation.icosphere(subdivisions=3)
    grey = np.array([0.2, 0.3, 0.4, 1.0])
    mesh = SourceMesh(vertices=sphere.vertices, faces=sphere.faces, uv=None, vertex_colors=None,
                      face_material=(sphere.triangles_center[:, 0] > 0).astype(np.int32),
                      materials=(Material("a", grey), Material("b", grey.copy())))
    options = GridOptions(block_size=0.1)
    assert np.array_equal(uniform_color(mesh, options), grey)  # two materials of one colour are one colour
    flat = surface.voxelize_surface(mesh, options)
    pieces, cells = surface.surface_pieces(mesh, 0.1)  # with areas: the general path
    np.testing.assert_array_equal(block_colors(mesh, pieces, len(cells), options), flat.colors)
    np.testing.assert_array_equal(cells, flat.cells)
    other = SourceMesh(vertices=mesh.vertices, faces=mesh.faces, uv=None, vertex_colors=None,
                       face_material=mesh.face_material, materials=(Material("a", grey), Material("b", np.ones(4))))
    assert uniform_color(other, options) is None
    varied = SourceMesh(vertices=mesh.vertices, faces=mesh.faces, uv=None,
                        vertex_colors=np.column_stack([np.abs(mesh.vertices), np.ones(len(mesh.vertices))]),
                        face_material=np.zeros(len(mesh.faces), np.int32), materials=(Material("a", grey),))
    assert uniform_color(varied, options) is None
    assert np.array_equal(uniform_color(varied, GridOptions(block_size=0.1, texture=False)), grey)


def sampled_block_means(mesh, pieces, k: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(covered (k,) bool, sRGB bytes of the covered blocks): every piece sampled by piece_samples at `spacing`,
    coloured in numpy (surface_colors), area-weighted per block."""
    from voxelize_cli.colors import linear_to_rgba_bytes
    from voxelize_cli.voxelizers.block_colors import surface_colors

    which, bary, weight = color_kernels.piece_samples(pieces.points, pieces.faces, pieces.tri, pieces.block, pieces.cells,
                                                spacing)
    color = surface_colors(mesh, pieces.tri[which], bary)
    block = pieces.block[which]
    total = np.bincount(block, weights=weight, minlength=k)
    mean = np.stack([np.bincount(block, weights=weight * color[:, c], minlength=k) for c in range(4)], 1)
    covered = total > 0
    return covered, linear_to_rgba_bytes(mean[covered] / total[covered, None])


def globe_pieces(vertex_colors: bool = False):
    import dataclasses
    from pathlib import Path

    from voxelize_cli import load

    mesh = load(Path(__file__).resolve().parent.parent / "samples" / "globe.glb")
    if vertex_colors:  # a tint that varies over the globe: the pieces are sampled, not integrated
        rng = np.random.default_rng(5)
        mesh = dataclasses.replace(mesh, vertex_colors=np.c_[rng.uniform(0.3, 1, (len(mesh.vertices), 3)),
                                                             np.ones(len(mesh.vertices))])
    s = float(np.ptp(mesh.vertices, axis=0).max()) / 24
    pieces, cells = surface.surface_pieces(mesh, s)
    return mesh, pieces, cells, s


def test_compiled_texture_means_are_the_dense_limit():
    """Average colours of a textured model: the compiled pass integrates the bilinear texture over each piece
    exactly, so it is what ever denser sampling tends to: against samples 1/16 of a block apart, every block
    within rounding (mean 0.0016); the quarter-block samples of before are 3 off there."""
    from voxelize_cli.voxelizers.block_colors import block_colors

    mesh, pieces, cells, s = globe_pieces()
    got = block_colors(mesh, pieces, len(cells), GridOptions(block_size=s))
    covered, dense = sampled_block_means(mesh, pieces, len(cells), 1 / 16)
    error = np.abs(got[covered].astype(int) - dense.astype(int))
    assert error.max() <= 1 and error.mean() < 0.01
    coarse = np.abs(sampled_block_means(mesh, pieces, len(cells), 0.25)[1].astype(int) - dense.astype(int))
    assert coarse.max() >= 3  # the reference is fine enough to tell the two apart


def test_compiled_texture_sampling_with_vertex_colours_equals_the_numpy_sampler():
    """With vertex colours the pieces are sampled a quarter block apart: the compiled pass against
    piece_samples + surface_colors."""
    from voxelize_cli.voxelizers.block_colors import block_colors

    mesh, pieces, cells, s = globe_pieces(vertex_colors=True)
    got = block_colors(mesh, pieces, len(cells), GridOptions(block_size=s))
    covered, want = sampled_block_means(mesh, pieces, len(cells), 0.25)
    assert np.abs(got[covered].astype(int) - want.astype(int)).max() <= 1


def test_unpack_keys_inverts_the_packing_and_checks_its_input():
    from voxelize_cli import _kernels
    from voxelize_cli.voxelizers.grid import unpack_keys

    origin, dims = np.array([-5, 3, -100]), np.array([7, 11, 13])
    cells = np.stack(np.meshgrid(*[np.arange(o, o + d) for o, d in zip(origin, dims)], indexing="ij"), -1).reshape(-1, 3)
    keys = ((cells[:, 0] - origin[0]) * dims[1] + (cells[:, 1] - origin[1])) * dims[2] + (cells[:, 2] - origin[2])
    np.testing.assert_array_equal(unpack_keys(keys, origin, dims), cells)
    with pytest.raises(ValueError, match="outside the frame"):
        unpack_keys(np.array([7 * 11 * 13]), origin, dims)
    with pytest.raises(ValueError, match="int64"):
        _kernels.unpack_keys(keys.astype(np.int32), (0, 0, 0), (7, 11, 13), np.empty((len(keys), 3), np.int64))


@settings(max_examples=100, deadline=None)
@given(st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(1, 9)), st.integers(0, 2**32 - 1), st.booleans())
def test_unpack_keys_in_any_order(dims, seed, rising):
    # sorted keys take a shortcut within a column (no division): it must give what the division gives, and
    # keys in any order, repeats and column jumps included, too
    from voxelize_cli.voxelizers.grid import unpack_keys

    rng = np.random.default_rng(seed)
    dims, origin = np.array(dims), rng.integers(-50, 50, 3)
    keys = rng.integers(0, int(np.prod(dims)), rng.integers(1, 80))
    keys = np.sort(keys) if rising else keys
    expected = np.column_stack([keys // (dims[1] * dims[2]), keys // dims[2] % dims[1], keys % dims[2]]) + origin
    np.testing.assert_array_equal(unpack_keys(keys, origin, dims), expected)


# ---------------------------------------------------------------- the solid mode's flood fill

def flood_by_labels(walls: np.ndarray) -> np.ndarray:
    """Oracle: scipy's connected components (6-connected) of the empty cells; the one holding (0, 0, 0)."""
    from scipy import ndimage

    labels, _ = ndimage.label(~walls, structure=ndimage.generate_binary_structure(3, 1))
    return (labels == labels[0, 0, 0]) & ~walls


def test_flood_outside_by_hand():
    # a 5^3 grid holding a closed 3^3 shell around one cell: everything but the shell (26) and the
    # enclosed centre (1) is outside: 125 - 27 = 98 cells
    grid = np.zeros((5, 5, 5), np.uint8)
    grid[1:4, 1:4, 1:4] = 1
    grid[2, 2, 2] = 0
    assert kernels.flood_outside(grid, grid.shape) == 98
    assert grid[2, 2, 2] == 0 and (grid[1:4, 1:4, 1:4] != 2).all() and (grid == 2).sum() == 98
    # a hole through one face lets the outside in
    grid = np.zeros((5, 5, 5), np.uint8)
    grid[1:4, 1:4, 1:4] = 1
    grid[2, 2, 2] = grid[2, 2, 3] = 0
    assert kernels.flood_outside(grid, grid.shape) == 100


@settings(max_examples=150, deadline=None)
@given(st.tuples(st.integers(1, 7), st.integers(1, 7), st.integers(1, 40)), st.floats(0, 0.8), st.integers(0, 2**32 - 1))
def test_flood_outside_matches_connected_components(shape, density, seed):
    # rows of up to 40 cells: the flood reads rows eight cells a step, so runs start and end at every offset
    # within a word; walls of any byte but 0 and 2 (0x80 and 0xFF test the zero-byte test's borrow)
    rng = np.random.default_rng(seed)
    walls = rng.random(shape) < density
    walls[0, 0, 0] = False
    grid = np.where(walls, rng.choice(np.array([1, 3, 0x7F, 0x80, 0xFF], np.uint8), shape), 0).astype(np.uint8)
    count = kernels.flood_outside(grid, shape)
    expected = flood_by_labels(walls)
    np.testing.assert_array_equal(grid == 2, expected)
    assert count == expected.sum()


@pytest.mark.parametrize("grid, dims", [
    (np.zeros((2, 2, 2), np.int64), (2, 2, 2)),       # not bytes
    (np.zeros((2, 2, 2), np.uint8), (2, 2, 3)),       # dims that do not match
    (np.zeros((2, 2, 2), np.uint8), (2, 2, 0)),       # empty dims
    (np.zeros((2, 2, 2), np.uint8)[:, :, ::-1], (2, 2, 2)),  # not contiguous
])
def test_flood_outside_checks_what_it_is_given(grid, dims):
    with pytest.raises((ValueError, BufferError)):
        kernels.flood_outside(grid, dims)


def test_interior_runs_by_hand():
    # a closed 5^3 shell of cells encloses its 3^3 core: nine runs along z, one per core column
    box = np.ones((5, 5, 5), bool)
    box[1:4, 1:4, 1:4] = False
    shell = np.argwhere(box) - 7  # anywhere in space, negative coordinates too
    runs = kernels.interior_runs(shell)
    assert runs.tolist() == [[x - 7, y - 7, -6, -4] for x in (1, 2, 3) for y in (1, 2, 3)]
    solid = kernels.solid_cells(shell, runs)
    assert solid.tolist() == (np.argwhere(np.ones((5, 5, 5), bool)) - 7).tolist()
    # one missing wall cell lets the outside in; so does a hole in the middle of the top or of a side
    for hole in ([0, 2, 2], [2, 2, 4], [2, 0, 3], [4, 1, 1]):
        holed = box.copy()
        holed[tuple(hole)] = False
        assert len(kernels.interior_runs(np.argwhere(holed))) == 0, hole
    # walls that meet only along an edge keep the outside out (6-connectivity): a 2 x 2 x 1 hollow turned
    # into a ring of 8 cells in one layer, closed above and below, encloses its centre cell
    ring = np.zeros((3, 3, 3), bool)
    ring[:, :, 0] = ring[:, :, 2] = True
    ring[:, :, 1] = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]  # the corners of the middle layer are empty
    assert kernels.interior_runs(np.argwhere(ring)).tolist() == [[1, 1, 1, 1]]
    # a shell inside a shell: the gap between them is enclosed too, and so is the inner core
    nested = np.ones((7, 7, 7), bool)
    nested[1:6, 1:6, 1:6] = False
    nested[2:5, 2:5, 2:5] = True
    nested[3, 3, 3] = False
    solid = kernels.solid_cells(np.argwhere(nested), kernels.interior_runs(np.argwhere(nested)))
    assert solid.tolist() == np.argwhere(np.ones((7, 7, 7), bool)).tolist()


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.integers(1, 7), st.integers(1, 7), st.integers(1, 9)), st.floats(0.05, 0.9),
       st.integers(0, 2**32 - 1))
def test_interior_runs_fill_what_the_dense_flood_fills(shape, density, seed):
    # the oracle: flood_outside on a dense grid of the cells' box plus a margin (itself checked against
    # scipy's connected components above); the solid cells are the cells it does not reach
    rng = np.random.default_rng(seed)
    occupied = rng.random(shape) < density
    occupied.flat[rng.integers(occupied.size)] = True
    cells = np.argwhere(occupied) + rng.integers(-50, 50, 3)
    origin = cells.min(axis=0) - 1
    dims = tuple(cells.max(axis=0) - origin + 2)
    grid = np.zeros(dims, np.uint8)
    grid[tuple((cells - origin).T)] = 1
    kernels.flood_outside(grid, dims)
    expected = np.argwhere(grid != 2) + origin
    runs = kernels.interior_runs(cells)
    np.testing.assert_array_equal(kernels.solid_cells(cells, runs), expected)
    assert (runs[:, 2] <= runs[:, 3]).all() and len(cells) + (runs[:, 3] - runs[:, 2] + 1).sum() == len(expected)


@pytest.mark.parametrize("cells, why", [
    (np.array([[0, 0, 1], [0, 0, 0]]), "rise strictly"),          # not in (x, y, z) order
    (np.array([[0, 0, 0], [0, 0, 0]]), "rise strictly"),          # a repeat
    (np.array([[0, 0, 2**62]]), "2\\^62"),                       # z + 1 could overflow
    (np.zeros((2, 2), np.int64), "rows of 3"),
])
def test_interior_runs_checks_its_cells(cells, why):
    with pytest.raises(ValueError, match=why):
        _kernels.interior_runs(np.ascontiguousarray(cells, np.int64))
    with pytest.raises(ValueError):
        _kernels.interior_runs(np.zeros((2, 3)))  # float64, not int64


def test_solid_cells_checks_its_runs():
    cells = np.array([[0, 0, 0], [0, 0, 4]])
    ok = np.array([[0, 0, 1, 3]])
    out = np.empty((5, 3), np.int64)
    _kernels.solid_cells(cells, ok, out)
    assert out.tolist() == [[0, 0, z] for z in range(5)]
    for runs, rows in ((np.array([[0, 0, 0, 2]]), 5), (np.array([[0, 0, 3, 1]]), 1),  # meets a cell; upside down
                       (np.array([[0, 0, 1, 3]]), 4), (np.array([[0, 0, 1, 2], [0, 0, 2, 3]]), 6)):  # rows; overlap
        with pytest.raises(ValueError):
            _kernels.solid_cells(cells, runs, np.empty((rows, 3), np.int64))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400), st.integers(0, 2**32 - 1), st.floats(0.05, 3.0))
def test_surface_keys_are_the_distinct_cells_of_the_hits(n, seed, scale):
    # the keys-only mode drops repeats through a small cache: the distinct cells must be exactly the pieces'
    rng = np.random.default_rng(seed)
    points = rng.random((3 * n, 3)) * 12 * scale
    points[1::3] = points[::3] + rng.normal(0, scale, (n, 3))  # small and large triangles, some slivers
    faces = np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    origin, dims = surface.grid_frame(points)
    _, key, _, _ = kernels.surface_hits(points, faces, origin, dims, clip=False)
    got = kernels.surface_keys(points, faces, origin, dims)
    assert len(got) <= len(key)
    np.testing.assert_array_equal(np.unique(got), np.unique(key))
    half = n // 2  # a slice of the faces, as a thread takes it
    part = kernels.surface_keys(points, faces, origin, dims, half, n)
    np.testing.assert_array_equal(np.unique(part), np.unique(kernels.surface_hits(points, faces, origin, dims, half, n,
                                                                                     clip=False)[1]))


def test_surface_hits_refuses_an_unknown_mode():
    points, faces = np.zeros((3, 3)), np.array([[0, 1, 2]], np.int64)
    with pytest.raises(ValueError, match="mode"):
        kernels.surface_hits_raw(points, faces, np.zeros(3, np.int64), np.ones(3, np.int64), mode=7)


@given(st.lists(st.integers(-2**63, 2**63 - 1) | st.integers(-3, 3), max_size=60))
@settings(max_examples=200, deadline=None)
def test_drop_repeats_and_distinct_against_numpy(values):
    from voxelize_cli.voxelizers.grid import distinct

    a = np.array(values, np.int64)
    runs = a.copy()
    count = _kernels.drop_repeats(runs)
    # the first of each run of equal neighbours, in order
    assert runs[:count].tolist() == [v for i, v in enumerate(values) if i == 0 or values[i - 1] != v]
    assert distinct(a).tolist() == np.unique(a).tolist()
    colours = (a & 0xFFFFFFFF).astype(np.uint32)  # colour keys keep their dtype: no widened copy
    assert distinct(colours).dtype == np.uint32 and distinct(colours).tolist() == np.unique(colours).tolist()


def shaded_sums(mesh, pieces, k, shaded):
    """accumulate_textured's block sums and weights, with the surface pass's shades or without them."""
    sums, weights = np.zeros((k, 4)), np.zeros(k)
    textured = np.array([m.texture is not None for m in mesh.materials])
    color_kernels.accumulate_textured(pieces.points, pieces.faces, pieces.tri, pieces.cells, pieces.block, 0.25,
                                mesh.face_material, mesh.uv, mesh.materials,
                                np.array([m.base_color for m in mesh.materials]), textured, None, sums, weights,
                                shaded=pieces.shade if shaded else None)
    return sums, weights


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.6), st.booleans())
@example(434942419, 0.12958008288702944, True)  # a sliver: its block's sums differ by 3e-9 relative
@example(5172, 0.055, True)  # a piece of 2.7e-8 of a face whose uvs span no area: sampled, as the rest of its face
def test_the_surface_pass_shades_each_piece_as_the_colour_pass_would(seed, s, flat_uv):
    """Shading a piece where the surface pass clips it gives the colour pass's sums (which clip each piece
    again, cell by cell) to rounding: the same polygon, cut a row, a column and a cell at a time there, so its
    corners can differ in the last bits and start at another corner (a sliver's mean, its sum over a tiny area
    in texture space, moves by a millionth where its corners move by an ulp). For textured and untextured materials,
    pieces of one cell and of many, and pieces whose uvs have no area (left to be sampled: area -1)."""
    rng = np.random.default_rng(seed)
    vertices = rng.uniform(-1, 1, (12, 3))
    faces = rng.integers(0, 12, (8, 3))
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    if len(faces) == 0:
        return
    vertices[faces[0]] = vertices[faces[0]] * 0.02 + 0.1  # a triangle inside one cell
    uv = rng.uniform(-0.5, 1.5, (12, 2))
    if flat_uv:
        uv[faces[-1]] = [[0.2, 0.3], [0.2, 0.3], [0.7, 0.9]]  # two corners share a uv: no area in the texture
    texture = rng.integers(0, 256, (5, 7, 4), dtype=np.uint8)
    materials = (Material("t", np.array([0.5, 1.0, 0.8, 1.0]), texture, ("repeat", "mirror")),
                 Material("plain", np.array([0.2, 0.4, 0.6, 1.0])))
    mesh = SourceMesh(vertices=vertices, faces=faces, uv=uv, vertex_colors=None,
                      face_material=rng.integers(0, 2, len(faces)), materials=materials)
    options = GridOptions(block_size=s)
    from voxelize_cli.voxelizers.block_colors import shade_table

    pieces, cells = surface.surface_pieces(mesh, s, shade_table(mesh, options))
    plain, _ = surface.surface_pieces(mesh, s)
    np.testing.assert_array_equal(pieces.area, plain.area)  # shading changes nothing else
    np.testing.assert_array_equal(pieces.block, plain.block)
    np.testing.assert_array_equal(pieces.cells, plain.cells)
    shade = pieces.shade
    assert shade.shape == (len(pieces.tri), 5)
    untextured = mesh.face_material[pieces.tri] == 1
    assert (shade[untextured] == 0).all()
    textured = ~untextured & (pieces.area > 0)
    exact = textured & (shade[:, 0] > 0)
    np.testing.assert_allclose(shade[exact, 0], pieces.area[exact], rtol=1e-9)
    assert (shade[textured & ~exact, 0] == -1).all()
    if flat_uv and mesh.face_material[-1] == 0:
        assert (shade[(pieces.tri == len(faces) - 1) & (pieces.area > 0), 0] == -1).all()
    for got, want in zip(shaded_sums(mesh, pieces, len(cells), True), shaded_sums(mesh, plain, len(cells), False)):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)  # a sliver's mean is ill-conditioned


def test_a_shade_by_hand():
    """A triangle of area 0.08 in one cell, on a 1 x 1 texture of byte (128, 64, 255, 51), tinted by
    (0.5, 1, 1, 1): shade = area, then area x tint x the texel's linear value."""
    from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
    from voxelize_cli.voxelizers.block_colors import shade_table

    texel = np.array([[[128, 64, 255, 51]]], np.uint8)
    mesh = SourceMesh(vertices=np.array([[0.0, 0, 0], [0.4, 0, 0], [0, 0.4, 0]]), faces=np.array([[0, 1, 2]]),
                      uv=np.array([[0.1, 0.1], [0.9, 0.2], [0.3, 0.8]]), vertex_colors=None,
                      face_material=np.array([0]), materials=(Material("t", np.array([0.5, 1, 1, 1]), texel),))
    pieces, cells = surface.surface_pieces(mesh, 1.0, shade_table(mesh, GridOptions(block_size=1.0)))
    assert len(cells) == 1
    linear = np.r_[SRGB_BYTE_TO_LINEAR[[128, 64, 255]], 51 / 255]
    np.testing.assert_allclose(pieces.shade[0], np.r_[0.08, 0.08 * np.array([0.5, 1, 1, 1]) * linear], rtol=1e-12)


def test_encoding_means_gives_the_bytes_of_linear_to_rgba_bytes():
    """The compiled encoder against colors.linear_to_rgba_bytes: random colours, values an ulp or a few
    either side of each threshold (where a byte changes) and of the encoder's buckets, out-of-range values and NaN (read as 0); rows of
    no weight are left alone."""
    from voxelize_cli.colors import linear_to_rgba_bytes, srgb_byte_thresholds

    thresholds = srgb_byte_thresholds()
    # by hand: byte 1 begins where 12.92 c reaches half a step (0.5 / 255), byte 255 where the power curve
    # reaches 254.5 / 255; each threshold is the first value of its byte
    assert thresholds[0] == pytest.approx(0.5 / 255 / 12.92, rel=1e-12)
    assert thresholds[254] == pytest.approx(((254.5 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-12)
    as_red = np.zeros((255, 4))
    as_red[:, 0] = thresholds
    np.testing.assert_array_equal(linear_to_rgba_bytes(as_red)[:, 0], np.arange(1, 256))
    as_red[:, 0] = np.nextafter(thresholds, 0)
    np.testing.assert_array_equal(linear_to_rgba_bytes(as_red)[:, 0], np.arange(0, 255))
    near = [thresholds]
    for direction in (-1.0, 2.0):
        t = thresholds
        for _ in range(3):
            t = np.nextafter(t, direction)
            near.append(t)
    edges = np.arange(4097) / 4096  # the encoder looks thresholds up from buckets of 1/4096: their edges too
    near += [edges, np.nextafter(edges, 0)]
    rng = np.random.default_rng(7)
    values = np.concatenate([*near, rng.random(40000), rng.random(4000) ** 4, [-1.0, 0.0, 1.0, 2.0, np.inf]])
    values = values[: len(values) // 4 * 4].reshape(-1, 4)
    weights = rng.uniform(0.5, 2.0, len(values))
    weights[::7] = 0
    sums = values * weights[:, None]
    sums[::7] = 1e300
    out = np.full((len(values), 4), 7, np.uint8)
    color_kernels.encode_means(sums, weights, out)
    covered = weights > 0
    np.testing.assert_array_equal(out[covered], linear_to_rgba_bytes(sums[covered] / weights[covered, None]))
    assert (out[~covered] == 7).all()
    nan = np.zeros((1, 4), np.uint8) + 9
    color_kernels.encode_means(np.full((1, 4), np.nan), np.ones(1), nan)
    assert (nan == 0).all()
    with pytest.raises(ValueError, match="thresholds must rise"):
        _kernels.encode_means(sums, weights, thresholds[::-1].copy(), out)
    with pytest.raises(ValueError, match="out must have"):
        _kernels.encode_means(sums, weights, thresholds, out[:-1])
    with pytest.raises(ValueError, match="weights must hold float64"):
        _kernels.encode_means(sums, weights.astype(np.float32), thresholds, out)


def test_window_counts_by_hand():
    block = np.array([2, 0, 2, 3, 1, 2])
    shaded = np.zeros((6, 5))
    shaded[[0, 3, 4], 0] = -1  # pieces 0 (block 2), 3 (block 3) and 4 (block 1) are to be sampled
    pieces, sampled = color_kernels.window_counts(block, shaded)  # every block
    assert pieces.tolist() == [1, 1, 3, 1] and sampled.tolist() == [0, 1, 1, 1]
    pieces, sampled = color_kernels.window_counts(block, shaded, 2, 3)  # blocks 2, 3, 4
    assert pieces.tolist() == [3, 1, 0] and sampled.tolist() == [1, 1, 0]
    pieces, sampled = color_kernels.window_counts(block, None, 1, 1)
    assert pieces.tolist() == [1] and sampled.tolist() == [0]
