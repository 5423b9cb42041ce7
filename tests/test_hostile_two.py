"""Hostile input, round two (issue 14): each class of defect found by attacks the first round did not try,
with its siblings. Escapes and data loss first: the path policy judges the file actually opened."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import gltf_doc, png_bytes

from voxelize_cli import load
from voxelize_cli.data import LoadOptions
from voxelize_cli.errors import InputError
from voxelize_cli.io import read_model

TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
SECRET = np.full((2, 2, 4), (255, 0, 255, 255), np.uint8)  # what must not reach an output: magenta


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "voxelize_cli", *args], capture_output=True, text=True, cwd=cwd)


def obj_naming(folder: Path, mtllib: str = "m.mtl", texture: str | None = None) -> Path:
    """An OBJ (one textured triangle) naming `mtllib`; when `texture` is given, m.mtl names it."""
    folder.mkdir(parents=True, exist_ok=True)
    if texture is not None:
        (folder / "m.mtl").write_text(f"newmtl skin\nKd 0.5 0.5 0.5\nmap_Kd {texture}\n")
    path = folder / "m.obj"
    path.write_text(f"mtllib {mtllib}\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    return path


@pytest.fixture
def outside(tmp_path) -> Path:
    """A folder beside the model's, with a texture, an MTL library and a buffer that must stay unread."""
    folder = tmp_path / "host"
    folder.mkdir()
    (folder / "secret.png").write_bytes(png_bytes(SECRET))
    (folder / "secret.mtl").write_text("newmtl skin\nKd 1 0 1\n")
    return folder


def skin(mesh):
    return next(m for m in mesh.materials if m.name == "skin")


# -------------------------------------------------- 1. the path policy judges the file actually opened

@pytest.mark.parametrize("written, link", [
    ("tex.png", "TEX.png"),          # the case-insensitive fallback
    ("sub/tex.png", "tex.png"),      # the bare-name fallback
    ("SUB/Tex.png", "sub/tex.png"),  # case-insensitive, component by component
])
def test_a_texture_fallback_that_leads_outside_is_refused(tmp_path, outside, written, link):
    path = obj_naming(tmp_path / "model", texture=written)
    (path.parent / link).parent.mkdir(exist_ok=True)
    (path.parent / link).symlink_to(outside / "secret.png")
    with pytest.warns(UserWarning, match=r"refused .*leads outside the model's folder.*--allow-external-paths"):
        model = read_model(path)
    assert skin(model.mesh).texture is None
    assert outside / "secret.png" not in [p.resolve() for p in model.companions]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # allowed: read, and no warning
        texture = skin(load(path, LoadOptions(allow_external_paths=True))).texture
    assert (texture == SECRET).all()


def test_a_fallback_inside_the_folder_is_still_found(tmp_path):
    # The fallbacks themselves stay: a texture named in the wrong case, or with a stale folder, is used.
    path = obj_naming(tmp_path / "model", texture="old\\folder\\TEX.PNG")
    (path.parent / "tex.png").write_bytes(png_bytes(SECRET))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = read_model(path)
    assert (skin(model.mesh).texture == SECRET).all()
    assert list(model.companions) == [path.parent / "m.mtl", path.parent / "tex.png"]


def test_an_mtl_library_fallback_that_leads_outside_is_refused_with_its_textures(tmp_path, outside):
    path = obj_naming(tmp_path / "model", mtllib="lib.mtl")
    (path.parent / "LIB.mtl").symlink_to(outside / "secret.mtl")
    with pytest.warns(UserWarning) as caught:
        mesh = load(path)
    messages = [str(w.message) for w in caught]
    assert any("refused 'lib.mtl': it leads outside" in m for m in messages)
    assert skin(mesh).base_color.tolist() == [1, 1, 1, 1]  # white, not the outside library's magenta


def test_a_symlinked_texture_beside_the_model_that_points_out_is_refused(tmp_path, outside):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "tex.png").symlink_to(outside / "secret.png")
    with pytest.warns(UserWarning, match="leads outside"):
        assert skin(load(path)).texture is None


def test_a_symlink_within_the_folder_is_followed(tmp_path):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "textures").mkdir()
    (path.parent / "textures" / "real.png").write_bytes(png_bytes(SECRET))
    (path.parent / "tex.png").symlink_to(path.parent / "textures" / "real.png")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (skin(load(path)).texture == SECRET).all()


def gltf_with_buffer_file(folder: Path, uri: str) -> tuple[Path, bytes]:
    """A .gltf whose buffer is the file `uri`; returns the path and the buffer's bytes."""
    doc = gltf_doc(TRI, [0, 1, 2])
    blob = base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])
    doc["buffers"][0]["uri"] = uri
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "c.gltf"
    path.write_text(json.dumps(doc))
    return path, blob


def test_a_gltf_buffer_fallback_that_leads_outside_is_an_error(tmp_path, outside):
    path, blob = gltf_with_buffer_file(tmp_path / "model", "data.bin")
    (outside / "real.bin").write_bytes(blob)
    (path.parent / "DATA.bin").symlink_to(outside / "real.bin")
    with pytest.raises(InputError, match=r"buffer 0: refused 'data.bin': it leads outside the model's folder"):
        load(path)
    run = cli(str(path), "-o", str(tmp_path / "out.glb"))
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.count("\n") == 1 and "leads outside" in run.stderr
    assert not (tmp_path / "out.glb").exists()
    assert load(path, LoadOptions(allow_external_paths=True)).faces.shape == (1, 3)


def test_the_cli_output_holds_no_outside_colour(tmp_path, outside):
    path = obj_naming(tmp_path / "model", texture="tex.png")
    (path.parent / "TEX.PNG").symlink_to(outside / "secret.png")
    out = tmp_path / "out.npz"
    run = cli(str(path), "-o", str(out), "--resolution", "4")
    assert run.returncode == 0, run.stderr
    assert "leads outside" in run.stderr
    with np.load(out) as data:
        colors = data["colors"]
    assert not (colors[:, :3] == (255, 0, 255)).all(axis=1).any()
