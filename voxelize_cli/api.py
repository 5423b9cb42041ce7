"""The whole pipeline for one file: load -> voxelize -> build_mesh -> save, with a report."""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np

from .choices import (
    COLOR_MODES,
    COLOR_SOURCES,
    DEFAULT_COLOR_MODE,
    DEFAULT_COLOR_SOURCE,
    DEFAULT_MAX_BLOCKS,
    DEFAULT_MAX_TEXTURE_PIXELS,
    DEFAULT_MAX_TRIANGLES,
    DEFAULT_MESHER,
    DEFAULT_OFFSET_SCALE,
    DEFAULT_RESOLUTION,
    DEFAULT_SHADER_MESHER,
    DEFAULT_UNIT,
    UNITS,
    ColorMode,
    ColorSource,
    Mesher,
    Mode,
)
from .colors import parse_hex_color, rgba_keys
from .data import BlockList, CubeMesh, QuadMesh, SourceMesh, VoxelGrid
from .errors import InputError, OptionError, OutputError, VoxelizeError, VoxelizeWarning
from .identity import option_files, output_metadata
from .io import read_model, save, writer_for
from .io.atomic import check_name_fits, refuse_replacing, write_files_atomically
from .io.registry import WriterFormat, writer_formats
from .meshing import MESHERS, ONE_BLOCK_PER_CELL, WATERTIGHT
from .meshing.certify import certify_manifold
from .meshing.frame import needs_local_frame, to_local_frame
from .options import GridOptions, LoadOptions, MeshOptions, PaletteOptions, ShaderOptions
from .prefetch import ReadAhead
from .preview import PreviewOptions, PreviewUnavailable, png_bytes, preview_image
from .threads import run_threads
from .voxelizers import DEFAULT_MODE, VOXELIZERS
from .voxelizers.grid import bounds, distinct, used_points

#: options that only some writers take (`WriterFormat.options`), refused for the others: they ask for something
#: those cannot do (`unit`, which 3MF takes, has a meaning by default and is left alone elsewhere)
WRITER_ONLY_OPTIONS = ("quantize", "compress")

_Stage = TypeVar("_Stage", LoadOptions, GridOptions, ShaderOptions, MeshOptions, PaletteOptions)


