"""Culled, greedy and watertight meshes: hand counts, equal coverage per colour, manifoldness, readers."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import manifold3d
import numpy as np
import pytest
import trimesh
from conftest import assert_valid_gltf, blender_probe
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli import ConvertOptions, convert, save
from voxelize_cli.data import VoxelGrid
from voxelize_cli.errors import OptionError
from voxelize_cli.meshing import MESHERS, WATERTIGHT
from voxelize_cli.meshing.exposed import block_quads

RED, BLUE = (255, 0, 0, 255), (0, 0, 255, 255)


def blocks_of(cells, colors=None, s=1.0) -> VoxelGrid:
    cells = np.array(sorted(map(tuple, cells)), dtype=np.int64).reshape(-1, 3)
    colors = np.tile(np.array([RED], np.uint8), (len(cells), 1)) if colors is None else np.asarray(colors, np.uint8)
    return VoxelGrid(cells=cells, colors=colors, block_size=s)


def triangles(blocks: VoxelGrid) -> dict[str, int]:
    out = {name: len(mesher(blocks).indices) for name, mesher in MESHERS.items()}
    out["watertight"] = len(WATERTIGHT(blocks).indices)
    return out


def cube_cells(n: int):
    return list(itertools.product(range(n), repeat=3))


def test_one_block_is_twelve_triangles_everywhere():
    assert triangles(blocks_of([(0, 0, 0)])) == {"cubes": 12, "culled": 12, "greedy": 12, "watertight": 12}


def test_two_adjacent_blocks():
    same = blocks_of([(0, 0, 0), (1, 0, 0)])
    assert triangles(same) == {"cubes": 24, "culled": 20, "greedy": 12, "watertight": 20}
    mixed = blocks_of([(0, 0, 0), (1, 0, 0)], [RED, BLUE])
    assert triangles(mixed)["greedy"] == 20  # different colours do not merge


def test_solid_cube_of_eight():
    counts = triangles(blocks_of(cube_cells(8)))
    assert (counts["cubes"], counts["culled"], counts["greedy"]) == (6144, 768, 12)


def test_hollow_shell():
    # 5x5x5 without its 3x3x3 core: 6 x 25 outer and 6 x 9 inner faces; greedy: one rectangle per side, 12
    cells = [c for c in cube_cells(5) if not all(1 <= x <= 3 for x in c)]
    counts = triangles(blocks_of(cells))
    assert counts["culled"] == 2 * (6 * 25 + 6 * 9)
    assert counts["greedy"] == 2 * 12


def unit_squares(blocks: VoxelGrid, merge: bool) -> Counter:
    """Every unit square the quads cover: (direction, doubled centre (x, y, z), colour), counted (overlaps show)."""
    corners, dirs, colours = block_quads(blocks, merge)
    frames = [(0, 1, 2), (0, 2, 1), (1, 2, 0), (1, 0, 2), (2, 0, 1), (2, 1, 0)]
    out = Counter()
    for quad, d, rgba in zip(corners, dirs, colours):
        n, u, v = frames[d]
        lo, hi = quad.min(axis=0), quad.max(axis=0)
        colour = tuple(int(c) for c in rgba)
        for cu in range(lo[u] + 1, hi[u], 2):  # centres of the unit squares, doubled
            for cv in range(lo[v] + 1, hi[v], 2):
                centre = [0, 0, 0]
                centre[n], centre[u], centre[v] = int(quad[0][n]), cu, cv
                out[(int(d), tuple(centre), colour)] += 1
    return out


grids = st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 3)), min_size=1, max_size=40,
                 unique=True)
palettes = st.lists(st.sampled_from([RED, BLUE, (0, 255, 0, 255)]), min_size=40, max_size=40)


@settings(max_examples=80, deadline=None)
@given(grids, palettes)
def test_culled_and_greedy_cover_the_same_squares(cells, palette):
    blocks = blocks_of(cells, palette[:len(cells)])
    occupied = {tuple(c) for c in blocks.cells.tolist()}
    culled, greedy = unit_squares(blocks, False), unit_squares(blocks, True)
    assert culled == greedy  # same area per colour and direction, same outline, nothing twice
    assert max(culled.values()) == 1
    # every square lies between a block of its colour and an empty cell
    frames = [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]
    colour_of = {tuple(c): tuple(col) for c, col in zip(blocks.cells.tolist(), blocks.colors.tolist())}
    for (d, centre, colour) in culled:
        n, sign = frames[d]
        inside = list(centre)
        inside[n] -= sign  # the doubled centre of the block behind the square
        inside = tuple(x // 2 for x in inside)
        outside = list(inside)
        outside[n] += sign
        assert inside in occupied and colour_of[inside] == colour and tuple(outside) not in occupied
    assert len(MESHERS["greedy"](blocks).indices) <= len(MESHERS["culled"](blocks).indices)
    for name in ("culled", "greedy"):  # counter-clockwise from outside: the winding's normal is the stored one
        mesh = MESHERS[name](blocks)
        tri = mesh.positions[mesh.indices].astype(np.float64)
        winding = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        winding /= np.linalg.norm(winding, axis=1, keepdims=True)
        np.testing.assert_allclose(winding, mesh.normals[mesh.indices[:, 0]], atol=1e-6)


def manifold_problems(positions: np.ndarray, indices: np.ndarray, volume: float) -> list[str]:
    """What keeps a triangle mesh from being a closed, oriented 2-manifold of the given volume, judged by its own
    vertex indices (no merging of equal positions): [] when nothing does."""
    indices = np.asarray(indices, np.int64)
    n = len(positions)
    problems = []
    directed = indices[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    forward = directed[:, 0] * n + directed[:, 1]
    if len(np.unique(forward)) != len(forward):
        problems.append("a directed edge in two triangles (inconsistent orientation or a shared edge)")
    if not np.isin(directed[:, 1] * n + directed[:, 0], forward).all():
        problems.append("an edge without its reverse (a hole)")
    undirected = np.sort(directed, axis=1)
    _, counts = np.unique(undirected[:, 0] * n + undirected[:, 1], return_counts=True)
    if (counts != 2).any():
        problems.append(f"edges in {sorted(set(counts.tolist()) - {2})} triangles")
    if len(np.unique(np.sort(indices, axis=1), axis=0)) != len(indices):
        problems.append("duplicate triangles")
    a, b, c = (np.asarray(positions, np.float64)[indices[:, i]] for i in range(3))
    if (np.linalg.norm(np.cross(b - a, c - a), axis=1) == 0).any():
        problems.append("a triangle of zero area")
    signed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    if not np.isclose(signed, volume, rtol=1e-9, atol=1e-12):
        problems.append(f"volume {signed} instead of {volume}")
    return problems


def vertex_fans(indices: np.ndarray, n: int) -> np.ndarray:
    """(n,) int: how many separate fans of triangles meet at each vertex (1 for a manifold vertex): the
    triangles around a vertex, joined where they share an edge at it."""
    corners = {}  # (vertex, other end of an edge at it): the triangles with that edge
    for t, tri in enumerate(np.asarray(indices).tolist()):
        for i in range(3):
            v, nxt, prv = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
            for other in (nxt, prv):
                corners.setdefault((v, other), []).append(t)
    links = {}  # per vertex: which of its triangles share an edge at it
    for (v, _other), ts in corners.items():
        for t in ts:
            links.setdefault(v, {}).setdefault(t, set()).update(x for x in ts if x != t)
    fans = np.zeros(n, int)
    for v, graph in links.items():
        seen, count = set(), 0
        for start in graph:
            if start in seen:
                continue
            count += 1
            stack = [start]
            while stack:
                t = stack.pop()
                if t not in seen:
                    seen.add(t)
                    stack.extend(graph[t] - seen)
        fans[v] = count
    return fans


def check_watertight(blocks: VoxelGrid) -> None:
    mesh = WATERTIGHT(blocks)
    s = blocks.block_size
    assert manifold_problems(mesh.positions, mesh.indices, len(blocks) * s**3) == []
    edges = np.sort(mesh.indices[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    tm = trimesh.Trimesh(mesh.positions, mesh.indices, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert np.isclose(tm.volume, len(blocks) * s**3)  # outward orientation: positive volume
    assert (tm.area_faces > 0).all()
    solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.ascontiguousarray(mesh.positions),
                                                tri_verts=np.ascontiguousarray(mesh.indices)))
    assert solid.status() == manifold3d.Error.NoError
    assert np.isclose(solid.volume(), len(blocks) * s**3)
    # no T-junctions: no vertex lies inside an edge (vertices sit on the half-block lattice: corners, and where
    # an edge contact is split, edge midpoints and face centres)
    p = mesh.positions.astype(np.float64)
    a, b = p[edges[:, 0]], p[edges[:, 1]]
    for v in np.unique(p, axis=0):
        t = np.einsum("ij,ij->i", v - a, b - a) / np.einsum("ij,ij->i", b - a, b - a)
        off = np.linalg.norm(a + t[:, None] * (b - a) - v, axis=1)
        assert not ((t > 1e-9) & (t < 1 - 1e-9) & (off < 1e-9 * s)).any()
    assert (vertex_fans(mesh.indices, len(mesh.positions))[np.unique(mesh.indices)] == 1).all()


def edge_neighbourhood(shape):
    return list(itertools.product(*(range(k) for k in shape)))


@pytest.mark.parametrize("shape", [(2, 2, 3), (3, 2, 2), (2, 3, 2)])
def test_watertight_every_occupancy_around_an_edge(shape):
    """All 4,095 non-empty occupancies of the 12 cells around a block edge and its two ends: each edge in
    exactly two triangles by the mesh's own indices, consistent orientation, volume = blocks x s^3."""
    cells = edge_neighbourhood(shape)
    failures = []
    for mask in range(1, 1 << len(cells)):
        chosen = [c for i, c in enumerate(cells) if mask >> i & 1]
        mesh = WATERTIGHT(blocks_of(chosen))
        problems = manifold_problems(mesh.positions, mesh.indices, float(len(chosen)))
        if problems:
            failures.append((chosen, problems))
    assert failures == []


