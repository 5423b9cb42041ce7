"""Texture sampling: bilinear between known texels, wrap modes, and V orientation through each loader."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TEX2, gltf_doc, textured_material, write_gltf, write_png
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from voxelize_cli import load
from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
from voxelize_cli.options import ShaderOptions
from voxelize_cli.voxelizers.block_colors import sample_bilinear, wrap_indices
from voxelize_cli.voxelizers.shader import voxelize_shader


def lin(rgba):
    out = SRGB_BYTE_TO_LINEAR[np.asarray(rgba, dtype=np.uint8)]
    out[..., 3] = np.asarray(rgba)[..., 3] / 255
    return out


@pytest.mark.parametrize("uv, expected", [
    ((0.25, 0.25), lin([255, 0, 0, 255])),          # centre of texel (0, 0): red exactly
    ((0.75, 0.25), lin([0, 255, 0, 255])),          # texel (1, 0): green
    ((0.25, 0.75), lin([0, 0, 255, 255])),          # texel (0, 1), the bottom row: blue
    ((0.5, 0.25), [0.5, 0.5, 0.0, 1.0]),            # halfway red -> green, in linear light
    ((0.5, 0.5), [0.5, 0.5, 0.5, 1.0]),             # the four texels' mean: (1+0+0+1)/4 = 0.5 per channel
    ((0.375, 0.25), [0.75, 0.25, 0.0, 1.0]),        # a quarter of the way from red to green
])
def test_bilinear_between_known_texels(uv, expected):
    got = sample_bilinear(TEX2, np.array([uv]), ("clamp", "clamp"))[0]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_wrap_indices():
    i = np.array([-3, -2, -1, 0, 1, 2, 3, 4])
    assert wrap_indices(i, 2, "repeat").tolist() == [1, 0, 1, 0, 1, 0, 1, 0]
    assert wrap_indices(i, 2, "clamp").tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    # mirrored repeat on 2 texels: ... 1 0 | 0 1 | 1 0 ...  (index -1 mirrors onto 0)
    assert wrap_indices(i, 2, "mirror").tolist() == [1, 1, 0, 0, 1, 1, 0, 0]


@pytest.mark.parametrize("wrap, expected", [
    ("repeat", [0, 1, 0, 1]),   # u = -0.25 lands on texel 1 (green) under repeat
    ("clamp", [1, 0, 0, 1]),    # clamps to texel 0 (red)
    ("mirror", [1, 0, 0, 1]),   # mirrors onto u = 0.25: red
])
def test_wrap_modes_outside_the_unit_square(wrap, expected):
    got = sample_bilinear(TEX2, np.array([[-0.25, 0.25]]), (wrap, wrap))[0]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_repeat_far_outside():
    got = sample_bilinear(TEX2, np.array([[6.25, -3.75]]), ("repeat", "repeat"))[0]
    np.testing.assert_allclose(got, [1, 0, 0, 1], atol=1e-9)  # same texel as (0.25, 0.25)


def one_triangle_obj(tmp_path, vt, mtl_line="map_Kd tex.png", extra_mtl=""):
    write_png(tmp_path / "tex.png")
    (tmp_path / "m.mtl").write_text(f"newmtl m\nKd 0.2 0.2 0.2\n{extra_mtl}{mtl_line}\n")
    (tmp_path / "m.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\n" + "".join(f"vt {u} {v}\n" for u, v in vt)
        + "usemtl m\nf 1/1 2/2 3/3\n")
    return tmp_path / "m.obj"


def block_color(path):
    return voxelize_shader(load(path), ShaderOptions(block_size=1.0)).colors[0].tolist()


def test_obj_v_origin_is_the_image_bottom(tmp_path):
    # OBJ v = 0.75 is near the top of the image: the top-left texel is red.
    assert block_color(one_triangle_obj(tmp_path, [(0.25, 0.75)] * 3)) == [255, 0, 0, 255]
    assert block_color(one_triangle_obj(tmp_path, [(0.25, 0.25)] * 3)) == [0, 0, 255, 255]


def test_gltf_v_origin_is_the_image_top(tmp_path):
    material, extra = textured_material()
    for uv, expected in (((0.25, 0.25), [255, 0, 0, 255]), ((0.25, 0.75), [0, 0, 255, 255])):
        doc = gltf_doc([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [0, 1, 2], uv=[uv] * 3, material=material, extra=extra)
        assert block_color(write_gltf(tmp_path / "t.gltf", doc)) == expected


def test_three_corner_samples_are_averaged(tmp_path):
    # corners on red, green and white texels: linear mean (2/3, 2/3, 1/3) -> sRGB bytes 213, 213, 156
    path = one_triangle_obj(tmp_path, [(0.25, 0.75), (0.75, 0.75), (0.75, 0.25)])
    assert block_color(path) == [213, 213, 156, 255]


def test_diffuse_colour_replaces_only_untextured_materials(tmp_path):
    from voxelize_cli.colors import parse_hex_color
    path = one_triangle_obj(tmp_path, [(0.25, 0.75)] * 3)
    orange = tuple(parse_hex_color("#ff8800"))
    textured = voxelize_shader(load(path), ShaderOptions(block_size=1.0, diffuse_color=orange))
    assert textured.colors[0].tolist() == [255, 0, 0, 255]  # the red texel, not tinted
    flat = voxelize_shader(load(path), ShaderOptions(block_size=1.0, diffuse_color=orange, texture=False))
    assert flat.colors[0].tolist() == [255, 136, 0, 255]


def test_non_finite_uvs_do_not_crash_sampling():
    got = sample_bilinear(TEX2, np.array([[np.nan, np.inf], [-np.inf, 0.25]]), ("repeat", "repeat"))
    assert np.isfinite(got).all()


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.sampled_from(["repeat", "clamp", "mirror"]),
       st.sampled_from(["repeat", "clamp", "mirror"]), st.integers(0, 2**32 - 1),
       st.lists(st.floats(-5, 5) | st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300]), min_size=2, max_size=40))
def test_the_compiled_sampler_is_the_numpy_one_bit_for_bit(w, h, wrap_u, wrap_v, seed, coords):
    # the production sampler (compiled) against the numpy sampler it replaced (tests/oracles/sampling.py)
    from oracles.sampling import sample_bilinear as numpy_sampler

    texture = np.random.default_rng(seed).integers(0, 256, (h, w, 4), dtype=np.uint8)
    uv = np.array(coords[: len(coords) // 2 * 2], np.float64).reshape(-1, 2)
    ours, theirs = sample_bilinear(texture, uv, (wrap_u, wrap_v)), numpy_sampler(texture, uv, (wrap_u, wrap_v))
    assert ours.tobytes() == theirs.tobytes()


def dense_triangle_mean(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str], n: int = 300) -> np.ndarray:
    """Linear RGBA mean of the bilinear texture over the triangle with corner UVs (3, 2): the centroids of its
    n x n equal sub-triangles, sampled by the numpy sampler (tests/oracles/sampling.py)."""
    from oracles.sampling import sample_bilinear as numpy_sampler

    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j <= n - 1)
    down = (i + j <= n - 2)
    b1 = np.concatenate([(i[up] + 1 / 3) / n, (i[down] + 2 / 3) / n])
    b2 = np.concatenate([(j[up] + 1 / 3) / n, (j[down] + 2 / 3) / n])
    points = (1 - b1 - b2)[:, None] * uv[0] + b1[:, None] * uv[1] + b2[:, None] * uv[2]
    return numpy_sampler(texture, points, wrap).mean(axis=0)


@settings(max_examples=80, deadline=None)
@given(w=st.integers(1, 5), h=st.integers(1, 5), wrap_u=st.sampled_from(["repeat", "clamp", "mirror"]),
       wrap_v=st.sampled_from(["repeat", "clamp", "mirror"]), seed=st.integers(0, 2**32 - 1))
def test_a_pieces_texture_mean_is_the_limit_of_dense_samples(w, h, wrap_u, wrap_v, seed):
    """One triangle inside one block: its block's colour sum is its area times the exact mean of the bilinear
    texture over it (cut along the texel cells, each part by its moments), which dense sampling approaches."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    vertices = rng.uniform(-0.45, 0.45, (3, 3))
    uv = rng.uniform(-0.5, 1.5, (3, 2))
    weight, mean = one_piece_mean(vertices, uv, texture, (wrap_u, wrap_v))
    a, b, c = vertices
    assert weight == pytest.approx(np.linalg.norm(np.cross(b - a, c - a)) / 2, rel=1e-12)
    np.testing.assert_allclose(mean, dense_triangle_mean(texture, uv, (wrap_u, wrap_v)), atol=2e-3)


