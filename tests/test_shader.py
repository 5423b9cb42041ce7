"""The Voxel Shader algorithm on hand-computed triangles: snapping, the discard test, colour, geometry, offset."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli.data import Material, SourceMesh
from voxelize_cli.meshing.cubes import mesh_cubes
from voxelize_cli.options import ShaderOptions
from voxelize_cli.voxelizers.shader import discard_mask, voxelize_shader


def mesh_of(triangles, colors=None, base=(1.0, 1.0, 1.0, 1.0)) -> SourceMesh:
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3)
    return SourceMesh(
        vertices=tri,
        faces=np.arange(len(tri)).reshape(-1, 3),
        uv=None,
        vertex_colors=None if colors is None else np.asarray(colors, dtype=np.float64),
        face_material=np.zeros(len(tri) // 3, np.int32),
        materials=(Material(name="m", base_color=np.asarray(base, dtype=np.float64)),),
    )


def test_one_triangle_gives_one_block_at_its_snapped_centroid():
    # c = (1/3, 1/3, 0) rounds to cell (0, 0, 0); dist2 = sqrt(2)/3 = 0.471 is below
    # distAvg / 0.7 = ((sqrt(2) + 2 sqrt(5)) / 9) / 0.7 = 0.934, so it is kept.
    blocks = voxelize_shader(mesh_of([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), ShaderOptions(block_size=1.0))
    assert len(blocks) == 1
    assert blocks.cells.tolist() == [[0, 0, 0]]
    # nudged by (c - p) * 0.01
    np.testing.assert_allclose(blocks.centers, [[1 / 300, 1 / 300, 0]])
    assert blocks.stats == {"triangles": 1, "discarded": 0}


def test_block_size_scales_the_grid():
    # c = (2, 2/3, 0) with s = 0.5 -> cell (4, 1, 0), centre (2, 0.5, 0)
    blocks = voxelize_shader(mesh_of([[1, 0, 0], [3, 0, 0], [2, 2, 0]]),
                             ShaderOptions(block_size=0.5, offset_scale=0.0))
    assert blocks.cells.tolist() == [[4, 1, 0]]
    np.testing.assert_allclose(blocks.centers, [[2.0, 0.5, 0.0]])


def test_round_half_to_even():
    # centroid exactly on a cell boundary: x = 0.5 rounds to 0, x = 1.5 rounds to 2
    tri = [[[0, 0, 0], [0.75, 0, 0], [0.75, 0, 0]], [[1, 0, 0], [1.75, 0, 0], [1.75, 0, 0]]]
    blocks = voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0))
    assert blocks.cells[:, 0].tolist() == [0, 2]


def test_two_triangles_in_one_cell_keep_two_blocks_nudged_apart():
    # centroids (0.133, 0.133, 0) and (-0.033, -0.033, 0.1): both in cell 0 and both well inside the threshold
    tri = [[[0, 0, 0], [0.4, 0, 0], [0, 0.4, 0]], [[-0.3, -0.3, 0.1], [0.4, -0.2, 0.1], [-0.2, 0.4, 0.1]]]
    blocks = voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0))
    assert blocks.cells.tolist() == [[0, 0, 0], [0, 0, 0]]
    c = np.array(tri).mean(axis=1)
    np.testing.assert_allclose(blocks.centers, c * 0.01)
    assert not np.allclose(blocks.centers[0], blocks.centers[1])


def test_small_triangle_far_from_its_cell_centre_is_discarded():
    # c = (0.40333, 0.40333, 0.4): dist2 = 0.697; distAvg = 0.00654, threshold 0.00934 -> discarded
    tri = [[0.4, 0.4, 0.4], [0.41, 0.4, 0.4], [0.4, 0.41, 0.4]]
    blocks = voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0))
    assert len(blocks) == 0 and blocks.stats["discarded"] == 1
    kept = voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0, discard=False))
    assert kept.cells.tolist() == [[0, 0, 0]] and kept.stats["discarded"] == 0


def test_zero_area_triangle_is_never_discarded():
    # Collinear, exactly representable: sides 0.125, 0.125, 0.25 -> Heron gives exactly 0, the ratio is
    # inf/inf = NaN and the comparison is false. Its c = (0.375, 0.25, 0.25) is 0.515 from the cell centre,
    # far past distAvg / 0.7 = 0.119, so a triangle with any area there would be discarded.
    degenerate = [[0.25, 0.25, 0.25], [0.375, 0.25, 0.25], [0.5, 0.25, 0.25]]
    assert not discard_mask(np.array([degenerate]), 1.0)[0]
    slim = [[0.25, 0.25, 0.25], [0.375, 0.25, 0.25], [0.5, 0.2500001, 0.25]]
    assert discard_mask(np.array([slim]), 1.0)[0]
    point = [[0.3, 0.3, 0.3]] * 3
    assert not discard_mask(np.array([point]), 1.0)[0]


def voxel_shader_formula(tri, s) -> bool:
    """The Voxel Shader's test written out literally with scalar math, as an independent reference."""
    c = [sum(v[i] for v in tri) / 3 for i in range(3)]
    p = [round(x / s) * s for x in c]  # Python's round is also half-to-even
    dist2 = math.dist(c, p)
    dist_avg = sum(math.dist(v, c) for v in tri) / 3
    a, b, cc = math.dist(tri[0], tri[1]), math.dist(tri[1], tri[2]), math.dist(tri[2], tri[0])
    h = (a + b + cc) / 2
    prod = h * (h - a) * (h - b) * (h - cc)
    tri_surface = math.sqrt(prod) if prod >= 0 else math.nan
    quad = s * s
    tris_in_block = quad / tri_surface if tri_surface != 0 else math.inf
    with np.errstate(invalid="ignore"):
        ratio = np.float64(tris_in_block) / np.float64(tris_in_block * 0.7)
    return bool(dist2 > dist_avg * ratio)


