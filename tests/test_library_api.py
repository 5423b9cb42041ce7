"""The library's per-stage contract (issue 13, item 2): load -> voxelize -> build_mesh -> save from the
package's top level, each stage with its own options and every other option at its default, gives exactly
what the command (ConvertOptions) gives."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

import voxelize_cli
from voxelize_cli import GridOptions, MeshOptions, ShaderOptions, build_mesh, load, save, voxelize
from voxelize_cli.api import ConvertOptions
from voxelize_cli.errors import OptionError

CRATE = ROOT / "samples" / "crate.obj"


def same_mesh(a, b) -> bool:
    return (type(a) is type(b) and np.array_equal(a.positions, b.positions) and np.array_equal(a.indices, b.indices)
            and np.array_equal(a.colors if a.face_colors is None else a.face_colors,
                               b.colors if b.face_colors is None else b.face_colors))


def test_the_three_lines_of_the_issue(tmp_path):
    mesh = load(CRATE)
    grid = voxelize(mesh, GridOptions(block_size=0.1))
    cubes = build_mesh(grid)
    save(cubes, tmp_path / "c.glb")
    # the command's path with the same block size
    options = ConvertOptions(block_size=0.1)
    assert np.array_equal(grid.cells, voxelize(mesh, options).cells)
    assert same_mesh(cubes, build_mesh(voxelize(mesh, options), options))
    assert (tmp_path / "c.glb").read_bytes()[:4] == b"glTF"
    assert cubes.triangle_count == build_mesh(grid, MeshOptions(mesher="greedy")).triangle_count


@pytest.mark.parametrize("stage, command", [
    ((GridOptions(block_size=0.1, mode="solid"), MeshOptions()), {"mode": "solid"}),
    ((GridOptions(block_size=0.1, color_mode="dominant"), MeshOptions(mesher="culled")),
     {"color_mode": "dominant", "mesh": "culled"}),
    ((GridOptions(block_size=0.1), MeshOptions(watertight=True)), {"watertight": True}),
    ((ShaderOptions(block_size=0.1), MeshOptions()), {"mode": "shader"}),
    ((ShaderOptions(block_size=0.1, discard=False), MeshOptions(mesher="cubes")), {"mode": "shader", "discard": False}),
])
def test_each_stage_option_matches_the_command(stage, command):
    mesh = load(CRATE)
    options = ConvertOptions(block_size=0.1, **command)
    ours, theirs = voxelize(mesh, stage[0]), voxelize(mesh, options)
    assert np.array_equal(ours.cells, theirs.cells) and np.array_equal(ours.colors, theirs.colors)
    assert same_mesh(build_mesh(ours, stage[1]), build_mesh(theirs, options))


def test_bad_stage_options_are_option_errors():
    mesh = load(CRATE)
    with pytest.raises(OptionError, match="GridOptions.mode"):
        voxelize(mesh, GridOptions(block_size=0.1, mode="shader"))
    with pytest.raises(OptionError, match="unknown mesher"):
        build_mesh(voxelize(mesh, GridOptions(block_size=0.1)), MeshOptions(mesher="marching"))


def test_the_top_level_names():
    for name in ("load", "voxelize", "build_mesh", "save", "convert", "GridOptions", "ShaderOptions", "MeshOptions",
                 "LoadOptions", "ConvertOptions", "PaletteOptions", "apply_palette", "read_model"):
        assert name in dir(voxelize_cli) and getattr(voxelize_cli, name) is not None


def test_the_palette_stage_takes_its_own_options():
    from voxelize_cli import PaletteOptions, apply_palette

    grid = voxelize(load(CRATE), GridOptions(block_size=0.1))
    assert apply_palette(grid) == (grid, None)  # no palette: the same blocks
    fewer, error = apply_palette(grid, PaletteOptions(colors=2))
    assert len(np.unique(fewer.colors, axis=0)) <= 2 and error > 0
    same, same_error = apply_palette(grid, ConvertOptions(palette=2))
    assert np.array_equal(same.colors, fewer.colors) and same_error == error
    with pytest.raises(OptionError, match="not both"):
        apply_palette(grid, PaletteOptions(colors=2, palette_file="x.png"))


def test_read_model_says_which_files_it_read():
    import hashlib

    from voxelize_cli import read_model

    model = read_model(CRATE)
    assert sorted(p.name for p in model.companions) == ["crate.mtl", "crate.png"]
    for path, identity in model.companions.items():
        assert identity.size == path.stat().st_size
        assert identity.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert model.identity.sha256 == hashlib.sha256(CRATE.read_bytes()).hexdigest() and model.missing == ()
