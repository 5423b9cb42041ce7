"""The glTF reader: transforms, texCoord sets, KHR_texture_transform, samplers, COLOR_0, broken files."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
from conftest import gltf_doc, need_models, textured_material, write_gltf

from voxelize_cli import load
from voxelize_cli.colors import linear_to_rgba_bytes
from voxelize_cli.errors import ParseError, VoxelizeWarning
from voxelize_cli.options import ShaderOptions
from voxelize_cli.voxelizers.shader import voxelize_shader

TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


def colour_of(path):
    return voxelize_shader(load(path), ShaderOptions(block_size=1.0)).colors[0].tolist()


def test_node_transforms_apply_down_the_tree(tmp_path):
    # parent: translate (10, 0, 0); child: rotate 90 degrees about Z, scale 2
    q = [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    nodes = [{"translation": [10, 0, 0], "children": [1]}, {"rotation": q, "scale": [2, 2, 2], "mesh": 0}]
    doc = gltf_doc(TRI, [0, 1, 2], nodes=nodes)
    doc["scenes"] = [{"nodes": [0]}]
    mesh = load(write_gltf(tmp_path / "t.gltf", doc))
    # (1,0,0) -> scale (2,0,0) -> rotate (0,2,0) -> translate (10,2,0); (0,1,0) -> (-2,0,0) -> (8,0,0)
    np.testing.assert_allclose(mesh.triangles[0], [[10, 0, 0], [10, 2, 0], [8, 0, 0]], atol=1e-12)


def test_node_matrix_is_column_major(tmp_path):
    matrix = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 5, 6, 7, 1]  # translation (5, 6, 7)
    doc = gltf_doc(TRI, [0, 1, 2], nodes=[{"matrix": matrix, "mesh": 0}])
    mesh = load(write_gltf(tmp_path / "t.gltf", doc))
    np.testing.assert_allclose(mesh.triangles[0][0], [5, 6, 7])


def test_mirroring_transform_keeps_faces_outward(tmp_path):
    doc = gltf_doc(TRI, [0, 1, 2], nodes=[{"scale": [-1, 1, 1], "mesh": 0}])
    mesh = load(write_gltf(tmp_path / "t.gltf", doc))
    t = mesh.triangles[0]
    assert np.cross(t[1] - t[0], t[2] - t[0])[2] > 0  # +Z facing, as before mirroring


def test_only_the_default_scene_is_read(tmp_path):
    doc = gltf_doc(TRI, [0, 1, 2], nodes=[{"mesh": 0}, {"mesh": 0, "translation": [0, 0, 5]}])
    doc["scenes"] = [{"nodes": [0]}, {"nodes": [1]}]
    doc["scene"] = 1
    mesh = load(write_gltf(tmp_path / "t.gltf", doc))
    assert len(mesh.faces) == 1 and mesh.vertices[0, 2] == 5


def test_texcoord_set_of_the_texture_info(tmp_path):
    material, extra = textured_material({"texCoord": 1})
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.25, 0.75)] * 3, uv1=[(0.75, 0.25)] * 3, material=material, extra=extra)
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == [0, 255, 0, 255]  # TEXCOORD_1 -> green


def test_texture_transform_offset(tmp_path):
    material, extra = textured_material({"extensions": {"KHR_texture_transform": {"offset": [0.5, 0]}}})
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.25, 0.25)] * 3, material=material, extra=extra)
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == [0, 255, 0, 255]  # red moved to green


def test_texture_transform_rotation_turns_as_the_sample_model_says(tmp_path):
    # u' = cos r u + sin r v, v' = -sin r u + cos r v (what Blender, three.js and the Khronos sample
    # TextureTransformTest agree on; the extension's GLSL listing has it the other way, KhronosGroup/glTF#1563).
    # With r = pi/2, (0.25, 0.75) -> (0.75, -0.25), which repeats onto (0.75, 0.75): white. The listing's
    # way gives (-0.75, 0.25) -> red; untransformed it would be blue.
    ext = {"KHR_texture_transform": {"rotation": math.pi / 2}}
    material, extra = textured_material({"extensions": ext})
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.25, 0.75)] * 3, material=material, extra=extra)
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == [255, 255, 255, 255]


def test_the_rotated_arrows_of_texturetransformtest_point_at_the_correct_markers():
    # The sample is the arbiter, read without our renderer: on each rotated panel, the surface points whose
    # transformed uv falls on the arrowhead of Arrow.png (uv about (0.63, 0.63)) must lie at the panel's
    # "Correct" marker, not at its "Error" or "Not Supported" one.
    models = need_models()
    folder = models / "texture_transform_test"
    doc = json.loads((folder / "TextureTransformTest.gltf").read_text())
    nodes = {n["name"]: n for n in doc["nodes"]}
    mesh = load(folder / "TextureTransformTest.gltf")
    names = [m.name for m in mesh.materials]
    for panel in ("Rotation", "All"):
        faces = np.flatnonzero(mesh.face_material == names.index(panel))
        bary = np.random.default_rng(0).dirichlet([1, 1, 1], size=(len(faces), 4000))
        corners = mesh.faces[faces]
        points = np.einsum("fsk,fkj->fsj", bary, mesh.vertices[corners]).reshape(-1, 3)
        uv = np.einsum("fsk,fkj->fsj", bary, mesh.uv[corners]).reshape(-1, 2)
        tip = points[np.linalg.norm(uv - (0.63, 0.63), axis=1) < 0.04].mean(axis=0)
        origin = np.array(nodes[panel]["translation"])
        distance = {marker: float(np.linalg.norm((origin + nodes[f"{panel} - {marker}"]["translation"])[:2] - tip[:2]))
                    for marker in ("Correct", "Error", "Not Supported") if f"{panel} - {marker}" in nodes}
        correct = distance.pop("Correct")
        assert correct < 0.25 and all(correct < d / 2 for d in distance.values()), (panel, correct, distance)


def test_texture_transform_scale_and_texcoord_override(tmp_path):
    ext = {"KHR_texture_transform": {"scale": [3, 1], "texCoord": 1}}
    material, extra = textured_material({"extensions": ext})
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.9, 0.9)] * 3, uv1=[(0.25, 0.25)] * 3, material=material, extra=extra)
    # TEXCOORD_1 (0.25, 0.25) scaled to (0.75, 0.25): green
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == [0, 255, 0, 255]


@pytest.mark.parametrize("wrap, expected", [(10497, [0, 255, 0, 255]), (33071, [255, 0, 0, 255]), (33648, [255, 0, 0, 255])])
def test_sampler_wrap_modes(tmp_path, wrap, expected):
    material, extra = textured_material(wrap=wrap)
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(-0.25, 0.25)] * 3, material=material, extra=extra)
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == expected


def test_base_colour_factor_times_texture_times_colour_0(tmp_path):
    material, extra = textured_material(factor=[0.5, 1, 1, 1])
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.75, 0.75)] * 3, colors=[[1, 1, 0.25]] * 3, color_type=5121,
                   material=material, extra=extra)
    # white texel x (0.5, 1, 1) x (1, 1, 0.251) in linear light -> sRGB bytes
    expected = linear_to_rgba_bytes(np.array([0.5, 1, round(0.25 * 255) / 255, 1])).tolist()
    assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == expected


def test_triangle_strip_and_fan(tmp_path):
    quad = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    strip = load(write_gltf(tmp_path / "s.gltf", gltf_doc(quad, [0, 1, 2, 3], mode=5)))
    assert strip.faces.tolist() == [[0, 1, 2], [2, 1, 3]]
    fan = load(write_gltf(tmp_path / "f.gltf", gltf_doc(quad, [0, 1, 3, 2], mode=6)))
    assert fan.faces.tolist() == [[0, 1, 3], [0, 3, 2]]


def test_missing_image_warns_and_uses_the_factor(tmp_path):
    material, extra = textured_material(factor=[0, 0, 1, 1])
    extra["images"] = [{"uri": "missing.png"}]
    material["name"] = "paint"
    doc = gltf_doc(TRI, [0, 1, 2], uv=[(0.25, 0.25)] * 3, material=material, extra=extra)
    with pytest.warns(VoxelizeWarning, match=r"'paint'.*missing\.png"):
        assert colour_of(write_gltf(tmp_path / "t.gltf", doc)) == [0, 0, 255, 255]


def glb_of(doc: dict, blob: bytes) -> bytes:
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    blob += b"\0" * (-len(blob) % 4)
    return (struct.pack("<4sII", b"glTF", 2, 28 + len(body) + len(blob)) + struct.pack("<I4s", len(body), b"JSON")
            + body + struct.pack("<I4s", len(blob), b"BIN\x00") + blob)


def test_glb_with_bin_chunk(tmp_path):
    doc = gltf_doc(TRI, [0, 1, 2])
    import base64
    blob = base64.b64decode(doc["buffers"][0].pop("uri").split(",", 1)[1])
    (tmp_path / "t.glb").write_bytes(glb_of(doc, blob))
    mesh = load(tmp_path / "t.glb")
    np.testing.assert_allclose(mesh.triangles[0], TRI)


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d["accessors"][0].update(count=100), "reads"),
    (lambda d: d["accessors"][1].update(byteOffset=4000), "reads"),
    (lambda d: d["bufferViews"][0].update(byteLength=10_000), "past the end"),
    (lambda d: d["meshes"][0]["primitives"][0].update(indices=7), r"accessors\[7\]"),
    (lambda d: d["nodes"][0].update(children=[0]), "cycle"),
    (lambda d: d["asset"].update(version="1.0"), "version"),
])
def test_corrupt_documents_are_parse_errors(tmp_path, mutate, words):
    doc = gltf_doc(TRI, [0, 1, 2])
    mutate(doc)
    with pytest.raises(ParseError, match=words):
        load(write_gltf(tmp_path / "t.gltf", doc))


def test_index_out_of_range_is_an_error(tmp_path):
    with pytest.raises(ParseError, match="out of range"):
        load(write_gltf(tmp_path / "t.gltf", gltf_doc(TRI, [0, 1, 5])))


@pytest.mark.parametrize("data, words", [
    (b"glTF\x02\x00\x00\x00\xff\x00\x00\x00", "truncated"),
    (b"glTF", "truncated"),
    (b"PK\x03\x04" + b"\0" * 40, "magic"),
])
def test_broken_glb_headers(tmp_path, data, words):
    (tmp_path / "b.glb").write_bytes(data)
    with pytest.raises(ParseError, match=words):
        load(tmp_path / "b.glb")


def test_malformed_json(tmp_path):
    (tmp_path / "b.gltf").write_text('{"asset": {"version": "2.0"}, "meshes": [')
    with pytest.raises(ParseError, match="malformed"):
        load(tmp_path / "b.gltf")


def test_box_textured_variants_agree(models):
    """The .gltf, .glb and embedded variants of the same model load to the same triangles and texture."""
    base = models / "box_textured"
    meshes = [load(base / p) for p in ("glTF/BoxTextured.gltf", "glTF-Binary/BoxTextured.glb",
                                       "glTF-Embedded/BoxTextured.gltf")]
    for m in meshes[1:]:
        np.testing.assert_array_equal(m.triangles, meshes[0].triangles)
        np.testing.assert_array_equal(m.uv, meshes[0].uv)
        tex = [x.texture for x in m.materials if x.texture is not None]
        assert len(tex) == 1 and tex[0].shape == (211, 211, 4)
    # the node matrix turns Z-up into Y-up: the extents stay a unit cube
    np.testing.assert_allclose(np.ptp(meshes[0].vertices, axis=0), [1, 1, 1], atol=1e-6)


def test_box_vertex_colors(models):
    mesh = load(models / "box_vertex_colors" / "BoxVertexColors.gltf")
    assert mesh.vertex_colors is not None and mesh.uv is None and len(mesh.faces) == 12
