"""GLB, glTF and PLY outputs, read back by readers we did not write (trimesh, pygltflib, the Khronos validator)."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pygltflib
import pytest
import trimesh
from conftest import ROOT, assert_valid_gltf

from voxelize_cli import build_mesh, load, save
from voxelize_cli.data import BlockList
from voxelize_cli.meshing.cubes import mesh_cubes


def two_blocks() -> BlockList:
    return BlockList(
        centers=np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        cells=np.array([[0, 0, 0], [1, 0, 0]]),
        colors=np.array([[188, 188, 188, 255], [255, 0, 0, 255]], dtype=np.uint8),
        block_size=1.0,
    )


@pytest.mark.parametrize("name", ["out.glb", "out.gltf", "out.ply"])
def test_trimesh_reloads_counts_and_colours(tmp_path, name):
    written = save(mesh_cubes(two_blocks()), tmp_path / name)
    assert written[0] == tmp_path / name
    scene = trimesh.load(str(tmp_path / name), process=False)
    mesh = scene if isinstance(scene, trimesh.Trimesh) else next(iter(scene.geometry.values()))
    assert len(mesh.vertices) == 48 and len(mesh.faces) == 24
    np.testing.assert_allclose(mesh.bounds, [[-0.5, -0.5, -0.5], [1.5, 0.5, 0.5]])
    if name.endswith(".ply"):  # PLY stores the sRGB bytes as they are
        colors = np.asarray(mesh.visual.vertex_colors)[:, :3]
        assert (colors[:24] == 188).all() and (colors[24:] == [255, 0, 0]).all()
    else:  # trimesh keeps COLOR_0 beside the material as the raw linear floats; sRGB 188 is linear 0.50289
        colors = np.asarray(mesh.visual.vertex_attributes["color"])[:, :3]
        np.testing.assert_allclose(colors[:24], 0.50289, atol=1e-5)
        np.testing.assert_allclose(colors[24:], np.tile([1, 0, 0], (24, 1)))


def test_gltf_color_0_is_linear_float(tmp_path):
    save(mesh_cubes(two_blocks()), tmp_path / "out.glb")
    doc = pygltflib.GLTF2().load(str(tmp_path / "out.glb"))
    prim = doc.meshes[0].primitives[0]
    acc = doc.accessors[prim.attributes.COLOR_0]
    assert (acc.componentType, acc.type) == (5126, "VEC3")
    view = doc.bufferViews[acc.bufferView]
    blob = doc.binary_blob()
    values = np.frombuffer(blob, "<f4", count=acc.count * 3, offset=view.byteOffset).reshape(-1, 3)
    # sRGB byte 188 decodes to ((188/255 + 0.055) / 1.055) ** 2.4 = 0.50289 in linear light
    np.testing.assert_allclose(values[0], [0.50289] * 3, atol=1e-5)
    assert doc.materials[prim.material].pbrMetallicRoughness.baseColorFactor == [1.0, 1.0, 1.0, 1.0]
    assert doc.accessors[prim.indices].componentType == 5123  # 48 vertices fit in uint16


def test_gltf_writes_its_bin_beside_it(tmp_path):
    written = save(mesh_cubes(two_blocks()), tmp_path / "out.gltf")
    assert [p.name for p in written] == ["out.gltf", "out.bin"]
    assert '"uri":"out.bin"' in (tmp_path / "out.gltf").read_text()


def test_validator_accepts_every_format(tmp_path):
    save(mesh_cubes(two_blocks()), tmp_path / "a.glb")
    save(mesh_cubes(two_blocks()), tmp_path / "b.gltf")
    assert_valid_gltf(tmp_path / "a.glb", tmp_path / "b.gltf")


def test_ply_header_and_layout(tmp_path):
    save(mesh_cubes(two_blocks()), tmp_path / "out.ply")
    data = (tmp_path / "out.ply").read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in header
    assert b"element vertex 48" in header and b"element face 24" in header
    assert b"property list uchar uint vertex_indices" in header
    assert len(body) == 48 * (6 * 4 + 3) + 24 * (1 + 3 * 4)


def test_outputs_are_byte_identical_across_runs(tmp_path):
    for name in ("a.glb", "b.glb", "a.ply", "b.ply"):
        save(mesh_cubes(two_blocks()), tmp_path / name)
    assert (tmp_path / "a.glb").read_bytes() == (tmp_path / "b.glb").read_bytes()
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()


def test_large_meshes_use_uint32_indices(tmp_path):
    k = 3000  # 72,000 vertices
    blocks = BlockList(centers=np.arange(k * 3, dtype=float).reshape(k, 3), cells=np.zeros((k, 3), int),
                       colors=np.full((k, 4), 200, np.uint8), block_size=1.0)
    save(mesh_cubes(blocks), tmp_path / "big.glb")
    doc = pygltflib.GLTF2().load(str(tmp_path / "big.glb"))
    assert doc.accessors[doc.meshes[0].primitives[0].indices].componentType == 5125
    assert_valid_gltf(tmp_path / "big.glb")


def test_glb_over_4_gib_is_refused_with_advice():
    from voxelize_cli.errors import FormatLimitError
    from voxelize_cli.io.gltf.write import check_glb_length
    check_glb_length(2**32 - 1)
    with pytest.raises(FormatLimitError, match="4 GiB limit.*--format ply"):
        check_glb_length(2**32)


@pytest.mark.parametrize("mesher", ["greedy", "watertight", "cubes"])
@pytest.mark.parametrize("metadata", [None, {"generator": "voxelize", "options": "0123456789abcdef",
                                             "companions": ["t\u00fcr.png"], "missing": [], "x": {"a": None}}])
def test_gltf_json_is_what_pygltflib_wrote(mesher, metadata):
    # The writer builds its JSON by hand; the pygltflib-based writer it replaced is the oracle, byte for byte.
    from oracles import gltf_pygltflib

    from voxelize_cli.api import ConvertOptions, build_mesh, voxelize
    from voxelize_cli.io.gltf import write as gltf_write

    options = ConvertOptions(resolution=12, mode="shader" if mesher == "cubes" else "surface",
                             watertight=mesher == "watertight")
    globe = load(ROOT / "samples" / "globe.glb")
    mesh = build_mesh(voxelize(globe, options.voxelize_options(globe)), options.mesh_options())
    oracle_mesh = mesh
    if mesher == "watertight":  # the oracle writes per-vertex colours: give it the split that glTF gets
        split, colors = gltf_write.split_by_color(mesh)
        oracle_mesh = SimpleNamespace(positions=split.positions, indices=split.indices, normals=None, colors=colors,
                                      face_colors=None)
    for write in ("write_glb", "write_gltf"):
        ours = getattr(gltf_write, write)(mesh, "o.gltf", metadata)
        theirs = getattr(gltf_pygltflib, write)(oracle_mesh, "o.gltf", metadata)
        assert list(ours) == list(theirs)
        for name in ours:
            assert b"".join(map(bytes, ours[name])) == b"".join(map(bytes, theirs[name]))


def test_watertight_gltf_colours_split_by_hand():
    # a red block beside a blue one: 12 shared vertices, of which the 4 on the plane between them carry both
    # colours (the red block's faces and the blue block's meet there): 16 vertices, one primitive
    from voxelize_cli.data import VoxelGrid
    from voxelize_cli.io.gltf import write as gltf_write
    from voxelize_cli.meshing import WATERTIGHT

    grid = VoxelGrid(cells=np.array([[0, 0, 0], [1, 0, 0]]), colors=np.array([[255, 0, 0, 255], [0, 0, 255, 255]],
                     np.uint8), block_size=1.0)
    mesh = WATERTIGHT(grid)
    split, colors = gltf_write.split_by_color(mesh)
    assert len(mesh.positions) == 12 and len(split.positions) == 16 and split.face_colors is None
    corner = colors[split.indices]  # (t, 3, 4): each triangle's corners have its colour
    assert (corner == mesh.face_colors[:, None, :]).all()
    np.testing.assert_array_equal(split.positions[split.indices], mesh.positions[mesh.indices])
    doc = json.loads(bytes(b"".join(map(bytes, gltf_write.write_gltf(mesh, "w.gltf")["w.gltf"]))))
    assert len(doc["meshes"][0]["primitives"]) == 1 and len(doc["materials"]) == 1
    assert set(doc["meshes"][0]["primitives"][0]["attributes"]) == {"POSITION", "COLOR_0"}


@pytest.mark.parametrize("mesher", ["greedy", "cubes"])
def test_streamed_gltf_chunks_join_to_the_whole_arrays(mesher, monkeypatch):
    # The writer makes NORMAL, COLOR_0 and the indices a few quads at a time: with 7 quads a chunk (uneven
    # pieces, a short last one) the bytes are still those of the whole arrays (the pygltflib oracle).
    from oracles import gltf_pygltflib

    from voxelize_cli.api import ConvertOptions, build_mesh, voxelize
    from voxelize_cli.io.gltf import write as gltf_write

    monkeypatch.setattr(gltf_write, "STREAM_ROWS", 11)
    options = ConvertOptions(resolution=9, mode="shader" if mesher == "cubes" else "surface")
    globe = load(ROOT / "samples" / "globe.glb")
    mesh = build_mesh(voxelize(globe, options.voxelize_options(globe)), options.mesh_options())
    assert mesh.quad_count % 11 != 0
    for write in ("write_glb", "write_gltf"):
        ours, theirs = getattr(gltf_write, write)(mesh, "o.gltf"), getattr(gltf_pygltflib, write)(mesh, "o.gltf")
        for name in theirs:
            assert b"".join(map(bytes, ours[name])) == b"".join(map(bytes, theirs[name]))


def test_quad_mesh_expands_to_four_vertices_a_quad():
    # by hand: two quads, directions -X and +Z, colours red and blue
    from voxelize_cli.data import QuadMesh

    mesh = QuadMesh(positions=np.zeros((8, 3), np.float32), directions=np.array([1, 4], np.uint8),
                    quad_colors=np.array([[255, 0, 0, 255], [0, 0, 255, 255]], np.uint8))
    assert mesh.triangle_count == 4
    np.testing.assert_array_equal(mesh.indices, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    np.testing.assert_array_equal(mesh.normals, [[-1, 0, 0]] * 4 + [[0, 0, 1]] * 4)
    np.testing.assert_array_equal(mesh.colors, [[255, 0, 0, 255]] * 4 + [[0, 0, 255, 255]] * 4)
    np.testing.assert_array_equal(mesh.indices_of(1, 2), [[4, 5, 6], [4, 6, 7]])


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".ply", ".obj", ".npz", ".vox", ".binvox"])
def test_each_format_reads_back_its_own_metadata(tmp_path, suffix):
    # the registry asks the format that wrote a file; .vox and .binvox have no room (None: always rebuilt)
    from voxelize_cli.api import convert
    from voxelize_cli.io.registry import read_metadata, writer_for

    convert(ROOT / "samples" / "crate.obj", tmp_path / ("c" + suffix), resolution=6)
    found = read_metadata(tmp_path / ("c" + suffix))
    if writer_for(tmp_path / ("c" + suffix)).read_metadata is None:
        assert found is None
        return
    import hashlib

    samples = ROOT / "samples"
    assert found["generator"] == "voxelize" and found.get("missing", []) == []
    assert found["input"] == {"size": (samples / "crate.obj").stat().st_size,
                              "sha256": hashlib.sha256((samples / "crate.obj").read_bytes()).hexdigest()}
    assert found["companions"] == [{"path": name, "size": (samples / name).stat().st_size,
                                    "sha256": hashlib.sha256((samples / name).read_bytes()).hexdigest()}
                                   for name in ("crate.mtl", "crate.png")]
    assert found.get("missing", []) == [] and len(found["options"]) == 16  # glTF leaves empty lists out
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / ("j" + suffix)).write_bytes(b"not what voxelize writes")
    assert read_metadata(tmp_path / "junk" / ("j" + suffix)) is None


def test_each_writer_takes_its_own_type(tmp_path):
    from voxelize_cli.data import VoxelGrid

    grid = VoxelGrid(cells=np.zeros((1, 3), np.int64), colors=np.full((1, 4), 255, np.uint8), block_size=1.0)
    quads = build_mesh(grid)  # greedy: a QuadMesh
    with pytest.raises(TypeError, match="the glb writer takes QuadMesh or CubeMesh, not VoxelGrid"):
        save(grid, tmp_path / "x.glb")
    with pytest.raises(TypeError, match="the vox writer takes VoxelGrid or BlockList, not QuadMesh"):
        save(quads, tmp_path / "x.vox")
    with pytest.raises(TypeError, match="the stl writer takes CubeMesh, not QuadMesh"):
        save(quads, tmp_path / "x.stl")  # printing formats take the watertight mesh
    assert not list(tmp_path.iterdir())
    # one cube: 6 quads of its one colour, 2 triangles each
    assert quads.triangle_colors().tolist() == [[255, 255, 255, 255]] * 12 and quads.vertex_normals().shape == (24, 3)