def one_piece_mean(vertices: np.ndarray, uv: np.ndarray, texture: np.ndarray, wrap: tuple[str, str]):
    """The weight and linear RGBA mean (4,) that the colour pass gives the one piece of a triangle inside one
    block (vertices (3, 3) within 0.5 of the origin, block size 1), for corner uvs (3, 2) on texture."""
    from voxelize_cli.data import Material, SourceMesh
    from voxelize_cli.voxelizers import color_kernels, surface

    mesh = SourceMesh(vertices=vertices, faces=np.array([[0, 1, 2]]), uv=uv, vertex_colors=None,
                      face_material=np.array([0]), materials=(Material("t", np.ones(4), texture, wrap),))
    pieces, cells = surface.surface_pieces(mesh, 1.0)
    assert len(cells) == 1 and len(pieces.tri) == 1
    sums, weights = np.zeros((1, 4)), np.zeros(1)
    color_kernels.accumulate_textured(pieces.points, pieces.faces, pieces.tri, pieces.cells, pieces.block, 0.25,
                                mesh.face_material, uv, mesh.materials, np.ones((1, 4)),
                                np.array([True]), None, sums, weights)
    return weights[0], sums[0] / weights[0]


@settings(max_examples=150, deadline=None)
@given(w=st.integers(1, 12), h=st.integers(1, 12), wrap_u=st.sampled_from(["repeat", "clamp", "mirror"]),
       wrap_v=st.sampled_from(["repeat", "clamp", "mirror"]), seed=st.integers(0, 2**32 - 1),
       span=st.floats(0.05, 2.0))
