"""A texture named by a path that is not there (a Windows path from the artist's machine, a stale folder) is
stood in for by the file of its name beside the model or its MTL, matched case-insensitively, with a warning
that says which file was used; never by a file outside the model's folder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TEX2, data_uri, gltf_doc, png_bytes, write_gltf

from voxelize_cli import load
from voxelize_cli.io import read_model
from voxelize_cli.options import LoadOptions

TEXELS = np.array([[[10, 20, 30, 255], [40, 50, 60, 255]], [[70, 80, 90, 255], [100, 110, 120, 255]]], np.uint8)


def textured_obj(folder: Path, map_kd: str, mtl_folder: str = ".") -> Path:
    """One textured triangle whose MTL (in `mtl_folder`) names its texture as `map_kd`."""
    (folder / mtl_folder).mkdir(parents=True, exist_ok=True)
    mtl = Path(mtl_folder) / "m.mtl"
    (folder / mtl).write_text(f"newmtl skin\nKd 0.5 0.5 0.5\nmap_Kd {map_kd}\n")
    path = folder / "m.obj"
    path.write_text(f"mtllib {mtl.as_posix()}\nusemtl skin\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"
                    "vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    return path


def skin_texture(mesh):
    return next(m for m in mesh.materials if m.name == "skin").texture


@pytest.mark.parametrize("allow", [False, True])
def test_a_windows_absolute_path_finds_the_texture_beside_the_model(tmp_path, allow):
    path = textured_obj(tmp_path, r"C:\Users\artist\Desktop\SPOT_TEXTURE.PNG")
    (tmp_path / "spot_texture.png").write_bytes(png_bytes(TEXELS))
    why = "was not found there" if allow else "is outside the model's folder"
    with pytest.warns(UserWarning, match=rf"texture 'C:\\\\Users.*SPOT_TEXTURE.PNG' of material 'skin' {why}; "
                      r"using .*spot_texture.png, the file of that name beside the model"):
        model = read_model(path, LoadOptions(allow_external_paths=allow))
    np.testing.assert_array_equal(skin_texture(model.mesh), TEXELS)
    assert tmp_path / "spot_texture.png" in model.companions


def test_the_mtl_folder_is_looked_in_before_the_model_folder(tmp_path):
    path = textured_obj(tmp_path, "/home/artist/maps/Skin.png", mtl_folder="materials")
    (tmp_path / "materials" / "skin.png").write_bytes(png_bytes(TEXELS))
    (tmp_path / "skin.png").write_bytes(png_bytes(TEX2))
    with pytest.warns(UserWarning, match=r"using .*materials/skin.png, the file of that name"):
        texture = skin_texture(load(path))
    np.testing.assert_array_equal(texture, TEXELS)


def test_allowed_external_paths_still_read_the_file_as_written(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "skin.png").write_bytes(png_bytes(TEXELS))
    model = tmp_path / "model"
    model.mkdir()
    path = textured_obj(model, str(elsewhere / "skin.png"))
    (model / "skin.png").write_bytes(png_bytes(TEX2))  # not taken: the named file exists and is allowed
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        texture = skin_texture(load(path, LoadOptions(allow_external_paths=True)))
    np.testing.assert_array_equal(texture, TEXELS)


def test_no_stand_in_leaves_the_material_colour_and_says_the_path_refused(tmp_path):
    path = textured_obj(tmp_path, r"C:\Users\artist\nothing_here.png")
    with pytest.warns(UserWarning, match="refused .*an absolute path"):
        assert skin_texture(load(path)) is None


def test_a_gltf_image_uri_from_another_machine_finds_the_file_beside_the_model(tmp_path):
    doc = gltf_doc([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [0, 1, 2], uv=[[0, 0], [1, 0], [0, 1]],
                   material={"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}},
                   extra={"images": [{"uri": "file:///C:/Users/artist/Tex.PNG"}], "textures": [{"source": 0}]})
    (tmp_path / "tex.png").write_bytes(png_bytes(TEXELS))
    with pytest.warns(UserWarning, match=r"image 'file:///C:/Users/artist/Tex.PNG' is outside the model's folder; "
                      r"using .*tex.png"):
        mesh = load(write_gltf(tmp_path / "t.gltf", doc))
    np.testing.assert_array_equal(mesh.materials[-1].texture, TEXELS)


def test_the_command_line_says_it_in_one_warning_and_converts_in_colour(tmp_path):
    path = textured_obj(tmp_path, r"C:\Users\artist\SPOT_TEXTURE.PNG")
    (tmp_path / "spot_texture.png").write_bytes(png_bytes(np.full((2, 2, 4), (255, 0, 0, 255), np.uint8)))
    done = subprocess.run([sys.executable, "-m", "voxelize_cli", str(path), "--block-size", "2", "--report", "-",
                           "-o", str(tmp_path / "out.ply"), "-q"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    warned = [line for line in done.stderr.splitlines() if "the file of that name beside the model" in line]
    assert len(warned) == 1, done.stderr
    report = json.loads(done.stdout)
    assert any("spot_texture.png" in w for w in report["files"][0]["warnings"])
    import trimesh

    colors = trimesh.load(tmp_path / "out.ply").visual.vertex_colors
    assert (colors[:, :3] == [255, 0, 0]).all()  # the texture's red, not the grey Kd
