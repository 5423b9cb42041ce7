"""GLB, glTF and PLY outputs, read back by readers we did not write (trimesh, pygltflib, the Khronos validator)."""

from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
import trimesh
from conftest import ROOT, assert_gltfpack_reads, assert_valid_gltf
from gltf_arrays import gltf_mesh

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
    np.testing.assert_allclose(mesh.bounds, [[-0.5, -0.5, -0.5], [1.5, 0.5, 0.5]])
    if name.endswith(".ply"):  # PLY: 24 vertices a cube, the sRGB bytes as they are
        assert len(mesh.vertices) == 48 and len(mesh.faces) == 24
        colors = np.asarray(mesh.visual.vertex_colors)[:, :3]
        assert (colors[:24] == 188).all() and (colors[24:] == [255, 0, 0]).all()
        return
    # glTF: each cube's 8 corners once in its colour (the 4 on the plane between them once in each), no normals;
    # trimesh keeps COLOR_0 as the raw normalized shorts: sRGB 188 is linear ((188/255 + 0.055) / 1.055) ** 2.4
    # = 0.502886, 32957 / 65535
    assert len(mesh.vertices) == 16 and len(mesh.faces) == 24
    colors = np.asarray(mesh.visual.vertex_attributes["color"])
    grey = round(((188 / 255 + 0.055) / 1.055) ** 2.4 * 65535)
    assert grey == 32957
    corners = {(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)}
    expected = {(p, (grey,) * 3) for p in corners} | {((x + 1, y, z), (65535, 0, 0)) for x, y, z in corners}
    found = {(tuple(map(float, v)), tuple(map(int, c))) for v, c in zip(mesh.vertices, colors)}
    assert found == expected


def test_gltf_color_0_is_linear_normalized_ushort(tmp_path):
    save(mesh_cubes(two_blocks()), tmp_path / "out.glb")
    doc = pygltflib.GLTF2().load(str(tmp_path / "out.glb"))
    prim = doc.meshes[0].primitives[0]
    assert set(prim.attributes.__dict__) >= {"POSITION", "COLOR_0"} and prim.attributes.NORMAL is None
    acc = doc.accessors[prim.attributes.COLOR_0]
    assert (acc.componentType, acc.type, acc.normalized) == (5123, "VEC3", True)
    view = doc.bufferViews[acc.bufferView]
    assert view.byteStride == 8 and view.byteLength == 8 * acc.count  # rows 4-byte aligned
    values = np.frombuffer(doc.binary_blob(), "<u2", count=acc.count * 4, offset=view.byteOffset).reshape(-1, 4)
    # sRGB byte 188 decodes to ((188/255 + 0.055) / 1.055) ** 2.4 = 0.502886 in linear light: 32957 / 65535
    assert values[0].tolist() == [32957, 32957, 32957, 0]
    assert doc.materials[prim.material].pbrMetallicRoughness.baseColorFactor == [1.0, 1.0, 1.0, 1.0]
    assert doc.accessors[prim.indices].componentType == 5123  # 16 vertices fit in uint16


def test_every_srgb_byte_comes_back_from_its_normalized_ushort():
    # the reader's view: value / 65535 is linear light; its sRGB encoding, rounded, is the byte we had
    from voxelize_cli.io.gltf.write import _SRGB_TO_LINEAR_U16

    linear = _SRGB_TO_LINEAR_U16 / 65535.0
    srgb = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)
    assert (np.round(srgb * 255) == np.arange(256)).all()
    # a normalized unsigned byte could not: 73 of the 256, the darkest, would fall on a neighbour's value
    bytes_ = np.round(_SRGB_TO_LINEAR_U16 / 65535.0 * 255) / 255
    back = np.round(np.where(bytes_ <= 0.0031308, 12.92 * bytes_, 1.055 * bytes_ ** (1 / 2.4) - 0.055) * 255)
    assert (back != np.arange(256)).sum() == 73


