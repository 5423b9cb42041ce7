"""The command line: parse options, call the library once per file, map errors to exit codes."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import click

from . import __version__
from .api import ConvertOptions, FileReport, convert
from .errors import OptionError, VoxelizeError, VoxelizeWarning
from .io import writer_names
from .io.atomic import write_files_atomically
from .meshing import MESHERS
from .types import COLOR_MODES
from .voxelizers import DEFAULT_MODE, VOXELIZERS

EXAMPLES = """
\b
Examples:
  voxelize model.obj                      # -> model.voxel.glb, 64 blocks across
  voxelize model.obj --block-size 4       # blocks of 4 model units
  voxelize scene.glb --resolution 128 -o scene.ply
  voxelize model.obj --no-texture --diffuse-color '#ff8800' -o orange.glb
  voxelize a.obj b.glb --report report.json
\b
Exit codes: 0 success, 1 a file failed, 2 usage error.
"""


@click.command(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
               epilog=EXAMPLES)
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=str),
              help="Output file (default: <input stem>.voxel.glb beside the input). Its extension picks the format.")
@click.option("--format", "format_name", type=click.Choice(writer_names()),
              help="Output format, overriding the extension: glb, gltf (+ .bin) or ply (binary).")
@click.option("--block-size", type=float, help="Edge of a block, in model units.")
@click.option("--resolution", type=int,
              help=f"Blocks along the longest side of the bounding box (default {64} if no --block-size).")
@click.option("--mode", type=click.Choice(list(VOXELIZERS)), default=DEFAULT_MODE, show_default=True,
              help="surface: one block per cell the surface passes through; solid: surface plus the inside; "
                   "shader: the seed's geometry-shader algorithm, one block per kept triangle.")
@click.option("--color-mode", type=click.Choice(list(COLOR_MODES)), default="average", show_default=True,
              help="Block colour in surface/solid modes: the area-weighted mean of the surface inside the block, "
                   "or the colour covering most of it.")
@click.option("--mesh", type=click.Choice(list(MESHERS)), default=None,
              help="cubes: every block as 6 quads (24 vertices, 12 triangles; the default in shader mode); "
                   "culled: only faces next to an empty cell; greedy (the default): culled faces merged into "
                   "one-colour rectangles.")
@click.option("--watertight", is_flag=True,
              help="A closed, oriented 2-manifold mesh (culled faces, shared vertices, colour per triangle) "
                   "for slicers and boolean tools; surface and solid modes.")
@click.option("--no-discard", is_flag=True, help="Shader mode: keep every triangle's block (no discard test).")
@click.option("--offset-scale", type=float, default=0.01, show_default=True,
              help="Shader mode: nudge each block by this fraction of its triangle's off-grid offset (0: off).")
@click.option("--no-texture", is_flag=True,
              help="Ignore textures and vertex colours: every block gets its material's diffuse colour.")
@click.option("--diffuse-color", metavar="#RRGGBB", help="Diffuse colour (sRGB hex) for every untextured material (every material with --no-texture).")
@click.option("--max-blocks", type=int, default=20_000_000, show_default=True,
              help="Refuse a result with more blocks than this.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=str),
              help="Write a JSON report of every file to this path ('-' for stdout).")
@click.option("-q", "--quiet", is_flag=True, help="Print only warnings and errors.")
@click.option("-v", "--verbose", is_flag=True, help="Print details of every file.")
@click.version_option(__version__, "--version", prog_name="voxelize")
def cli(inputs: tuple[str, ...], output: str | None, format_name: str | None, block_size: float | None,
        resolution: int | None, mode: str, color_mode: str, mesh: str | None, watertight: bool, no_discard: bool, offset_scale: float, no_texture: bool,
        diffuse_color: str | None, max_blocks: int, report_path: str | None, quiet: bool, verbose: bool) -> None:
    """Rebuild 3D models (OBJ, glTF/GLB, PLY, STL) out of coloured cubes.

    Writes the blocks as a mesh (GLB, glTF or PLY), coloured from the model's textures,
    vertex colours or material colours.
    """
    options = ConvertOptions(
        block_size=block_size, resolution=resolution, mode=mode, color_mode=color_mode, mesh=mesh, watertight=watertight,
        format=format_name,
        discard=not no_discard, offset_scale=offset_scale, texture=not no_texture,
        diffuse_color=diffuse_color, max_blocks=max_blocks,
    )
    try:
        options.check()
        if output is not None and len(inputs) > 1:
            raise OptionError("-o names one output, but several inputs were given")
    except VoxelizeError as err:
        raise click.UsageError(err.one_line()) from None

    reports = [_convert_one(path, output, options, quiet=quiet, verbose=verbose) for path in inputs]
    if report_path is not None:
        _write_report(reports, report_path)
    failed = sum(r.status == "failed" for r in reports)
    if len(reports) > 1 and not quiet:
        click.echo(f"{len(reports) - failed} converted, {failed} failed", err=True)
    sys.exit(1 if failed else 0)


def _convert_one(path: str, output: str | None, options: ConvertOptions, *, quiet: bool, verbose: bool) -> FileReport:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VoxelizeWarning)  # printed below, from the report
        try:
            report = convert(path, output, options)
        except VoxelizeError as err:
            if isinstance(err, OptionError):
                err.with_path(path)
            click.echo(f"voxelize: error: {err.one_line()}", err=True)
            return FileReport(input=path, output=output, status="failed", error=err.one_line(), mode=options.mode)
    for message in report.warnings:
        click.echo(f"voxelize: warning: {path}: {message}", err=True)
    if not quiet:
        click.echo(f"{path} -> {report.output}: {report.blocks:,} blocks, {report.output_triangles:,} triangles "
                   f"({report.seconds:.2f} s)", err=True)
    if verbose:
        click.echo(f"  mode {report.mode}, block size {report.block_size:g}, {report.triangles:,} source triangles, "
                   f"{report.discarded:,} discarded, mesh {report.mesh} "
                   f"({report.triangles_vs_cubes:.1%} of the triangles of cubes)", err=True)
    return report


def _write_report(reports: list[FileReport], report_path: str) -> None:
    data = (json.dumps({"files": [r.to_dict() for r in reports]}, indent=2) + "\n").encode("utf-8")
    if report_path == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
        return
    path = Path(report_path)
    try:
        write_files_atomically(path.parent, {path.name: data})
    except VoxelizeError as err:
        click.echo(f"voxelize: error: {err.one_line()}", err=True)
        sys.exit(1)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: click's parsing with one-line usage errors and no tracebacks for user errors."""
    try:
        cli.main(args=argv, prog_name="voxelize", standalone_mode=False)
    except click.UsageError as err:
        hint = " (see voxelize --help)"
        click.echo(f"voxelize: error: {' '.join(err.format_message().split())}{hint}", err=True)
        return 2
    except click.Abort:
        click.echo("voxelize: interrupted", err=True)
        return 130
    except click.exceptions.Exit as done:
        return done.exit_code
    except SystemExit as done:
        return int(done.code or 0)
    except KeyboardInterrupt:
        click.echo("voxelize: interrupted", err=True)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