def test_watertight_edge_contact_closed_at_both_ends():
    # The ten blocks: two full layers (x = -1, 1) and, between them, two blocks touching only along
    # an edge whose both ends the layers close. The edge carries four faces; each block's two get a midpoint
    # vertex of their own there.
    cells = [(x, y, z) for x in (-1, 1) for y in (0, 1) for z in (0, 1)] + [(0, 0, 1), (0, 1, 0)]
    blocks = blocks_of(cells)
    check_watertight(blocks)
    mesh = WATERTIGHT(blocks)
    culled = len(MESHERS["culled"](blocks).indices)  # 2 triangles a face
    # the four faces on the shared edge become fans of 5 (4 corners + 1 midpoint, around their centre)
    assert len(mesh.indices) == culled - 4 * 2 + 4 * 5
    positions = {tuple(p) for p in (mesh.positions * 2).astype(int).tolist()}
    assert (0, 1, 1) in positions  # the edge's midpoint, in doubled coordinates


def test_watertight_where_blocks_touch_along_an_edge_or_corner():
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 0)]))
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 1)]))
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)], s=0.25))  # four diagonal blocks


@settings(max_examples=60, deadline=None)
@given(grids)
def test_watertight_random_grids(cells):
    check_watertight(blocks_of(cells, s=0.5))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.3, 0.8))
