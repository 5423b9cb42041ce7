"""Printable outputs (issue 16): 3MF with colours and units, binary STL, both watertight and certified by
manifold3d, read back by lib3mf (the 3MF Consortium's library) and by a real slicer (PrusaSlicer, headless,
when installed: .ci/run installs it)."""

from __future__ import annotations

import shutil
import struct
import subprocess
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import IN_CI, ROOT, need_models, run_blender
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.text_columns import decimal_field, integer_field, join_rows

from voxelize_cli import convert
from voxelize_cli.colors import rgba_keys
from voxelize_cli.data import CubeMesh, VoxelGrid
from voxelize_cli.errors import OptionError, OutputError
from voxelize_cli.io.registry import read_metadata
from voxelize_cli.io.threemf import write_3mf
from voxelize_cli.meshing import WATERTIGHT
from voxelize_cli.meshing.certify import certify_manifold

pytestmark = pytest.mark.smoke  # the printing path: CI runs it on the oldest declared releases too
lib3mf = pytest.importorskip("lib3mf")
CRATE = ROOT / "samples" / "crate.obj"


def read_3mf(path: Path) -> dict:
    """What lib3mf sees: unit, per object triangle count, manifold flag, vertices, triangles, and the
    triangles' colours (RGBA bytes, through their base material group)."""
    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    reader = model.QueryReader("3mf")
    reader.ReadFromFile(str(path))
    objects = model.GetMeshObjects()
    out = {"warnings": reader.GetWarningCount(), "unit": model.GetUnit(), "objects": []}
    while objects.MoveNext():
        mesh = objects.GetCurrentMeshObject()
        vertices = np.array([v.Coordinates[0:3] for v in mesh.GetVertices()], np.float64)
        triangles = np.array([t.Indices[0:3] for t in mesh.GetTriangleIndices()], np.int64)
        colors = []
        for prop in mesh.GetAllTriangleProperties():
            group = model.GetBaseMaterialGroupByID(prop.ResourceID)
            c = group.GetDisplayColor(prop.PropertyIDs[0])
            colors.append((c.Red, c.Green, c.Blue, c.Alpha))
        out["objects"].append({"triangles": mesh.GetTriangleCount(), "manifold": mesh.IsManifoldAndOriented(),
                               "vertices": vertices, "indices": triangles, "colors": np.array(colors, np.uint8)})
    return out