@dataclass(frozen=True)
class ConvertOptions:
    """Everything `convert` takes besides the file names (the CLI's options), one flat record that the stages'
    options are built from: each stage field is the field of the same name here, with the same default
    (`load_options`, `voxelize_options`, `mesh_options`, `palette_options`); only the block size (from
    `resolution`, once the model is read), the diffuse colour (from sRGB hex) and the mesher (its default)
    are derived. Its fields are also what the output's fingerprint records (`identity.options_fingerprint`).

    Attributes
    ----------
    block_size : float or None
        Edge of a block in model units; exclusive with `resolution`.
    resolution : int or None
        Blocks along the longest side of the bounding box (64 when neither is given).
    mode : str
        A name from `voxelizers.VOXELIZERS`.
    color_mode : str
        One of `choices.COLOR_MODES` (surface and solid modes).
    color_source : str
        One of `choices.COLOR_SOURCES` (surface and solid modes): the surface seen from outside, or all.
    mesh : str or None
        A name from `meshing.MESHERS`; None: ``greedy``, or ``cubes`` in shader mode.
    watertight : bool
        Write a closed 2-manifold (culled faces, shared vertices, colour per triangle).
    palette : int or None
        Reduce the block colours to at most this many (`palette.reduce_colors`).
    palette_file : str or None
        Map every block to the nearest colour of this image's colours (exclusive with `palette`).
    allow_external_paths, max_texture_pixels, max_triangles
        See `LoadOptions`.
    format : str or None
        Output format name; None picks it from the output's extension.
    discard, offset_scale, texture, diffuse_color, max_blocks
        See `ShaderOptions`; `diffuse_color` is '#rrggbb' (sRGB).
    unit : str
        One of `choices.UNITS`: what a model unit is in a 3MF output (the format records it).
    quantize : bool
        glTF/GLB only: positions as exact lattice integers (KHR_mesh_quantization), a node transform placing them.
    compress : bool
        glTF/GLB only: quantize, and code every buffer view with EXT_meshopt_compression (needs the
        ``compress`` extra, meshoptimizer's Python bindings).
    """

    block_size: float | None = None
    resolution: int | None = None
    mode: Mode = DEFAULT_MODE
    color_mode: ColorMode = DEFAULT_COLOR_MODE
    color_source: ColorSource = DEFAULT_COLOR_SOURCE
    mesh: Mesher | None = None
    watertight: bool = False
    palette: int | None = None
    palette_file: str | None = None
    allow_external_paths: bool = False
    max_texture_pixels: int = DEFAULT_MAX_TEXTURE_PIXELS
    max_triangles: int = DEFAULT_MAX_TRIANGLES
    format: str | None = None
    discard: bool = True
    offset_scale: float = DEFAULT_OFFSET_SCALE
    texture: bool = True
    diffuse_color: str | None = None
    max_blocks: int = DEFAULT_MAX_BLOCKS
    unit: str = DEFAULT_UNIT
    quantize: bool = False
    compress: bool = False

    @property
    def mesher(self) -> Mesher | Literal["watertight"]:
        """The mesher that runs: `mesh`, else the mode's default; ``watertight`` for `watertight`."""
        if self.watertight:
            return "watertight"
        if self.mesh is not None:
            return self.mesh
        return DEFAULT_SHADER_MESHER if self.mode == "shader" else DEFAULT_MESHER

    def _stage(self, stage: type[_Stage], **given: Any) -> _Stage:
        """The options of `stage`: each of its fields is the field of that name here (one name per idea, one
        default: a test holds the stages' fields and defaults to these), but for those `given`."""
        shared = {f.name: getattr(self, f.name) for f in fields(stage) if f.name not in given}
        return stage(**shared, **given)

    def load_options(self) -> LoadOptions:
        """The reading stage's options."""
        return self._stage(LoadOptions)

    def voxelize_options(self, mesh: SourceMesh) -> GridOptions | ShaderOptions:
        """The voxelizing stage's options for `mesh` (whose extent sets the block size from `resolution`)."""
        diffuse = None
        if self.diffuse_color is not None:
            r, g, b, a = (float(c) for c in parse_hex_color(self.diffuse_color))
            diffuse = (r, g, b, a)
        size = block_size_for(mesh, self)
        if self.mode == "shader":
            return self._stage(ShaderOptions, block_size=size, diffuse_color=diffuse)
        return self._stage(GridOptions, block_size=size, diffuse_color=diffuse)

    def palette_options(self) -> PaletteOptions:
        """The palette stage's options."""
        return self._stage(PaletteOptions)

    def mesh_options(self) -> MeshOptions:
        """The meshing stage's options: `mesher` unless watertight."""
        return self._stage(MeshOptions, mesh=None if self.watertight else self.mesher)

    def check(self) -> ConvertOptions:
        """Raise `OptionError` for impossible values, naming the fields (the command line shows its flags);
        return self."""

        def refuse(message: str, *fields: str) -> OptionError:
            return OptionError(message, fields=fields)

        if self.block_size is not None and self.resolution is not None:
            raise refuse("give {block_size} or {resolution}, not both", "block_size", "resolution")
        if self.block_size is not None and not (math.isfinite(self.block_size) and self.block_size > 0):
            raise refuse(f"{{block_size}} must be a positive number, not {self.block_size}", "block_size")
        if self.resolution is not None and self.resolution < 1:
            raise refuse(f"{{resolution}} must be at least 1, not {self.resolution}", "resolution")
        if not math.isfinite(self.offset_scale):
            raise refuse(f"{{offset_scale}} must be a finite number, not {self.offset_scale}", "offset_scale")
        if self.max_texture_pixels < 1 or self.max_triangles < 1:
            raise refuse("{max_texture_pixels} and {max_triangles} must be at least 1", "max_texture_pixels",
                         "max_triangles")
        if self.max_blocks < 1:
            raise refuse(f"{{max_blocks}} must be at least 1, not {self.max_blocks}", "max_blocks")
        for name, value, choices in (("mode", self.mode, tuple(VOXELIZERS)), ("color_mode", self.color_mode, COLOR_MODES),
                                     ("unit", self.unit, UNITS), ("color_source", self.color_source, COLOR_SOURCES)):
            if value not in choices:
                raise refuse(f"unknown {{{name}}} {value!r}; choose one of {', '.join(choices)}", name)
        if self.mesh is not None and self.mesh not in MESHERS:
            raise refuse(f"unknown {{mesh}} {self.mesh!r}; choose one of {', '.join(MESHERS)}", "mesh")
        if self.mode == "shader" and (self.mesh in ONE_BLOCK_PER_CELL or self.watertight):
            what = "{watertight}" if self.watertight else f"{{mesh}} {self.mesh}"
            raise refuse(f"{what} needs one block per cell, which shader mode does not give; "
                         "use {mode} surface or solid, or {mesh} cubes", "watertight", "mesh", "mode")
        if self.watertight and self.mesh not in (None, "culled"):
            raise refuse(f"{{watertight}} builds culled faces with shared vertices; drop {{mesh}} {self.mesh} "
                         "(merged rectangles would leave T-junctions)", "watertight", "mesh")
        if self.diffuse_color is not None:
            parse_hex_color(self.diffuse_color)
        if self.palette is not None and self.palette_file is not None:
            raise refuse("give {palette} or {palette_file}, not both", "palette", "palette_file")
        if self.palette is not None and not 1 <= self.palette <= 65536:
            raise refuse(f"{{palette}} must be between 1 and 65536 colours, not {self.palette}", "palette")
        if self.compress:
            from .io.gltf.meshopt import codec

            codec()  # installed, or an OptionError that says how
        return self

    def check_writer(self, fmt: WriterFormat) -> None:
        """`OptionError` when the options ask what `fmt` cannot give: a printing format (always watertight) with
        the shader mode or merged faces, or a writer's option (`quantize`, `compress`) it does not take."""
        if fmt.watertight and (self.mode == "shader" or self.mesh not in (None, "culled")):
            what = "{mode} shader" if self.mode == "shader" else f"{{mesh}} {self.mesh}"
            raise OptionError(f"{fmt.name} output is a closed, printable mesh ({{watertight}}), which {what} cannot "
                              "give; use {mode} surface or solid without {mesh}", fields=("watertight", "mode", "mesh"))
        for name in WRITER_ONLY_OPTIONS:
            if getattr(self, name) and name not in fmt.options:
                takers = ", ".join(f.extension for f in writer_formats() if name in f.options)
                raise OptionError(f"{{{name}}} applies to {takers} outputs, not {fmt.extension}; drop it or write "
                                  f"one of those", fields=(name,))


