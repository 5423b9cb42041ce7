"""PLY: the reader, triangle meshes straight into numpy, binary or ASCII; anything else through trimesh.

PLY files from scanners and exporters are almost always one ``vertex`` element of scalar properties
and one ``face`` element with a single list of three indices per face. Binary ones are read here with
two ``np.frombuffer`` calls (a million triangles in a few hundredths of a second, against trimesh's
import alone taking half a second); ASCII ones with the compiled line reader
(`voxelize_cli._parsers.ascii_rows`), which gives trimesh's values: each number correctly rounded, then
to the property's type. Polygons, face colours, odd spellings and other layouts go to the trimesh reader.

The writer: binary little-endian PLY, positions, normals and sRGB colour bytes per vertex, or colours per
face.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__, _parsers
from ..colors import rgba_bytes_to_linear
from ..data import Material, Mesh, QuadMesh, SourceMesh
from ..errors import ParseError
from ..gather import in_row_ranges
from .companions import ModelFiles
from .registry import register_reader, register_writer, world_positions
from .trimesh_read import read_with_trimesh

_SCALARS = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_MAX_HEADER = 1 << 16


def _parse_header(data: bytes):
    """(byte order '<' or '>', or 'ascii'; header length; elements) for a PLY, or None when it is odd.

    Elements are (name, count, [(property name, dtype string) or (name, (count dtype, item dtype))]).
    """
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if not data.startswith(b"ply") or end < 0:
        return None
    newline = data.find(b"\n", end)
    if newline < 0:
        return None
    lines = data[:end].decode("ascii", "replace").splitlines()
    order = None
    elements: list = []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            order = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}.get(words[1])
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if len(words) == 3 and words[1] in _SCALARS:
                elements[-1][2].append((words[2], _SCALARS[words[1]]))
            elif len(words) == 5 and words[1] == "list" and words[2] in _SCALARS and words[3] in _SCALARS:
                elements[-1][2].append((words[4], (_SCALARS[words[2]], _SCALARS[words[3]])))
            else:
                return None
        else:
            return None
    if order is None:
        return None
    return order, newline + 1, elements


def _fast_read(data: bytes) -> SourceMesh | None:
    """The mesh of a plain triangle PLY (binary or ASCII), or None when the file needs the general reader."""
    header = _parse_header(data)
    if header is None:
        return None
    order, offset, elements = header
    if [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vertex_props), (_, n_faces, face_props) = elements
    if any(isinstance(kind, tuple) for _, kind in vertex_props) or len(face_props) != 1:
        return None
    names = [name for name, _ in vertex_props]
    if not {"x", "y", "z"} <= set(names) or len(set(names)) != len(names):
        return None
    name, kind = face_props[0]
    if name not in ("vertex_indices", "vertex_index") or not isinstance(kind, tuple):
        return None
    if kind[0][0] not in "iu" or kind[1][0] not in "iu":
        raise ParseError(f"the face list's {'count' if kind[0][0] not in 'iu' else 'index'} type is a float; "
                         "PLY face lists hold integers: the file is corrupt or wrongly exported")
    if order == "ascii":
        _check_ascii_counts(data, offset, len(vertex_props), n_vertices, n_faces)
        rows = _ascii_rows(data, offset, vertex_props, n_vertices, n_faces, kind)
        if rows is None:
            return None
        vertex_rows, face_rows = rows
        vertex_type = vertex_rows.dtype
    else:
        vertex_type = np.dtype([(n, order + k) for n, k in vertex_props])
        face_type = np.dtype([("n", order + kind[0]), ("i", order + kind[1], 3)])
        need = offset + vertex_type.itemsize * n_vertices + face_type.itemsize * n_faces
        if len(data) < need:
            # a short file may also be a polygon mesh (faces of other sizes); the general reader decides
            return None
        vertex_rows = np.frombuffer(data, vertex_type, n_vertices, offset)
        face_rows = np.frombuffer(data, face_type, n_faces, offset + vertex_type.itemsize * n_vertices)
    if n_faces and not (face_rows["n"] == 3).all():
        return None  # polygons: trimesh triangulates them
    vertices = np.column_stack([vertex_rows[a].astype(np.float64) for a in "xyz"])
    faces = face_rows["i"].astype(np.int64)
    colors = None
    channels = [c for c in ("red", "green", "blue", "alpha") if c in names]
    if channels[:3] == ["red", "green", "blue"]:
        if any(vertex_type[c] != np.dtype("u1") for c in channels):
            return None  # float colours: leave the conventions to trimesh
        rgba = np.full((n_vertices, 4), 255, np.uint8)
        for i, c in enumerate(channels):
            rgba[:, i] = vertex_rows[c]
        colors = rgba_bytes_to_linear(rgba)
    return SourceMesh(vertices=vertices, faces=faces, uv=None, vertex_colors=colors,
                      face_material=np.zeros(len(faces), np.int32),
                      materials=(Material(name="", base_color=np.ones(4)),))


def _check_ascii_counts(data: bytes, offset: int, width: int, n_vertices: int, n_faces: int) -> None:
    """ParseError when the header declares more rows than the lines after it (a truncated file, or counts
    no file holds): a row is a line, so there must be a line for every vertex and face."""
    lines = data.count(b"\n", offset) + (0 if data.endswith(b"\n") or len(data) == offset else 1)
    if n_vertices + n_faces > lines:
        raise ParseError(f"the header declares {n_vertices:,} vertices and {n_faces:,} faces, but only {lines:,} "
                         "lines follow it; the file is truncated or corrupt")


def _ascii_rows(data: bytes, offset: int, vertex_props, n_vertices: int, n_faces: int, kind):
    """The vertex and face rows of an ASCII triangle PLY as structured arrays of the declared types, or None
    when a line is not plain (another count, a blank line, a number the fast reader leaves to Python)."""
    width = len(vertex_props)
    vertices = _parsers.ascii_rows(data, offset, n_vertices, width)
    faces = None if vertices is None else _parsers.ascii_rows(data, vertices[1], n_faces, 4)
    if faces is None:
        return None
    values = np.frombuffer(vertices[0], np.float64).reshape(n_vertices, width)
    corners = np.frombuffer(faces[0], np.float64).reshape(n_faces, 4)
    integer = [i for i, (_, k) in enumerate(vertex_props) if k[0] in "iu"]
    if (values[:, integer] != np.trunc(values[:, integer])).any() or (corners != np.trunc(corners)).any():
        return None  # fractions where integers belong: the general reader's conventions
    vertex_rows = np.empty(n_vertices, np.dtype([(n, k) for n, k in vertex_props]))
    for i, (name, k) in enumerate(vertex_props):
        limits = np.iinfo(k) if k[0] in "iu" else None
        if limits is not None and len(values) and (values[:, i].min() < limits.min or values[:, i].max() > limits.max):
            raise ParseError(f"a vertex's {name} is outside its declared type ({k}); the file is corrupt")
        vertex_rows[name] = values[:, i]  # a float property is rounded to its type, as trimesh casts it
    limits = np.iinfo(kind[1])
    if len(corners) and (corners[:, 1:].min() < limits.min or corners[:, 1:].max() > limits.max):
        worst = corners[:, 1:].max() if corners[:, 1:].max() > limits.max else corners[:, 1:].min()
        raise ParseError(f"a face index ({worst:.0f}) is outside its declared type ({kind[1]}); the file is corrupt")
    face_rows = np.empty(n_faces, np.dtype([("n", np.int64), ("i", np.int64, 3)]))
    face_rows["n"] = corners[:, 0]
    face_rows["i"] = corners[:, 1:]
    return vertex_rows, face_rows


def read_ply(path: Path, files: ModelFiles) -> SourceMesh:
    """Read a PLY file; vertex colours (sRGB bytes) become linear."""
    data = files.read_model()
    if not data.startswith(b"ply"):
        raise ParseError("not a PLY file (it does not start with 'ply'); check the file or its extension")
    mesh = _fast_read(data)
    return mesh if mesh is not None else read_with_trimesh(data, "ply")


_POSITION = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
_POSITION_DOUBLE = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
_NORMAL = [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
_RGB = [("red", "u1"), ("green", "u1"), ("blue", "u1")]
_PLY_TYPES = {"<f4": "float", "<f8": "double", "u1": "uchar"}


def _fill_vertices(rows: np.ndarray, positions: np.ndarray, normals: np.ndarray | None,
                   colors: np.ndarray | None) -> None:
    """Rows of the vertex table: (n, 3) positions, (n, 3) normals and (n, 4) sRGB colours (their RGB) if given."""
    for i, axis in enumerate("xyz"):
        rows[axis] = positions[:, i]
        if normals is not None:
            rows["n" + axis] = normals[:, i]
    for i, (channel, _) in enumerate(_RGB):
        if colors is not None:
            rows[channel] = colors[:, i]


def _fill_faces(rows: np.ndarray, indices: np.ndarray, colors: np.ndarray | None) -> None:
    """Rows of the face table: (t, 3) vertex indices and (t, 4) sRGB colours (their RGB) if given."""
    rows["n"] = 3
    rows["vertex_indices"] = indices
    for i, (channel, _) in enumerate(_RGB):
        if colors is not None:
            rows[channel] = colors[:, i]


def write_ply(mesh: Mesh, name: str, metadata: dict | None = None) -> dict[str, list]:
    """Encode `mesh` as binary PLY; colours (per vertex or per face) are sRGB bytes, as shown."""
    # A mesh in a local frame (far from the origin, or extreme sizes) is written in model space as doubles:
    # PLY has no transform, and float32 would lose it.
    positions = world_positions(mesh) if mesh.framed else mesh.positions
    # a QuadMesh has normals and colours per corner, made here a range of quads at a time; a CubeMesh, colours
    # per triangle
    quads = isinstance(mesh, QuadMesh)
    vertex_fields = (_POSITION_DOUBLE if mesh.framed else _POSITION) + (_NORMAL + _RGB if quads else [])
    vertices = np.empty(len(mesh.positions), dtype=np.dtype(vertex_fields))
    face_fields = [("n", "u1"), ("vertex_indices", "<u4", (3,))] + ([] if quads else _RGB)
    if isinstance(mesh, QuadMesh):
        faces = np.empty(mesh.triangle_count, dtype=np.dtype(face_fields))

        def quad_rows(lo: int, hi: int) -> None:
            _fill_vertices(vertices[4 * lo:4 * hi], positions[4 * lo:4 * hi], mesh.normals_of(lo, hi),
                           mesh.colors_of(lo, hi))
            _fill_faces(faces[2 * lo:2 * hi], mesh.indices_of(lo, hi), None)

        in_row_ranges(quad_rows, mesh.quad_count)  # the interleaved rows in ranges, on all threads
    else:
        faces = np.empty(len(mesh.indices), dtype=np.dtype(face_fields))
        face_colors = mesh.triangle_colors()
        in_row_ranges(lambda lo, hi: _fill_vertices(vertices[lo:hi], positions[lo:hi], None, None), len(vertices))
        in_row_ranges(lambda lo, hi: _fill_faces(faces[lo:hi], mesh.indices[lo:hi], face_colors[lo:hi]), len(faces))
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


register_reader("ply", (".ply",), read_ply)
register_writer("ply", ".ply", write_ply, read_metadata=read_ply_metadata)
