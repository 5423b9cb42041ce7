"""voxelize: rebuild 3D models out of coloured cubes.

The library does what the CLI does::

    from voxelize_cli import convert
    report = convert("model.obj", "model.voxel.glb", block_size=0.05)

or step by step: ``load`` -> ``voxelize`` -> ``build_mesh`` -> ``save``.
"""

__version__ = "0.1.0"

from .api import ConvertOptions, FileReport, build_mesh, convert, voxelize  # noqa: E402
from .errors import VoxelizeError, VoxelizeWarning  # noqa: E402
from .io import load, save  # noqa: E402

__all__ = [
    "ConvertOptions", "FileReport", "VoxelizeError", "VoxelizeWarning",
    "build_mesh", "convert", "load", "save", "voxelize", "__version__",
]
