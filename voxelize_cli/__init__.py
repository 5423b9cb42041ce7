"""voxelize: rebuild 3D models out of coloured cubes.

The library does what the CLI does::

    from voxelize_cli import convert
    report = convert("model.obj", "model.voxel.glb", block_size=0.05)

or step by step, each stage with its own options (every other option at its default)::

    from voxelize_cli import GridOptions, build_mesh, load, save, voxelize
    mesh = load("model.obj")
    grid = voxelize(mesh, GridOptions(block_size=0.1))
    cubes = build_mesh(grid)
    save(cubes, "model.voxel.glb")

The names below are imported on first use (PEP 562), so that ``voxelize --version`` and ``--help``
start without numpy.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC = {
    "ConvertOptions": ".api", "FileReport": ".api", "build_mesh": ".api", "convert": ".api", "voxelize": ".api",
    "VoxelizeError": ".errors", "VoxelizeWarning": ".errors",
    "load": ".io", "save": ".io",
    "GridOptions": ".options", "ShaderOptions": ".options", "MeshOptions": ".options", "LoadOptions": ".options",
    "PaletteOptions": ".options", "apply_palette": ".api", "read_model": ".io",
}

__all__ = [*_PUBLIC, "__version__"]


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name], __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
