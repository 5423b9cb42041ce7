"""glTF files read as a viewer draws them (glTF 2.0 spec): morph targets at their default weights, skins at rest,
the required-extension rule, and compressed geometry (EXT_meshopt_compression decoded, Draco through DracoPy)."""

from __future__ import annotations

import json
import math
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, VALIDATOR_DIR, data_uri, gltf_doc, write_gltf
from gltf_arrays import canonical_triangles

from voxelize_cli import convert, load
from voxelize_cli.errors import ParseError
from voxelize_cli.io.gltf.extensions import IMPLEMENTED

TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


def cli(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-m", "voxelize_cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def one_error_line(done) -> str:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    return lines[0]


def add_accessor(doc: dict, values: np.ndarray, component: int, kind: str, **extra) -> int:
    """Append `values` to the document's one data-URI buffer as a new view and accessor; its index."""
    blob = bytearray(_blob(doc))
    blob += b"\0" * (-len(blob) % 4)
    data = np.ascontiguousarray(values).tobytes()
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
    blob += data
    doc["buffers"][0] = {"byteLength": len(blob), "uri": data_uri(bytes(blob))}
    doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "componentType": component,
                             "count": len(values), "type": kind, **extra})
    return len(doc["accessors"]) - 1


def _blob(doc: dict) -> bytes:
    import base64

    return base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])


# ---------------------------------------------------------------- morph targets


def morph_doc(mesh_weights=None, node_weights=None) -> dict:
    doc = gltf_doc(TRI, [0, 1, 2])
    shift = add_accessor(doc, np.array([[0, 0, 0], [0, 0, 0], [0, 0, 4]], "<f4"), 5126, "VEC3")
    lift = add_accessor(doc, np.array([[0, 0, 2], [0, 0, 2], [0, 0, 2]], "<f4"), 5126, "VEC3")
    doc["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": shift}, {"POSITION": lift}]
    if mesh_weights is not None:
        doc["meshes"][0]["weights"] = mesh_weights
    if node_weights is not None:
        doc["nodes"][0]["weights"] = node_weights
    return doc


def test_morph_targets_are_blended_by_the_mesh_weights(tmp_path):
    mesh = load(write_gltf(tmp_path / "m.gltf", morph_doc(mesh_weights=[0.5, 0.25])))
    # z: 0.5 x (0, 0, 4) + 0.25 x (2, 2, 2)
    np.testing.assert_allclose(mesh.vertices, [[0, 0, 0.5], [1, 0, 0.5], [0, 1, 2.5]], atol=1e-12)


def test_the_node_weights_win_over_the_mesh_weights_and_no_weights_are_zeros(tmp_path):
    mesh = load(write_gltf(tmp_path / "n.gltf", morph_doc(mesh_weights=[0.5, 0.25], node_weights=[1, 0])))
    np.testing.assert_allclose(mesh.vertices[:, 2], [0, 0, 4], atol=1e-12)
    mesh = load(write_gltf(tmp_path / "z.gltf", morph_doc()))
    np.testing.assert_allclose(mesh.vertices, TRI, atol=1e-12)


def test_a_sparse_morph_target_moves_only_its_vertices(tmp_path):
    doc = gltf_doc(TRI, [0, 1, 2])
    indices = add_accessor(doc, np.array([1], "<u2"), 5123, "SCALAR")
    values = add_accessor(doc, np.array([[3, 0, 0]], "<f4"), 5126, "VEC3")
    iv, vv = (doc["accessors"][i]["bufferView"] for i in (indices, values))
    doc["accessors"].append({"componentType": 5126, "count": 3, "type": "VEC3", "sparse": {
        "count": 1, "indices": {"bufferView": iv, "componentType": 5123}, "values": {"bufferView": vv}}})
    doc["meshes"][0]["primitives"][0]["targets"] = [{"POSITION": len(doc["accessors"]) - 1}]
    doc["meshes"][0]["weights"] = [0.5]
    mesh = load(write_gltf(tmp_path / "s.gltf", doc))
    np.testing.assert_allclose(mesh.vertices, [[0, 0, 0], [2.5, 0, 0], [0, 1, 0]], atol=1e-12)


def test_morph_weights_that_do_not_match_the_targets_are_a_corrupt_file(tmp_path):
    with pytest.raises(ParseError, match="morph weights are not 2 numbers"):
        load(write_gltf(tmp_path / "w.gltf", morph_doc(mesh_weights=[1.0])))