def test_one_colour_is_the_material_and_identical_corners_are_one_vertex(tmp_path):
    # two blocks of one colour, culled: 10 quads (40 corners) on the 12 corner points of the 1 x 1 x 2 box;
    # one colour, so no COLOR_0: the material holds it (linear 0.502886, the float32 COLOR_0 had)
    from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
    from voxelize_cli.data import VoxelGrid
    from voxelize_cli.meshing import MESHERS

    grid = VoxelGrid(cells=np.array([[0, 0, 0], [1, 0, 0]]), colors=np.full((2, 4), [188, 188, 188, 255], np.uint8),
                     block_size=1.0)
    mesh = MESHERS["culled"](grid)
    assert mesh.quad_count == 10
    save(mesh, tmp_path / "one.glb")
    doc = pygltflib.GLTF2().load(str(tmp_path / "one.glb"))
    prim = doc.meshes[0].primitives[0]
    assert prim.attributes.COLOR_0 is None and prim.attributes.NORMAL is None
    assert doc.accessors[prim.attributes.POSITION].count == 12 and doc.accessors[prim.indices].count == 60
    factor = doc.materials[prim.material].pbrMetallicRoughness.baseColorFactor
    assert factor == [float(np.float32(SRGB_BYTE_TO_LINEAR[188]))] * 3 + [1.0]
    assert_valid_gltf(tmp_path / "one.glb")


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


def test_large_meshes_are_cut_into_primitives_of_uint16_indices(tmp_path):
    # 9000 cubes along a diagonal, 8 corners each (whole cubes share none): 72,000 vertices. A piece takes the
    # triangles while their vertices fit in 65,535: 8,191 whole cubes and part of the next, whose vertices the
    # second piece has again (at most 8 more), then the rest
    k = 9000
    blocks = BlockList(centers=np.arange(k * 3, dtype=float).reshape(k, 3), cells=np.zeros((k, 3), int),
                       colors=np.full((k, 4), 200, np.uint8), block_size=1.0)
    mesh = mesh_cubes(blocks)
    save(mesh, tmp_path / "big.glb")
    doc = pygltflib.GLTF2().load(str(tmp_path / "big.glb"))
    prims = doc.meshes[0].primitives
    counts = [doc.accessors[p.attributes.POSITION].count for p in prims]
    assert len(counts) == 2 and 8191 * 8 <= counts[0] <= 65535 and 72000 <= sum(counts) <= 72008
    assert sum(doc.accessors[p.indices].count for p in prims) == k * 36
    assert {doc.accessors[p.indices].componentType for p in prims} == {5123}
    read = gltf_mesh(tmp_path / "big.glb")
    positions, triangles = read.stored, read.triangles
    def rows_sorted(a):  # the same triangles, corners in the same turn, in another order
        a = a.reshape(-1, 9)
        return a[np.lexsort(a.T[::-1])]
    np.testing.assert_array_equal(rows_sorted(positions[triangles]), rows_sorted(mesh.positions[mesh.indices]))
    assert_valid_gltf(tmp_path / "big.glb")
    assert_gltfpack_reads(tmp_path / "big.glb", tmp_path)


def test_glb_over_4_gib_is_refused_with_advice():
    from voxelize_cli.errors import FormatLimitError
    from voxelize_cli.io.gltf.write import check_glb_length
    check_glb_length(2**32 - 1)
    with pytest.raises(FormatLimitError, match="4 GiB limit.*--format ply"):
        check_glb_length(2**32)


