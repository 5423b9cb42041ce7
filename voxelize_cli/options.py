"""Each stage's options: how to read a model, voxelize it, mesh the blocks and map their colours.

Every option checks itself when it is built: a wrong value raises `OptionError` naming the field, the value
and, for a closed set, the choices (which `choices` holds, and ``--help`` lists). One name per idea: the
fields are named as the command line's flags are (``texture``, ``mesh``, ``palette``), and each default is
the one `choices` holds.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass

from .choices import (
    COLOR_MODES,
    COLOR_SOURCES,
    DEFAULT_COLOR_MODE,
    DEFAULT_COLOR_SOURCE,
    DEFAULT_MAX_BLOCKS,
    DEFAULT_MAX_TEXTURE_PIXELS,
    DEFAULT_MAX_TRIANGLES,
    DEFAULT_OFFSET_SCALE,
    GRID_MODES,
    MAX_PALETTE,
    MESHERS,
    ColorMode,
    ColorSource,
    GridMode,
    Mesher,
)
from .errors import OptionError


def _is_bool(value: object) -> bool:
    """Whether `value` is True or False (Python's, or numpy's bool, which is no subclass of it)."""
    return isinstance(value, bool) or type(value).__name__ in ("bool_", "bool")


def check_choice(owner: str, name: str, value: object, choices: Sequence[str]) -> None:
    """`OptionError` unless `value` is one of `choices`: ``GridOptions.color_mode 'x' is not one of ...``."""
    if not isinstance(value, str) or value not in choices:
        raise OptionError(f"{{{owner}.{name}}} is {value!r}, not one of {', '.join(choices)}",
                          fields=(f"{owner}.{name}",))


def check_positive(owner: str, name: str, value: object) -> None:
    """`OptionError` unless `value` is a finite number above 0."""
    if _is_bool(value) or not isinstance(value, numbers.Real) or not (math.isfinite(value) and float(value) > 0):
        raise OptionError(f"{{{owner}.{name}}} must be a finite number above 0, not {value!r}",
                          fields=(f"{owner}.{name}",))


def check_count(owner: str, name: str, value: object, low: int = 1, high: int | None = None) -> None:
    """`OptionError` unless `value` is a whole number in low .. high."""
    if _is_bool(value) or not isinstance(value, numbers.Integral) or int(value) < low or \
            (high is not None and int(value) > high):
        where = f"at least {low:,}" if high is None else f"between {low:,} and {high:,}"
        raise OptionError(f"{{{owner}.{name}}} must be a whole number {where}, not {value!r}",
                          fields=(f"{owner}.{name}",))


def check_flag(owner: str, name: str, value: object) -> None:
    """`OptionError` unless `value` is True or False (a string such as "no" would count as true)."""
    if not _is_bool(value):
        raise OptionError(f"{{{owner}.{name}}} must be True or False, not {value!r}", fields=(f"{owner}.{name}",))


def check_linear_rgba(owner: str, name: str, value: object) -> None:
    """`OptionError` unless `value` is None or four finite numbers in 0 .. 1."""
    if value is None:
        return
    try:
        numbers = [float(c) for c in value]  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        numbers = []
    if len(numbers) != 4 or not all(0.0 <= c <= 1.0 for c in numbers):
        raise OptionError(f"{{{owner}.{name}}} must be None or four numbers (linear RGBA) in 0 .. 1, not {value!r}",
                          fields=(f"{owner}.{name}",))


@dataclass(frozen=True)
class LoadOptions:
    """How to read a model.

    Attributes
    ----------
    texture : bool
        False skips decoding images (``--no-texture``).
    allow_external_paths : bool
        Follow references to files outside the model's folder (absolute, ``..``, ``file:`` URIs);
        by default they are refused with a warning (``--allow-external-paths``).
    max_texture_pixels : int
        Refuse (with a warning and the material colour) a texture of more pixels than this,
        before decoding it (``--max-texture-pixels``).
    max_triangles : int
        Refuse a model of more triangles than this (``--max-triangles``).
    """

    texture: bool = True
    allow_external_paths: bool = False
    max_texture_pixels: int = DEFAULT_MAX_TEXTURE_PIXELS
    max_triangles: int = DEFAULT_MAX_TRIANGLES

    def __post_init__(self) -> None:
        check_flag("LoadOptions", "texture", self.texture)
        check_flag("LoadOptions", "allow_external_paths", self.allow_external_paths)
        check_count("LoadOptions", "max_texture_pixels", self.max_texture_pixels)
        check_count("LoadOptions", "max_triangles", self.max_triangles)


def _check_blocks(owner: str, options: ShaderOptions | GridOptions) -> None:
    """What the shader and grid options share: block size, texture, diffuse colour, block limit."""
    check_positive(owner, "block_size", options.block_size)
    check_flag(owner, "texture", options.texture)
    check_linear_rgba(owner, "diffuse_color", options.diffuse_color)
    check_count(owner, "max_blocks", options.max_blocks)


@dataclass(frozen=True)
class ShaderOptions:
    """The Voxel Shader algorithm, a geometry shader's one block per triangle (``--mode shader``).

    Attributes
    ----------
    block_size : float
        Edge length of a block, in model units (> 0).
    discard : bool
        Apply the Voxel Shader's discard heuristic.
    offset_scale : float
        Fraction of each triangle's off-grid offset added to its block (0 turns it off).
    texture : bool
        Sample textures and vertex colours; False gives every block its diffuse colour.
    diffuse_color : (4,) float or None
        Linear RGBA that replaces every material's base colour.
    max_blocks : int
        Refuse to build more blocks than this.
    """

    block_size: float
    discard: bool = True
    offset_scale: float = DEFAULT_OFFSET_SCALE
    texture: bool = True
    diffuse_color: tuple[float, float, float, float] | None = None
    max_blocks: int = DEFAULT_MAX_BLOCKS

    def __post_init__(self) -> None:
        _check_blocks("ShaderOptions", self)
        check_flag("ShaderOptions", "discard", self.discard)
        if _is_bool(self.offset_scale) or not isinstance(self.offset_scale, numbers.Real) or \
                not math.isfinite(self.offset_scale):
            raise OptionError(f"{{ShaderOptions.offset_scale}} must be a finite number, not {self.offset_scale!r}",
                              fields=("ShaderOptions.offset_scale",))


@dataclass(frozen=True)
class GridOptions:
    """Exact voxelization (``--mode surface`` and ``--mode solid``).

    Attributes
    ----------
    block_size : float
    mode : str
        One of `choices.GRID_MODES`: ``surface`` (the cells the surface passes through) or ``solid`` (and the
        cells it encloses).
    color_mode : str
        One of `choices.COLOR_MODES`.
    color_source : str
        One of `choices.COLOR_SOURCES`: ``visible``, the surface seen from outside through the blocks' exposed
        faces (`voxelizers.visibility`), or ``all``, every surface inside a block.
    texture, diffuse_color, max_blocks
        As in `ShaderOptions`.
    """

    block_size: float
    mode: GridMode = "surface"
    color_mode: ColorMode = DEFAULT_COLOR_MODE
    color_source: ColorSource = DEFAULT_COLOR_SOURCE
    texture: bool = True
    diffuse_color: tuple[float, float, float, float] | None = None
    max_blocks: int = DEFAULT_MAX_BLOCKS

    def __post_init__(self) -> None:
        _check_blocks("GridOptions", self)
        if self.mode == "shader":
            raise OptionError("{GridOptions.mode} is 'surface' or 'solid', not 'shader' (the Voxel Shader algorithm "
                              "takes ShaderOptions)", fields=("GridOptions.mode",))
        check_choice("GridOptions", "mode", self.mode, GRID_MODES)
        check_choice("GridOptions", "color_mode", self.color_mode, COLOR_MODES)
        check_choice("GridOptions", "color_source", self.color_source, COLOR_SOURCES)


@dataclass(frozen=True)
class MeshOptions:
    """How blocks become triangles (`api.build_mesh`).

    Attributes
    ----------
    mesh : str or None
        One of `choices.MESHERS` (``cubes``, ``culled``, ``greedy``); None: ``greedy`` for one block per cell,
        ``cubes`` for the shader mode's blocks.
    watertight : bool
        A closed, oriented 2-manifold instead (culled faces with shared vertices, colour per triangle).
    """

    mesh: Mesher | None = None
    watertight: bool = False

    def __post_init__(self) -> None:
        if self.mesh is not None:
            check_choice("MeshOptions", "mesh", self.mesh, MESHERS)
        check_flag("MeshOptions", "watertight", self.watertight)
        if self.watertight and self.mesh not in (None, "culled"):
            raise OptionError(f"{{MeshOptions.watertight}} builds culled faces with shared vertices, not {self.mesh} "
                              "(merged rectangles would leave T-junctions); leave {MeshOptions.mesh} None",
                              fields=("MeshOptions.watertight", "MeshOptions.mesh"))


@dataclass(frozen=True)
class PaletteOptions:
    """Fewer or given block colours (`api.apply_palette`); both None: the colours as they are.

    Attributes
    ----------
    palette : int or None
        Reduce to at most this many colours, 1..65536 (``--palette``: median cut + k-means in OKLab).
    palette_file : str or None
        Map every block to the nearest colour of this image (``--palette-file``); exclusive with `palette`.
    """

    palette: int | None = None
    palette_file: str | None = None

    def __post_init__(self) -> None:
        if self.palette is not None:
            check_count("PaletteOptions", "palette", self.palette, 1, MAX_PALETTE)
        if self.palette is not None and self.palette_file is not None:
            raise OptionError("PaletteOptions takes {palette} or {palette_file}, not both",
                              fields=("palette", "palette_file"))

    @property
    def changes_colors(self) -> bool:
        """Whether the stage does anything."""
        return self.palette is not None or self.palette_file is not None


__all__ = ["LoadOptions", "ShaderOptions", "GridOptions", "MeshOptions", "PaletteOptions", "check_choice"]
