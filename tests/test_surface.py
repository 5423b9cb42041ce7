"""Surface and solid voxelization against independent references; block colours by area."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
import trimesh
from conftest import gltf_doc, need_models, write_gltf
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli import ConvertOptions, load, voxelize
from voxelize_cli.data import Material, SourceMesh
from voxelize_cli.errors import LimitError
from voxelize_cli.options import GridOptions
from voxelize_cli.voxelizers.solid import voxelize_solid
from voxelize_cli.voxelizers.surface import voxelize_surface


def mesh_of(triangles) -> SourceMesh:
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3)
    return SourceMesh(vertices=tri, faces=np.arange(len(tri)).reshape(-1, 3), uv=None, vertex_colors=None,
                      face_material=np.zeros(len(tri) // 3, np.int32),
                      materials=(Material(name="", base_color=np.ones(4)),))


def cells_of(triangles, s=1.0) -> set[tuple[int, int, int]]:
    return set(map(tuple, voxelize_surface(mesh_of(triangles), GridOptions(block_size=s)).cells.tolist()))


def clip_intersects(tri, lo, hi) -> bool:
    """Independent reference: clip the triangle polygon by the box's six planes (Sutherland-Hodgman)."""
    poly = [np.asarray(p, dtype=np.float64) for p in tri]
    for axis, bound in itertools.product(range(3), (0, 1)):
        limit = lo[axis] if bound == 0 else hi[axis]

        def inside(p, axis=axis, bound=bound, limit=limit):
            return p[axis] >= limit if bound == 0 else p[axis] <= limit
        out = []
        for i, cur in enumerate(poly):
            prev = poly[i - 1]
            if inside(cur):
                if not inside(prev):
                    t = (limit - prev[axis]) / (cur[axis] - prev[axis])
                    out.append(prev + t * (cur - prev))
                out.append(cur)
            elif inside(prev):
                t = (limit - prev[axis]) / (cur[axis] - prev[axis])
                out.append(prev + t * (cur - prev))
        poly = out
        if not poly:
            return False
    return True


def reference_cells(triangles, s, eps):
    """Cells the triangles surely intersect (box shrunk by eps) and may intersect (box grown by eps)."""
    sure, maybe = set(), set()
    for tri in triangles:
        t = np.asarray(tri) / s
        lo = np.floor(t.min(axis=0) + 0.5).astype(int) - 1
        hi = np.floor(t.max(axis=0) + 0.5).astype(int) + 1
        for k in itertools.product(*(range(a, b + 1) for a, b in zip(lo, hi))):
            k_arr = np.array(k, dtype=float)
            if clip_intersects(t, k_arr - 0.5 + eps, k_arr + 0.5 - eps):
                sure.add(k)
            if clip_intersects(t, k_arr - 0.5 - eps, k_arr + 0.5 + eps):
                maybe.add(k)
    return sure, maybe


coord = st.floats(-3, 3, allow_nan=False, width=64)
point = st.tuples(coord, coord, coord)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(point, point, point), min_size=1, max_size=3), st.sampled_from([0.5, 1.0, 1.5]))
def test_surface_cells_agree_with_polygon_clipping(triangles, s):
    got = cells_of(triangles, s)
    sure, maybe = reference_cells(triangles, s, 1e-9)
    assert sure <= got <= maybe


@st.composite
def thin_triangles(draw):
    """Collinear corners (a CAD export's zero-area triangle) or a sliver a hair off its line."""
    p, q = np.array(draw(point)), np.array(draw(point))
    t = draw(st.floats(-0.5, 1.5))
    off = draw(st.sampled_from([0.0, 1e-12, 1e-7, 1e-3])) * np.array(draw(st.tuples(*[st.floats(-1, 1)] * 3)))
    return [p.tolist(), q.tolist(), (p + t * (q - p) + off).tolist()]


@settings(max_examples=150, deadline=None)
@given(st.lists(thin_triangles(), min_size=1, max_size=2), st.sampled_from([0.5, 1.0]))
def test_degenerate_and_sliver_cells_agree_with_polygon_clipping(triangles, s):
    # The candidate search walks these along their length (issue 14, item 5): it must still find every cell.
    got = cells_of(triangles, s)
    sure, maybe = reference_cells(triangles, s, 1e-9)
    assert sure <= got <= maybe