@dataclass
class FileReport:
    """What happened to one input file (one entry of ``--report``)."""

    input: str
    output: str | None = None
    #: "converted", "skipped" (up to date), "failed", or "not run" (the batch was interrupted first)
    status: str = "converted"
    error: str | None = None
    mode: str | None = None
    block_size: float | None = None
    triangles: int | None = None
    blocks: int | None = None
    discarded: int | None = None
    mesh: str | None = None
    output_triangles: int | None = None
    #: distinct block colours written, and (with a palette) the mean OKLab error x 100 it caused and the
    #: largest change of any block's R, G or B byte
    colors: int | None = None
    color_error: float | None = None
    color_error_max: int | None = None
    #: a watertight mesh that manifold3d certified (every watertight output is; None: not watertight)
    manifold: bool | None = None
    preview: str | None = None
    #: why the preview could not be made (the mesh was written all the same)
    preview_error: str | None = None
    #: output triangles / (12 x blocks), the Voxel Shader's cube geometry
    triangles_vs_cubes: float | None = None
    seconds: float | None = None
    warnings: list[str] = field(default_factory=list)
    #: the Dask worker that converted it (cluster batches only)
    worker: str | None = None

    def to_dict(self) -> dict:
        out = asdict(self)
        for key in ("error", "preview", "preview_error", "color_error", "color_error_max", "manifold", "worker"):
            if out[key] is None:
                del out[key]
        return out


def output_name(stem: str, extension: str) -> str:
    """``<stem>.voxel<extension>``: the name of a model's output (a batch never takes such a file as input)."""
    return stem + ".voxel" + extension


