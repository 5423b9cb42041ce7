"""The command line: parse options, call the library once per file, map errors to exit codes."""

from __future__ import annotations

import json
import os
import stat
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import click

from . import __version__
from .choices import (
    COLOR_MODES,
    COLOR_SOURCES,
    DEFAULT_BACKGROUND,
    DEFAULT_COLOR_MODE,
    DEFAULT_COLOR_SOURCE,
    DEFAULT_LIGHT_DIR,
    DEFAULT_MAX_BLOCKS,
    DEFAULT_MAX_TEXTURE_PIXELS,
    DEFAULT_MAX_TRIANGLES,
    DEFAULT_MODE,
    DEFAULT_OFFSET_SCALE,
    DEFAULT_PREVIEW_SIZE,
    DEFAULT_RESOLUTION,
    DEFAULT_SHININESS,
    DEFAULT_SPECULAR_COLOR,
    DEFAULT_UNIT,
    DEFAULT_VIEW,
    INPUT_EXTENSIONS,
    MESHERS,
    MODES,
    OUTPUT_FORMATS,
    UNITS,
    VIEWS,
    ColorMode,
    ColorSource,
    Mesher,
    Mode,
)
from .errors import InputError, OptionError, VoxelizeError, VoxelizeWarning, how_stopped, printable, wants_traceback

# Everything else is imported where it is used: --help and --version must not pay for numpy.
if TYPE_CHECKING:
    from .api import FileReport
    from .preview import PreviewOptions

EXAMPLES = """
\b
Examples:
  voxelize model.obj                      # -> model.voxel.glb, 64 blocks across
  voxelize model.obj --block-size 4       # blocks of 4 model units
  voxelize scene.glb --resolution 128 -o scene.ply
  voxelize model.obj --no-texture --diffuse-color '#ff8800' -o orange.glb
  voxelize a.obj b.glb --report report.json
  voxelize model.obj --preview model.png   # the mesh and a rendered picture of it
  voxelize preview model.voxel.glb         # render any model to a PNG (voxelize preview --help)
\b
Exit codes: 0 success, 1 a file failed, 2 usage error, 3 the mesh was written but the
preview could not be rendered (no moderngl or no OpenGL).
"""

PREVIEW_EXAMPLES = """
\b
Examples:
  voxelize preview model.voxel.glb                 # -> model.voxel.png
  voxelize preview model.obj -o original.png --preview-view front
\b
Exit codes: 0 success, 1 the model could not be read, 2 usage error, 3 no moderngl or no OpenGL.
"""


def _floats(text: str, n: int, name: str, sep: str = ",") -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(sep))
    except ValueError:
        values = ()
    if len(values) != n:
        raise OptionError(f"{name} takes {n} numbers separated by '{sep}', not {text!r}")
    return values


def preview_options_from(size: str, view: str, light_dir: str, specular_color: str, shininess: float,
                         background: str) -> PreviewOptions:
    """The preview options from their command-line spellings (`OptionError` for bad ones)."""
    from .preview import PREVIEW_FLAGS, PreviewOptions, linear_rgb

    w, h = _floats(size.lower(), 2, "--preview-size", sep="x")
    if w != int(w) or h != int(h):
        raise OptionError(f"--preview-size takes whole pixels, like 800x600, not {size!r}")
    r, g, b = _floats(light_dir, 3, "--light-dir")
    try:
        return PreviewOptions(size=(int(w), int(h)), view=view, light_dir=(r, g, b),  # type: ignore[arg-type]
                              specular_color=linear_rgb(specular_color), shininess=shininess,
                              background=linear_rgb(background))
    except OptionError as err:
        raise err.with_flag(PREVIEW_FLAGS) from None