# ---------------------------------------------------------------- skins


def skinned_strip(tmp_path: Path, with_inverse_binds: bool = True) -> Path:
    """Five vertices of the z = 0 plane: (0, 0) and (1, 0) on joint 0, (0, 1) and (1, 1) on joint 1, (1, 0.5)
    half on each. Joint 0 sits at x = -0.5; joint 1 is its child one up, turned 90 degrees about z; the mesh's
    node is moved by (5, 0, 0) and mirrored, which a skinned mesh ignores."""
    positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0.5, 0]]
    doc = gltf_doc(positions, [0, 1, 4, 0, 4, 2, 2, 4, 3])
    joints = add_accessor(doc, np.array([[0, 0, 0, 0]] * 2 + [[1, 0, 0, 0]] * 2 + [[0, 1, 0, 0]], "u1"), 5121, "VEC4")
    weights = add_accessor(doc, np.array([[1, 0, 0, 0]] * 4 + [[0.5, 0.5, 0, 0]], "<f4"), 5126, "VEC4")
    doc["meshes"][0]["primitives"][0]["attributes"].update({"JOINTS_0": joints, "WEIGHTS_0": weights})
    q = [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    doc["nodes"] = [{"mesh": 0, "skin": 0, "translation": [5, 0, 0], "scale": [-1, 1, 1]},
                    {"translation": [-0.5, 0, 0], "children": [2]}, {"translation": [0, 1, 0], "rotation": q}]
    doc["scenes"] = [{"nodes": [0, 1]}]
    skin: dict = {"joints": [1, 2]}
    if with_inverse_binds:  # joint 0 bound at the origin, joint 1 at (0, 1, 0), unturned (column-major)
        binds = np.array([np.eye(4), [[1, 0, 0, 0], [0, 1, 0, -1], [0, 0, 1, 0], [0, 0, 0, 1]]]).transpose(0, 2, 1)
        skin["inverseBindMatrices"] = add_accessor(doc, binds.reshape(2, 16).astype("<f4"), 5126, "MAT4")
    doc["skins"] = [skin]
    return write_gltf(tmp_path / "skin.gltf", doc)


def test_a_skinned_strip_is_placed_by_its_joints_not_by_its_node(tmp_path):
    mesh = load(skinned_strip(tmp_path))
    # joint 0: x - 0.5. joint 1: (x, y - 1) turned to (1 - y, x), then up 1, then x - 0.5:
    # (0, 1) -> (-0.5, 1), (1, 1) -> (-0.5, 2); (1, 0.5): half (0.5, 0.5) and half (0, 2)
    np.testing.assert_allclose(mesh.vertices, [[-0.5, 0, 0], [0.5, 0, 0], [-0.5, 1, 0], [-0.5, 2, 0], [0.25, 1.25, 0]],
                               atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 4], [0, 4, 2], [2, 4, 3]])  # no mirror: the node is ignored


def test_a_skin_without_inverse_bind_matrices_uses_the_joints_world_matrices(tmp_path):
    mesh = load(skinned_strip(tmp_path, with_inverse_binds=False))
    # joint 1's world: up 1, turned, x - 0.5: (0, 1) -> (-1 - 0.5, 1); (1, 1) -> (-1.5, 2); (1, 0.5) half
    # (0.5, 0.5) and half (-1, 2)
    np.testing.assert_allclose(mesh.vertices[2:], [[-1.5, 1, 0], [-1.5, 2, 0], [-0.25, 1.25, 0]], atol=1e-6)


def test_a_joint_index_past_the_skin_is_a_corrupt_file(tmp_path):
    path = skinned_strip(tmp_path)
    doc = json.loads(path.read_text())
    doc["skins"][0]["joints"] = [1]
    doc["skins"][0].pop("inverseBindMatrices")
    with pytest.raises(ParseError, match="names a joint that a skin of 1 does not have"):
        load(write_gltf(tmp_path / "bad.gltf", doc))


# ---------------------------------------------------------------- required extensions