def test_watertight_dense_random_grids(seed, fill):
    """Dense random 6 x 6 x 6 grids: edge and corner contacts everywhere, closed at their ends."""
    rng = np.random.default_rng(seed)
    cells = np.argwhere(rng.random((6, 6, 6)) < fill)
    if len(cells):
        check_watertight(blocks_of(cells.tolist(), s=0.25))


def test_watertight_keeps_colours_per_triangle(tmp_path):
    blocks = blocks_of([(0, 0, 0), (1, 0, 0)], [RED, BLUE])
    mesh = WATERTIGHT(blocks)
    assert Counter(map(tuple, mesh.face_colors.tolist())) == {RED: 10, BLUE: 10}
    paths = save(mesh, tmp_path / "w.ply") + save(mesh, tmp_path / "w.glb")
    ply = trimesh.load(paths[0], process=False)
    assert ply.is_watertight and ply.visual.kind == "face"
    assert Counter(map(tuple, np.asarray(ply.visual.face_colors).tolist())) == {RED: 10, BLUE: 10}
    assert_valid_gltf(paths[1])


@pytest.mark.parametrize("mesher", ["cubes", "culled", "greedy", "watertight"])
def test_every_mesher_passes_the_validator_and_blender(tmp_path, mesher):
    globe = Path(__file__).resolve().parent.parent / "samples" / "globe.glb"  # our own sample
    options = {"watertight": True} if mesher == "watertight" else {"mesh": mesher}
    report = convert(globe, tmp_path / "g.glb", resolution=24, **options)
    assert report.mesh == mesher and report.output_triangles > 0
    assert report.triangles_vs_cubes == round(report.output_triangles / (12 * report.blocks), 4)
    assert_valid_gltf(tmp_path / "g.glb")
    seen = blender_probe(tmp_path / "g.glb")
    assert seen["faces"] == report.output_triangles, seen
    assert seen["color_attrs"], seen  # the colours as a colour attribute, watertight too (COLOR_0)
    assert seen["materials"] == 1


