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


def check_watertight(blocks: VoxelGrid) -> None:
    mesh = WATERTIGHT(blocks)
    s = blocks.block_size
    edges = np.sort(mesh.indices[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()  # every edge in exactly two triangles
    tm = trimesh.Trimesh(mesh.positions, mesh.indices, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert np.isclose(tm.volume, len(blocks) * s**3)  # outward orientation: positive volume
    assert (tm.area_faces > 0).all()
    solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.ascontiguousarray(mesh.positions),
                                                tri_verts=np.ascontiguousarray(mesh.indices)))
    assert solid.status() == manifold3d.Error.NoError
    assert np.isclose(solid.volume(), len(blocks) * s**3)
    # no T-junctions: every edge is a block edge (s) or a face diagonal (s sqrt 2) between grid points, so no
    # grid point, hence no vertex, lies inside one
    lengths = np.linalg.norm(mesh.positions[edges[:, 0]] - mesh.positions[edges[:, 1]], axis=1)
    assert (np.isclose(lengths, s, rtol=1e-5) | np.isclose(lengths, s * np.sqrt(2), rtol=1e-5)).all()


def test_watertight_where_blocks_touch_along_an_edge_or_corner():
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 0)]))
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 1)]))
    check_watertight(blocks_of([(0, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 1)], s=0.25))  # four diagonal blocks


@settings(max_examples=60, deadline=None)
@given(grids)
def test_watertight_random_grids(cells):
    check_watertight(blocks_of(cells, s=0.5))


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
    if mesher == "watertight":
        assert seen["materials"] > 1  # one material per colour
    else:
        assert seen["color_attrs"], seen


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
    from voxelize_cli.data import BlockList, MeshOptions
    from voxelize_cli.errors import OptionError

    grid = blocks_of([(0, 0, 0), (1, 0, 0)])
    shader = BlockList(centers=grid.center_points(), cells=grid.cells, colors=grid.colors, block_size=1.0)
    assert build_mesh(shader).triangle_count == 24  # cubes, the shader mode's default
    assert build_mesh(grid).triangle_count == 12  # greedy: one rectangle per side of the 2 x 1 x 1 box
    for options in (MeshOptions(mesher="greedy"), MeshOptions(mesher="culled"), MeshOptions(watertight=True)):
        with pytest.raises(OptionError, match="one block per cell"):
            build_mesh(shader, options)
