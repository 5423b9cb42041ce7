"""Binary little-endian PLY writer: positions, normals and sRGB colour bytes per vertex, or colours per face."""

from __future__ import annotations

import json

import numpy as np

from .. import __version__
from ..types import CubeMesh
from . import register_writer

_POSITION = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_NORMAL = [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
_RGB = [("red", "u1"), ("green", "u1"), ("blue", "u1")]
_PLY_TYPES = {"<f4": "float", "u1": "uchar"}


def write_ply(mesh: CubeMesh, name: str) -> dict[str, list]:
    """Encode `mesh` as binary PLY; colours (per vertex or per face) are sRGB bytes, as shown."""
    vertex_fields = _POSITION + (_NORMAL if mesh.normals is not None else []) + (_RGB if mesh.colors is not None else [])
    vertices = np.empty(len(mesh.positions), dtype=np.dtype(vertex_fields))
    for i, axis in enumerate("xyz"):
        vertices[axis] = mesh.positions[:, i]
        if mesh.normals is not None:
            vertices["n" + axis] = mesh.normals[:, i]
    face_fields = [("n", "u1"), ("vertex_indices", "<u4", (3,))] + (_RGB if mesh.face_colors is not None else [])
    faces = np.empty(len(mesh.indices), dtype=np.dtype(face_fields))
    faces["n"] = 3
    faces["vertex_indices"] = mesh.indices
    for i, (channel, _) in enumerate(_RGB):
        if mesh.colors is not None:
            vertices[channel] = mesh.colors[:, i]
        if mesh.face_colors is not None:
            faces[channel] = mesh.face_colors[:, i]
    header = "\n".join([
        "ply",
        "format binary_little_endian 1.0",
        f"comment made by voxelize {__version__}",
        *([f"comment voxelize-metadata {json.dumps(mesh.metadata, sort_keys=True, separators=(',', ':'))}"]
          if mesh.metadata else []),
        f"element vertex {len(vertices)}",
        *(f"property {_PLY_TYPES[t]} {p}" for p, t in vertex_fields),
        f"element face {len(faces)}",
        "property list uchar uint vertex_indices",
        *(f"property {_PLY_TYPES[t]} {p}" for p, t in face_fields[2:]),
        "end_header",
        "",
    ]).encode("ascii")
    return {name: [header, memoryview(vertices).cast("B"), memoryview(faces).cast("B")]}


register_writer("ply", ".ply", write_ply)
