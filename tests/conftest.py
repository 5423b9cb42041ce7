"""Shared test helpers: where the shared models are, real readers (glTF validator, trimesh, Blender),
and small builders for OBJ and glTF files."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT.parent / "shared" / "models"
BLENDER_PROBE = ROOT.parent / "shared" / "tools" / "blender_probe.py"
VALIDATOR_DIR = Path(__file__).resolve().parent / "gltf_validator"
IN_CI = bool(os.environ.get("CI"))


def need_models() -> Path:
    """The shared model folder, or skip (a fresh clone has none; CI has it)."""
    if not MODELS.is_dir():
        if IN_CI:
            pytest.fail(f"CI must have the shared models at {MODELS}")
        pytest.skip("../shared/models is absent")
    return MODELS


def validate_gltf(*paths: Path) -> list[dict]:
    """Run the Khronos glTF validator on each file; skip locally if it is not installed (never in CI)."""
    node = shutil.which("node")
    if node is None or not (VALIDATOR_DIR / "node_modules" / "gltf-validator").is_dir():
        if IN_CI:
            pytest.fail("gltf-validator is not installed: run npm install --prefix tests/gltf_validator")
        pytest.skip("gltf-validator not installed (npm install --prefix tests/gltf_validator)")
    out = subprocess.run([node, str(VALIDATOR_DIR / "validate.js"), *map(str, paths)],
                         capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout)


#: what gltfpack says of any quantized input (its own re-quantizing may lose precision), not a complaint
GLTFPACK_QUANTIZED_NOTE = "Warning: file uses quantized geometry; repacking may result in increased quantization error"


def assert_gltfpack_reads(path: Path, tmp: Path) -> None:
    """gltfpack (npm, beside the validator) reads `path` and writes it again, exit 0, nothing on stderr but its
    note on quantized input; skip locally if it is not installed (never in CI)."""
    node, tool = shutil.which("node"), VALIDATOR_DIR / "node_modules" / "gltfpack" / "cli.js"
    if node is None or not tool.is_file():
        if IN_CI:
            pytest.fail("gltfpack is not installed: run npm install --prefix tests/gltf_validator")
        pytest.skip("gltfpack not installed (npm install --prefix tests/gltf_validator)")
    done = subprocess.run([node, str(tool), "-i", str(path), "-o", str(tmp / "gltfpack.glb")], capture_output=True,
                          text=True, timeout=300)
    said = [line for line in done.stderr.splitlines() if line.strip() and line.strip() != GLTFPACK_QUANTIZED_NOTE]
    assert done.returncode == 0 and not said, done.stderr


def assert_valid_gltf(*paths: Path) -> None:
    for report in validate_gltf(*paths):
        assert report["errors"] == 0, report
        assert report["warnings"] == 0, report


def run_blender(script: Path, *args: str) -> dict:
    """Run `script` in Blender headless (``-- args``) and read its ``PROBE {json}`` line (skips when Blender is
    not installed)."""
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("Blender is not installed")
    # Blender finds its Python through PATH; keep a pyenv or virtualenv interpreter out of its way.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYENV", "PYTHON", "VIRTUAL_ENV"))}
    env["PATH"] = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    out = subprocess.run([blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script),
                          "--", *args], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("PROBE "))
    return json.loads(line[len("PROBE "):])


def blender_probe(path: Path) -> dict:
    """What Blender sees of a file (../shared/tools/blender_probe.py; skips when Blender is not installed)."""
    if shutil.which("blender") is not None and not BLENDER_PROBE.is_file():
        pytest.skip(f"Blender is installed but its probe script {BLENDER_PROBE} is absent (../shared/tools)")
    return run_blender(BLENDER_PROBE, str(path))


# A 2 x 2 texture, row 0 at the top: red, green / blue, white.
RED, GREEN, BLUE, WHITE = (255, 0, 0, 255), (0, 255, 0, 255), (0, 0, 255, 255), (255, 255, 255, 255)
TEX2 = np.array([[RED, GREEN], [BLUE, WHITE]], dtype=np.uint8)


def write_png(path: Path, texels: np.ndarray = TEX2) -> Path:
    Image.fromarray(texels, mode="RGBA").save(path)
    return path


def png_bytes(texels: np.ndarray = TEX2) -> bytes:
    import io

    buf = io.BytesIO()
    Image.fromarray(texels, mode="RGBA").save(buf, format="PNG")
    return buf.getvalue()


def data_uri(data: bytes, mime: str = "application/octet-stream") -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode()


def gltf_doc(positions, indices=None, *, uv=None, uv1=None, colors=None, color_type=5126,
             material=None, nodes=None, mode=None, extra: dict | None = None) -> dict:
    """A one-primitive glTF document with an embedded (data-URI) buffer, for reader tests.

    `colors` are written as floats (5126) or normalised unsigned bytes (5121).
    """
    blob = b""
    accessors, views = [], []

    def add(arr: np.ndarray, comp: int, kind: str, **kw) -> int:
        nonlocal blob
        blob += b"\0" * (-len(blob) % 4)
        data = arr.tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        blob += data
        accessors.append({"bufferView": len(views) - 1, "componentType": comp, "count": len(arr), "type": kind, **kw})
        return len(accessors) - 1

    pos = np.asarray(positions, dtype="<f4")
    attrs = {"POSITION": add(pos, 5126, "VEC3", min=pos.min(0).tolist(), max=pos.max(0).tolist())}
    if uv is not None:
        attrs["TEXCOORD_0"] = add(np.asarray(uv, "<f4"), 5126, "VEC2")
    if uv1 is not None:
        attrs["TEXCOORD_1"] = add(np.asarray(uv1, "<f4"), 5126, "VEC2")
    if colors is not None:
        c = np.asarray(colors)
        if color_type == 5121:
            attrs["COLOR_0"] = add(np.rint(c * 255).astype("u1"), 5121, f"VEC{c.shape[1]}", normalized=True)
        else:
            attrs["COLOR_0"] = add(c.astype("<f4"), 5126, f"VEC{c.shape[1]}")
    prim: dict = {"attributes": attrs}
    if indices is not None:
        prim["indices"] = add(np.asarray(indices, "<u4").ravel(), 5125, "SCALAR")
    if mode is not None:
        prim["mode"] = mode
    doc: dict = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
                 "nodes": nodes or [{"mesh": 0}], "meshes": [{"primitives": [prim]}],
                 "accessors": accessors, "bufferViews": views,
                 "buffers": [{"byteLength": len(blob), "uri": data_uri(blob)}]}
    if material is not None:
        prim["material"] = 0
        doc["materials"] = [material]
    doc.update(extra or {})
    return doc


def write_gltf(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def textured_material(texture_info: dict | None = None, wrap: int | None = None, factor=None) -> tuple[dict, dict]:
    """(material, extra top-level entries) for a material using TEX2 as an embedded base colour texture."""
    info = {"index": 0, **(texture_info or {})}
    material = {"pbrMetallicRoughness": {"baseColorTexture": info}}
    if factor is not None:
        material["pbrMetallicRoughness"]["baseColorFactor"] = factor
    texture = {"source": 0}
    extra = {"images": [{"uri": data_uri(png_bytes(), "image/png")}], "textures": [texture]}
    if wrap is not None:
        texture["sampler"] = 0
        extra["samplers"] = [{"wrapS": wrap, "wrapT": wrap}]
    return material, extra


@pytest.fixture
def models() -> Path:
    return need_models()


def pytest_collection_modifyitems(config, items):
    """Tests marked slow (the README's commands in a fresh clone: minutes) run in CI or with VOXELIZE_SLOW=1."""
    if IN_CI or os.environ.get("VOXELIZE_SLOW"):
        return
    skip = pytest.mark.skip(reason="slow: runs in CI, or with VOXELIZE_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
