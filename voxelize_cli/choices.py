"""The names and defaults the command line offers, importable without numpy (so ``--help`` and ``--version``
start fast). Each default lives here once: the option dataclasses and click read it from here.

The registries behind them (`voxelizers.VOXELIZERS`, `meshing.MESHERS`, the writers in `io`,
`preview.VIEWS`) are checked against these tuples by the tests, so ``--help`` lists exactly what works.

Each closed set is a `Literal` type (what the option fields are annotated with), and its tuple of names is
read from that type: the options check values against the same names that ``--help`` offers.
"""

from typing import Literal, get_args

#: ``--mode``: surface and solid (`options.GridOptions`), or the Voxel Shader algorithm (`options.ShaderOptions`)
Mode = Literal["surface", "solid", "shader"]
GridMode = Literal["surface", "solid"]
MODES: tuple[str, ...] = get_args(Mode)
GRID_MODES: tuple[str, ...] = get_args(GridMode)
DEFAULT_MODE: Mode = "surface"
#: ``--color-mode``: the area-weighted mean, or the colour covering the largest area
ColorMode = Literal["average", "dominant"]
COLOR_MODES: tuple[str, ...] = get_args(ColorMode)
DEFAULT_COLOR_MODE: ColorMode = "average"
#: ``--color-source``: the surface seen from outside, or every surface in the block
ColorSource = Literal["visible", "all"]
COLOR_SOURCES: tuple[str, ...] = get_args(ColorSource)
DEFAULT_COLOR_SOURCE: ColorSource = "visible"
#: ``--mesh``
Mesher = Literal["cubes", "culled", "greedy"]
MESHERS: tuple[str, ...] = get_args(Mesher)
#: ``--format``, sorted
OUTPUT_FORMATS = ("3mf", "binvox", "glb", "gltf", "npz", "obj", "ply", "stl", "vox")
#: ``--unit``: the units a 3MF model may declare (its coordinates are model units: --block-size in these)
Unit = Literal["micron", "millimeter", "centimeter", "inch", "foot", "meter"]
UNITS: tuple[str, ...] = get_args(Unit)
DEFAULT_UNIT = "millimeter"
#: the model files a folder is searched for, sorted
INPUT_EXTENSIONS = (".glb", ".gltf", ".obj", ".ply", ".stl")
#: ``--preview-view``
View = Literal["iso", "front", "side", "top"]
VIEWS: tuple[str, ...] = get_args(View)

#: blocks along the longest side when neither --resolution nor --block-size is given
DEFAULT_RESOLUTION = 64
#: the default meshers: one block per cell (surface, solid), and the Voxel Shader's overlapping blocks (shader)
DEFAULT_MESHER: Mesher = "greedy"
DEFAULT_SHADER_MESHER: Mesher = "cubes"
#: ``--max-blocks``, ``--max-triangles``, ``--max-texture-pixels``
DEFAULT_MAX_BLOCKS = 20_000_000
DEFAULT_MAX_TRIANGLES = 50_000_000
DEFAULT_MAX_TEXTURE_PIXELS = 64_000_000
#: ``--offset-scale``: the Voxel Shader's anti-z-fighting nudge
DEFAULT_OFFSET_SCALE = 0.01
#: ``--palette``: the most colours a palette may have
MAX_PALETTE = 65536

#: the preview's look (`preview.PreviewOptions`), in the command line's spellings: ``--preview-size``,
#: ``--preview-view``, ``--light-dir`` (the direction the light travels), ``--specular-color`` and
#: ``--preview-background`` (sRGB), ``--shininess`` (the Blinn exponent)
DEFAULT_PREVIEW_SIZE = (800, 800)
DEFAULT_VIEW: View = "iso"
DEFAULT_LIGHT_DIR = (-0.4, -1.0, -0.7)
DEFAULT_SPECULAR_COLOR = "#898989"
DEFAULT_SHININESS = 32.0
DEFAULT_BACKGROUND = "#2d3035"