def test_a_collinear_triangle_meets_the_cells_its_segment_touches():
    # (0,0,0)-(1,1,1) at s = 0.25 is the diagonal t (1,1,1), t in [0, 4] in grid units: it passes through the
    # shared corner of the 8 cells {k, k+1}^3 at t = k + 1/2, k = 0..3: 4 x 8 cells, 3 counted twice.
    got = cells_of([[[0, 0, 0], [0.5, 0.5, 0.5], [1, 1, 1]]], 0.25)
    assert got == {(k + a, k + b, k + c) for k in range(4) for a in (0, 1) for b in (0, 1) for c in (0, 1)}
    assert len(got) == 29


def test_triangle_spanning_five_blocks():
    # inside the slab y in [-0.5, 0.5], z = 0.25, from x = -0.4 to 4.4: cells x = 0..4 only
    assert cells_of([[[-0.4, -0.4, 0.25], [4.4, -0.4, 0.25], [-0.4, 0.4, 0.25]]]) == {(x, 0, 0) for x in range(5)}


def test_long_sliver_has_no_gaps():
    # a needle from (0.2, 0.2, 0.2) to (9.8, 0.3, 0.2): every cell x = 0..10 (round(9.8) = 10) of row y = 0, z = 0
    got = cells_of([[[0.2, 0.2, 0.2], [9.8, 0.3, 0.2], [9.8, 0.3000001, 0.2]]])
    assert got == {(x, 0, 0) for x in range(11)}


def test_big_triangle_many_blocks_wide():
    # the right triangle x, y >= 0, x + y <= 20 in the plane z = 0.1, block size 1: the square of cell (i, j)
    # (i, j >= 0) meets it when its point nearest the origin inside x, y >= 0 has x + y <= 20
    got = cells_of([[[0, 0, 0.1], [20, 0, 0.1], [0, 20, 0.1]]])
    expected = {(i, j, 0) for i in range(22) for j in range(22) if max(i - 0.5, 0) + max(j - 0.5, 0) <= 20}
    assert got == expected


def test_vertex_on_a_cell_corner():
    tri = [[[0.5, 0.5, 0.5], [0.9, 0.6, 0.6], [0.6, 0.9, 0.6]]]
    got = cells_of(tri)
    assert (1, 1, 1) in got
    assert got <= set(itertools.product((0, 1), repeat=3))
    assert cells_of(tri) == got  # deterministic


def test_one_block_per_cell_sorted():
    sphere = load_sphere()
    blocks = voxelize(sphere, ConvertOptions(resolution=20).voxelize_options(sphere))
    cells = blocks.cells
    assert len(np.unique(cells, axis=0)) == len(cells)
    assert (np.lexsort(cells.T[::-1]) == np.arange(len(cells))).all()
    assert not hasattr(blocks, "centers")  # a VoxelGrid's blocks sit at their cells' centres
    np.testing.assert_allclose(blocks.center_points(), cells * blocks.block_size)


def load_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    return mesh_of(sphere.vertices[sphere.faces])