def test_lean_meshers_refuse_shader_mode():
    for options in (ConvertOptions(mode="shader", mesh="greedy"), ConvertOptions(mode="shader", watertight=True),
                    ConvertOptions(watertight=True, mesh="greedy")):
        with pytest.raises(OptionError):
            options.check()
    assert ConvertOptions(mode="shader").mesher == "cubes" and ConvertOptions().mesher == "greedy"


def test_a_voxel_grid_checks_its_cells():
    # by hand: distinct, sorted (x, then y, then z) int64 cells, one RGBA byte row each
    red = np.array([RED, RED], np.uint8)
    VoxelGrid(cells=np.array([[0, 0, 1], [0, 1, 0]], np.int64), colors=red, block_size=1.0)
    for cells, words in [([[0, 1, 0], [0, 0, 1]], "order"), ([[2, 0, 0], [2, 0, 0]], "distinct"),
                         ([[1, 0, 0], [0, 9, 9]], "order")]:
        with pytest.raises(ValueError, match=words):
            VoxelGrid(cells=np.array(cells, np.int64), colors=red, block_size=1.0)
    with pytest.raises(ValueError, match="int64"):
        VoxelGrid(cells=np.array([[0, 0, 0], [0, 0, 1]], np.int32), colors=red, block_size=1.0)
    with pytest.raises(ValueError, match="uint8"):
        VoxelGrid(cells=np.array([[0, 0, 0], [0, 0, 1]], np.int64), colors=red[:1], block_size=1.0)
    with pytest.raises(ValueError, match="block_size"):
        VoxelGrid(cells=np.zeros((0, 3), np.int64), colors=np.zeros((0, 4), np.uint8), block_size=0.0)
    # across the check's slices of 2^20 rows: a line of cells, one out of order near the end
    line = np.zeros(((1 << 20) + 5, 3), np.int64)
    line[:, 2] = np.arange(len(line))
    VoxelGrid(cells=line, colors=np.zeros((len(line), 4), np.uint8), block_size=1.0)
    line[-2:, 2] = line[-2:, 2][::-1]
    with pytest.raises(ValueError, match="order"):
        VoxelGrid(cells=line, colors=np.zeros((len(line), 4), np.uint8), block_size=1.0)


def test_one_block_per_cell_meshes_take_a_voxel_grid_only():
    from voxelize_cli.api import build_mesh
    from voxelize_cli.data import BlockList
    from voxelize_cli.errors import OptionError
    from voxelize_cli.options import MeshOptions

    grid = blocks_of([(0, 0, 0), (1, 0, 0)])
    shader = BlockList(centers=grid.center_points(), cells=grid.cells, colors=grid.colors, block_size=1.0)
    assert build_mesh(shader).triangle_count == 24  # cubes, the shader mode's default
    assert build_mesh(grid).triangle_count == 12  # greedy: one rectangle per side of the 2 x 1 x 1 box
    for options in (MeshOptions(mesh="greedy"), MeshOptions(mesh="culled"), MeshOptions(watertight=True)):
        with pytest.raises(OptionError, match="one block per cell"):
            build_mesh(shader, options)
