"""The library's per-stage contract (issue 13, item 2): load -> voxelize -> build_mesh -> save from the
package's top level, each stage with its own options and every other option at its default, gives exactly
what the command (ConvertOptions) gives."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from conftest import ROOT

import voxelize_cli
from voxelize_cli import (
    GridOptions,
    LoadOptions,
    MeshOptions,
    PaletteOptions,
    ShaderOptions,
    apply_palette,
    build_mesh,
    load,
    save,
    voxelize,
)
from voxelize_cli.api import ConvertOptions
from voxelize_cli.errors import OptionError
from voxelize_cli.preview import PreviewOptions

CRATE = ROOT / "samples" / "crate.obj"


def same_mesh(a, b) -> bool:
    return (type(a) is type(b) and np.array_equal(a.positions, b.positions) and np.array_equal(a.indices, b.indices)
            and np.array_equal(a.triangle_colors(), b.triangle_colors()))


def test_the_three_lines_of_the_issue(tmp_path):
    mesh = load(CRATE)
    grid = voxelize(mesh, GridOptions(block_size=0.1))
    cubes = build_mesh(grid)
    save(cubes, tmp_path / "c.glb")
    # the command's path with the same block size
    options = ConvertOptions(block_size=0.1)
    assert np.array_equal(grid.cells, voxelize(mesh, options.voxelize_options(mesh)).cells)
    assert same_mesh(cubes, build_mesh(voxelize(mesh, options.voxelize_options(mesh)), options.mesh_options()))
    assert (tmp_path / "c.glb").read_bytes()[:4] == b"glTF"
    assert cubes.triangle_count == build_mesh(grid, MeshOptions(mesh="greedy")).triangle_count


@pytest.mark.parametrize("stage, command", [
    ((GridOptions(block_size=0.1, mode="solid"), MeshOptions()), {"mode": "solid"}),
    ((GridOptions(block_size=0.1, color_mode="dominant"), MeshOptions(mesh="culled")),
     {"color_mode": "dominant", "mesh": "culled"}),
    ((GridOptions(block_size=0.1), MeshOptions(watertight=True)), {"watertight": True}),
    ((ShaderOptions(block_size=0.1), MeshOptions()), {"mode": "shader"}),
    ((ShaderOptions(block_size=0.1, discard=False), MeshOptions(mesh="cubes")), {"mode": "shader", "discard": False}),
])
def test_each_stage_option_matches_the_command(stage, command):
    mesh = load(CRATE)
    options = ConvertOptions(block_size=0.1, **command)
    assert options.voxelize_options(mesh) == stage[0]
    ours, theirs = voxelize(mesh, stage[0]), voxelize(mesh, options.voxelize_options(mesh))
    assert np.array_equal(ours.cells, theirs.cells) and np.array_equal(ours.colors, theirs.colors)
    assert same_mesh(build_mesh(ours, stage[1]), build_mesh(theirs, options.mesh_options()))


def test_bad_stage_options_are_option_errors():
    with pytest.raises(OptionError, match="GridOptions.mode"):
        GridOptions(block_size=0.1, mode="shader")
    with pytest.raises(OptionError, match="MeshOptions.mesh is 'marching', not one of cubes, culled, greedy"):
        MeshOptions(mesh="marching")


@pytest.mark.parametrize("make, words", [
    # the issue's two: a misspelt colour mode averaged, a misspelt source meant "all"
    (lambda: GridOptions(block_size=1, color_mode="dominat"),
     "GridOptions.color_mode is 'dominat', not one of average, dominant"),
    (lambda: GridOptions(block_size=1, color_source="visibel"),
     "GridOptions.color_source is 'visibel', not one of visible, all"),
    (lambda: GridOptions(block_size=1, mode="solidd"), "GridOptions.mode is 'solidd', not one of surface, solid"),
    (lambda: GridOptions(block_size=0), "GridOptions.block_size must be a finite number above 0, not 0"),
    (lambda: GridOptions(block_size=float("nan")), "GridOptions.block_size must be a finite number above 0"),
    (lambda: GridOptions(block_size=1, texture="no"), "GridOptions.texture must be True or False, not 'no'"),
    (lambda: GridOptions(block_size=1, max_blocks=0), "GridOptions.max_blocks must be a whole number at least 1"),
    (lambda: GridOptions(block_size=1, diffuse_color=(1, 0, 0)), "GridOptions.diffuse_color must be None or four"),
    (lambda: ShaderOptions(block_size=-1), "ShaderOptions.block_size must be a finite number above 0, not -1"),
    (lambda: ShaderOptions(block_size=1, offset_scale=float("inf")), "ShaderOptions.offset_scale must be a finite"),
    (lambda: ShaderOptions(block_size=1, discard=None), "ShaderOptions.discard must be True or False, not None"),
    (lambda: MeshOptions(mesh="greedy", watertight=True), "MeshOptions.watertight builds culled faces"),
    (lambda: LoadOptions(max_triangles=0), "LoadOptions.max_triangles must be a whole number at least 1, not 0"),
    (lambda: LoadOptions(max_texture_pixels=2.5), "LoadOptions.max_texture_pixels must be a whole number"),
    (lambda: PaletteOptions(palette=65537), "PaletteOptions.palette must be a whole number between 1 and 65,536"),
    (lambda: PaletteOptions(palette=2, palette_file="x.png"), "palette or palette_file, not both"),
    (lambda: PreviewOptions(view="isometric"), "PreviewOptions.view is 'isometric', not one of iso, front"),
    (lambda: PreviewOptions(size=(8, 8)), "PreviewOptions.size must be between 16x16 and 16384x16384, not 8x8"),
    (lambda: PreviewOptions(light_dir=(0, 0, 0)), "PreviewOptions.light_dir must be three finite numbers"),
    (lambda: PreviewOptions(shininess=-1), "PreviewOptions.shininess must be a number >= 0, not -1"),
])
def test_every_stage_option_checks_itself_when_built(make, words):
    with pytest.raises(OptionError, match=re.escape(words)) as caught:
        make()
    assert caught.value.exit_code == 2


def test_right_values_of_every_kind_are_taken():
    assert GridOptions(block_size=np.float32(0.5), texture=np.bool_(False), max_blocks=np.int64(5)).max_blocks == 5
    assert GridOptions(block_size=2, mode="solid", color_mode="dominant", color_source="all",
                       diffuse_color=(1.0, 0.5, 0.0, 1.0)).color_source == "all"
    assert MeshOptions(mesh="culled", watertight=True).watertight and PaletteOptions(palette=65536).palette == 65536


def test_the_stages_take_their_own_options_only():
    mesh = load(CRATE)
    with pytest.raises(TypeError, match="voxelize takes GridOptions or ShaderOptions, not ConvertOptions"):
        voxelize(mesh, ConvertOptions(block_size=0.1))
    grid = voxelize(mesh, GridOptions(block_size=0.1))
    with pytest.raises(TypeError, match="build_mesh takes MeshOptions, not ConvertOptions"):
        build_mesh(grid, ConvertOptions())
    with pytest.raises(TypeError, match="apply_palette takes PaletteOptions, not ConvertOptions"):
        apply_palette(grid, ConvertOptions(palette=2))


def test_the_defaults_have_one_home():
    from voxelize_cli import choices
    from voxelize_cli.cli import convert_cli

    flags = {p.name: p.default for p in convert_cli.params}
    assert ConvertOptions().color_mode == GridOptions(1).color_mode == flags["color_mode"] == choices.DEFAULT_COLOR_MODE
    assert ConvertOptions().color_source == GridOptions(1).color_source == flags["color_source"] == "visible"
    look = PreviewOptions()
    assert look.size == (800, 800) == tuple(int(n) for n in flags["preview_size"].split("x"))
    assert look.light_dir == tuple(float(c) for c in flags["light_dir"].split(","))
    # the library's preview colours are the command line's sRGB defaults, decoded: #898989 is 137/255
    assert look.specular_color == pytest.approx([((137 / 255 + 0.055) / 1.055) ** 2.4] * 3, abs=1e-12)
    assert flags["specular_color"] == choices.DEFAULT_SPECULAR_COLOR and flags["shininess"] == look.shininess


def test_the_top_level_names():
    for name in ("load", "voxelize", "build_mesh", "save", "convert", "GridOptions", "ShaderOptions", "MeshOptions",
                 "LoadOptions", "ConvertOptions", "PaletteOptions", "apply_palette", "read_model"):
        assert name in dir(voxelize_cli) and getattr(voxelize_cli, name) is not None


def test_the_palette_stage_takes_its_own_options():
    from voxelize_cli import PaletteOptions, apply_palette

    grid = voxelize(load(CRATE), GridOptions(block_size=0.1))
    assert apply_palette(grid) == (grid, None)  # no palette: the same blocks
    fewer, error = apply_palette(grid, PaletteOptions(palette=2))
    assert len(np.unique(fewer.colors, axis=0)) <= 2 and error > 0
    same, same_error = apply_palette(grid, ConvertOptions(palette=2).palette_options())
    assert np.array_equal(same.colors, fewer.colors) and same_error == error
    with pytest.raises(OptionError, match="not both"):
        PaletteOptions(palette=2, palette_file="x.png")


def test_read_model_says_which_files_it_read():
    import hashlib

    from voxelize_cli import read_model

    model = read_model(CRATE)
    assert sorted(p.name for p in model.companions) == ["crate.mtl", "crate.png"]
    for path, identity in model.companions.items():
        assert identity.size == path.stat().st_size
        assert identity.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert model.identity.sha256 == hashlib.sha256(CRATE.read_bytes()).hexdigest() and model.missing == ()


def test_every_stage_field_is_a_conversion_field_with_the_same_default():
    # ConvertOptions builds the stages' options by field name: a stage field missing here, or defaulting to
    # something else, would be a second home for an option. The derived ones are listed by hand.
    from dataclasses import MISSING, fields

    from voxelize_cli.options import GridOptions, LoadOptions, MeshOptions, PaletteOptions, ShaderOptions

    derived = {"block_size", "diffuse_color"}  # from resolution and the model; from sRGB hex
    defaults = {f.name: f.default for f in fields(ConvertOptions)}
    for stage in (LoadOptions, GridOptions, ShaderOptions, MeshOptions, PaletteOptions):
        for f in fields(stage):
            if f.name in derived:
                continue
            assert f.name in defaults, (stage.__name__, f.name)
            assert f.default is not MISSING and f.default == defaults[f.name], (stage.__name__, f.name)
    options = ConvertOptions(texture=False, max_triangles=7, palette=3, mesh="culled", color_source="all",
                             mode="solid", diffuse_color="#ff0000", resolution=4)
    mesh = load(CRATE)
    assert options.load_options() == LoadOptions(texture=False, max_triangles=7)
    assert options.palette_options() == PaletteOptions(palette=3)
    assert options.mesh_options() == MeshOptions(mesh="culled")
    assert ConvertOptions(watertight=True).mesh_options() == MeshOptions(watertight=True)
    assert ConvertOptions(mode="shader").mesh_options() == MeshOptions(mesh="cubes")
    grid = options.voxelize_options(mesh)
    assert grid == GridOptions(block_size=grid.block_size, mode="solid", color_source="all", texture=False,
                               diffuse_color=(1.0, 0.0, 0.0, 1.0))
    extent = float((mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)).max())
    assert grid.block_size == pytest.approx(extent / 4)


def test_a_batch_is_prepared_with_its_options_checked_by_field(tmp_path):
    # batch.prepare: the checks the command line made itself, in the library, by field; the command line shows
    # its flags (-o as its messages always wrote it). A path is never read for placeholders.
    from voxelize_cli.batch import PreviewRequest, make_output_folders, prepare
    from voxelize_cli.cli import _field_flags

    for name in ("a.obj", "{out_dir}.obj"):
        shutil.copy(CRATE, tmp_path / name)
    cases = [
        (dict(workers=0), "workers must be at least 1, not 0", "--jobs must be at least 1, not 0"),
        (dict(output="x.glb", out_dir="o"), "give output or out_dir, not both", "give -o or --out-dir, not both"),
        (dict(output="x.glb"), "output names one output, but several inputs were given (2 model files); use out_dir",
         "-o names one output, but several inputs were given (2 model files); use --out-dir"),
        (dict(preview=PreviewRequest("p.png")), "preview names one picture, but several inputs were given",
         "--preview names one picture, but several inputs were given"),
    ]
    for kwargs, library, command_line in cases:
        with pytest.raises(OptionError) as caught:
            prepare([tmp_path], ConvertOptions(), **kwargs)
        assert caught.value.one_line() == library
        assert caught.value.with_flag(_field_flags()).one_line() == command_line
    with pytest.raises(OptionError) as caught:
        prepare([tmp_path / "a.obj"], ConvertOptions(), preview=PreviewRequest(compare=True))
    assert caught.value.with_flag(_field_flags()).one_line() == "--preview-compare needs --preview FILE.png"
    with pytest.raises(OptionError, match="^give block_size or resolution, not both$"):
        prepare([tmp_path], ConvertOptions(block_size=1.0, resolution=2))
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sub").symlink_to(tmp_path.parent, target_is_directory=True)
    (tmp_path / "deep" / "sub").mkdir(parents=True)
    shutil.copy(CRATE, tmp_path / "deep" / "sub" / "{out_dir}.obj")
    with pytest.raises(OptionError) as caught:
        prepare([tmp_path / "deep"], ConvertOptions(), out_dir=tmp_path / "out")
    assert caught.value.with_flag(_field_flags()).one_line() == (
        f"{tmp_path}/deep/sub/{{out_dir}}.obj would be written outside --out-dir "
        f"({tmp_path}/out/sub/{{out_dir}}.voxel.glb); refusing")
    work = prepare([tmp_path / "deep"], ConvertOptions(), out_dir=tmp_path / "new")
    assert [job.output for job in work] == [tmp_path / "new" / "sub" / "{out_dir}.voxel.glb"]
    make_output_folders(work, tmp_path / "new")
    assert (tmp_path / "new" / "sub").is_dir() and not any((tmp_path / "new" / "sub").iterdir())


def test_the_library_names_fields_and_the_command_line_its_flags():
    from voxelize_cli.cli import _field_flags

    with pytest.raises(OptionError) as caught:
        ConvertOptions(block_size=1.0, resolution=2).check()
    assert caught.value.one_line() == "give block_size or resolution, not both"
    assert caught.value.with_flag(_field_flags()).one_line() == "give --block-size or --resolution, not both"
    with pytest.raises(OptionError) as caught:
        ConvertOptions(mode="shader", watertight=True).check()
    assert caught.value.one_line() == ("watertight needs one block per cell, which shader mode does not give; use mode "
                                       "surface or solid, or mesh cubes")
    assert caught.value.with_flag(_field_flags()).one_line() == (
        "--watertight needs one block per cell, which shader mode does not give; use --mode surface or solid, or "
        "--mesh cubes")
    with pytest.raises(OptionError, match="^palette must be between 1 and 65536 colours, not 0$"):
        voxelize_cli.convert(CRATE, "unused.glb", palette=0)
    with pytest.raises(OptionError) as caught:
        PreviewOptions(size=(8, 8))
    flags = {"PreviewOptions.size": "--preview-size"}
    assert caught.value.with_flag(flags).with_flag(_field_flags()).one_line() == (  # flags given before are kept
        "--preview-size must be between 16x16 and 16384x16384, not 8x8")