def default_output(input_path: str | os.PathLike, format_name: str | None = None) -> Path:
    """``<stem>.voxel.glb`` (or the format's extension) beside the input."""
    path = Path(input_path)
    return path.with_name(output_name(path.stem, writer_for(Path("x.glb"), format_name).extension))


def warn_of_surprises(mesh: SourceMesh, blocks: VoxelGrid | BlockList, options: ConvertOptions, output: Path,
                      fmt: WriterFormat) -> None:
    """Warn of a result that is almost surely not what was meant: a --block-size at least the model's longest
    side (a block or a few), a solid mode that filled (almost) nothing inside the surface (an open model), an
    output named with another format's extension than the one written."""
    if options.block_size is not None and len(mesh.faces):
        lo, hi = bounds(used_points(mesh))
        with np.errstate(over="ignore", invalid="ignore"):
            longest = float((hi - lo).max())
        if options.block_size >= longest > 0:
            warnings.warn(f"--block-size {options.block_size:g} is at least the model's longest side ({longest:.4g}): "
                          f"{len(blocks):,} block{'s' if len(blocks) != 1 else ''}; give a smaller --block-size, or "
                          "--resolution N for N blocks along that side", VoxelizeWarning, stacklevel=3)
    inside, surface = blocks.stats.get("interior_blocks"), blocks.stats.get("surface_blocks")
    if options.mode == "solid" and inside is not None and surface and 100 * inside < surface:
        warnings.warn(f"--mode solid filled {inside:,} cells inside {surface:,} surface blocks: the surface encloses "
                      "(almost) nothing, so it is open (a hole lets the outside in); close the model's holes, or use "
                      "--mode surface", VoxelizeWarning, stacklevel=3)
    named = output.suffix.lower()
    if named != fmt.extension and any(named == f.extension for f in writer_formats()):
        warnings.warn(f"{output.name} is written as {fmt.name} (--format {fmt.name}), not as its extension says; "
                      f"name it {output.stem}{fmt.extension}", VoxelizeWarning, stacklevel=3)


def block_size_for(mesh: SourceMesh, options: ConvertOptions) -> float:
    """The block size: given, or the longest side of the used vertices' bounding box / resolution."""
    if options.block_size is not None:
        return float(options.block_size)
    lo, hi = bounds(used_points(mesh))
    with np.errstate(over="ignore"):
        longest = float((hi - lo).max())
    if longest == np.inf:
        raise InputError(f"the model spans more than 64-bit floats hold (from {lo.min():.3g} to {hi.max():.3g}), so "
                         "--resolution cannot set a block size; give --block-size")
    if not longest > 0:
        raise OptionError("the model has no extent (all its vertices coincide), so --resolution cannot "
                          "set a block size; give --block-size")
    return longest / (options.resolution or DEFAULT_RESOLUTION)


def voxelize(mesh: SourceMesh, options: GridOptions | ShaderOptions) -> VoxelGrid | BlockList:
    """Blocks of a loaded mesh: surface or solid mode for `GridOptions` (its ``mode``), the Voxel
    Shader algorithm for `ShaderOptions` (`ConvertOptions.voxelize_options` gives the command's)."""
    if isinstance(options, ShaderOptions):
        return VOXELIZERS["shader"](mesh, options)
    if not isinstance(options, GridOptions):
        raise TypeError(f"voxelize takes GridOptions or ShaderOptions, not {type(options).__name__}")
    return VOXELIZERS[options.mode](mesh, options)


