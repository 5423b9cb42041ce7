"""Binary little-endian PLY writer (positions, normals, sRGB colour bytes per vertex)."""

from __future__ import annotations

import numpy as np

from .. import __version__
from ..types import CubeMesh
from . import register_writer

_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                    ("red", "u1"), ("green", "u1"), ("blue", "u1")])
_FACE = np.dtype([("n", "u1"), ("vertex_indices", "<u4", (3,))])


def write_ply(mesh: CubeMesh, name: str) -> dict[str, list]:
    """Encode `mesh` as binary PLY; colours are stored as they are shown (sRGB bytes)."""
    vertices = np.empty(len(mesh.positions), dtype=_VERTEX)
    for i, axis in enumerate("xyz"):
        vertices[axis] = mesh.positions[:, i]
        vertices["n" + axis] = mesh.normals[:, i]
    for i, channel in enumerate(("red", "green", "blue")):
        vertices[channel] = mesh.colors[:, i]
    faces = np.empty(len(mesh.indices), dtype=_FACE)
    faces["n"] = 3
    faces["vertex_indices"] = mesh.indices
    header = "\n".join([
        "ply",
        "format binary_little_endian 1.0",
        f"comment made by voxelize {__version__}",
        f"element vertex {len(vertices)}",
        *(f"property float {p}" for p in ("x", "y", "z", "nx", "ny", "nz")),
        *(f"property uchar {p}" for p in ("red", "green", "blue")),
        f"element face {len(faces)}",
        "property list uchar uint vertex_indices",
        "end_header",
        "",
    ]).encode("ascii")
    return {name: [header, memoryview(vertices).cast("B"), memoryview(faces).cast("B")]}


register_writer("ply", ".ply", write_ply)
