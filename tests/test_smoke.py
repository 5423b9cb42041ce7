"""Every input format to every output format, on one model whose result is known by hand.

The crate sample is the cube [-1, 1]^3. At ``--resolution 8`` a block is 0.25 and block centres sit on the
grid points -1, -0.75, ..., 1, nine a side; the faces run through the centres of the outer layer, so the
surface blocks are the shell of a 9 x 9 x 9 cube: 9^3 - 7^3 = 386 blocks (729 with ``--mode solid``). With
``--no-texture`` every block has one colour, so greedy meshing leaves one rectangle (2 triangles) for each of
the 6 outer and the 6 inner faces of the shell: 24 triangles. The watertight mesh of the printing formats has
every exposed block face, 6 x 81 outside + 6 x 49 inside, 2 triangles each: 1,560, enclosing 386 / 64.

The crate is given as OBJ (the sample), as textured glTF and GLB (the test's own glTF builder) and as PLY and STL,
binary and ASCII (trimesh): none of them written by voxelize. With tests/test_printing.py and tests/test_preview.py
this module is the smoke subset (``pytest -m smoke``), the quick check of an install, whatever its releases.
"""

from __future__ import annotations

import json
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ROOT, assert_valid_gltf, data_uri, gltf_doc
from test_voxel_formats import read_binvox_by_the_spec, read_vox

from voxelize_cli.cli import main

pytestmark = pytest.mark.smoke

CRATE = ROOT / "samples" / "crate.obj"
SHELL_BLOCKS = 9**3 - 7**3
GREEDY_TRIANGLES = 2 * 12
WATERTIGHT_TRIANGLES = 2 * (6 * 81 + 6 * 49)
INPUTS = ["obj", "gltf", "glb", "ply", "ply-ascii", "stl", "stl-ascii"]
OUTPUTS = ["glb", "gltf", "ply", "obj", "3mf", "stl", "vox", "binvox", "npz"]


