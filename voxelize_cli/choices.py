"""The names the command line offers, importable without numpy (so ``--help`` and ``--version`` start fast).

The registries behind them (`voxelizers.VOXELIZERS`, `meshing.MESHERS`, the writers in `io`,
`preview.VIEWS`) are checked against these tuples by the tests, so ``--help`` lists exactly what works.
"""

#: ``--mode``; the first is the default
MODES = ("surface", "solid", "shader")
DEFAULT_MODE = MODES[0]
#: ``--color-mode``: the area-weighted mean, or the colour covering the largest area
COLOR_MODES = ("average", "dominant")
#: ``--mesh``
MESHERS = ("cubes", "culled", "greedy")
#: ``--format``, sorted
OUTPUT_FORMATS = ("binvox", "glb", "gltf", "npz", "obj", "ply", "vox")
#: the model files a folder is searched for, sorted
INPUT_EXTENSIONS = (".glb", ".gltf", ".obj", ".ply", ".stl")
#: ``--preview-view``
VIEWS = ("iso", "front", "side", "top")