def volume(vertices: np.ndarray, indices: np.ndarray) -> float:
    a, b, c = (vertices[indices[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


def test_3mf_of_two_blocks_by_hand(tmp_path):
    # two red-and-blue blocks side by side, block size 2 (millimetres): 10 faces, 20 triangles, 12 vertices,
    # volume 2 x 8 mm^3, and the colours per triangle as base materials
    grid = VoxelGrid(cells=np.array([[0, 0, 0], [1, 0, 0]]), colors=np.array([[255, 0, 0, 255], [0, 0, 255, 255]],
                     np.uint8), block_size=2.0)
    mesh = WATERTIGHT(grid)
    path = tmp_path / "two.3mf"
    path.write_bytes(write_3mf(mesh, "two.3mf", {"generator": "voxelize"})["two.3mf"])
    seen = read_3mf(path)
    assert seen["warnings"] == 0 and seen["unit"] == lib3mf.ModelUnit.MilliMeter
    (obj,) = seen["objects"]
    assert obj["triangles"] == 20 and obj["manifold"] and len(obj["vertices"]) == 12
    assert volume(obj["vertices"], obj["indices"]) == pytest.approx(16.0)
    x_of_triangle = obj["vertices"][obj["indices"]].mean(axis=1)[:, 0]
    red = (obj["colors"] == (255, 0, 0, 255)).all(axis=1)
    assert red.sum() == 10 and (x_of_triangle[red] < 1).all()  # the red block spans x in [-1, 1]
    assert ((obj["colors"] == (0, 0, 255, 255)).all(axis=1) == ~red).all()
    assert read_metadata(path) == {"generator": "voxelize"}
    with zipfile.ZipFile(path) as archive:
        assert archive.namelist() == ["[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"]
    assert path.read_bytes() == write_3mf(mesh, "two.3mf", {"generator": "voxelize"})["two.3mf"]  # deterministic


@pytest.mark.parametrize("unit", ["millimeter", "centimeter", "inch"])
def test_3mf_records_the_unit(tmp_path, unit):
    warnings.simplefilter("ignore")
    report = convert(CRATE, tmp_path / "crate.3mf", resolution=8, unit=unit)
    assert report.mesh == "watertight" and report.manifold is True
    seen = read_3mf(tmp_path / "crate.3mf")
    assert seen["unit"] == {"millimeter": lib3mf.ModelUnit.MilliMeter, "centimeter": lib3mf.ModelUnit.CentiMeter,
                            "inch": lib3mf.ModelUnit.Inch}[unit]


def test_stl_by_hand(tmp_path):
    warnings.simplefilter("ignore")
    grid = VoxelGrid(cells=np.array([[0, 0, 0]]), colors=np.full((1, 4), 255, np.uint8), block_size=3.0)
    from voxelize_cli.io.stl import write_stl

    data = b"".join(bytes(c) for c in write_stl(WATERTIGHT(grid), "a.stl")["a.stl"])
    assert len(data) == 80 + 4 + 12 * 50 and struct.unpack("<I", data[80:84]) == (12,)
    rows = np.frombuffer(data[84:], np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    assert set(np.abs(rows["v"]).reshape(-1).tolist()) == {1.5}  # the cube [-1.5, 1.5]^3
    normals = np.cross(rows["v"][:, 1] - rows["v"][:, 0], rows["v"][:, 2] - rows["v"][:, 0])
    np.testing.assert_allclose(normals / np.linalg.norm(normals, axis=1, keepdims=True), rows["n"], atol=1e-6)
    assert (np.einsum("ij,ij->i", rows["n"], rows["v"].mean(axis=1)) > 0).all()  # pointing outwards


def test_printing_formats_refuse_what_cannot_be_watertight(tmp_path):
    for options in ({"mode": "shader"}, {"mesh": "greedy"}):
        with pytest.raises(OptionError, match="closed, printable mesh"):
            convert(CRATE, tmp_path / "x.stl", resolution=8, **options)
    assert not list(tmp_path.iterdir())


def test_a_failed_certification_writes_nothing(tmp_path, monkeypatch):
    import voxelize_cli.api as api

    def broken(blocks, options=None):
        mesh = WATERTIGHT(blocks)
        return CubeMesh(positions=mesh.positions, indices=mesh.indices[1:], face_colors=mesh.face_colors[1:])

    monkeypatch.setattr(api, "build_mesh", broken)
    warnings.simplefilter("ignore")
    with pytest.raises(OutputError, match=r"manifold3d's check \(NotManifold\)") as err:
        convert(CRATE, tmp_path / "crate.3mf", resolution=8)
    assert str(CRATE) in str(err.value)
    assert not list(tmp_path.iterdir())


def test_certify_names_manifold3ds_error_in_every_release():
    """manifold3d 4 raises ManifoldError from the constructor where 2.x and 3.x return a status to read."""
    grid = VoxelGrid(cells=np.array([[0, 0, 0]]), colors=np.full((1, 4), 255, np.uint8), block_size=1.0)
    mesh = WATERTIGHT(grid)
    open_box = CubeMesh(positions=mesh.positions, indices=mesh.indices[2:], face_colors=mesh.face_colors[2:])
    with pytest.raises(OutputError, match=r"^the watertight mesh failed manifold3d's check \(NotManifold\), so it"):
        certify_manifold(open_box, 1, 1.0)


def test_certify_checks_the_volume():
    grid = VoxelGrid(cells=np.array([[0, 0, 0]]), colors=np.full((1, 4), 255, np.uint8), block_size=1.0)
    mesh = WATERTIGHT(grid)
    certify_manifold(mesh, 1, 1.0)
    with pytest.raises(OutputError, match="encloses 1 cubic units, not the blocks' 2"):
        certify_manifold(mesh, 2, 1.0)


def test_text_columns():
    assert join_rows([b"<", integer_field(np.array([0, 7, 10, 123])), b">"]) == b"<0><7><10><123>"
    values = np.array([0.0, -0.0, 1.5, -2.25, 1e-10, 3.0, 0.1, -123.456789012, 4.9999999999, 1e9])
    text = join_rows([decimal_field(values), b" "]).decode().split()
    assert text == ["0", "0", "1.5", "-2.25", "0", "3", "0.1", "-123.456789012", "5", "1000000000"]
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1000, 10_000)
    back = np.array(join_rows([decimal_field(x), b" "]).decode().split(), float)
    assert np.abs(back - x).max() <= 5e-10 * (1 + 1e-6)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e8, 1e8) | st.sampled_from([0.0, -0.0, 0.5e-9, -0.5e-9, 1.5e-9, 2.5e-9, 4.9999999995]),
                min_size=3, max_size=90).map(lambda v: v[:len(v) // 3 * 3]), st.sampled_from([6, 9]),
       st.sampled_from([1, 2, 3, 7]))
def test_the_3mf_text_is_what_numpy_made(values, places, threads):
    # the compiled "%.Nt" and "%d" against the numpy text columns they replaced (tests/oracles/text_columns.py)
    from voxelize_cli import _parsers

    xyz = np.array(values, np.float64).reshape(-1, 3)
    fields = [decimal_field(xyz[:, a], places) for a in range(3)]
    expected = join_rows([b'<vertex x="', fields[0], b'" y="', fields[1], b'" z="', fields[2], b'"/>\n']) \
        if len(xyz) else b""
    fmt = f'<vertex x="%.{places}t" y="%.{places}t" z="%.{places}t"/>'
    assert _parsers.format_rows(xyz, fmt, threads) == expected
    ids = np.abs(np.round(xyz * 1000)).astype(np.int64)
    expected = join_rows([b"<t v1=\"", integer_field(ids[:, 0]), b'" v2="', integer_field(ids[:, 1]), b'" v3="',
                          integer_field(ids[:, 2]), b'"/>\n']) if len(ids) else b""
    assert _parsers.format_rows(ids, '<t v1="%d" v2="%d" v3="%d"/>', threads) == expected


def test_3mf_text_refuses_what_numpy_refused():
    from voxelize_cli import _parsers

    for bad in (2.0**62 / 1e9, np.inf, np.nan):
        with pytest.raises(ValueError, match="2\\^62"):
            decimal_field(np.array([bad]))
        with pytest.raises(ValueError, match="2\\^62"):
            _parsers.format_rows(np.array([[bad]]), "%.9t")


def prusa_slicer() -> str:
    found = shutil.which("prusa-slicer")
    if found is None:
        if IN_CI:
            pytest.fail("CI must have PrusaSlicer (.ci/run installs the Debian package prusa-slicer)")
        pytest.skip("PrusaSlicer is not installed")
    return found


def slicer_info(path: Path) -> dict:
    out = subprocess.run([prusa_slicer(), "--info", str(path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return dict(line.split(" = ", 1) for line in out.stdout.splitlines() if " = " in line)


def printable_models() -> list[tuple[str, Path, dict]]:
    models = need_models()
    return [("spot", models / "spot" / "spot.obj", {"resolution": 48, "unit": "centimeter"}),
            ("dragon", models / "stanford_dragon" / "dragon_vrip_binary.ply", {"mode": "solid", "resolution": 128})]


@pytest.mark.parametrize("which", [0, 1])
def test_3mf_and_stl_of_shared_models_are_manifold_to_lib3mf_and_prusaslicer(tmp_path, which):
    name, model, options = printable_models()[which]
    warnings.simplefilter("ignore")
    report = convert(model, tmp_path / f"{name}.3mf", **options)
    stl = convert(model, tmp_path / f"{name}.stl", **options)
    assert report.manifold is True and stl.manifold is True
    seen = read_3mf(tmp_path / f"{name}.3mf")
    (obj,) = seen["objects"]
    assert seen["warnings"] == 0 and obj["manifold"] and obj["triangles"] == report.output_triangles
    expected = report.blocks * report.block_size**3
    assert volume(obj["vertices"], obj["indices"]) == pytest.approx(expected, rel=1e-6)
    if name == "spot":  # textured: every triangle has its block's colour
        from voxelize_cli import ConvertOptions, load, voxelize

        mesh = load(model)
        grid = voxelize(mesh, ConvertOptions(**options).voxelize_options(mesh))
        assert (obj["colors"] == WATERTIGHT(grid).face_colors).all()
        assert len(np.unique(rgba_keys(obj["colors"]))) > 100
    for path in (tmp_path / f"{name}.3mf", tmp_path / f"{name}.stl"):
        info = slicer_info(path)
        assert info["manifold"] == "yes" and int(info["number_of_facets"]) == report.output_triangles
        scale = 10.0 if options.get("unit") == "centimeter" and path.suffix == ".3mf" else 1.0
        assert float(info["volume"]) == pytest.approx(expected * scale**3, rel=1e-4, abs=1e-6)  # 6 decimals


def test_prusaslicer_slices_the_3mf_and_the_stl(tmp_path):
    # the crate in centimetres (21 mm) from the 3MF; for the STL (millimetres) a 20 mm block
    warnings.simplefilter("ignore")
    convert(CRATE, tmp_path / "crate.3mf", resolution=16, unit="centimeter")
    grid = VoxelGrid(cells=np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0]]), colors=np.full((3, 4), 200, np.uint8),
                     block_size=10.0)
    from voxelize_cli import save

    save(WATERTIGHT(grid), tmp_path / "blocks.stl")
    for path in (tmp_path / "crate.3mf", tmp_path / "blocks.stl"):
        gcode = path.with_suffix(".gcode")
        out = subprocess.run([prusa_slicer(), "--export-gcode", str(path), "--output", str(gcode)],
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
        assert gcode.stat().st_size > 10_000 and b"G1 " in gcode.read_bytes()


def blender_manifold(path: Path, merge: bool = False) -> dict:
    """What Blender sees of a watertight output (tests/blender_manifold.py); skips without Blender."""
    return run_blender(Path(__file__).parent / "blender_manifold.py", str(path), *(["merge"] if merge else []))


def test_blender_sees_the_watertight_routes_manifold_and_coloured(tmp_path):
    model = need_models() / "spot" / "spot.obj"  # textured: hundreds of colours
    warnings.simplefilter("ignore")
    for name in ("w.glb", "w.obj", "w.stl"):
        convert(model, tmp_path / name, resolution=32, watertight=True)
    glb = blender_manifold(tmp_path / "w.glb", merge=True)
    assert glb["non_manifold_edges"] == 0 and glb["materials"] == 1 and glb["colors"], glb
    assert blender_manifold(tmp_path / "w.obj")["non_manifold_edges"] == 0
    assert blender_manifold(tmp_path / "w.stl")["non_manifold_edges"] == 0


def test_the_readme_printing_commands_work(tmp_path):
    """Each command of the README's Printing section, run as written on a copy of the crate sample."""
    import re
    import sys

    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Printing", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```\n(.*?)```", section, flags=re.S).group(1)
    commands = [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]
    assert [c.split()[3] for c in commands] == ["blocks.3mf", "blocks.stl", "blocks.obj"]
    for name in ("crate.obj", "crate.mtl", "crate.png"):
        shutil.copy(ROOT / "samples" / name, tmp_path / name.replace("crate.obj", "model.obj"))
    exe = Path(sys.executable).parent / "voxelize"
    for command in commands:
        out = subprocess.run([str(exe), *command.split()[1:]], cwd=tmp_path, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, out.stderr
    seen = read_3mf(tmp_path / "blocks.3mf")
    assert seen["objects"][0]["manifold"] and seen["unit"] == lib3mf.ModelUnit.MilliMeter
    for name in ("blocks.3mf", "blocks.stl"):
        assert slicer_info(tmp_path / name)["manifold"] == "yes"
