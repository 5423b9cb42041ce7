"""STL: the reader (binary and ASCII), straight into numpy: one triangle per facet, three vertices of its own.

Binary: an 80-byte header, a uint32 facet count, then 50 bytes a facet (normal, three corners as
float32, a uint16 attribute); a file whose length matches its count is binary, whatever its header says
(many binary files start with "solid"). ASCII: the three numbers after every ``vertex`` keyword, read by
the compiled line reader. As trimesh reads them: no vertices are merged, facet normals and attributes
are not used (the winding gives the front), and there are no colours.

The writer: binary STL of the watertight mesh (`registry.WriterFormat.watertight`), float32 model-space
corners and unit normals; no colour and no unit (slicers take millimetres), no room for metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import __version__, _parsers
from ..data import CubeMesh, Material, SourceMesh
from ..errors import ParseError
from .companions import ModelFiles
from .registry import register_reader, register_writer, world_positions

_FACET = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _binary_corners(data: bytes) -> np.ndarray | None:
    """(3 t, 3) float64 corners of a binary STL, or None when the length does not match a binary file."""
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    if len(data) - 84 != count * _FACET.itemsize:
        return None
    return np.frombuffer(data, _FACET, count, 84)["corners"].reshape(-1, 3).astype(np.float64)


def read_stl(path: Path, files: ModelFiles) -> SourceMesh:
    """Read a binary or ASCII STL file."""
    data = files.read_model()
    corners = _binary_corners(data)
    if corners is None:
        if not data.lstrip()[:5].lower() == b"solid":
            raise ParseError("not an STL file: too short or long for its facet count, and not ASCII ('solid ...'); "
                             "it is truncated or corrupt")
        block, count = _parsers.stl_vertices(data)
        if count is None:
            raise ParseError("a 'vertex' line does not hold three numbers; the file is corrupt", line=block)
        if count % 3:
            raise ParseError(f"{count:,} vertices, not a multiple of 3: a facet is cut short; the file is corrupt")
        corners = np.frombuffer(block, np.float64).reshape(-1, 3)
    faces = np.arange(len(corners), dtype=np.int64).reshape(-1, 3)
    return SourceMesh(vertices=corners, faces=faces, uv=None, vertex_colors=None,
                      face_material=np.zeros(len(faces), np.int32),
                      materials=(Material(name="", base_color=np.ones(4)),))


def write_stl(mesh: CubeMesh, name: str, metadata: dict | None = None) -> dict[str, list]:
    """Encode `mesh` as binary STL (float32 model-space corners, unit normals; no colour)."""
    corners = world_positions(mesh)[mesh.indices]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    triangles = np.zeros(len(mesh.indices), _FACET)
    triangles["normal"] = normals
    triangles["corners"] = corners
    header = f"voxelize {__version__} watertight mesh".encode("ascii").ljust(80, b" ")
    return {name: [header, np.uint32(len(triangles)).tobytes(), triangles.data.cast("B")]}


register_reader("stl", (".stl",), read_stl)
register_writer("stl", ".stl", write_stl, takes=(CubeMesh,), watertight=True)