@pytest.mark.parametrize("name, reads", [
    ("KHR_texture_transform", True), ("KHR_mesh_quantization", True), ("KHR_materials_emissive_strength", True),
    ("KHR_materials_unlit", True), ("KHR_lights_punctual", True), ("EXT_texture_webp", True),
    ("KHR_technique_webgl", False), ("KHR_techniques_webgl", False), ("FAKE_unknown_extension", False),
    ("KHR_texture_basisu", False), ("EXT_mesh_gpu_instancing", False), ("KHR_materials_pbrSpecularGlossiness", False),
])
def test_a_required_extension_is_read_only_when_it_is_implemented(tmp_path, name, reads):
    doc = gltf_doc(TRI, [0, 1, 2], extra={"extensionsUsed": [name], "extensionsRequired": [name]})
    path = write_gltf(tmp_path / "e.gltf", doc)
    done = cli(path, "--block-size", "0.5", "-o", tmp_path / "e.glb")
    if reads:
        assert done.returncode == 0 and (tmp_path / "e.glb").exists(), done.stderr
        assert name in IMPLEMENTED
    else:
        line = one_error_line(done)
        assert name in line and "e.gltf" in line and "does not implement" in line, line
        assert not (tmp_path / "e.glb").exists()


def test_an_extension_only_used_is_not_required(tmp_path):
    doc = gltf_doc(TRI, [0, 1, 2], extra={"extensionsUsed": ["FAKE_unknown_extension"]})
    assert len(load(write_gltf(tmp_path / "u.gltf", doc)).faces) == 1


@pytest.mark.parametrize("version, words", [("2.0", None), ("2.1", "needs glTF 2.1"), ("3.0", "needs glTF 3.0"),
                                            ("two", "not a version")])
def test_asset_min_version_above_2_0_is_refused(tmp_path, version, words):
    doc = gltf_doc(TRI, [0, 1, 2])
    doc["asset"]["minVersion"] = version
    path = write_gltf(tmp_path / "v.gltf", doc)
    if words is None:
        assert len(load(path).faces) == 1
    else:
        with pytest.raises(ParseError, match=words):
            load(path)


# ---------------------------------------------------------------- EXT_meshopt_compression


def gltfpack(source: Path, target: Path, *flags: str) -> Path:
    node, tool = shutil.which("node"), VALIDATOR_DIR / "node_modules" / "gltfpack" / "cli.js"
    if node is None or not tool.is_file():
        pytest.skip("gltfpack not installed (npm install --prefix tests/gltf_validator)")
    subprocess.run([node, str(tool), "-i", str(source), "-o", str(target), *flags], check=True, capture_output=True)
    return target


@pytest.mark.parametrize("flags", [["-cc", "-noq"], ["-cc"], ["-cc", "-vpf"]], ids=["lossless", "quantized", "filtered"])
def test_gltfpack_compressed_files_read_as_the_plain_one(tmp_path, flags):
    plain = tmp_path / "plain.glb"
    convert(ROOT / "samples" / "crate.obj", plain, resolution=16)
    packed = gltfpack(plain, tmp_path / "packed.glb", *flags)
    doc = json.loads(packed.read_bytes()[20:20 + struct.unpack_from("<I", packed.read_bytes(), 12)[0]])
    assert "EXT_meshopt_compression" in doc["extensionsRequired"]
    a, b = load(plain), load(packed)
    assert len(a.faces) == len(b.faces) and len(a.faces) > 0
    if flags == ["-cc", "-noq"]:  # lossless: the same triangles
        np.testing.assert_array_equal(canonical_triangles(b.vertices[b.faces]), canonical_triangles(a.vertices[a.faces]))
    else:  # 14-bit positions: each corner within a 2^-13 of the box of a corner of the plain file
        from scipy.spatial import cKDTree

        extent = float(np.ptp(a.vertices, axis=0).max())
        distance, _ = cKDTree(a.vertices).query(b.vertices)
        assert distance.max() <= extent * 2.0 ** -13


def compressed_copy(tmp_path: Path, edit) -> Path:
    """Our own --compress output of the crate with its JSON changed by `edit(doc)`, as a .glb."""
    source = tmp_path / "c.glb"
    convert(ROOT / "samples" / "crate.obj", source, resolution=8, compress=True)
    data = source.read_bytes()
    length = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + length])
    edit(doc)
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    rest = data[20 + length:]
    out = tmp_path / "edited.glb"
    out.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(body) + len(rest)) +
                    struct.pack("<I4s", len(body), b"JSON") + body + rest)
    return out


def test_compressed_views_are_decoded_when_the_extension_is_only_in_extensions_used(tmp_path):
    path = compressed_copy(tmp_path, lambda doc: doc.__setitem__("extensionsRequired", ["KHR_mesh_quantization"]))
    plain = tmp_path / "p.glb"
    convert(ROOT / "samples" / "crate.obj", plain, resolution=8, quantize=True)
    a, b = load(plain), load(path)
    np.testing.assert_array_equal(canonical_triangles(b.vertices[b.faces]), canonical_triangles(a.vertices[a.faces]))