@pytest.mark.parametrize("mesher", ["greedy", "culled", "watertight", "cubes"])
def test_gltf_holds_each_triangle_exactly_with_its_colour(tmp_path, mesher):
    # every triangle of the mesh, in order, with the very float32 corners and the sRGB colour of its quad (or
    # triangle), whatever sharing the writer did; valid for the Khronos validator, 0 errors and 0 warnings
    from voxelize_cli.api import ConvertOptions, build_mesh, voxelize
    from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
    from voxelize_cli.io.gltf.write import _SRGB_TO_LINEAR_U16

    options = ConvertOptions(resolution=12, mode="shader" if mesher == "cubes" else "surface",
                             watertight=mesher == "watertight", mesh=None if mesher in ("cubes", "watertight") else mesher)
    globe = load(ROOT / "samples" / "globe.glb")
    mesh = build_mesh(voxelize(globe, options.voxelize_options(globe)), options.mesh_options())
    save(mesh, tmp_path / "m.glb")
    assert_valid_gltf(tmp_path / "m.glb")
    assert_gltfpack_reads(tmp_path / "m.glb", tmp_path)
    read = gltf_mesh(tmp_path / "m.glb")
    positions, colors, triangles, factor = read.stored, read.colors, read.triangles, read.base_color
    assert len(positions) < 3 * len(mesh.indices)  # corners are shared
    np.testing.assert_array_equal(positions[triangles].view(np.uint32), mesh.positions[mesh.indices].view(np.uint32))
    want = mesh.triangle_colors()[:, :3]  # (t, 3) sRGB bytes
    assert colors is not None and factor == [1.0, 1.0, 1.0, 1.0]
    corner = colors[triangles]  # (t, 3 corners, 3 channels)
    assert (corner == corner[:, :1]).all()  # one colour a triangle
    assert (corner[:, 0] == _SRGB_TO_LINEAR_U16[want]).all()
    assert len(np.unique(_SRGB_TO_LINEAR_U16)) == 256 and SRGB_BYTE_TO_LINEAR[0] == 0


def test_gltf_json_and_metadata(tmp_path):
    # what a reader finds besides the arrays: the metadata in asset.extras (empty lists dropped), one node, mesh,
    # material and primitive, and the same bytes from .glb and .gltf + .bin
    from voxelize_cli.io.gltf import write as gltf_write

    metadata = {"generator": "voxelize", "options": "0123456789abcdef", "companions": ["t\u00fcr.png"],
                "missing": [], "x": {"a": None}}
    mesh = mesh_cubes(two_blocks())
    glb = b"".join(map(bytes, gltf_write.write_glb(mesh, "o.glb", metadata)["o.glb"]))
    files = gltf_write.write_gltf(mesh, "o.gltf", metadata)
    doc = json.loads(b"".join(map(bytes, files["o.gltf"])))
    assert doc["asset"]["extras"] == {"generator": "voxelize", "options": "0123456789abcdef",
                                      "companions": ["t\u00fcr.png"], "x": {}}
    assert doc["buffers"] == [{"uri": "o.bin", "byteLength": len(b"".join(map(bytes, files["o.bin"])))}]
    assert [len(doc[k]) for k in ("nodes", "meshes", "materials")] == [1, 1, 1]
    assert glb.endswith(b"".join(map(bytes, files["o.bin"])))
    assert doc["accessors"][0]["min"] == [-0.5, -0.5, -0.5] and doc["accessors"][0]["max"] == [1.5, 0.5, 0.5]


def test_watertight_gltf_colours_split_by_hand():
    # a red block beside a blue one: 12 shared vertices, of which the 4 on the plane between them carry both
    # colours (the red block's faces and the blue block's meet there): 16 vertices, one primitive
    from voxelize_cli.data import VoxelGrid
    from voxelize_cli.io.gltf import write as gltf_write
    from voxelize_cli.io.gltf.layout import split_by_color
    from voxelize_cli.meshing import WATERTIGHT

    grid = VoxelGrid(cells=np.array([[0, 0, 0], [1, 0, 0]]), colors=np.array([[255, 0, 0, 255], [0, 0, 255, 255]],
                     np.uint8), block_size=1.0)
    mesh = WATERTIGHT(grid)
    split, colors = split_by_color(mesh)
    assert len(mesh.positions) == 12 and len(split.positions) == 16 and split.face_colors is None
    corner = colors[split.indices]  # (t, 3, 4): each triangle's corners have its colour
    assert (corner == mesh.face_colors[:, None, :]).all()
    np.testing.assert_array_equal(split.positions[split.indices], mesh.positions[mesh.indices])
    doc = json.loads(bytes(b"".join(map(bytes, gltf_write.write_gltf(mesh, "w.gltf")["w.gltf"]))))
    assert len(doc["meshes"][0]["primitives"]) == 1 and len(doc["materials"]) == 1
    assert set(doc["meshes"][0]["primitives"][0]["attributes"]) == {"POSITION", "COLOR_0"}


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
