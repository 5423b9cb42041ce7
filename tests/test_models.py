"""Every shared model: loadable ones convert (counts checked against an independent reference),
broken ones fail with one line, and the outputs pass trimesh, the glTF validator and Blender."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
import trimesh
from conftest import MODELS, assert_valid_gltf, blender_probe, need_models
from test_shader import voxel_shader_formula

from voxelize_cli import VoxelizeWarning, convert

# path under ../shared/models -> triangles, from the models' README table (computed there with trimesh)
LOADABLE = {
    "spot/spot.obj": 5856,
    "spot_quads/spot_quadrangulated.obj": 5856,
    "spot_quads/spot_quadrangulated_mtl.obj": 5856,
    "spider/spider.obj": 1368,
    "box_textured/glTF/BoxTextured.gltf": 12,
    "box_textured/glTF-Binary/BoxTextured.glb": 12,
    "box_textured/glTF-Embedded/BoxTextured.gltf": 12,
    "cesium_milk_truck/CesiumMilkTruck.glb": 3624,
    "texture_transform_test/TextureTransformTest.gltf": 24,
    "box_vertex_colors/BoxVertexColors.gltf": 12,
    "stanford_dragon/dragon_vrip_binary.ply": 871414,
    "stanford_dragon/dragon_vrip_res4.ply": 11102,
    "stanford_bunny/stanford-bunny.obj": 69451,
    "stanford_armadillo_remeshed/armadillo.obj": 29170,
    "utah_teapot/teapot.obj": 6320,
    "suzanne/suzanne.obj": 968,
    "obj_vertex_colors/cube_with_vertexcolors.obj": 12,
    "obj_negative_indices/negative_indices.obj": 12,
    "obj_concave_ngon/concave_polygon.obj": 64,
    "broken_obj_missing_texture/spot.obj": 5856,   # loads, with a warning
    "broken_obj_malformed/malformed2.obj": 10,      # loads, with warnings
}
# file -> words its warning must contain
WARNS = {
    "broken_obj_missing_texture/spot.obj": "texture not found",
    "broken_obj_malformed/malformed2.obj": "DefaultDoesNotExist",
}
# file -> words of its one-line error
BROKEN = {
    "broken_glb_truncated/CesiumMilkTruck_truncated_in_bin_chunk.glb": "truncated GLB",
    "broken_glb_truncated/CesiumMilkTruck_truncated_in_json_chunk.glb": "truncated GLB",
    "broken_gltf_accessor_out_of_range/BoxTextured_accessor_out_of_range.gltf": "accessor",
    "broken_gltf_accessor_out_of_range/BoxTextured_index_offset_out_of_range.gltf": "accessor",
    "broken_gltf_index_out_of_range/IndexOutOfRange.gltf": "out of range",
    "broken_gltf_index_out_of_range/AllIndicesOutOfRange.gltf": "out of range",
    "broken_gltf_missing_bin/BoxTextured.gltf": "not found",
    "broken_obj_malformed/malformed.obj": "index 0",
    "broken_obj_malformed/empty.obj": "no triangles",
    "broken_glb_infinite_values/BoxWithInfinites.glb": "non-finite",
}
EXTENSIONS = {".obj", ".gltf", ".glb", ".ply", ".stl"}


def test_every_model_file_is_listed():
    root = need_models()
    found = {str(p.relative_to(root)) for p in root.rglob("*") if p.suffix.lower() in EXTENSIONS}
    assert found == set(LOADABLE) | set(BROKEN)


def block_size_for(path) -> float:
    mesh = trimesh.load(str(path), process=False, force="mesh")
    return float(np.ptp(mesh.vertices, axis=0).max()) / 24


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """Convert every loadable model once to PLY and GLB (shader mode, 24 blocks across)."""
    root = need_models()
    out = tmp_path_factory.mktemp("models")
    results = {}
    for i, name in enumerate(sorted(LOADABLE)):
        s = block_size_for(root / name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VoxelizeWarning)  # checked from the reports below
            ply = convert(root / name, out / f"{i}.ply", mode="shader", block_size=s)
            glb = convert(root / name, out / f"{i}.glb", mode="shader", block_size=s)
        results[name] = (ply, glb, s)
    return results


@pytest.mark.parametrize("name", sorted(LOADABLE))
def test_model_converts_with_one_block_per_kept_triangle(converted, name):
    ply, glb, s = converted[name]
    assert ply.triangles == LOADABLE[name]
    assert ply.blocks + ply.discarded == ply.triangles
    assert ply.blocks > 0
    mesh = trimesh.load(ply.output, process=False)
    assert len(mesh.vertices) == 24 * ply.blocks and len(mesh.faces) == 12 * ply.blocks
    assert len(np.asarray(mesh.visual.vertex_colors)) == 24 * ply.blocks
    assert (glb.blocks, glb.output_triangles) == (ply.blocks, 12 * ply.blocks)
    if name in WARNS:
        assert any(WARNS[name] in w for w in ply.warnings), ply.warnings
    else:
        assert ply.warnings == []


# Not suzanne: 6 of its quads are concave, where trimesh splits along the wrong diagonal and we do not.
REFERENCE = ["spot/spot.obj", "spider/spider.obj", "utah_teapot/teapot.obj",
             "stanford_armadillo_remeshed/armadillo.obj", "cesium_milk_truck/CesiumMilkTruck.glb",
             "box_textured/glTF/BoxTextured.gltf", "stanford_dragon/dragon_vrip_res4.ply"]


@pytest.mark.parametrize("name", REFERENCE)
def test_kept_cells_match_an_independent_reference(converted, name):
    """trimesh's loader + the Voxel Shader's formula in scalar Python give the same multiset of cells."""
    root = need_models()
    ply, _, s = converted[name]
    mesh = trimesh.load(str(root / name), process=False, force="mesh")
    tris = mesh.vertices[mesh.faces]
    kept = [tri for tri in tris.tolist() if not voxel_shader_formula(tri, s)]
    expected = sorted(tuple(round(sum(v[i] for v in tri) / 3 / s) for i in range(3)) for tri in kept)
    out = trimesh.load(ply.output, process=False)
    # each block is 24 vertices; its cell is the rounded centre (the nudge is < 1% of a block)
    centres = np.asarray(out.vertices).reshape(-1, 24, 3).mean(axis=1)
    got = sorted(map(tuple, np.rint(centres / s).astype(int).tolist()))
    assert got == expected


def test_glb_outputs_pass_the_validator(converted):
    assert_valid_gltf(*[glb.output for _, glb, _ in converted.values()])


def test_blender_imports_outputs_with_colours(converted):
    for name in ("spot/spot.obj", "cesium_milk_truck/CesiumMilkTruck.glb"):
        ply, glb, _ = converted[name]
        for report in (glb, ply):
            seen = blender_probe(report.output)
            assert seen["objects"] == 1 and seen["faces"] == 12 * report.blocks, seen
            assert seen["color_attrs"], seen


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_model_fails_with_one_line(tmp_path, name):
    root = need_models()
    out = tmp_path / "out.glb"
    done = subprocess.run([sys.executable, "-m", "voxelize_cli.cli", str(root / name), "-o", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert str(root / name) in lines[0] and BROKEN[name] in lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_spot_colours_come_from_its_texture(converted):
    """Spot's texture is mostly white/beige with dark spots: its blocks are not one flat colour."""
    ply, _, _ = converted["spot/spot.obj"]
    colors = np.asarray(trimesh.load(ply.output, process=False).visual.vertex_colors)[::24, :3]
    assert len(np.unique(colors, axis=0)) > 100
    missing, _, _ = converted["broken_obj_missing_texture/spot.obj"]
    flat = np.asarray(trimesh.load(missing.output, process=False).visual.vertex_colors)[::24, :3]
    assert len(np.unique(flat, axis=0)) == 1  # the fallback material colour everywhere


assert MODELS.name == "models"
