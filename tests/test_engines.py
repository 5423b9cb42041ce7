"""Engine-facing glTF: three.js's GLTFLoader in a real browser (Debian's chromium, headless, WebGL on SwiftShader,
driven by puppeteer-core: tests/threejs) loads our outputs; what three.js sees must be what we wrote, and the frame
it renders must show the model. Skipped where chromium or the npm packages are missing, never in CI."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import IN_CI, ROOT

from voxelize_cli import convert, save
from voxelize_cli.data import BlockList
from voxelize_cli.meshing.cubes import mesh_cubes

THREEJS = Path(__file__).resolve().parent / "threejs"


def three_js(*paths: Path) -> list[dict]:
    """What three.js sees of each file (tests/threejs/page.html)."""
    node, chromium = shutil.which("node"), shutil.which("chromium") or shutil.which("chromium-browser")
    missing = [what for what, ok in (("node", node), ("chromium", chromium),
                                     ("npm install --prefix tests/threejs", (THREEJS / "node_modules" / "three").is_dir()))
               if not ok]
    if missing:
        if IN_CI:
            pytest.fail(f"the three.js check needs {', '.join(missing)}")
        pytest.skip(f"the three.js check needs {', '.join(missing)}")
    done = subprocess.run([node, str(THREEJS / "run.js"), chromium, *map(str, paths)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def hex_colors(rgba: np.ndarray) -> list[str]:
    return sorted({bytes(c[:3]).hex() for c in np.asarray(rgba, np.uint8)})


def test_three_js_sees_our_triangles_bounds_and_exact_colours_and_shades_them_flat(tmp_path):
    from voxelize_cli.api import ConvertOptions, build_mesh, voxelize
    from voxelize_cli.io import load

    crate = ROOT / "samples" / "crate.obj"
    options = ConvertOptions(resolution=16)
    source = load(crate)
    mesh = build_mesh(voxelize(source, options.voxelize_options(source)), options.mesh_options())
    report = convert(crate, tmp_path / "crate.glb", options)
    watertight = convert(crate, tmp_path / "tight.glb", ConvertOptions(resolution=16, watertight=True))
    k = 9000  # cut into two primitives (tests/test_writers.py), one colour: the material's
    big = mesh_cubes(BlockList(centers=np.arange(k * 3, dtype=float).reshape(k, 3), cells=np.zeros((k, 3), int),
                               colors=np.full((k, 4), [40, 90, 200, 255], np.uint8), block_size=1.0))
    save(big, tmp_path / "big.glb")
    seen = three_js(tmp_path / "crate.glb", tmp_path / "tight.glb", tmp_path / "big.glb")
    for found in seen:
        assert not found["errors"], found["errors"]
        assert found["flatShading"] == [True] and found["normals"] == [False]  # spec: flat normals when absent
    crate_seen, tight_seen, big_seen = seen
    for found in (crate_seen, tight_seen):  # the model is in the frame, lit (the cubes' diagonal is a thin line)
        assert found["litPixels"] > 0.05 * found["pixels"] and found["shades"] > 10, found
    assert crate_seen["triangles"] == report.output_triangles and tight_seen["triangles"] == watertight.output_triangles
    np.testing.assert_allclose(crate_seen["min"], mesh.positions.min(axis=0), rtol=0, atol=1e-6)
    np.testing.assert_allclose(crate_seen["max"], mesh.positions.max(axis=0), rtol=0, atol=1e-6)
    # every block colour exactly: three.js decodes the normalized shorts and encodes sRGB bytes again
    assert crate_seen["colors"] == hex_colors(mesh.triangle_colors())
    assert big_seen["meshes"] == 2 and big_seen["triangles"] == 12 * k and big_seen["colors"] == ["285ac8"]
    np.testing.assert_allclose(big_seen["max"], [3 * k - 2.5, 3 * k - 1.5, 3 * k - 0.5])  # centre (3k-3, 3k-2, 3k-1) + 0.5


def test_blender_shades_every_face_of_our_glb_flat(tmp_path):
    # no NORMAL: Blender's importer computes them, and must shade each face flat, every corner with its face's
    # normal, as when the files carried normals; and every triangle is a face (none merged)
    from conftest import run_blender

    report = convert(ROOT / "samples" / "crate.obj", tmp_path / "crate.glb", resolution=16)
    seen = run_blender(Path(__file__).parent / "blender_shading.py", str(tmp_path / "crate.glb"))
    assert seen["polygons"] == report.output_triangles
    assert seen["smooth"] == 0 and seen["off_face_normal"] == 0, seen
