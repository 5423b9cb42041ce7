"""voxelize preview reads voxelize's own .vox and .3mf outputs: the blocks come back where they were, in their
colours (checked against the blocks written, and against a 3MF written by hand)."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT
from gltf_arrays import canonical_triangles
from PIL import Image

from voxelize_cli import convert, save
from voxelize_cli.cli import main
from voxelize_cli.data import VoxelGrid
from voxelize_cli.io.own_formats import blocks_mesh, read_3mf, read_vox

RED, BLUE = (255, 0, 0, 255), (0, 0, 255, 255)


def coloured_triangles(mesh) -> np.ndarray:
    """(t, 3, 7) corners with their face's linear RGBA, as a set (`canonical_triangles`), from the smallest corner."""
    corners = mesh.triangles - mesh.vertices.min(axis=0)
    colours = np.array([m.base_color for m in mesh.materials])[mesh.face_material]
    return canonical_triangles(np.concatenate([corners, np.repeat(colours[:, None, :], 3, axis=1)], axis=2))


@pytest.mark.parametrize("cells", [
    [[0, 0, 0], [1, 0, 0], [0, 2, 1]],   # not symmetric: a turn or a mirror would show
    [[0, 0, 0], [299, 3, -40]],           # past 256 along x: two MagicaVoxel models, placed by the scene graph
])
def test_vox_reads_back_the_blocks_written(tmp_path, cells):
    cells = np.array(cells, np.int64)
    colours = np.array([RED, BLUE, RED][:len(cells)], np.uint8)
    order = np.lexsort(cells.T[::-1])
    grid = VoxelGrid(cells=cells[order], colors=colours[order], block_size=0.5)
    save(grid, tmp_path / "b.vox")
    read = read_vox(tmp_path / "b.vox")
    assert len(read.faces) > 0
    np.testing.assert_allclose(coloured_triangles(read), coloured_triangles(blocks_mesh(cells, colours)), atol=1e-9)


def handmade_3mf(path: Path) -> Path:
    model = """<?xml version="1.0" encoding="UTF-8"?>
<model unit="millimeter" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">
<resources><basematerials id="5"><base name="a" displaycolor="#FF0000"/><base name="b" displaycolor="#0000FFFF"/>
</basematerials><object id="7" type="model" pid="5" pindex="1"><mesh><vertices>
<vertex x="0" y="0" z="0"/><vertex x="1" y="0" z="0"/><vertex x="0" y="1" z="0"/><vertex x="0" y="0" z="1"/>
</vertices><triangles><triangle v1="0" v2="2" v3="1" pid="5" p1="0"/><triangle v1="0" v2="1" v3="3"/>
</triangles></mesh></object></resources>
<build><item objectid="7" transform="1 0 0 0 1 0 0 0 1 10 20 30"/></build></model>"""
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("3D/3dmodel.model", model)
    return path


def test_3mf_reads_vertices_transforms_and_base_material_colours(tmp_path):
    mesh = read_3mf(handmade_3mf(tmp_path / "h.3mf"), 1000)
    np.testing.assert_array_equal(mesh.vertices, [[10, 20, 30], [11, 20, 30], [10, 21, 30], [10, 20, 31]])
    np.testing.assert_array_equal(mesh.faces, [[0, 2, 1], [0, 1, 3]])
    colours = [mesh.materials[m].base_color.tolist() for m in mesh.face_material]
    assert colours == [[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]]  # its own p1, then the object's pindex


def test_our_3mf_reads_back_as_the_blocks_written(tmp_path):
    report = convert(ROOT / "samples" / "crate.obj", tmp_path / "c.3mf", resolution=6)
    mesh = read_3mf(tmp_path / "c.3mf", 10**6)
    assert len(mesh.faces) == report.output_triangles
    npz = convert(ROOT / "samples" / "crate.obj", tmp_path / "c.npz", resolution=6)
    with np.load(tmp_path / "c.npz") as blocks:
        written = {tuple(c) for c in blocks["colors"].tolist()}
        size, origin = float(blocks["block_size"]), blocks["origin"]
        lo = origin + blocks["coords"].min(axis=0) * size - size / 2
        hi = origin + blocks["coords"].max(axis=0) * size + size / 2
    assert npz.blocks == report.blocks
    np.testing.assert_allclose(mesh.vertices.min(axis=0), lo, atol=1e-9)
    np.testing.assert_allclose(mesh.vertices.max(axis=0), hi, atol=1e-9)
    from voxelize_cli.colors import linear_to_rgba_bytes

    read = {tuple(linear_to_rgba_bytes(m.base_color[None])[0].tolist()) for m in mesh.materials[1:]}
    assert read == written


@pytest.mark.parametrize("extension", [".vox", ".3mf"])
def test_voxelize_preview_draws_its_own_vox_and_3mf_as_the_glb(tmp_path, extension):
    pytest.importorskip("moderngl")
    pictures = {}
    for ext in (".glb", extension):
        convert(ROOT / "samples" / "globe.glb", tmp_path / f"g{ext}", resolution=24, block_size=None)
        assert main(["preview", str(tmp_path / f"g{ext}"), "-o", str(tmp_path / f"{ext}.png"),
                     "--preview-size", "96x96"]) == 0
        pictures[ext] = np.asarray(Image.open(io.BytesIO((tmp_path / f"{ext}.png").read_bytes())), np.float64)
    diff = np.abs(pictures[".glb"] - pictures[extension])
    assert diff.mean() < 3.0, diff.mean()  # the same blocks, the same camera (the .vox is a block off centre)


def test_a_broken_vox_is_one_line(tmp_path, capsys):
    (tmp_path / "x.vox").write_bytes(b"VOX " + b"\x96\0\0\0MAIN" + b"\0\0\0\0\xff\0\0\0")
    assert main(["preview", str(tmp_path / "x.vox")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.vox" in err[0] and "Traceback" not in err[0], err


@pytest.mark.parametrize("vertex, triangle", [('x="a" y="0" z="0"', 'v1="0" v2="0" v3="0"'),
                                              ('x="0" y="0" z="0"', 'v1="0" v3="0"'),
                                              ('x="0" y="0" z="0"', 'v1="0" v2="0" v3="9"')])
def test_a_corrupt_3mf_is_one_line(tmp_path, capsys, vertex, triangle):
    model = (f'<model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources><object id="1">'
             f'<mesh><vertices><vertex {vertex}/></vertices><triangles><triangle {triangle}/></triangles></mesh>'
             '</object></resources><build><item objectid="1"/></build></model>')
    with zipfile.ZipFile(tmp_path / "x.3mf", "w") as archive:
        archive.writestr("3D/3dmodel.model", model)
    assert main(["preview", str(tmp_path / "x.3mf")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.3mf" in err[0] and "the file is corrupt" in err[0], err