def test_a_pieces_texture_mean_over_many_texel_cells_is_the_clipped_integral(w, h, wrap_u, wrap_v, seed, span):
    """A piece over many texel cells (integrated along its edges, Green's theorem) has the mean that clipping
    it to every texel cell gives (tests/oracles/texture_mean.py), to rounding: the cells it covers whole, the
    ones its edges cross and the wrap modes past the texture's sides."""
    from oracles.texture_mean import exact_triangle_mean

    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    vertices = rng.uniform(-0.45, 0.45, (3, 3))
    uv = rng.uniform(-0.5, 1.0, 2) + rng.uniform(0, span, (3, 2))
    texels = uv * [w, h] - 0.5
    box = np.prod(np.floor(texels.max(0)) - np.floor(texels.min(0)) + 1)
    (ax, ay), (bx, by) = texels[1] - texels[0], texels[2] - texels[0]
    twice_area = abs(ax * by - ay * bx)
    assume(box <= 256 and twice_area > 1e-3)  # past 256 texel cells a piece is sampled instead
    _, mean = one_piece_mean(vertices, uv, texture, (wrap_u, wrap_v))
    np.testing.assert_allclose(mean, exact_triangle_mean(texture, uv, (wrap_u, wrap_v)), rtol=0, atol=1e-9)


@pytest.mark.parametrize("uv", [[[0.2, 0.3], [0.2, 0.3], [0.9, 0.6]],    # two corners share a uv
                                [[0.4, 0.1], [0.4, 0.8], [0.4, 0.5]],    # every corner on one line u = 0.4
                                [[0.1, 0.1], [0.5, 0.5], [0.9, 0.9]]])   # a diagonal line
def test_a_piece_mapped_onto_a_line_of_the_texture_gets_that_lines_colours(uv):
    """A triangle whose uvs have no area (a modelling shortcut in the milk truck) takes the texture along the
    line, as dense samples do: its pieces' area in texture space is rounding, never a weight to divide by (the
    bug it caught: 252 instead of 193 for such a piece)."""
    from voxelize_cli.data import Material, SourceMesh
    from voxelize_cli.voxelizers import color_kernels, surface

    texture = np.random.default_rng(1).integers(0, 256, (8, 8, 4), dtype=np.uint8)
    uv = np.array(uv, np.float64)
    vertices = np.array([[-0.4, -0.3, 0.1], [0.4, -0.2, -0.1], [0.0, 0.4, 0.2]])
    mesh = SourceMesh(vertices=vertices, faces=np.array([[0, 1, 2]]), uv=uv, vertex_colors=None,
                      face_material=np.array([0]), materials=(Material("t", np.ones(4), texture),))
    pieces, cells = surface.surface_pieces(mesh, 0.25)  # pieces cut by the cells: their uvs are interpolated
    assert len(cells) > 4
    sums, weights = np.zeros((len(cells), 4)), np.zeros(len(cells))
    color_kernels.accumulate_textured(pieces.points, pieces.faces, pieces.tri, pieces.cells, pieces.block, 0.25,
                                mesh.face_material, uv, mesh.materials, np.ones((1, 4)),
                                np.array([True]), None, sums, weights)
    # the pieces tile the triangle: their area-weighted mean is the triangle's (within the sampler's accuracy)
    np.testing.assert_allclose(sums.sum(0) / weights.sum(), dense_triangle_mean(texture, uv, ("repeat", "repeat")),
                               atol=0.03)