def preview_look_options(command=None, *, compare: bool = True):
    """The look of the picture, shared by ``--preview`` and ``voxelize preview`` (which has no
    ``--preview-compare``: its help does not name it)."""
    if command is None:
        return lambda command: preview_look_options(command, compare=compare)
    halves = " (each half, with --preview-compare)" if compare else ""
    decorators = [
        click.option("--preview-size", default="x".join(map(str, DEFAULT_PREVIEW_SIZE)), show_default=True, metavar="WxH",
                     help=f"Picture size in pixels{halves}."),
        click.option("--preview-view", type=click.Choice(VIEWS), default=DEFAULT_VIEW, show_default=True,
                     help="Camera: three-quarter view (iso), or from the front (+z), side (+x) or top (+y)."),
        click.option("--light-dir", default=",".join(f"{c:g}" for c in DEFAULT_LIGHT_DIR), show_default=True,
                     metavar="X,Y,Z",
                     help="Direction the light travels."),
        click.option("--specular-color", default=DEFAULT_SPECULAR_COLOR, show_default=True, metavar="#RRGGBB",
                     help="Colour of the Blinn highlights (sRGB)."),
        click.option("--shininess", type=float, default=DEFAULT_SHININESS, show_default=True, help="Blinn exponent."),
        click.option("--preview-background", default=DEFAULT_BACKGROUND, show_default=True, metavar="#RRGGBB",
                     help="Background colour (sRGB)."),
    ]
    for decorator in reversed(decorators):
        command = decorator(command)
    return command


class _ConvertCommand(click.Command):
    """The conversion, the group's default command: its usage and help read as the top-level command's
    (``voxelize [OPTIONS] INPUTS...``), and its help lists the other commands."""

    def format_usage(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        top = ctx.find_root().command_path
        formatter.write_usage(top, " ".join(self.collect_usage_pieces(ctx)))

    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        group = ctx.find_root().command
        assert isinstance(group, click.Group)
        rows = [(name, command.get_short_help_str(80)) for name, command in group.commands.items()
                if command is not self]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)
        super().format_epilog(ctx, formatter)


class _DefaultGroup(click.Group):
    """``voxelize``: converts unless the first argument names another command (``voxelize preview ...``);
    ``voxelize --help`` is the conversion's help, which lists the commands."""

    default_command = "convert"

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if not args or (args[0] not in self.commands and args[0] != "--version"):
            args = [self.default_command, *args]
        return super().parse_args(ctx, args)


@click.group(cls=_DefaultGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, "--version", prog_name="voxelize")
def cli() -> None:
    """Rebuild 3D models out of coloured cubes (the conversion is the default command)."""


@cli.command("convert", cls=_ConvertCommand, epilog=EXAMPLES,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=str),
              help="Output file (default: <input stem>.voxel.glb beside the input). Its extension picks the format. "
                   "One input only.")
@click.option("--out-dir", type=click.Path(file_okay=False, path_type=str),
              help="Write outputs here, mirroring each file's place below the folder it was found in.")
@click.option("-j", "--jobs", type=int, default=None,
              help="Files converted in parallel processes (default: the number of CPUs, divided by --threads).")
@click.option("--threads", type=click.IntRange(min=1), default=None, metavar="N",
              help="Threads for each file's conversion (default: $VOXELIZE_THREADS, else the CPUs shared among "
                   "the --jobs processes). The output is the same for any number.")
@click.option("--force", is_flag=True,
              help="Convert every file, even those whose output is up to date (made with the same options from "
                   "the input, MTL files, textures and buffers as they are now, by content).")
@click.option("--no-touch", is_flag=True,
              help="Leave the time of an up-to-date output as it is (by default it is set to now, so that make "
                   "sees it newer than an input that was touched but not changed).")
@click.option("--format", "format_name", type=click.Choice(OUTPUT_FORMATS),
              help="Output format, overriding the extension: glb, gltf (+ .bin), ply (binary), obj (+ .mtl + palette "
                   "PNG), vox (MagicaVoxel), binvox, npz; for printing 3mf (colours, units) and stl, always watertight.")