def shell_cells() -> set[tuple[int, int, int]]:
    """The grid coordinates (0..8 from the minimum corner) of the 9 x 9 x 9 shell."""
    grid = np.stack(np.meshgrid(*[np.arange(9)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return {tuple(c) for c in grid[((grid == 0) | (grid == 8)).any(1)].tolist()}


def crate_triangles() -> tuple[np.ndarray, np.ndarray]:
    """The sample crate read by hand: (3n, 3) corner positions and (3n, 2) glTF UVs (v = 0 at the top of the
    image), three corners a triangle; each of its quads (flat squares) split into two."""
    v, vt, corners = [], [], []
    for line in CRATE.read_text().splitlines():
        head, *rest = line.split() or [""]
        if head == "v":
            v.append([float(x) for x in rest])
        elif head == "vt":
            vt.append([float(x) for x in rest])
        elif head == "f":
            quad = [[int(i) - 1 for i in corner.split("/")] for corner in rest]
            corners += [quad[0], quad[1], quad[2], quad[0], quad[2], quad[3]]
    corners = np.array(corners)
    uv = np.array(vt)[corners[:, 1]]
    return np.array(v)[corners[:, 0]], np.column_stack([uv[:, 0], 1 - uv[:, 1]])


def glb_of(doc: dict) -> bytes:
    """A GLB of one JSON chunk (the buffer and the image stay data URIs, which GLB allows)."""
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    return struct.pack("<4sII", b"glTF", 2, 20 + len(body)) + struct.pack("<I4s", len(body), b"JSON") + body


def crate_as(kind: str, folder: Path) -> Path:
    """The crate in the format `kind`, written without voxelize: the OBJ is the sample with its MTL and PNG;
    glTF and GLB (textured) come from the test's own glTF builder, PLY and STL (geometry) from trimesh."""
    if kind == "obj":
        for name in ("crate.obj", "crate.mtl", "crate.png"):
            (folder / name).write_bytes((ROOT / "samples" / name).read_bytes())
        return folder / "crate.obj"
    positions, uv = crate_triangles()
    faces = np.arange(len(positions)).reshape(-1, 3)
    path = folder / ("crate." + kind.split("-")[0])
    if kind in ("gltf", "glb"):
        texture = {"images": [{"uri": data_uri((ROOT / "samples" / "crate.png").read_bytes(), "image/png")}],
                   "textures": [{"source": 0}]}
        doc = gltf_doc(positions, faces, uv=uv, material={"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}},
                       extra=texture)
        path.write_bytes(glb_of(doc) if kind == "glb" else json.dumps(doc).encode())
        return path
    mesh = trimesh.Trimesh(positions, faces, process=False)
    if kind.startswith("ply"):
        path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="ascii" if "ascii" in kind else "binary"))
    else:
        path.write_bytes(trimesh.exchange.stl.export_stl_ascii(mesh).encode() if "ascii" in kind
                         else trimesh.exchange.stl.export_stl(mesh))
    return path


def convert(source: Path, out: Path, *options: str) -> dict:
    """Run the command line on `source` and give its report."""
    report = out.parent / (out.name + ".json")
    warnings.simplefilter("ignore")
    code = main([str(source), "-o", str(out), "--resolution", "8", "--no-texture", "--report", str(report), "-q",
                 *options])
    assert code == 0
    return json.loads(report.read_text())["files"][0]


@pytest.mark.parametrize("output", OUTPUTS)
@pytest.mark.parametrize("kind", INPUTS)
def test_every_input_format_to_every_output_format(tmp_path, kind, output):
    source = crate_as(kind, tmp_path)
    out = tmp_path / f"blocks.{output}"
    report = convert(source, out)
    assert report["status"] == "converted" and report["blocks"] == SHELL_BLOCKS
    assert report["triangles"] == 6 * 16 * 16 * 2  # every input is the sample's 1,536 quads, triangulated
    if output in ("vox", "binvox", "npz"):
        if output == "vox":
            world, models, used, _ = read_vox(out)
            cells = {(x, z, -y) for x, y, z in world}  # MagicaVoxel's z-up axes back to ours
            assert models == 1 and len(used) == 1
        elif output == "binvox":
            cells = {tuple(c) for c in read_binvox_by_the_spec(out)[0].tolist()}
        else:
            cells = {tuple(c) for c in np.load(out)["coords"].tolist()}
        low = np.min(list(cells), axis=0)
        assert {tuple((np.array(c) - low).tolist()) for c in cells} == shell_cells()
        return
    expected = WATERTIGHT_TRIANGLES if output in ("3mf", "stl") else GREEDY_TRIANGLES
    assert report["output_triangles"] == expected
    if output == "3mf":
        from test_printing import read_3mf, volume

        seen = read_3mf(out)["objects"][0]
        assert seen["triangles"] == expected and seen["manifold"]
        assert volume(seen["vertices"], seen["indices"]) == pytest.approx(SHELL_BLOCKS / 64, rel=1e-9)
        return
    if output in ("glb", "gltf"):
        assert_valid_gltf(out)
    mesh = trimesh.load(out, process=False, force="mesh")
    assert len(mesh.faces) == expected
    assert np.allclose(mesh.bounds, [[-1.125] * 3, [1.125] * 3])
    if output == "stl":
        mesh.merge_vertices()
        assert mesh.is_watertight and mesh.volume == pytest.approx(SHELL_BLOCKS / 64, rel=1e-9)


@pytest.mark.parametrize("kind", ["obj", "gltf", "glb"])
def test_textured_inputs_keep_their_texture(tmp_path, kind):
    """The crate's texture reaches the blocks through OBJ + MTL and through glTF and GLB with an embedded
    image: its four quadrant colours, border and white "F" make many block colours, not --no-texture's one."""
    source = crate_as(kind, tmp_path)
    out = tmp_path / "blocks.npz"
    warnings.simplefilter("ignore")
    assert main([str(source), "-o", str(out), "--resolution", "8", "-q"]) == 0
    colors = np.load(out)["colors"]
    assert len(colors) == SHELL_BLOCKS and len(np.unique(colors, axis=0)) >= 5


def test_solid_mode_fills_the_cube(tmp_path):
    report = convert(crate_as("obj", tmp_path), tmp_path / "solid.npz", "--mode", "solid")
    assert report["blocks"] == 9**3

