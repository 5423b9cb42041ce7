"""Binary little-endian PLY writer: positions, normals and sRGB colour bytes per vertex, or colours per face."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..data import Mesh
from .registry import register_writer, world_positions

_POSITION = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_POSITION_DOUBLE = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
_NORMAL = [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
_RGB = [("red", "u1"), ("green", "u1"), ("blue", "u1")]
_PLY_TYPES = {"<f4": "float", "<f8": "double", "u1": "uchar"}


def write_ply(mesh: Mesh, name: str, metadata: dict | None = None) -> dict[str, list]:
    """Encode `mesh` as binary PLY; colours (per vertex or per face) are sRGB bytes, as shown."""
    # A mesh in a local frame (far from the origin, or extreme sizes) is written in model space as doubles:
    # PLY has no transform, and float32 would lose it.
    positions = world_positions(mesh) if mesh.framed else mesh.positions
    normals, colors = mesh.vertex_normals(), mesh.vertex_colors()
    face_colors = mesh.triangle_colors() if colors is None else None  # per vertex where the vertices have them
    vertex_fields = ((_POSITION_DOUBLE if mesh.framed else _POSITION) + (_NORMAL if normals is not None else [])
                     + (_RGB if colors is not None else []))
    vertices = np.empty(len(mesh.positions), dtype=np.dtype(vertex_fields))
    for i, axis in enumerate("xyz"):
        vertices[axis] = positions[:, i]
        if normals is not None:
            vertices["n" + axis] = normals[:, i]
    face_fields = [("n", "u1"), ("vertex_indices", "<u4", (3,))] + (_RGB if face_colors is not None else [])
    faces = np.empty(len(mesh.indices), dtype=np.dtype(face_fields))
    faces["n"] = 3
    faces["vertex_indices"] = mesh.indices
    for i, (channel, _) in enumerate(_RGB):
        if colors is not None:
            vertices[channel] = colors[:, i]
        if face_colors is not None:
            faces[channel] = face_colors[:, i]
    header = "\n".join([
        "ply",
        "format binary_little_endian 1.0",
        f"comment made by voxelize {__version__}",
        *([f"{_METADATA_TAG}{json.dumps(metadata, sort_keys=True, separators=(',', ':'))}"]
          if metadata else []),
        f"element vertex {len(vertices)}",
        *(f"property {_PLY_TYPES[t]} {p}" for p, t in vertex_fields),
        f"element face {len(faces)}",
        "property list uchar uint vertex_indices",
        *(f"property {_PLY_TYPES[str(t)]} {p}" for p, t, *_ in face_fields[2:]),
        "end_header",
        "",
    ]).encode("ascii")
    return {name: [header, vertices.data.cast("B"), faces.data.cast("B")]}


_METADATA_TAG = "comment voxelize-metadata "


def read_ply_metadata(path: Path) -> dict | None:
    """The metadata comment that `write_ply` put in the header."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    if not head.startswith(b"ply"):
        return None
    for line in head.split(b"end_header", 1)[0].decode("ascii", "replace").splitlines():
        if line.startswith(_METADATA_TAG):
            return json.loads(line[len(_METADATA_TAG):])
    return None


register_writer("ply", ".ply", write_ply, read_metadata=read_ply_metadata)