def build_mesh(blocks: VoxelGrid | BlockList, options: MeshOptions | None = None) -> QuadMesh | CubeMesh:
    """Turn blocks into triangles: `MeshOptions.mesh` (by default greedy, or cubes for shader-mode blocks,
    which may share cells), or a closed 2-manifold with `MeshOptions.watertight`."""
    options = options or MeshOptions()
    if not isinstance(options, MeshOptions):
        raise TypeError(f"build_mesh takes MeshOptions, not {type(options).__name__}")
    grid = isinstance(blocks, VoxelGrid)
    mesher = "watertight" if options.watertight else options.mesh or (DEFAULT_MESHER if grid else DEFAULT_SHADER_MESHER)
    if not grid and (mesher == "watertight" or mesher in ONE_BLOCK_PER_CELL):
        raise OptionError(f"the {mesher} mesh needs one block per cell (a VoxelGrid, from surface or solid mode), "
                          "which shader mode does not give; use --mesh cubes")
    make = WATERTIGHT if mesher == "watertight" else MESHERS[mesher]
    if not needs_local_frame(blocks):
        return make(blocks)
    local, offset, scale = to_local_frame(blocks)  # far from the origin, or extreme sizes: exact float32
    return replace(make(local), offset=offset, scale=scale)


def apply_palette(blocks: VoxelGrid | BlockList, options: PaletteOptions | None = None,
                  ) -> tuple[VoxelGrid | BlockList, float | None]:
    """The blocks with colours reduced (`PaletteOptions.palette`) or mapped (`PaletteOptions.palette_file`), and
    the mean OKLab error x 100 that caused (None: nothing changed)."""
    options = options or PaletteOptions()
    if not isinstance(options, PaletteOptions):
        raise TypeError(f"apply_palette takes PaletteOptions, not {type(options).__name__}")
    if not options.changes_colors:
        return blocks, None
    from .palette import map_to_palette, read_palette_file, reduce_colors

    if options.palette is not None:
        colors, _, error = reduce_colors(blocks.colors, options.palette)
    else:
        assert options.palette_file is not None
        colors, _, error = map_to_palette(blocks.colors, read_palette_file(options.palette_file))
    return replace(blocks, colors=colors), error


def convert(input_path: str | os.PathLike, output_path: str | os.PathLike | None = None,
            options: ConvertOptions | None = None, *, preview: str | os.PathLike | None = None,
            preview_options: PreviewOptions | None = None, preview_compare: bool = False,
            on_stage: Callable[[str], None] | None = None, read_ahead: ReadAhead | None = None,
            threads: int | None = None, **overrides) -> FileReport:
    """Convert one model file to a voxel mesh file.

    Parameters
    ----------
    input_path : path
        An .obj, .gltf, .glb, .ply or .stl file.
    output_path : path or None
        Where to write; None writes ``<stem>.voxel.glb`` beside the input.
    options : ConvertOptions or None
    preview : path or None
        Also render the result to this PNG (needs the ``preview`` extra and OpenGL; when they are
        missing the mesh is still written and ``preview_error`` says why).
    preview_options : PreviewOptions or None
    preview_compare : bool
        The preview shows the source model (left) beside the voxels (right).
    on_stage : callable or None
        Called with "reading", "voxelizing", "meshing", "writing", "rendering" as each begins.
    read_ahead : prefetch.ReadAhead or None
        The input read (and parsed) ahead while voxelize started; used only if it is still that file.
    threads : int or None
        Threads for this conversion's stages (None: ``VOXELIZE_THREADS``, else every CPU this process may use).
        The output is the same for any number.
    **overrides
        Fields of `ConvertOptions`, e.g. ``block_size=0.1``.

    Returns
    -------
    FileReport
        Counts and timings; ``warnings`` lists what was lost or replaced (also issued as
        `VoxelizeWarning`).

    Raises
    ------
    VoxelizeError
        On any user error; nothing is written then, and an existing output is left untouched.
    """
    with run_threads(threads):
        return _convert(input_path, output_path, replace(options or ConvertOptions(), **overrides).check(), preview,
                        preview_options or PreviewOptions(), preview_compare, on_stage, read_ahead)