coord = st.floats(-10, 10, allow_nan=False, width=64)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord), min_size=3, max_size=3), st.sampled_from([0.1, 0.5, 1.0, 3.0]))
def test_discard_matches_the_literal_formula(tri, s):
    assert bool(discard_mask(np.array([tri], dtype=np.float64), s)[0]) == voxel_shader_formula(tri, s)


def test_block_colour_is_the_linear_mean_of_the_corners():
    # Red, green, blue corners average to 1/3 in linear light -> sRGB byte round(0.6125 * 255) = 156,
    # not the 85 that averaging the sRGB bytes would give.
    colors = [[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]]
    blocks = voxelize_shader(mesh_of([[0, 0, 0], [1, 0, 0], [0, 1, 0]], colors=colors), ShaderOptions(block_size=1.0))
    assert blocks.colors.tolist() == [[156, 156, 156, 255]]


def test_no_texture_gives_the_diffuse_colour():
    colors = [[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]]
    mesh = mesh_of([[0, 0, 0], [1, 0, 0], [0, 1, 0]], colors=colors, base=(0.5, 0.5, 0.5, 1))
    plain = voxelize_shader(mesh, ShaderOptions(block_size=1.0, texture=False))
    assert plain.colors.tolist() == [[188, 188, 188, 255]]  # linear 0.5 is sRGB 0.7354 -> 188
    orange = voxelize_shader(mesh, ShaderOptions(block_size=1.0, texture=False, diffuse_color=(1.0, 0.5, 0.0, 1.0)))
    assert orange.colors.tolist() == [[255, 188, 0, 255]]


def test_cube_geometry_has_24_vertices_12_outward_ccw_triangles():
    blocks = voxelize_shader(mesh_of([[0, 0, 0], [1, 0, 0], [0, 1, 0]]), ShaderOptions(block_size=2.0, offset_scale=0))
    mesh = mesh_cubes(blocks)
    assert mesh.positions.shape == (24, 3) and mesh.indices.shape == (12, 3)
    np.testing.assert_allclose(mesh.positions.min(0), [-1, -1, -1])
    np.testing.assert_allclose(mesh.positions.max(0), [1, 1, 1])
    tri = mesh.positions[mesh.indices].astype(np.float64)
    geometric = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    stored = mesh.normals[mesh.indices[:, 0]]
    # counter-clockwise seen from outside: the winding normal is the stored outward normal
    np.testing.assert_allclose(geometric / np.linalg.norm(geometric, axis=1, keepdims=True), stored, atol=1e-6)
    assert (np.einsum("ij,ij->i", tri.mean(axis=1), stored) > 0).all()  # faces point away from the centre
    assert sorted(map(tuple, np.unique(mesh.normals, axis=0).astype(int))) == sorted(
        [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)])
    assert (mesh.colors == blocks.colors[0]).all()


def test_offset_moves_all_24_vertices_by_the_same_amount():
    tri = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    still = mesh_cubes(voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0, offset_scale=0)))
    moved = mesh_cubes(voxelize_shader(mesh_of(tri), ShaderOptions(block_size=1.0, offset_scale=0.5)))
    np.testing.assert_allclose(moved.positions - still.positions, np.tile([1 / 6, 1 / 6, 0], (24, 1)), atol=1e-6)
