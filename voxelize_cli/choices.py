"""The names and defaults the command line offers, importable without numpy (so ``--help`` and ``--version``
start fast). Each default lives here once: the option dataclasses and click read it from here.

The registries behind them (`voxelizers.VOXELIZERS`, `meshing.MESHERS`, the writers in `io`,
`preview.VIEWS`) are checked against these tuples by the tests, so ``--help`` lists exactly what works.
"""

#: ``--mode``; the first is the default
MODES = ("surface", "solid", "shader")
DEFAULT_MODE = MODES[0]
#: ``--color-mode``: the area-weighted mean, or the colour covering the largest area
COLOR_MODES = ("average", "dominant")
#: ``--color-source``; the first is the default: the surface seen from outside, or every surface in the block
COLOR_SOURCES = ("visible", "all")
#: ``--mesh``
MESHERS = ("cubes", "culled", "greedy")
#: ``--format``, sorted
OUTPUT_FORMATS = ("3mf", "binvox", "glb", "gltf", "npz", "obj", "ply", "stl", "vox")
#: ``--unit``: the units a 3MF model may declare (its coordinates are model units: --block-size in these)
UNITS = ("micron", "millimeter", "centimeter", "inch", "foot", "meter")
DEFAULT_UNIT = "millimeter"
#: the model files a folder is searched for, sorted
INPUT_EXTENSIONS = (".glb", ".gltf", ".obj", ".ply", ".stl")
#: ``--preview-view``
VIEWS = ("iso", "front", "side", "top")

#: blocks along the longest side when neither --resolution nor --block-size is given
DEFAULT_RESOLUTION = 64
#: the default meshers: one block per cell (surface, solid), and the Voxel Shader's overlapping blocks (shader)
DEFAULT_MESHER, DEFAULT_SHADER_MESHER = "greedy", "cubes"
#: ``--max-blocks``, ``--max-triangles``, ``--max-texture-pixels``
DEFAULT_MAX_BLOCKS = 20_000_000
DEFAULT_MAX_TRIANGLES = 50_000_000
DEFAULT_MAX_TEXTURE_PIXELS = 64_000_000
#: ``--offset-scale``: the Voxel Shader's anti-z-fighting nudge
DEFAULT_OFFSET_SCALE = 0.01