def _convert(input_path: str | os.PathLike, output_path: str | os.PathLike | None, options: ConvertOptions,
             preview: str | os.PathLike | None, preview_options: PreviewOptions, preview_compare: bool,
             on_stage: Callable[[str], None] | None, read_ahead: ReadAhead | None) -> FileReport:
    """`convert`'s work, its options checked, on the run's threads."""
    started = time.perf_counter()
    output = Path(output_path) if output_path is not None else default_output(input_path, options.format)
    fmt = writer_for(output, options.format)  # fail on an unknown output format before any work
    options.check_writer(fmt)
    check_name_fits(output.parent, output.name)
    if Path(input_path).exists() and output.exists() and output.resolve() == Path(input_path).resolve():
        raise OutputError("the output would overwrite the input; choose another -o", path=str(output))
    try:  # every error of the run names a file: the output's its own, any other the input
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", VoxelizeWarning)
            stage = on_stage or (lambda name: None)
            stage("reading")
            model = read_model(input_path, options.load_options(), read_ahead)
            mesh = model.mesh
            read = [Path(input_path), *model.companions, *model.missing,  # what no output may replace
                    *option_files(options).values()]
            if preview is not None:
                refuse_replacing(Path(preview).parent, [Path(preview).name], read)
            stage("voxelizing")
            blocks = voxelize(mesh, options.voxelize_options(mesh))
            if len(blocks) == 0:
                raise OutputError(f"no blocks to write: the discard test removed all {len(mesh.faces)} triangles; "
                                  "use --no-discard or a smaller --block-size", path=str(input_path))
            warn_of_surprises(mesh, blocks, options, output, fmt)
            before = blocks.colors
            blocks, color_error = apply_palette(blocks, options.palette_options())
            worst = None
            if color_error is not None:
                from .palette import worst_channel_error

                worst = worst_channel_error(before, blocks.colors)
            metadata = output_metadata(input_path, model, options)
            block_size, block_count = blocks.block_size, len(blocks)
            triangle_count = int(blocks.stats.get("triangles", len(mesh.faces)))
            discarded = int(blocks.stats.get("discarded", 0))
            color_count = len(distinct(rgba_keys(blocks.colors)))
            cubes: QuadMesh | CubeMesh | None = None  # voxel formats store the blocks: no triangles unless a preview
            watertight = fmt.takes_mesh and (options.watertight or fmt.watertight)
            if fmt.takes_mesh or preview is not None:
                stage("meshing")
                cubes = build_mesh(blocks, MeshOptions(watertight=True) if watertight else options.mesh_options())
                if watertight:
                    assert isinstance(cubes, CubeMesh)
                    certify_manifold(cubes, block_count, block_size)
            stage("writing")
            if fmt.max_colors is not None:  # the format holds so many colours (.vox): reduced, with a warning
                from .palette import fit_colors

                blocks = replace(blocks, colors=fit_colors(blocks.colors, fmt.max_colors, fmt.extension))
            if fmt.takes_mesh:
                del blocks  # the mesh is all that is left to write: its memory, not both, while the file is made
                assert cubes is not None
                save(cubes, output, options.format, metadata, read,
                     writer_options={"unit": options.unit, "quantize": options.quantize, "compress": options.compress})
            else:
                save(blocks, output, options.format, metadata, read)
    except VoxelizeError as err:
        raise err.with_path(str(input_path)) from None
    preview_error = None
    if preview is not None:
        stage("rendering")
        try:
            assert cubes is not None
            image = preview_image(cubes, preview_options, source=mesh if preview_compare else None)
            write_files_atomically(Path(preview).parent, {Path(preview).name: png_bytes(image)})
        except PreviewUnavailable as err:
            preview_error = err.one_line()
    messages = [str(w.message) for w in caught if issubclass(w.category, VoxelizeWarning)]
    for message in messages:
        warnings.warn(message, VoxelizeWarning, stacklevel=3)  # at convert's caller
    return FileReport(
        input=str(input_path),
        output=str(output),
        mode=options.mode,
        block_size=block_size,
        triangles=triangle_count,
        blocks=block_count,
        discarded=discarded,
        mesh=("watertight" if watertight else options.mesher) if cubes is not None and fmt.takes_mesh else None,
        manifold=True if watertight else None,
        output_triangles=cubes.triangle_count if cubes is not None and fmt.takes_mesh else None,
        triangles_vs_cubes=round(cubes.triangle_count / (12 * block_count), 4)
        if cubes is not None and fmt.takes_mesh else None,
        colors=color_count,
        color_error=None if color_error is None else round(color_error, 3),
        color_error_max=worst,
        preview=None if preview is None or preview_error else str(preview),
        preview_error=preview_error,
        seconds=round(time.perf_counter() - started, 3),
        warnings=messages,
    )