@click.option("--quantize", is_flag=True,
              help="glTF/GLB: store positions as exact integer grid coordinates (KHR_mesh_quantization), 15-19% "
                   "smaller; readers need that extension (Blender, three.js and gltfpack have it).")
@click.option("--compress", is_flag=True,
              help="glTF/GLB: --quantize and EXT_meshopt_compression, about a sixth of the default size; "
                   "three.js (with MeshoptDecoder) and gltfpack read it, Blender does not. Needs "
                   "pip install 'voxelize-cli[compress]' ('.[compress]' in a checkout).")
@click.option("--block-size", type=float, help="Edge of a block, in model units.")
@click.option("--unit", type=click.Choice(UNITS), default=DEFAULT_UNIT, show_default=True,
              help="What a model unit is, recorded in 3MF output: --block-size 2 --unit millimeter makes 2 mm blocks.")
@click.option("--resolution", type=int,
              help=f"Blocks along the longest side of the bounding box (default {DEFAULT_RESOLUTION} if no --block-size).")
@click.option("--mode", type=click.Choice(MODES), default=DEFAULT_MODE, show_default=True,
              help="surface: one block per cell the surface passes through; solid: surface plus the inside; "
                   "shader: the Voxel Shader algorithm (a geometry shader), one block per kept triangle.")
@click.option("--color-mode", type=click.Choice(COLOR_MODES), default=DEFAULT_COLOR_MODE, show_default=True,
              help="Block colour in surface/solid modes: the area-weighted mean of the surface inside the block, "
                   "or the colour covering most of it.")
@click.option("--color-source", type=click.Choice(COLOR_SOURCES), default=DEFAULT_COLOR_SOURCE, show_default=True,
              help="Which surface colours a block: visible, what is seen from outside through the block's exposed "
                   "faces (a cap hides the neck inside it; blocks with no exposed face take the nearest visible "
                   "colour); all, every surface inside the block.")
@click.option("--mesh", type=click.Choice(MESHERS), default=None,
              help="cubes: every block as 6 quads (24 vertices, 12 triangles; the default in shader mode); "
                   "culled: only faces next to an empty cell; greedy (the default): culled faces merged into "
                   "one-colour rectangles.")
@click.option("--watertight", is_flag=True,
              help="A closed, oriented 2-manifold mesh (culled faces, shared vertices, colour per triangle) "
                   "for slicers and boolean tools; surface and solid modes.")
@click.option("--no-discard", is_flag=True, help="Shader mode: keep every triangle's block (no discard test).")
@click.option("--offset-scale", type=float, default=DEFAULT_OFFSET_SCALE, show_default=True,
              help="Shader mode: nudge each block by this fraction of its triangle's off-grid offset (0: off).")
@click.option("--no-texture", is_flag=True,
              help="Ignore textures and vertex colours: every block gets its material's diffuse colour.")
@click.option("--diffuse-color", metavar="#RRGGBB", help="Diffuse colour (sRGB hex) for every untextured material (every material with --no-texture).")
@click.option("--palette", type=int, help="Reduce the block colours to at most N (median cut + k-means in OKLab).")
@click.option("--palette-file", type=click.Path(dir_okay=False, path_type=str),
              help="Map every block to the nearest colour (in OKLab) of this image's colours, a house palette.")
@click.option("--max-blocks", type=int, default=DEFAULT_MAX_BLOCKS, show_default=True,
              help="Refuse a result with more blocks than this.")
@click.option("--max-triangles", type=int, default=DEFAULT_MAX_TRIANGLES, show_default=True,
              help="Refuse a model with more triangles than this.")
@click.option("--max-texture-pixels", type=int, default=DEFAULT_MAX_TEXTURE_PIXELS, show_default=True,
              help="Skip (with a warning, using the material colour) a texture with more pixels than this.")
@click.option("--allow-external-paths", is_flag=True,
              help="Read textures, MTL files and buffers that a model names outside its own folder "
                   "(absolute paths, '..', file: URIs); refused with a warning by default.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=str),
              help="Write a JSON report of every file to this path ('-' for stdout).")
