"""--quantize (KHR_mesh_quantization: positions as lattice integers) and --compress (EXT_meshopt_compression on
top): lossless against the default file, hand-counted on small cases, and read by real clients (the Khronos
validator, gltfpack, three.js in a browser, Blender's importer)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, assert_gltfpack_reads, assert_valid_gltf, run_blender
from gltf_arrays import canonical_triangles, gltf_mesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from voxelize_cli import convert, save
from voxelize_cli.api import ConvertOptions, build_mesh, voxelize
from voxelize_cli.data import VoxelGrid
from voxelize_cli.io import load
from voxelize_cli.meshing.exposed import mesh_greedy

MODES = {"quantize": {"quantize": True}, "compress": {"compress": True}}


def grid(cells, block_size: float, colors=None) -> VoxelGrid:
    cells = np.array(sorted(map(tuple, cells)), np.int64).reshape(-1, 3)
    if colors is None:
        colors = np.full((len(cells), 4), [200, 30, 90, 255], np.uint8)
    return VoxelGrid(cells=cells, colors=np.asarray(colors, np.uint8), block_size=block_size)


def test_one_block_quantized_by_hand(tmp_path):
    # cell (3, -2, 0) of 2-unit blocks spans x 5..7, y -5..-3, z -1..1: its corners are the lattice's half-block
    # integers themselves (the node's scale is half a block, 1.0), which signed bytes hold. One colour: no
    # COLOR_0, 8 shared corners, 12 triangles. Bytes: 8 rows of 4 (3 bytes and a pad) and 36 uint16 indices,
    # 32 + 72 = 104, where float32 positions take 8 x 12 + 72 = 168
    mesh = mesh_greedy(grid([(3, -2, 0)], 2.0))
    save(mesh, tmp_path / "q.glb", writer_options={"quantize": True})
    save(mesh, tmp_path / "f.glb")
    read, plain = gltf_mesh(tmp_path / "q.glb"), gltf_mesh(tmp_path / "f.glb")
    doc = read.doc
    assert doc.extensionsUsed == doc.extensionsRequired == ["KHR_mesh_quantization"]
    assert doc.nodes[0].scale == [1.0, 1.0, 1.0] and doc.nodes[0].translation is None
    position = doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION]
    assert position.componentType == 5120 and not position.normalized  # BYTE
    assert doc.bufferViews[position.bufferView].byteStride == 4
    assert (position.min, position.max) == ([5, -5, -1], [7, -3, 1])
    assert read.stored.dtype == np.int8 and len(read.stored) == 8 and read.colors is None
    assert sorted(map(tuple, read.stored.tolist())) == [(x, y, z) for x in (5, 7) for y in (-5, -3) for z in (-1, 1)]
    assert doc.buffers[0].byteLength == 104 and plain.doc.buffers[0].byteLength == 168
    assert_valid_gltf(tmp_path / "q.glb")


def meshes():
    """(name, mesh) of each mesher on a textured sample, plus grid cubes: every layout the writer meets."""
    globe = load(ROOT / "samples" / "globe.glb")
    for name, options in (("greedy", ConvertOptions(resolution=12)), ("culled", ConvertOptions(resolution=12, mesh="culled")),
                          ("watertight", ConvertOptions(resolution=12, watertight=True)),
                          ("grid cubes", ConvertOptions(resolution=12, mesh="cubes"))):
        yield name, build_mesh(voxelize(globe, options.voxelize_options(globe)), options.mesh_options())


@pytest.mark.parametrize("mode", list(MODES))
def test_every_triangle_and_colour_comes_back_exactly(tmp_path, mode):
    # decoded as the spec says (the node's scale times the integers, in float64, then float32 as the default
    # file holds them), the same triangles with the same corners and colours as the default file: in the same
    # order for --quantize; --compress reorders them (and may rotate a triangle, keeping its winding)
    for name, mesh in meshes():
        save(mesh, tmp_path / "f.glb")
        save(mesh, tmp_path / "m.glb", writer_options=MODES[mode])
        plain, read = gltf_mesh(tmp_path / "f.glb"), gltf_mesh(tmp_path / "m.glb")
        assert read.doc.extensionsRequired == ["KHR_mesh_quantization"] + (["EXT_meshopt_compression"] if mode == "compress" else [])
        assert np.issubdtype(read.stored.dtype, np.integer), name
        assert len(read.stored) == len(plain.stored) and len(read.triangles) == len(mesh.indices), name
        np.testing.assert_array_equal(plain.float32_positions()[plain.triangles], mesh.positions[mesh.indices])
        # colours as a reader shows them: sRGB bytes (the exact shorts for --quantize; --compress's decode to
        # the same bytes, test_compress_colours_decode_to_every_srgb_byte)
        np.testing.assert_array_equal(srgb_bytes(plain.colors)[plain.triangles][:, 0], mesh.triangle_colors()[:, :3])
        want = np.concatenate([plain.float32_positions()[plain.triangles], srgb_bytes(plain.colors)[plain.triangles]], axis=2)
        got = np.concatenate([read.float32_positions()[read.triangles], srgb_bytes(read.colors)[read.triangles]], axis=2)
        if mode == "quantize":
            np.testing.assert_array_equal(read.colors, plain.colors)
            np.testing.assert_array_equal(got, want, err_msg=name)
        else:
            np.testing.assert_array_equal(canonical_triangles(got), canonical_triangles(want), err_msg=name)
        assert_valid_gltf(tmp_path / "m.glb")


def srgb_bytes(shorts: np.ndarray) -> np.ndarray:
    """Normalized shorts of linear light as the sRGB bytes a reader shows (encode, then round)."""
    from voxelize_cli.colors import linear_to_srgb

    return np.round(linear_to_srgb(shorts / 65535.0) * 255).astype(np.int64)


def test_compress_colours_decode_to_every_srgb_byte():
    # --compress's shorts: each sRGB byte's comes back as that byte, within 0.45 of a step (float32 readers too),
    # with at least as many trailing zero bits (what the codec codes cheaply) as the nearest short
    from voxelize_cli.colors import linear_to_srgb
    from voxelize_cli.io.gltf.write import _SRGB_TO_LINEAR_U16, _compact_shorts

    table = _compact_shorts()
    assert srgb_bytes(table).tolist() == list(range(256)) == srgb_bytes(_SRGB_TO_LINEAR_U16).tolist()
    srgb = linear_to_srgb(table / 65535.0) * 255
    assert np.abs(srgb - np.arange(256)).max() <= 0.45
    as_float32 = linear_to_srgb((table.astype(np.float32) / np.float32(65535)).astype(np.float32)) * 255
    assert np.round(as_float32).astype(int).tolist() == list(range(256))

    def trailing(v):
        return np.array([(int(x) & -int(x)).bit_length() if x else 17 for x in v])
    assert (trailing(table) >= trailing(_SRGB_TO_LINEAR_U16)).all() and (table % 256 == 0).sum() > 128


def test_a_model_far_from_the_origin_keeps_its_frame_exactly(tmp_path):
    # 10^7 blocks out the mesh is in a local frame (the node's translation and scale); quantized, the node gives
    # the very float64 positions the default file's node gives
    mesh = build_mesh(grid([(10**7, 5, -10**7), (10**7 + 1, 5, -10**7), (10**7, 6, -10**7)], 0.01))
    assert mesh.framed
    for mode, options in MODES.items():
        save(mesh, tmp_path / "f.glb")
        save(mesh, tmp_path / f"{mode}.glb", writer_options=options)
        plain, read = gltf_mesh(tmp_path / "f.glb"), gltf_mesh(tmp_path / f"{mode}.glb")
        assert np.issubdtype(read.stored.dtype, np.integer)
        np.testing.assert_array_equal(canonical_triangles(read.positions[read.triangles]),
                                      canonical_triangles(plain.positions[plain.triangles]))


def test_a_lattice_beyond_16_bits_from_the_origin_is_shifted_and_checked(tmp_path):
    # cells 40,000 out: corners at 80,000 half-blocks, more than 16 bits hold, so the integers start from the
    # lowest corner and the node's translation carries the rest; decoded, the float32 positions of the default
    mesh = build_mesh(grid([(40000, 0, 0), (40001, 0, 0), (40000, 1, 0)], 0.1))
    assert not mesh.framed
    save(mesh, tmp_path / "f.glb")
    save(mesh, tmp_path / "q.glb", writer_options={"quantize": True})
    plain, read = gltf_mesh(tmp_path / "f.glb"), gltf_mesh(tmp_path / "q.glb")
    assert read.stored.dtype == np.uint8 and read.stored.min() == 0  # 79,999 .. 80,003, less 79,999
    assert read.doc.nodes[0].translation == [79999 * 0.05, -0.05, -0.05]
    np.testing.assert_array_equal(read.float32_positions()[read.triangles], plain.float32_positions()[plain.triangles])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cells=st.lists(st.tuples(*[st.integers(-6, 6)] * 3), min_size=1, max_size=30, unique=True),
       origin=st.tuples(*[st.integers(-50, 50) | st.integers(-2**21, 2**21)] * 3),
       size=st.floats(1e-4, 1e4, allow_nan=False).filter(lambda s: s > 0))
def test_quantized_positions_are_never_wrong(tmp_path, cells, origin, size):
    # any blocks, anywhere (in model space or a local frame), any size: the quantized file decodes to the
    # default file's positions, as integers when they are exact, else as the same float32 positions
    mesh = build_mesh(grid([tuple(c + o for c, o in zip(cell, origin)) for cell in cells], size))
    save(mesh, tmp_path / "f.glb")
    save(mesh, tmp_path / "q.glb", writer_options={"quantize": True})
    plain, read = gltf_mesh(tmp_path / "f.glb"), gltf_mesh(tmp_path / "q.glb")
    if not np.issubdtype(read.stored.dtype, np.integer):  # float positions kept: the default's
        np.testing.assert_array_equal(read.stored, plain.stored)
    elif mesh.framed:
        np.testing.assert_array_equal(read.positions, plain.positions)
    else:
        np.testing.assert_array_equal(read.float32_positions(), plain.stored)
    np.testing.assert_array_equal(read.triangles, plain.triangles)


def test_the_voxel_shaders_nudged_cubes_keep_float_positions(tmp_path):
    # off the lattice, the positions stay float32: --quantize writes the default file, byte for byte, and
    # --compress codes float32 positions (no KHR_mesh_quantization)
    crate = ROOT / "samples" / "crate.obj"
    convert(crate, tmp_path / "f.glb", resolution=8, mode="shader")
    convert(crate, tmp_path / "q.glb", resolution=8, mode="shader", quantize=True)
    convert(crate, tmp_path / "c.glb", resolution=8, mode="shader", compress=True)
    plain, compressed = gltf_mesh(tmp_path / "f.glb"), gltf_mesh(tmp_path / "c.glb")
    # the metadata's options fingerprint differs (--quantize is an option): compare the documents without it
    def without_options(path):
        doc = json.loads(path.read_bytes()[20:20 + int.from_bytes(path.read_bytes()[12:16], "little")])
        doc["asset"]["extras"].pop("options")
        return doc
    assert without_options(tmp_path / "q.glb") == without_options(tmp_path / "f.glb")
    assert compressed.doc.extensionsRequired == ["EXT_meshopt_compression"] and compressed.stored.dtype == np.float32
    np.testing.assert_array_equal(canonical_triangles(compressed.stored[compressed.triangles]),
                                  canonical_triangles(plain.stored[plain.triangles]))


def test_compressed_output_is_deterministic_and_smaller(tmp_path):
    crate = ROOT / "samples" / "crate.obj"
    sizes = {}
    for name, options in {"default": {}, "quantize": {"quantize": True}, "compress": {"compress": True},
                          "again": {"compress": True}}.items():
        convert(crate, tmp_path / f"{name}.glb", resolution=24, **options)
        sizes[name] = (tmp_path / f"{name}.glb").stat().st_size
    assert (tmp_path / "compress.glb").read_bytes() == (tmp_path / "again.glb").read_bytes()
    assert sizes["compress"] < sizes["quantize"] < sizes["default"], sizes


@pytest.mark.parametrize("mode", list(MODES))
def test_clients_read_each_mode_as_the_default(tmp_path, mode):
    # the Khronos validator (0 errors, 0 warnings), gltfpack, and three.js: the same triangles, bounds (to
    # float32), exact colours and a lit frame as the default file
    from test_engines import three_js

    crate = ROOT / "samples" / "crate.obj"
    convert(crate, tmp_path / "f.glb", resolution=16)
    convert(crate, tmp_path / "m.glb", resolution=16, **MODES[mode])
    convert(crate, tmp_path / "m.gltf", resolution=16, **MODES[mode])
    assert_valid_gltf(tmp_path / "m.glb", tmp_path / "m.gltf")
    assert_gltfpack_reads(tmp_path / "m.glb", tmp_path)
    plain, seen = three_js(tmp_path / "f.glb", tmp_path / "m.glb")
    assert not seen["errors"], seen["errors"]
    for key in ("meshes", "triangles", "colors", "flatShading", "normals", "litPixels", "shades"):
        assert seen[key] == plain[key], key
    np.testing.assert_allclose(seen["min"], plain["min"], rtol=1e-7)
    np.testing.assert_allclose(seen["max"], plain["max"], rtol=1e-7)


def test_blender_imports_quantized_positions_colours_and_material_as_the_default(tmp_path):
    crate = ROOT / "samples" / "crate.obj"
    convert(crate, tmp_path / "f.glb", resolution=16)
    convert(crate, tmp_path / "q.glb", resolution=16, quantize=True)
    script = Path(__file__).parent / "blender_vertices.py"
    plain = run_blender(script, str(tmp_path / "f.glb"))
    quantized = run_blender(script, str(tmp_path / "q.glb"))
    assert quantized["faces"] == plain["faces"] and quantized["materials"] == plain["materials"]
    assert quantized["colors"] == plain["colors"]  # (corner colour, as Blender holds it) of every face corner
    # Blender applies the node's scale in float32: the same corners to float32's precision
    np.testing.assert_allclose(np.array(quantized["corners"]), np.array(plain["corners"]), rtol=0, atol=1e-6)


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "voxelize_cli", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=300)


def test_quantize_and_compress_are_refused_for_other_formats(tmp_path):
    crate = ROOT / "samples" / "crate.obj"
    for flag in ("--quantize", "--compress"):
        for target in (["-o", tmp_path / "x.ply"], ["--format", "stl", "--out-dir", tmp_path / "out"]):
            done = cli(crate, "--resolution", "4", flag, *target)
            lines = done.stderr.strip().splitlines()
            assert done.returncode == 2 and len(lines) == 1, done.stderr
            assert flag in lines[0] and ".glb, .gltf" in lines[0], lines[0]
    assert not (tmp_path / "x.ply").exists() and not (tmp_path / "out").exists()


def test_compress_without_meshoptimizer_says_what_to_install(tmp_path):
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "meshoptimizer.py").write_text("raise ImportError('not installed')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(shim), os.environ.get("PYTHONPATH", "")])}
    done = cli(ROOT / "samples" / "crate.obj", "--resolution", "4", "--compress", "-o", tmp_path / "c.glb", env=env)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "voxelize-cli[compress]" in lines[0], done.stderr
    assert "pip install '.[compress]'" in lines[0], lines[0]
    assert not (tmp_path / "c.glb").exists()


def test_an_output_made_without_the_flags_is_rebuilt_with_them(tmp_path):
    # the flags are options: an up-to-date default output is converted again with --quantize (and then up to
    # date with it); the options left at their defaults do not enter the fingerprint
    from voxelize_cli import __version__
    from voxelize_cli.identity import options_fingerprint

    src = tmp_path / "crate.obj"
    src.write_bytes((ROOT / "samples" / "crate.obj").read_bytes())
    for name in ("crate.mtl", "crate.png"):
        if (ROOT / "samples" / name).exists():
            (tmp_path / name).write_bytes((ROOT / "samples" / name).read_bytes())
    for args, status in ((), "converted"), ((), "skipped"), (("--quantize",), "converted"), (("--quantize",), "skipped"):
        done = cli(src, "--resolution", "4", *args, "--report", tmp_path / "r.json")
        assert done.returncode == 0, done.stderr
        assert json.loads((tmp_path / "r.json").read_text())["files"][0]["status"] == status, args
    import hashlib

    assert options_fingerprint(ConvertOptions()) == hashlib.sha256(
        json.dumps({"version": __version__}).encode()).hexdigest()[:16]


def test_voxelize_reads_its_quantized_and_compressed_output_back(tmp_path):
    crate = ROOT / "samples" / "crate.obj"
    convert(crate, tmp_path / "f.glb", resolution=16)
    convert(crate, tmp_path / "q.glb", resolution=16, quantize=True)
    convert(crate, tmp_path / "c.glb", resolution=16, compress=True)
    plain, quantized, compressed = (load(tmp_path / name) for name in ("f.glb", "q.glb", "c.glb"))
    assert len(quantized.faces) == len(plain.faces) == len(compressed.faces)
    # float32 positions against the float64 the node gives: equal to float32's precision
    np.testing.assert_allclose(quantized.vertices[quantized.faces], plain.vertices[plain.faces], rtol=0, atol=1e-6)
    # the meshopt code reorders triangles and may rotate each one's corners: the same set of triangles
    np.testing.assert_array_equal(canonical_triangles(compressed.vertices[compressed.faces]),
                                  canonical_triangles(quantized.vertices[quantized.faces]))
    done = cli(tmp_path / "c.glb", "--resolution", "4", "-o", tmp_path / "again.glb")
    assert done.returncode == 0 and (tmp_path / "again.glb").exists(), done.stderr


