"""Preview renders on Mesa's llvmpipe (or a GPU): the Voxel Shader's shading per pixel, framing, compare, failures."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from voxelize_cli.cli import main
from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
from voxelize_cli.data import BlockList
from voxelize_cli.meshing.cubes import mesh_cubes
from voxelize_cli.preview import PreviewOptions, batches_of_blocks, camera, encode_srgb, render

pytestmark = pytest.mark.smoke  # the preview path: CI runs it on the oldest declared releases too
SAMPLES = Path(__file__).resolve().parent.parent / "samples"
GOLDEN = Path(__file__).resolve().parent / "golden"


def one_block(color=(200, 100, 50, 255)) -> BlockList:
    return BlockList(centers=np.zeros((1, 3)), cells=np.zeros((1, 3), np.int64),
                     colors=np.array([color], np.uint8), block_size=2.0)


def expected_cube_image(options: PreviewOptions, color, s=2.0):
    """Ray-cast the cube [-s/2, s/2]^3 through every pixel centre and shade it with the Voxel Shader's formula.

    Returns the expected sRGB image (h, w, 3) and the face index per pixel (-1: background).
    """
    w, h = options.size
    lo, hi = np.full(3, -s / 2), np.full(3, s / 2)
    eye, mvp = camera(lo, hi, options.view, w / h)
    inverse = np.linalg.inv(mvp)
    x = (np.arange(w) + 0.5) / w * 2 - 1
    y = 1 - (np.arange(h) + 0.5) / h * 2  # row 0 at the top
    ndc = np.stack(np.meshgrid(x, y), -1).reshape(-1, 2)
    far = np.column_stack([ndc, np.ones(len(ndc)), np.ones(len(ndc))]) @ inverse.T
    far = far[:, :3] / far[:, 3:]
    ray = far - eye
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    best_t = np.full(len(ray), np.inf)
    face = np.full(len(ray), -1)
    normals = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    for f, n in enumerate(normals):
        denom = ray @ n
        t = (s / 2 - eye @ n) / np.where(denom < 0, denom, np.nan)  # front faces only: back-face culling
        hit = eye + t[:, None] * ray
        inside = (np.abs(hit) <= s / 2 + 1e-9).all(axis=1) & (t > 0) & (t < best_t)
        best_t[inside], face[inside] = t[inside], f
    light = np.asarray(options.light_dir, float)
    light /= np.linalg.norm(light)
    base = SRGB_BYTE_TO_LINEAR[np.array(color[:3])]
    out = np.tile(np.asarray(options.background), (len(ray), 1))
    lit = face >= 0
    n = normals[face[lit]]
    diffuse = np.clip(n @ -light, 0, 1)[:, None] * base
    half = ray[lit] + light
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    specular = np.clip(np.einsum("ij,ij->i", n, -half), 0, 1)[:, None] ** options.shininess \
        * np.asarray(options.specular_color)
    out[lit] = diffuse + specular
    return encode_srgb(out).reshape(h, w, 3), face.reshape(h, w)


def interior(mask: np.ndarray, margin: int = 2) -> np.ndarray:
    """The pixels of `mask` at least `margin` pixels from its edge (edges are antialiased)."""
    keep = mask.copy()
    for dy in range(-margin, margin + 1):
        for dx in range(-margin, margin + 1):
            keep &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return keep


@pytest.mark.parametrize("view", ["iso", "front", "top"])
def test_one_block_is_shaded_as_the_voxel_shader_says(view):
    color = (200, 100, 50, 255)
    options = PreviewOptions(size=(160, 120), view=view, light_dir=(-0.3, -1.0, -0.5),
                             specular_color=(0.3, 0.3, 0.3), shininess=8.0)
    got = render(batches_of_blocks(mesh_cubes(one_block(color))), options).astype(int)
    want, face = expected_cube_image(options, color)
    assert got.shape == want.shape == (120, 160, 3)
    faces_seen = set(np.unique(face)) - {-1}
    assert len(faces_seen) == (3 if view == "iso" else 1)
    for f in faces_seen | {-1}:
        region = interior(face == f)
        assert region.sum() > 50
        assert np.abs(got[region] - want[region]).max() <= 2, f"face {f}"


def decoded(png: Path) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png.read_bytes())).convert("RGB")).astype(int)


def test_camera_frames_the_model(tmp_path):
    out, picture = tmp_path / "g.glb", tmp_path / "g.png"
    assert main([str(SAMPLES / "globe.glb"), "--resolution", "24", "-o", str(out), "--preview", str(picture),
                 "--preview-size", "200x150"]) == 0
    image = decoded(picture)
    assert image.shape == (150, 200, 3)
    background = np.array([0x2d, 0x30, 0x35])
    model = (np.abs(image - background) > 3).any(axis=2)
    border = np.concatenate([model[0], model[-1], model[:, 0], model[:, -1]])
    assert not border.any()  # nothing touches the edge
    assert 0.10 < model.mean() < 0.8  # and the model is not a speck


def test_compare_shows_both_models_and_matches_the_golden_image(tmp_path):
    out, picture = tmp_path / "c.glb", tmp_path / "c.png"
    assert main([str(SAMPLES / "crate.obj"), "--resolution", "16", "-o", str(out), "--preview", str(picture),
                 "--preview-compare", "--preview-size", "160x160"]) == 0
    image = decoded(picture)
    assert image.shape == (160, 320, 3)
    background = np.array([0x2d, 0x30, 0x35])
    for half in (image[:, :160], image[:, 160:]):
        assert (np.abs(half - background) > 3).any(axis=2).mean() > 0.2
    # tests/golden/crate_compare.png: looked at by eye when it was made (the textured crate on the
    # left, its 16-block voxel version on the right, lit from the upper left)
    golden = decoded(GOLDEN / "crate_compare.png")
    diff = np.abs(image - golden)
    assert diff.mean() < 2.0 and np.percentile(diff, 99) < 40


def test_preview_subcommand_renders_any_model(tmp_path):
    picture = tmp_path / "thumb.png"
    assert main(["preview", str(SAMPLES / "globe.glb"), "-o", str(picture), "--preview-size", "64x48"]) == 0
    assert decoded(picture).shape == (48, 64, 3)


def test_without_moderngl_the_mesh_is_written_and_the_exit_code_is_3(tmp_path, monkeypatch, capsys):
    import sys
    monkeypatch.setitem(sys.modules, "moderngl", None)  # import moderngl now raises ImportError
    out, picture = tmp_path / "g.glb", tmp_path / "g.png"
    assert main([str(SAMPLES / "globe.glb"), "--resolution", "8", "-o", str(out), "--preview", str(picture)]) == 3
    err = capsys.readouterr().err
    assert "pip install 'voxelize-cli[preview]'" in err and "Traceback" not in err
    assert "in a checkout of voxelize: pip install '.[preview]'" in err  # what works before it is on an index
    assert out.is_file() and not picture.exists()
    assert main(["preview", str(out), "-o", str(picture)]) == 3


def test_without_opengl_the_message_says_what_to_install(tmp_path, monkeypatch, capsys):
    import moderngl

    def no_egl(*args, **kwargs):
        raise Exception("libEGL.so: cannot open shared object file")  # what moderngl raises without EGL
    monkeypatch.setattr(moderngl, "create_standalone_context", no_egl)
    out, picture = tmp_path / "g.glb", tmp_path / "g.png"
    assert main([str(SAMPLES / "globe.glb"), "--resolution", "8", "-o", str(out), "--preview", str(picture)]) == 3
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("voxelize: error:")]
    assert len(errors) == 1 and "no OpenGL" in errors[0] and "libegl1" in errors[0] and str(out) in errors[0]
    assert out.is_file() and not picture.exists()


def test_bad_preview_options_are_usage_errors(tmp_path, capsys):
    model = str(SAMPLES / "globe.glb")
    for args in (["--preview-size", "0x10"], ["--preview-size", "10"], ["--light-dir", "0,0,0"],
                 ["--light-dir", "1,2"], ["--specular-color", "red"], ["--shininess", "-1"]):
        assert main([model, "-o", str(tmp_path / "g.glb"), "--preview", str(tmp_path / "g.png"), *args]) == 2, args
    assert main([model, "-o", str(tmp_path / "g.glb"), "--preview-compare"]) == 2  # compare without a picture
    assert not list(tmp_path.iterdir())  # usage errors write nothing
