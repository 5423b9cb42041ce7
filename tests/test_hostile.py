"""Hostile and broken input: a generated corpus plus ../shared/models/broken_*; one-line errors or warnings,
exit 0 or 1, bounded time and memory, nothing written outside the output folder, no external reads."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, gltf_doc, need_models, png_bytes

from voxelize_cli import load
from voxelize_cli.errors import VoxelizeError
from voxelize_cli.options import LoadOptions

SAMPLES = ROOT / "samples"
TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]

CHILD = r"""
import json, sys, time
from voxelize_cli.cli import main
start = time.perf_counter()
code = main(sys.argv[1:])
hwm = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
print(json.dumps({"code": code, "seconds": time.perf_counter() - start, "peak_mib": hwm / 1024}))
"""


def glb(doc: dict, binary: bytes = b"", json_length: int | None = None) -> bytes:
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", json_length or len(body), b"JSON") + body
    if binary:
        chunks += struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header claims width x height, with a token of image data."""
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))


def zip_bomb_png(side: int = 12000) -> bytes:
    """A real, valid PNG of side x side black grey pixels: a few hundred kB that decode to side^2 bytes."""
    raw = zlib.compress(b"".join(b"\0" + b"\0" * side for _ in range(side)), 9)
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", raw) + chunk(b"IEND", b""))


def textured_obj(folder: Path, texture: str, image: bytes | None = None) -> Path:
    (folder / "m.mtl").write_text(f"newmtl skin\nKd 0.5 0.5 0.5\nmap_Kd {texture}\n")
    if image is not None:
        (folder / texture).write_bytes(image)
    path = folder / "m.obj"
    path.write_text("mtllib m.mtl\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    return path


def special_cases(folder: Path) -> dict[str, Path]:
    """Named hostile files, each in its own folder (so each run's outputs are its own)."""
    cases: dict[str, bytes | Path] = {}
    doc = gltf_doc(TRI, [0, 1, 2])
    cases["wrong_magic.glb"] = b"glTX" + glb(doc)[4:]
    cases["huge_json_length.glb"] = glb(doc, json_length=0xFFFFFFF0)
    big = json.loads(json.dumps(doc))
    big["accessors"][0]["count"] = 2**31 - 1
    cases["huge_accessor_count.gltf"] = json.dumps(big).encode()
    past = json.loads(json.dumps(doc))
    past["bufferViews"][0]["byteOffset"] = 10**9
    cases["accessor_past_buffer.gltf"] = json.dumps(past).encode()
    cases["negative_index.obj"] = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -9\n"
    cases["huge_index.obj"] = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n"
    cases["nan_inf.obj"] = b"v nan 0 0\nv inf 0 0\nv 0 -inf 0\nf 1 2 3\n"
    cases["zero_area.obj"] = b"v 0 0 0\nv 0 0 0\nv 0 0 0\nv 1 1 1\nf 1 2 3\nf 1 1 4\n"
    cases["huge_vertex_count.ply"] = (b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
                                      b"property float x\nproperty float y\nproperty float z\nelement face 1\n"
                                      b"property list uchar int vertex_indices\nend_header\n" + b"\0" * 64)
    cases["deep_nesting.gltf"] = b"[" * 2_000_000 + b"]" * 2_000_000
    cases["deep_nesting.glb"] = struct.pack("<4sII", b"glTF", 2, 12 + 8 + 400_000) + struct.pack(
        "<I4s", 400_000, b"JSON") + b"[" * 200_000 + b"]" * 200_000
    cases["mtllib_flood.obj"] = b"mtllib a.mtl\n" * 10_000_000 + b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
    cases["binary_garbage.obj"] = bytes(np.random.default_rng(5).integers(0, 256, 20000, dtype=np.uint8))
    out: dict[str, Path] = {}
    for name, data in cases.items():
        (folder / name).mkdir()
        path = folder / name / name
        path.write_bytes(data)
        out[name] = path
    for name, texture, image in (("png_50000_squared", "t.png", png_header_only(50000, 50000)),
                                 ("png_zip_bomb", "t.png", zip_bomb_png()),
                                 ("texture_parent_dir", "../../../../../../etc/passwd", None),
                                 ("texture_absolute", "/etc/passwd", None)):
        (folder / name).mkdir()
        out[name] = textured_obj(folder / name, texture, image)
    uri_doc = gltf_doc(TRI, [0, 1, 2], uv=[[0, 0], [1, 0], [0, 1]],
                       material={"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}},
                       extra={"images": [{"uri": "file:///etc/passwd"}], "textures": [{"source": 0}]})
    (folder / "file_uri").mkdir()
    out["file_uri"] = folder / "file_uri" / "m.gltf"
    out["file_uri"].write_text(json.dumps(uri_doc))
    http_doc = json.loads(json.dumps(doc))
    http_doc["buffers"][0]["uri"] = "http://example.com/evil.bin"
    (folder / "http_buffer").mkdir()
    out["http_buffer"] = folder / "http_buffer" / "m.gltf"
    out["http_buffer"].write_text(json.dumps(http_doc))
    return out


def run_cli(model: Path, out_dir: Path) -> tuple[dict, str]:
    done = subprocess.run([sys.executable, "-c", CHILD, str(model), "--out-dir", str(out_dir), "--resolution", "8",
                           "--jobs", "1"], capture_output=True, text=True, timeout=60)
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def check_run(model: Path, tmp_path: Path) -> tuple[int, list[str]]:
    out_dir = tmp_path / "out" / model.parent.name
    before = {p for p in tmp_path.rglob("*")}
    result, err = run_cli(model, out_dir)
    assert result["code"] in (0, 1), (model.name, err)
    assert result["seconds"] < 10, (model.name, result)
    assert result["peak_mib"] < 1024, (model.name, result)
    assert "Traceback" not in err, (model.name, err)
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("voxelize: error:")]
    assert (len(errors) == 1) == (result["code"] == 1), (model.name, err)
    assert all(str(model) in line for line in errors), (model.name, err)
    new = {p for p in tmp_path.rglob("*")} - before
    assert all(out_dir in p.parents or p == out_dir or p in out_dir.parents for p in new), (model.name, new)
    return result["code"], lines


EXPECTED = {  # exit code, and words of the error or warning
    "wrong_magic.glb": (1, "GLB"),
    "huge_json_length.glb": (1, "truncated"),
    "huge_accessor_count.gltf": (1, ""),
    "accessor_past_buffer.gltf": (1, ""),
    "negative_index.obj": (1, "vertex"),
    "huge_index.obj": (1, ""),
    "nan_inf.obj": (1, "non-finite"),
    "zero_area.obj": (0, ""),
    "huge_vertex_count.ply": (1, ""),
    "deep_nesting.gltf": (1, ""),
    "deep_nesting.glb": (1, ""),
    "mtllib_flood.obj": (0, "material library not found"),
    "binary_garbage.obj": (1, ""),
    "png_50000_squared": (0, "--max-texture-pixels"),
    "png_zip_bomb": (0, "--max-texture-pixels"),
    "texture_parent_dir": (0, "--allow-external-paths"),
    "texture_absolute": (0, "--allow-external-paths"),
    "file_uri": (0, "--allow-external-paths"),
    "http_buffer": (1, "--allow-external-paths"),
}


def test_generated_hostile_corpus(tmp_path):
    (tmp_path / "corpus").mkdir()
    cases = special_cases(tmp_path / "corpus")
    assert set(cases) == set(EXPECTED)
    for name, model in cases.items():
        code, lines = check_run(model, tmp_path)
        want_code, words = EXPECTED[name]
        assert code == want_code, (name, lines)
        assert words in "\n".join(lines), (name, lines)


def test_shared_broken_models(tmp_path):
    models = need_models()
    broken = sorted(p for p in models.glob("broken_*/*") if p.suffix.lower() in {".obj", ".gltf", ".glb", ".ply"})
    assert broken
    for model in broken:
        check_run(model, tmp_path)


def test_external_paths_are_read_only_when_allowed(tmp_path):
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "t.png").write_bytes(png_bytes())
    (tmp_path / "model").mkdir()
    path = textured_obj(tmp_path / "model", "../outside/t.png")
    def skin(mesh):
        return next(m for m in mesh.materials if m.name == "skin")

    with pytest.warns(UserWarning, match="leads outside the model's folder"):
        assert skin(load(path)).texture is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert skin(load(path, LoadOptions(allow_external_paths=True))).texture is not None