def winding_inside(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Independent point-in-mesh: generalized winding number (sum of signed solid angles) > 0.5."""
    total = np.zeros(len(points))
    for start in range(0, len(triangles), 256):
        t = triangles[start:start + 256][None] - points[:, None, None, :]  # (q, m, 3, 3)
        a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("qmi,qmi->qm", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("qmi,qmi->qm", a, b) * lc + np.einsum("qmi,qmi->qm", b, c) * la \
            + np.einsum("qmi,qmi->qm", c, a) * lb
        total += (2 * np.arctan2(det, den)).sum(axis=1)
    return total / (4 * np.pi) > 0.5


def check_solid_against_winding(mesh: SourceMesh, s: float):
    solid = voxelize_solid(mesh, GridOptions(block_size=s))
    surface = voxelize_surface(mesh, GridOptions(block_size=s))
    surface_set = set(map(tuple, surface.cells.tolist()))
    solid_set = set(map(tuple, solid.cells.tolist()))
    assert surface_set <= solid_set
    lo, hi = solid.cells.min(axis=0) - 1, solid.cells.max(axis=0) + 1
    grid = np.stack(np.meshgrid(*(np.arange(a, b + 1) for a, b in zip(lo, hi)), indexing="ij"), -1).reshape(-1, 3)
    off_surface = np.array([tuple(c) not in surface_set for c in grid.tolist()])
    grid = grid[off_surface]  # cells the surface passes through (within half a block of it) may differ
    inside = winding_inside(grid * s, mesh.triangles)
    ours = np.array([tuple(c) in solid_set for c in grid.tolist()])
    assert (ours == inside).all(), f"{(ours != inside).sum()} cells differ"
    assert inside.sum() > 0


def test_solid_interior_matches_point_in_mesh_for_a_sphere():
    check_solid_against_winding(load_sphere(), 0.1)


def test_solid_interior_matches_point_in_mesh_for_a_shared_model():
    mesh = load(need_models() / "stanford_armadillo_remeshed" / "armadillo.obj")
    s = float(np.ptp(mesh.vertices, axis=0).max()) / 16
    check_solid_against_winding(mesh, s)


def test_interior_takes_the_nearest_surface_colour():
    # a closed box: the left half of its faces red, the right half blue (by vertex colour per face)
    box = trimesh.creation.box(extents=(6, 2, 2))
    tri = box.vertices[box.faces]
    mesh = SourceMesh(vertices=tri.reshape(-1, 3), faces=np.arange(len(tri) * 3).reshape(-1, 3), uv=None,
                      vertex_colors=None, face_material=(tri.mean(axis=1)[:, 0] > 0).astype(np.int32),
                      materials=(Material("red", np.array([1.0, 0, 0, 1])), Material("blue", np.array([0, 0, 1.0, 1]))))
    # dominant colours keep the surface blocks pure, so any mix inside would come from the fill
    solid = voxelize_solid(mesh, GridOptions(block_size=0.5, color_mode="dominant"))
    inner = solid.colors[(np.abs(solid.cells) <= 1).all(axis=1) & (np.abs(solid.cells[:, 0]) >= 1)]
    assert len(inner) > 0 and set(map(tuple, inner[:, :3].tolist())) <= {(255, 0, 0), (0, 0, 255)}


def two_colour_quad(tmp_path):
    """Quad x in [-0.5, 3.5], y in [-0.5, 0.5], z = 0, textured with red left of u = 7/16 (x = 1.25), blue right."""
    texels = np.zeros((1, 16, 4), np.uint8)
    texels[:, :7] = (255, 0, 0, 255)
    texels[:, 7:] = (0, 0, 255, 255)
    from conftest import data_uri, png_bytes
    material = {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}
    extra = {"images": [{"uri": data_uri(png_bytes(texels), "image/png")}], "textures": [{"source": 0, "sampler": 0}],
             "samplers": [{"wrapS": 33071, "wrapT": 33071}]}
    pos = [[-0.5, -0.5, 0], [3.5, -0.5, 0], [3.5, 0.5, 0], [-0.5, 0.5, 0]]
    uv = [[0, 1], [1, 1], [1, 0], [0, 0]]
    doc = gltf_doc(pos, [0, 1, 2, 0, 2, 3], uv=uv, material=material, extra=extra)
    return load(write_gltf(tmp_path / "quad.gltf", doc))


def test_average_colour_is_the_area_weighted_mix(tmp_path):
    blocks = voxelize_surface(two_colour_quad(tmp_path), GridOptions(block_size=1.0))
    # the quad's edges lie on cell faces (y = +-0.5, x = 3.5), so cells that it only touches may be there
    # too (rows y = -1 and 1, cell x = 4): look at cells 0..3 of row y = 0
    row = {tuple(c): col for c, col in zip(blocks.cells.tolist(), blocks.colors.tolist()) if c[1] == 0}
    assert {(x, 0, 0) for x in range(4)} <= set(row) <= {(x, 0, 0) for x in range(5)}
    assert row[(0, 0, 0)] == [255, 0, 0, 255] and row[(2, 0, 0)] == row[(3, 0, 0)] == [0, 0, 255, 255]
    # cell 1 spans x 0.5..1.5: 3/4 red, 1/4 blue in linear light (the bilinear ramp is symmetric about 1.25)
    from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
    linear = SRGB_BYTE_TO_LINEAR[row[(1, 0, 0)][:3]]
    np.testing.assert_allclose(linear, [0.75, 0, 0.25], atol=0.04)


def test_dominant_colour_never_mixes(tmp_path):
    blocks = voxelize_surface(two_colour_quad(tmp_path), GridOptions(block_size=1.0, color_mode="dominant"))
    colours = set(map(tuple, blocks.colors.tolist()))
    assert colours <= {(255, 0, 0, 255), (0, 0, 255, 255)}
    row = {tuple(c): col for c, col in zip(blocks.cells.tolist(), blocks.colors.tolist()) if c[1] == 0}
    assert row[(1, 0, 0)] == [255, 0, 0, 255]  # 3/4 of it is red


def test_colours_are_deterministic(tmp_path):
    a = voxelize_surface(two_colour_quad(tmp_path), GridOptions(block_size=0.3))
    b = voxelize_surface(two_colour_quad(tmp_path), GridOptions(block_size=0.3))
    assert (a.colors == b.colors).all() and (a.cells == b.cells).all()


@pytest.mark.parametrize("mode", ["surface", "solid"])
def test_every_mode_on_every_loadable_model_gives_a_valid_glb(tmp_path, mode):
    import warnings

    from conftest import assert_valid_gltf
    from test_models import LOADABLE

    from voxelize_cli import VoxelizeWarning, convert
    root = need_models()
    outputs = []
    for i, name in enumerate(sorted(LOADABLE)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VoxelizeWarning)
            report = convert(root / name, tmp_path / f"{i}.glb", mode=mode, resolution=24)
        assert report.blocks > 0
        outputs.append(tmp_path / f"{i}.glb")
    assert_valid_gltf(*outputs)


def box_mesh(open_top: bool = False) -> SourceMesh:
    box = trimesh.creation.box(extents=(1, 1, 1))
    faces = box.faces[box.face_normals[:, 2] < 0.5] if open_top else box.faces
    return SourceMesh(vertices=box.vertices, faces=faces, uv=None, vertex_colors=None,
                      face_material=np.zeros(len(faces), np.int32), materials=(Material("", np.ones(4)),))


def test_enclosed_volume_of_closed_meshes_only():
    from voxelize_cli.voxelizers.solid import enclosed_volume

    assert enclosed_volume(box_mesh()) == pytest.approx(1.0, abs=1e-12)
    assert enclosed_volume(box_mesh(open_top=True)) is None
    flipped = box_mesh()
    flipped = SourceMesh(vertices=flipped.vertices, faces=np.r_[flipped.faces[:1, ::-1], flipped.faces[1:]], uv=None,
                         vertex_colors=None, face_material=flipped.face_material, materials=flipped.materials)
    assert enclosed_volume(flipped) is None  # one triangle wound the other way: not consistent


def _edge_hash_sum(a: np.ndarray, b: np.ndarray) -> int:
    """The edge hash of `kernels.edge_sums`, summed mod 2^64, in Python integers (its oracle)."""
    mask, total = (1 << 64) - 1, 0
    for p, q in zip(a.tolist(), b.tolist()):
        h = (((p & mask) * 0x9E3779B97F4A7C15) & mask) ^ (q & mask)
        h = (h * 0xBF58476D1CE4E5B9) & mask
        total = (total + (h ^ (h >> 31))) & mask
    return total


@given(st.lists(st.tuples(*[st.integers(-2**63, 2**63 - 1)] * 3), max_size=30))
@settings(max_examples=100, deadline=None)
def test_edge_sums_against_python_integers(rows):
    from voxelize_cli.voxelizers import kernels

    faces = np.array(rows, np.int64).reshape(-1, 3)
    a, b, c = faces.T
    forward = (_edge_hash_sum(a, b) + _edge_hash_sum(b, c) + _edge_hash_sum(c, a)) % 2**64
    backward = (_edge_hash_sum(b, a) + _edge_hash_sum(c, b) + _edge_hash_sum(a, c)) % 2**64
    assert kernels.edge_sums(faces) == (forward, backward)


def test_edge_sums_tell_closed_from_open():
    from voxelize_cli.voxelizers import kernels

    edges, back = kernels.edge_sums(box_mesh().faces)
    assert edges == back  # every directed edge has its reverse
    edges, back = kernels.edge_sums(box_mesh(open_top=True).faces)
    assert edges != back


def test_solid_over_max_blocks_is_refused_before_the_work():
    # a closed unit cube in blocks of 0.01 encloses 10^6 blocks (its 60,000-block surface alone would fit)
    started = time.process_time()
    with pytest.raises(LimitError, match=r"at least 999,999 blocks \(the closed model encloses 1 cubic units\)"):
        voxelize_solid(box_mesh(), GridOptions(block_size=0.01, max_blocks=500_000))
    assert time.process_time() - started < 3  # refused up front: the cube's fill takes longer than that
    # the same box without its top is not closed: no bound up front, and its fill leaks out (surface only)
    blocks = voxelize_solid(box_mesh(open_top=True), GridOptions(block_size=0.05, max_blocks=5_000))
    assert blocks.stats["interior_blocks"] == 0


def _two_tiny_triangles(offset, colors=None):
    tiny = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]])
    return SourceMesh(vertices=np.r_[tiny, tiny + offset], faces=np.array([[0, 1, 2], [3, 4, 5]]), uv=None,
                      vertex_colors=colors, face_material=np.zeros(2, np.int32), materials=(Material("", np.ones(4)),))


def test_solid_of_one_colour_needs_no_grid_of_the_box():
    # Two tiny triangles 2000 cells apart: their box holds 8e9 cells (a dense fill grid of 15 GiB, which was
    # refused), but the fill works from the two surface cells, and nothing is enclosed.
    started = time.process_time()
    grid = voxelize_solid(_two_tiny_triangles(2000), GridOptions(block_size=1.0))
    assert grid.cells.tolist() == [[0, 0, 0], [2000, 2000, 2000]]
    assert grid.stats["interior_blocks"] == 0 and grid.colors.tolist() == [[255, 255, 255, 255]] * 2
    assert time.process_time() - started < 3  # no grid of the box was made


def test_solid_interior_colours_over_the_memory_budget_are_refused_before_the_work():
    # 1103^3 cells: 25 GiB with the interior colours (20 bytes a cell) when the colours vary.
    two = np.repeat([[1, 0, 0, 1], [0, 1, 0, 1]], 3, axis=0).astype(np.float64)
    started = time.process_time()
    with pytest.raises(LimitError, match=r"about 25\.0 GiB for its 1,103 x 1,103 x 1,103 grid "
                                         r"\(1,341,919,727 cells, with its interior colours\)"):
        voxelize_solid(_two_tiny_triangles(1100, two), GridOptions(block_size=1.0))
    assert time.process_time() - started < 3  # up front: no grid was made


@pytest.mark.parametrize("x0", range(0, 61, 6))
def test_a_thin_stripe_of_texture_counts_by_its_area(x0):
    # A quad filling one cell's cross-section, textured 64 x 64 white with a black stripe 4 texels wide: the
    # block is the area-weighted mean, 60/64 white in linear light, sRGB byte 248, wherever the stripe lies.
    # (Samples a quarter block apart, 16 texels, missed it or caught it whole: off by up to 7.)
    from voxelize_cli.colors import linear_to_rgba_bytes

    texture = np.full((64, 64, 4), 255, np.uint8)
    texture[:, x0:x0 + 4, :3] = 0
    corners = np.array([[-0.49, -0.49, 0], [0.49, -0.49, 0], [0.49, 0.49, 0], [-0.49, 0.49, 0]], float)
    mesh = SourceMesh(vertices=corners, faces=np.array([[0, 1, 2], [0, 2, 3]]),
                      uv=np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float), vertex_colors=None,
                      face_material=np.zeros(2, np.int32),
                      materials=(Material("t", np.ones(4), texture=texture, wrap=("clamp", "clamp")),))
    grid = voxelize(mesh, GridOptions(block_size=1.0))
    assert linear_to_rgba_bytes(np.array([[60 / 64] * 3 + [1.0]]))[0, 0] == 248
    assert grid.colors.tolist() == [[248, 248, 248, 255]]