@click.option("--preview", "preview_path", type=click.Path(dir_okay=False, path_type=str),
              help="Also render the result to this PNG, lit as the Voxel Shader's pixel shader lights it "
                   "(needs the preview extra: pip install 'voxelize-cli[preview]', or '.[preview]' in a checkout). One input only.")
@click.option("--preview-compare", is_flag=True,
              help="The preview shows the original model (left) beside the voxels (right), same camera and light.")
@preview_look_options
@click.option("--scheduler", metavar="ADDRESS",
              help="Convert on a Dask cluster: the scheduler's address (tcp://host:8786); default "
                   "$VOXELIZE_SCHEDULER, then $DASK_SCHEDULER_ADDRESS. Inputs and outputs travel as bytes: the "
                   "workers need no shared disk (pip install 'voxelize-cli[cluster]', or '.[cluster]' in a checkout).")
@click.option("-q", "--quiet", is_flag=True, help="Print only warnings and errors.")
@click.option("-v", "--verbose", is_flag=True,
              help="Print details of every file (and, should voxelize itself fail, the traceback to report).")
@click.version_option(__version__, "--version", prog_name="voxelize")
def convert_cli(inputs: tuple[str, ...], output: str | None, out_dir: str | None, jobs: int | None,
        threads: int | None, force: bool, no_touch: bool,
        format_name: str | None, quantize: bool, compress: bool, block_size: float | None, unit: str,
        resolution: int | None, mode: Mode, color_mode: ColorMode, color_source: ColorSource, mesh: Mesher | None,
        watertight: bool, no_discard: bool, offset_scale: float, no_texture: bool,
        diffuse_color: str | None, palette: int | None, palette_file: str | None, max_blocks: int,
        max_triangles: int, max_texture_pixels: int, allow_external_paths: bool, report_path: str | None, preview_path: str | None,
        preview_compare: bool, preview_size: str, preview_view: str, light_dir: str, specular_color: str,
        shininess: float, preview_background: str, scheduler: str | None, quiet: bool, verbose: bool) -> None:
    """Rebuild 3D models (OBJ, glTF/GLB, PLY, STL) out of coloured cubes.

    Writes the blocks, coloured from the model's textures, vertex colours or material colours, as a mesh
    (GLB, glTF, OBJ, PLY), for printing (3MF, STL) or as voxels (VOX, binvox, NPZ).
    """
    read_ahead = None
    if _worth_reading_ahead(inputs, output, out_dir, format_name, force, scheduler):
        from .prefetch import ReadAhead

        read_ahead = ReadAhead(inputs[0], threads)  # parsed on the other core while the imports below run here
    from .api import ConvertOptions
    from .batch import PreviewRequest, convert_many, make_output_folders, prepare, remove_empty_folders
    from .preview import PreviewUnavailable
    from .progress import Progress

    options = ConvertOptions(
        block_size=block_size, resolution=resolution, mode=mode, color_mode=color_mode, color_source=color_source, mesh=mesh,
        watertight=watertight, format=format_name, unit=unit, quantize=quantize, compress=compress,
        discard=not no_discard, offset_scale=offset_scale, texture=not no_texture,
        diffuse_color=diffuse_color, palette=palette, palette_file=palette_file, max_blocks=max_blocks,
        max_triangles=max_triangles, max_texture_pixels=max_texture_pixels, allow_external_paths=allow_external_paths,
    )
    try:
        if report_path == "-" and output is not None:
            from .io.atomic import descriptor_of

            if descriptor_of(output) == 1:
                raise OptionError("{report} - and {output} both write to the standard output; give the report a file",
                                  fields=("report", "output"))
        caught: list = []
        try:
            with warnings.catch_warnings(record=True) as caught:  # links that lead nowhere: one line each
                warnings.simplefilter("always", VoxelizeWarning)
                work = prepare(list(inputs), options, output=output, out_dir=out_dir, workers=jobs,
                               preview=PreviewRequest(preview_path, compare=preview_compare),
                               report=None if report_path in (None, "-") else report_path)
        finally:
            for warning in caught:
                _say(f"voxelize: warning: {warning.message}")
        from .cluster import scheduler_address

        address = scheduler_address(scheduler)
        if address is not None and preview_path is not None:
            raise OptionError("--preview renders one file here; convert without --scheduler (or unset "
                              "VOXELIZE_SCHEDULER and DASK_SCHEDULER_ADDRESS) to make it")
        look = preview_options_from(preview_size, preview_view, light_dir, specular_color, shininess,
                                    preview_background)
        made = make_output_folders(work, out_dir)
    except OSError as err:
        raise click.UsageError(f"cannot create --out-dir {out_dir}: {err.strerror or err}") from None
    except OptionError as err:  # the library names fields: the command line, its flags
        raise click.UsageError(err.with_flag(_field_flags()).one_line()) from None
    except VoxelizeError as err:
        raise click.UsageError(err.one_line()) from None
    try:
        if not work:
            raise click.UsageError("no model files found in the inputs "
                                   f"(looked for {', '.join(INPUT_EXTENSIONS)})")
        if address is None and len(work) > 1:  # as many processes as the open-file limit holds, said here
            from .batch import workers_descriptors_allow
            from .threads import worker_threads

            with warnings.catch_warnings(record=True) as limited:
                warnings.simplefilter("always", VoxelizeWarning)
                jobs = workers_descriptors_allow(min(jobs or max(1, worker_threads() // (threads or 1)), len(work)))
            for warning in limited:
                _say(f"voxelize: warning: {warning.message}")

        preview = PreviewRequest(preview_path, look, preview_compare)
        progress = Progress([str(job.input) for job in work], quiet=quiet, verbose=verbose)

        def connect_to_cluster():
            from .cluster import connect

            return connect(address, quiet=True)

        try:
            result = convert_many(work, options, force=force, touch=not no_touch, preview=preview, workers=jobs,
                                  connect=connect_to_cluster if address is not None else None,
                                  on_done=progress.file_done, on_start=progress.start, on_stage=progress.stage,
                                  read_ahead=read_ahead, threads=threads)
        except InputError as err:  # a file that an option names cannot be read: a usage error
            raise click.UsageError(err.one_line()) from None
        except VoxelizeError as err:  # no Dask, or no scheduler there: one line, before any progress
            _say(f"voxelize: error: {err.one_line()}")
            click.get_current_context().exit(err.exit_code)
        reports = result.reports
        progress.finish(reports)
        if report_path is not None:
            _write_report(reports, report_path)
        if result.stopped is not None:
            line, code = how_stopped(result.stopped)
            _say(line)
            click.get_current_context().exit(code)
        failed = sum(r.status == "failed" for r in reports)
        click.get_current_context().exit(1 if failed else PreviewUnavailable.exit_code
                                         if any(r.preview_error for r in reports) else 0)
    finally:  # an interrupted or failed batch leaves no empty folder it made
        remove_empty_folders(made)


def _field_flags() -> dict[str, str]:
    """Each `ConvertOptions` field -> the flag that sets it (``texture`` -> ``--no-texture``), from the
    conversion's own parameters."""
    flags = {}
    fields = {"format_name": "format", "jobs": "workers", "preview_path": "preview",  # where the names differ
              "report_path": "report"}
    for param in convert_cli.params:
        if isinstance(param, click.Option) and param.name:
            flags[fields.get(param.name, param.name.removeprefix("no_"))] = max(param.opts, key=len)
    flags["output"] = "-o"  # as the messages have always called it
    return flags


def _worth_reading_ahead(inputs: tuple[str, ...], output: str | None, out_dir: str | None,
                         format_name: str | None, force: bool, scheduler: str | None) -> bool:
    """Whether to read and parse the input while the pipeline is imported (`prefetch`): one OBJ file,
    converted here, and likely to be converted at all. Only a guess that saves time: whatever it says,
    the conversion and its output are the same."""
    if len(inputs) != 1 or scheduler is not None or os.environ.get("VOXELIZE_SCHEDULER") or \
            os.environ.get("DASK_SCHEDULER_ADDRESS") or not inputs[0].lower().endswith(".obj"):
        return False
    try:
        found = os.stat(inputs[0])
    except OSError:
        return False
    if not stat.S_ISREG(found.st_mode):  # a FIFO or a device: opening it may take what a writer sends
        return False
    source = found.st_mtime_ns
    if force:
        return True
    if output is None and format_name is None:  # the default output, <stem>.voxel.glb (see api.default_output)
        stem = os.path.splitext(os.path.basename(inputs[0]))[0] + ".voxel.glb"
        output = os.path.join(out_dir if out_dir is not None else os.path.dirname(inputs[0]), stem)
    try:  # an output newer than its input is probably up to date: no work to start early
        return output is None or os.stat(output).st_mtime_ns < source
    except OSError:
        return True


def _say(line: str) -> None:
    """One line on stderr, its control characters escaped (`errors.printable`: names are data)."""
    click.echo(printable(line), err=True)


def _decodable(value):
    """`value` (the report's dicts, lists and strings) with the bytes of file names that are not UTF-8 (lone
    surrogates, as Python reads such names) written as ``\\xNN`` text: the report stays valid UTF-8 JSON,
    which strict parsers accept."""
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return value.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
        return value
    if isinstance(value, dict):
        return {key: _decodable(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_decodable(item) for item in value]
    return value


def _write_report(reports: list[FileReport], report_path: str) -> None:
    from .io.atomic import write_files_atomically

    data = (json.dumps(_decodable({"files": [r.to_dict() for r in reports]}), indent=2) + "\n").encode("utf-8")
    if report_path == "-":
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
        return
    path = Path(report_path)
    try:
        write_files_atomically(path.parent, {path.name: data})
    except VoxelizeError as err:
        _say(f"voxelize: error: {err.one_line()}")
        click.get_current_context().exit(err.exit_code)


@cli.command("preview", epilog=PREVIEW_EXAMPLES, short_help="Render a model (a voxelize output or any model) to a PNG.",
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.argument("model", type=click.Path(path_type=str))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=str),
              help="The PNG to write (default: <model stem>.png beside the model).")
@preview_look_options(compare=False)
def preview_cli(model: str, output: str | None, preview_size: str, preview_view: str, light_dir: str,
                specular_color: str, shininess: float, preview_background: str) -> None:
    """Render a model (a voxelize output, or any model voxelize reads) to a PNG with the Voxel Shader's lighting."""
    from .io.atomic import write_files_atomically
    from .preview import batches_of_source, png_bytes, render

    try:
        look = preview_options_from(preview_size, preview_view, light_dir, specular_color, shininess,
                                    preview_background)
    except VoxelizeError as err:
        raise click.UsageError(err.one_line()) from None
    target = Path(output) if output is not None else Path(model).with_suffix(".png")
    try:
        image = render(batches_of_source(_preview_source(model)), look)
        write_files_atomically(target.parent, {target.name: png_bytes(image)})
    except VoxelizeError as err:
        err.with_path(model)
        _say(f"voxelize: error: {err.one_line()}")
        click.get_current_context().exit(err.exit_code)
    _say(f"{model} -> {target}")


def _preview_source(model: str):
    """The model to preview: any input voxelize reads, or one of its own .vox and .3mf outputs."""
    suffix = Path(model).suffix.lower()
    if suffix in (".vox", ".3mf"):
        from .choices import DEFAULT_MAX_TRIANGLES
        from .io.own_formats import read_3mf, read_vox

        if not Path(model).is_file():
            raise InputError("no such file; check the path", path=model)
        try:
            return read_vox(Path(model)) if suffix == ".vox" else read_3mf(Path(model), DEFAULT_MAX_TRIANGLES)
        except OSError as err:
            raise InputError(f"cannot read it ({err.strerror or err})", path=model) from None
    from .io import load

    return load(model)


#: blocks of this many bytes or more are mapped on their own and given back when freed (`_return_freed_blocks`)
MMAP_THRESHOLD = 1 << 20


def _return_freed_blocks() -> None:
    """Fix glibc's mmap threshold at `MMAP_THRESHOLD` (`_kernels.fixed_mmap_threshold`), unless the user set
    one (MALLOC_MMAP_THRESHOLD_, or glibc.malloc.mmap_threshold in GLIBC_TUNABLES): by default glibc raises it
    as large blocks are freed, and the blocks that the worker threads then freed stayed in their arenas, so a
    run's peak grew with its threads (the dragon at 1024: 462 MiB on one thread, 676 MiB on sixteen; 438
    and 458 MiB with the threshold fixed). For the command's own process only: the library leaves a caller's
    malloc alone."""
    if "MALLOC_MMAP_THRESHOLD_" in os.environ or "mmap_threshold" in os.environ.get("GLIBC_TUNABLES", ""):
        return
    from . import _kernels

    _kernels.fixed_mmap_threshold(MMAP_THRESHOLD)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: click's parsing with one-line usage errors and no tracebacks for user errors.

    A bug in voxelize itself is one line too ("internal error"), with its traceback first when asked for
    (``-v`` or ``VOXELIZE_TRACEBACK=1``).
    """
    # numpy's OpenBLAS starts a thread per core at import (30 ms and a busy core on a small machine); voxelize
    # multiplies only 4 x 4 matrices, and its own kernels take the cores. A user's own setting wins.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # likewise an OpenMP runtime that a BLAS build or another library brings: on a 16-core workstation, Spot at
    # 128 took 0.59-0.64 s, and 0.44-0.46 s with this and the line above set (../shared/bench/sixteen-cores.md)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # numpy (and our compiled columns, which follow its switch) ask for transparent huge pages on every
    # array of 4 MB or more. Where the kernel must compact memory to find them (defrag=madvise, and VMs
    # that hand freed memory back to their host), touching a fresh 300 MB then took 3-4 s against 0.15 s in
    # 4 KB pages; the dragon's solid run at 600 went from 12 s to 3.4 s without them. A user's setting wins.
    os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
    _return_freed_blocks()
    args = list(sys.argv[1:] if argv is None else argv)
    if "-v" in args or "--verbose" in args:
        os.environ.setdefault("VOXELIZE_TRACEBACK", "1")  # a bug's traceback, from every worker too
    try:
        # without standalone mode, click returns the code that a command exits with (ctx.exit)
        code = cli.main(args=args, prog_name="voxelize", standalone_mode=False)
    except click.UsageError as err:
        command = err.ctx.command_path if err.ctx is not None and err.ctx.command is not convert_cli else "voxelize"
        _say(f"voxelize: error: {' '.join(err.format_message().split())} (see {command} --help)")
        return 2
    except (click.Abort, KeyboardInterrupt) as err:  # click turns KeyboardInterrupt (and Terminated) into Abort
        stop = err.__cause__ if isinstance(err, click.Abort) else err
        line, code = how_stopped(stop if isinstance(stop, KeyboardInterrupt) else KeyboardInterrupt())
        _say(line)
        return code
    except click.exceptions.Exit as done:
        return done.exit_code
    except SystemExit as done:
        return int(done.code or 0)
    except Exception as err:  # a bug, not a user error: still one line, and a way to report it
        if wants_traceback():
            import traceback

            traceback.print_exc()
        _say(f"voxelize: internal error: {err.__class__.__name__}: {str(err)[:200]} "
             "(please report it with the command and the file; -v shows the traceback)")
        return 1
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())