def test_first_pieces_are_each_blocks_lowest_numbered_piece():
    from voxelize_cli.voxelizers.block_colors import first_pieces

    block = np.array([3, 1, 3, 0, 1, 2, 0, 3])  # piece i lies in block block[i]
    np.testing.assert_array_equal(first_pieces(block, np.array([0, 1, 2, 3]), 4), [3, 1, 5, 0])
    np.testing.assert_array_equal(first_pieces(block, np.array([1, 3]), 5), [1, 0])
    assert first_pieces(block, np.array([], np.int64), 4).tolist() == []
    # and on real pieces: as rank_keys finds each block's first position, with every block asked for
    from voxelize_cli.data import Material, SourceMesh
    from voxelize_cli.voxelizers import kernels, surface

    mesh = SourceMesh(vertices=np.array([[0, 0, 0], [4.3, 0.2, 0.1], [0.4, 3.7, 2.9], [3, 3, 3]], float),
                      faces=np.array([[0, 1, 2], [1, 3, 2]]), uv=None, vertex_colors=None,
                      face_material=np.array([0, 0]), materials=(Material("m", np.ones(4), None),))
    pieces, cells = surface.surface_pieces(mesh, 0.5)
    _, _, first = kernels.rank_keys(pieces.block)  # blocks rank as their cells' keys: 0 .. k - 1, each present
    np.testing.assert_array_equal(first_pieces(pieces.block, np.arange(len(cells)), len(cells)), first)


@pytest.mark.parametrize("textured, colored", [(True, False), (False, True), (True, True)])
def test_average_colours_summed_a_window_of_blocks_at_a_time_are_the_same_bytes(monkeypatch, textured, colored):
    # The average colours sum a window of blocks at a time (every block's values are added in the same order
    # in any window), so windows of 7 blocks give the bytes of one window for all: shaded textured pieces
    # (textured), plain pieces at their centroids (colored) and sampled ones (both: vertex colours x texture).
    import trimesh

    from voxelize_cli.data import Material, SourceMesh
    from voxelize_cli.options import GridOptions
    from voxelize_cli.voxelizers import block_colors as colors_module
    from voxelize_cli.voxelizers import surface
    from voxelize_cli.voxelizers.visibility import exposed_faces, visible_pieces

    rng = np.random.default_rng(7)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = sphere.vertices
    uv = np.column_stack([0.5 + np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi), 0.5 + np.arcsin(v[:, 2]) / np.pi])
    texture = rng.integers(0, 256, (16, 16, 4), dtype=np.uint8) if textured else None
    materials = (Material("a", np.array([1.0, 0.8, 0.6, 1.0]), texture), Material("b", np.array([0.2, 0.4, 0.9, 1.0]),
                                                                               None))
    mesh = SourceMesh(vertices=v * 6, faces=sphere.faces, uv=uv if textured else None,
                      vertex_colors=rng.uniform(0, 1, (len(v), 4)) if colored else None,
                      face_material=(np.arange(len(sphere.faces)) % 3 == 0).astype(np.int64), materials=materials)
    options = GridOptions(block_size=1.0)
    pieces, cells = surface.surface_pieces(mesh, 1.0, colors_module.shade_table(mesh, options))
    visible = visible_pieces(pieces, cells, exposed_faces(cells))
    whole = [colors_module.block_colors(mesh, pieces, len(cells), options, use) for use in (None, visible)]
    monkeypatch.setattr(colors_module, "_BLOCKS_PER_WINDOW", 7)
    assert len(cells) > 20 * 7  # many windows
    for use, expected in zip((None, visible), whole):
        np.testing.assert_array_equal(colors_module.block_colors(mesh, pieces, len(cells), options, use), expected)