def first_coded_view(doc: dict) -> dict:
    return next(v["extensions"]["EXT_meshopt_compression"] for v in doc["bufferViews"] if "extensions" in v)


@pytest.mark.parametrize("edit, words", [
    (lambda ext: ext.__setitem__("count", ext["count"] + 1), "decoded, but the view is"),
    (lambda ext: ext.__setitem__("mode", "SPLINES"), "is not one voxelize decodes"),
    (lambda ext: ext.__setitem__("filter", "COLOR"), "is not one voxelize decodes"),
    (lambda ext: ext.__setitem__("byteStride", 6), "does not suit mode"),
    (lambda ext: ext.__setitem__("byteLength", ext["byteLength"] // 2), "does not decode"),  # truncated code
])
def test_bad_meshopt_views_are_one_line_errors(tmp_path, edit, words):
    path = compressed_copy(tmp_path, lambda doc: edit(first_coded_view(doc)))
    line = one_error_line(cli(path, "--resolution", "4", "-o", tmp_path / "x.glb"))
    assert words in line and "edited.glb" in line, line


def test_a_view_claiming_more_than_its_code_can_hold_is_refused_before_decoding(tmp_path):
    def claim(doc):
        ext = first_coded_view(doc)
        view = next(v for v in doc["bufferViews"] if v.get("extensions", {}).get("EXT_meshopt_compression") is ext)
        ext["count"] = 1 << 26
        view["byteLength"] = ext["count"] * ext["byteStride"]

    with pytest.raises(ParseError, match="cannot hold the"):
        load(compressed_copy(tmp_path, claim))


def test_reading_meshopt_without_meshoptimizer_says_what_to_install(tmp_path):
    path = compressed_copy(tmp_path, lambda doc: None)
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "meshoptimizer.py").write_text("raise ImportError('not installed')\n")
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), str(ROOT)])}
    line = one_error_line(cli(path, "--resolution", "4", "-o", tmp_path / "x.glb", env=env))
    assert "meshoptimizer" in line and "pip install" in line, line


# ---------------------------------------------------------------- KHR_draco_mesh_compression


def draco_doc(code: bytes, count: int) -> dict:
    blob = code + b"\0" * (-len(code) % 4)
    return {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_draco_mesh_compression"],
            "extensionsRequired": ["KHR_draco_mesh_compression"], "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "translation": [10, 0, 0]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "extensions": {
                "KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}}}]}],
            "accessors": [{"componentType": 5126, "count": count, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]},
                          {"componentType": 5125, "count": 6, "type": "SCALAR"}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(code)}],
            "buffers": [{"byteLength": len(blob), "uri": data_uri(blob)}]}


def test_a_draco_primitive_is_decoded(tmp_path):
    draco = pytest.importorskip("DracoPy")
    corners = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    code = draco.encode(corners, np.array([[0, 1, 2], [0, 2, 3]], np.uint32), preserve_order=True)
    mesh = load(write_gltf(tmp_path / "d.gltf", draco_doc(code, 4)))
    # 0 and 1 are the ends of the quantized range: exact; the node's translation applies
    np.testing.assert_array_equal(canonical_triangles(mesh.vertices[mesh.faces]),
                                  canonical_triangles(corners[[[0, 1, 2], [0, 2, 3]]] + [10, 0, 0]))


def test_a_corrupt_draco_bitstream_is_one_line(tmp_path):
    pytest.importorskip("DracoPy")
    path = write_gltf(tmp_path / "d.gltf", draco_doc(b"DRACO\x02\x02garbage" * 3, 4))
    line = one_error_line(cli(path, "--resolution", "4", "-o", tmp_path / "x.glb"))
    assert "Draco bitstream does not decode" in line and "d.gltf" in line, line


def test_draco_without_dracopy_says_what_to_install(tmp_path):
    path = write_gltf(tmp_path / "d.gltf", draco_doc(b"DRACO" + b"\0" * 11, 4))
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "DracoPy.py").write_text("raise ImportError('not installed')\n")
    import os

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), str(ROOT)])}
    line = one_error_line(cli(path, "--resolution", "4", "-o", tmp_path / "x.glb", env=env))
    assert "DracoPy" in line and "voxelize-cli[draco]" in line and "pip install '.[draco]'" in line, line