def mutations(data: bytes, count: int, seed: int):
    rng = np.random.default_rng(seed)
    for n in range(0, len(data), 7):
        yield data[:n]  # truncated at every 7th byte
    for _ in range(count):
        flipped = bytearray(data)
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(0, len(flipped)))
            flipped[i] ^= 1 << int(rng.integers(0, 8))
        yield bytes(flipped)


@pytest.mark.parametrize("name, data", [
    ("small.glb", glb(gltf_doc(TRI, [0, 1, 2], uv=[[0, 0], [1, 0], [0, 1]]))),
    ("small.gltf", json.dumps(gltf_doc(TRI, [0, 1, 2], colors=[[1, 0, 0, 1]] * 3)).encode()),
    ("small.obj", (SAMPLES / "crate.obj").read_bytes()[:2500]),
    ("small.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                  b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                  + np.array(TRI, "<f4").tobytes() + b"\x03" + np.array([0, 1, 2], "<i4").tobytes()),
])
def test_truncations_and_bit_flips_never_crash(tmp_path, name, data):
    path = tmp_path / name
    for case in mutations(data, 300, seed=len(name)):
        path.write_bytes(case)
        started = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                load(path)
            except VoxelizeError as err:
                assert "\n" not in err.one_line()
        assert time.perf_counter() - started < 10




def test_out_dir_is_never_left(tmp_path, capsys):
    from voxelize_cli.cli import main
    assets = tmp_path / "assets"
    (assets / "sub").mkdir(parents=True)
    (assets / "sub" / "loop").symlink_to(assets, target_is_directory=True)  # a symlink loop
    (assets / "sub" / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = tmp_path / "out"
    dotted = assets / "sub" / ".." / ".." / "b.obj"  # an input named with ..
    assert main([str(assets), str(dotted), "--out-dir", str(out), "--resolution", "4", "-q"]) == 0
    written = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()
                     and "loop" not in p.parts)
    assert written == ["assets/sub/a.obj", "b.obj", "out/b.voxel.glb", "out/sub/a.voxel.glb"]


@pytest.mark.parametrize("image", [
    b"\x89PNG\r\n\x1a\n",                      # the signature alone
    b"\x89PNG\r\n\x1a\ngarbage",               # a signature, then no chunk
    png_header_only(4, 4)[:40],                # cut inside the first chunks
], ids=["signature", "garbage", "cut"])
def test_a_broken_png_texture_is_a_loud_warning_and_the_material_colour(tmp_path, capsys, image):
    # PNGs are opened by Pillow's PNG plugin directly (not Image.open): its errors must still be a warning
    from voxelize_cli.cli import main

    path = textured_obj(tmp_path, "t.png", image)
    assert main([str(path), "-o", str(tmp_path / "o.glb")]) == 0
    err = capsys.readouterr().err
    assert "cannot read the texture of material 'skin'" in err and "t.png" in err and "material colour" in err
    assert "Traceback" not in err
    assert (tmp_path / "o.glb").exists()
