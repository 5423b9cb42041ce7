"""glTF 2.0 writers: binary .glb and .gltf with a .bin beside it (Khronos glTF 2.0 spec).

The JSON is built from plain dicts: importing pygltflib (and dataclasses_json, marshmallow) cost 70 ms of
every conversion. Keys come in pygltflib's order with its defaults, so the bytes are what voxelize wrote
with pygltflib before (tests/oracles/gltf_pygltflib.py is the oracle).
"""

from __future__ import annotations

import copy
import json
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path, PurePath

import numpy as np

from ... import __version__
from ...colors import SRGB_BYTE_TO_LINEAR, rgba_keys, rgba_of_keys
from ...data import CubeMesh, QuadMesh
from ...errors import FormatLimitError
from ..registry import beyond_float64, register_writer

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _material(name: str, rgb: list[float]) -> dict:
    return {"pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "emissiveFactor": [0.0, 0.0, 0.0], "alphaMode": "OPAQUE", "doubleSided": False, "name": name}


#: quads (or colour rows) a streamed chunk holds: a few MB, so an attribute is never made whole
STREAM_ROWS = 1 << 18


@dataclass(frozen=True)
class _Stream:
    """An array made and written a chunk at a time: `chunks()` yields its bytes, `count` rows in all."""

    count: int
    nbytes: int
    chunks: Callable[[], Iterator[np.ndarray]]


def _slices(total: int) -> Iterator[tuple[int, int]]:
    for start in range(0, total, STREAM_ROWS):
        yield start, min(start + STREAM_ROWS, total)


def _vertex_attributes(mesh: CubeMesh | QuadMesh) -> list[tuple[str, _Stream]]:
    """A QuadMesh's NORMAL and COLOR_0 (VEC3 float32, linear light, decoded from the sRGB colours), made in
    chunks as they are written (at 2048 blocks a side, each would take about 440 MB); a CubeMesh has neither
    (its faces are flat, its colours per triangle)."""
    if not isinstance(mesh, QuadMesh):
        return []
    q = mesh.quad_count
    return [("NORMAL", _Stream(4 * q, 48 * q, lambda: (mesh.normals_of(a, b) for a, b in _slices(q)))),
            ("COLOR_0", _Stream(4 * q, 48 * q, lambda: (
                np.repeat(_SRGB_TO_LINEAR_F4[mesh.quad_colors[a:b, :3]], 4, axis=0) for a, b in _slices(q))))]


def _indices(mesh: CubeMesh | QuadMesh, faces: np.ndarray | None, dtype: str) -> np.ndarray | _Stream:
    """The indices of one primitive as `dtype`: `faces` (t, 3), or all of a QuadMesh's triangles, streamed."""
    if faces is not None:
        return np.ascontiguousarray(faces.reshape(-1), dtype=dtype)
    assert isinstance(mesh, QuadMesh)  # a CubeMesh's primitives list their faces
    quads = mesh
    q, size = quads.quad_count, np.dtype(dtype).itemsize
    return _Stream(6 * q, 6 * q * size, lambda: (quads.indices_of(a, b).astype(dtype) for a, b in _slices(q)))


def _primitive_faces(mesh: CubeMesh | QuadMesh) -> list[tuple[np.ndarray | None, dict]]:
    """(triangle indices (t, 3), material) of the one primitive, with a white material so that the vertex
    colours show as they are; None: all of a QuadMesh's triangles."""
    return [(None if isinstance(mesh, QuadMesh) else mesh.indices, _material("voxels", [1.0, 1.0, 1.0]))]


def split_by_color(mesh: CubeMesh) -> tuple[CubeMesh, np.ndarray | None]:
    """A watertight mesh's colours per triangle as glTF can hold them, per vertex: each vertex copied once per
    colour of the triangles around it (one copy where they all have one colour), so that the mesh is one
    primitive with one material. The mesh's own vertices are shared only within a colour: a reader that
    merges vertices by position (Blender's import option "Merge Vertices") gets the closed surface back.

    Returns
    -------
    mesh : CubeMesh
        Without face colours; vertices in order of (vertex, packed colour).
    colors : (v, 4) uint8 or None
        sRGB RGBA of each vertex (None: the mesh had no colours per triangle).
    """
    if mesh.face_colors is None:
        return mesh, None
    corner_color = np.repeat(rgba_keys(mesh.face_colors).astype(np.int64), 3)
    pairs = mesh.indices.reshape(-1).astype(np.int64) << 32 | corner_color
    unique, inverse = np.unique(pairs, return_inverse=True)
    vertex = (unique >> 32).astype(np.int64)
    colors = rgba_of_keys((unique & 0xFFFFFFFF).astype(np.uint64))
    split = replace(mesh, positions=mesh.positions[vertex], indices=inverse.reshape(-1, 3).astype(np.uint32),
                    face_colors=None)
    return split, colors


def _document(mesh: CubeMesh | QuadMesh, bin_uri: str | None, metadata: dict | None) -> tuple[dict, list[bytes | memoryview | _Stream], int]:
    """The glTF document for `mesh`, its binary buffer as chunks (joining would copy it), and the buffer's size.

    One mesh of one primitive: POSITION, then `_vertex_attributes` (a watertight mesh's colours per triangle
    become COLOR_0, `split_by_color`), and indices (uint16 when they fit, else uint32).
    """
    mesh, corner_colors = split_by_color(mesh) if isinstance(mesh, CubeMesh) else (mesh, None)
    n_vertices = len(mesh.positions)
    index_type, index_dtype = (_USHORT, "<u2") if n_vertices < 65535 else (_UINT, "<u4")
    positions = np.ascontiguousarray(mesh.positions, dtype="<f4")
    arrays: list[tuple[np.ndarray | _Stream, int, str, int]] = [(positions, _FLOAT, "VEC3", _ARRAY_BUFFER)]
    attributes = {"POSITION": 0}
    for name, values in _vertex_attributes(mesh):
        attributes[name] = len(arrays)
        arrays.append((values, _FLOAT, "VEC3", _ARRAY_BUFFER))
    if corner_colors is not None:
        attributes["COLOR_0"] = len(arrays)
        arrays.append((np.ascontiguousarray(_SRGB_TO_LINEAR_F4[corner_colors[:, :3]]), _FLOAT, "VEC3", _ARRAY_BUFFER))
    primitives: list[dict] = []
    materials: list[dict] = []
    for faces, material in _primitive_faces(mesh):
        primitives.append({"attributes": dict(attributes), "indices": len(arrays), "mode": 4,
                           "material": len(materials)})
        materials.append(material)
        arrays.append((_indices(mesh, faces, index_dtype), index_type, "SCALAR", _ELEMENT_ARRAY_BUFFER))
    chunks: list[bytes | memoryview | _Stream] = []
    size = 0
    views, accessors = [], []
    for i, (arr, component, kind, target) in enumerate(arrays):
        padding = b"\0" * (-size % 4)
        chunks.append(padding)
        size += len(padding)
        views.append({"buffer": 0, "byteOffset": size, "byteLength": arr.nbytes, "target": target})
        chunks.append(arr if isinstance(arr, _Stream) else arr.data.cast("B"))
        size += arr.nbytes
        accessor = {"bufferView": i, "byteOffset": 0, "componentType": component, "normalized": False,
                    "count": arr.count if isinstance(arr, _Stream) else len(arr), "type": kind}
        if i == 0:  # per column: an axis-0 reduction of millions of rows is several times slower
            assert isinstance(arr, np.ndarray)  # the positions
            accessor["max"] = [float(arr[:, a].max()) for a in range(3)]
            accessor["min"] = [float(arr[:, a].min()) for a in range(3)]
        accessors.append(accessor)
    padding = b"\0" * (-size % 4)
    chunks.append(padding)
    size += len(padding)
    doc = {
        "accessors": accessors,
        "asset": {"extras": copy.deepcopy(metadata) if metadata else None, "generator": f"voxelize {__version__}",
                  "version": "2.0"},
        "bufferViews": views,
        "buffers": [{"uri": bin_uri, "byteLength": size}],
        "materials": materials,
        "meshes": [{"primitives": primitives, "name": "voxels"}],
        "nodes": [{"mesh": 0, "name": "voxels", **_node_frame(mesh)}],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
    }
    return doc, chunks, size


def _node_frame(mesh: CubeMesh | QuadMesh) -> dict:
    """The node's translation and scale for a mesh in a local frame (`CubeMesh.offset`): glTF keeps them in
    float64 JSON, so far-away and extreme-sized models stay exact; none for a mesh in model space."""
    if not mesh.framed:
        return {}
    frame = [*mesh.offset, mesh.scale]
    if not all(np.isfinite(frame)) or not 0 < mesh.scale < np.inf:
        raise beyond_float64()
    return {"scale": [mesh.scale] * 3, "translation": list(mesh.offset)}


def _flatten(chunks: list) -> Iterator[bytes | memoryview]:
    """The bytes of `chunks` in order, streams made a chunk at a time."""
    for chunk in chunks:
        if isinstance(chunk, _Stream):
            for part in chunk.chunks():
                yield np.ascontiguousarray(part).data.cast("B")
        else:
            yield chunk


def _drop_empty(values: dict) -> dict:
    """Remove keys whose value is None or empty, in nested dicts and in dicts inside lists (a dict emptied
    this way stays): what pygltflib did before writing, so metadata such as ``"missing": []`` is left out."""
    for key, value in list(values.items()):
        if value is None or (hasattr(value, "__iter__") and len(value) == 0):
            del values[key]
        elif isinstance(value, dict):
            _drop_empty(value)
        elif isinstance(value, list):
            for item in value:
                if isinstance(item, dict):
                    _drop_empty(item)
    return values


def _json_bytes(doc: dict) -> bytes:
    return json.dumps(_drop_empty(doc), separators=(",", ":"), allow_nan=False).encode("utf-8")


def check_glb_length(length: int) -> None:
    """GLB stores its length in 32 bits: refuse (with what to do) a file of 4 GiB or more."""
    if length >= 2**32:
        raise FormatLimitError(f"the GLB would be {length / 2**30:.1f} GiB, over the format's 4 GiB limit; "
                               "use a larger --block-size, or --format ply")


def write_glb(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None) -> dict[str, Iterator[bytes | memoryview]]:
    """Encode `mesh` as one .glb file: 12-byte header, JSON chunk, BIN chunk, each 4-byte aligned.

    The BIN chunk is streamed (`_flatten`): its large arrays are made while the file is written.
    """
    doc, blob, blob_size = _document(mesh, None, metadata)
    body = _json_bytes(doc)
    body += b" " * (-len(body) % 4)
    length = 12 + 8 + len(body) + 8 + blob_size
    check_glb_length(length)
    head = [struct.pack("<4sII", b"glTF", 2, length), struct.pack("<I4s", len(body), b"JSON"), body,
            struct.pack("<I4s", blob_size, b"BIN\x00")]
    return {name: _flatten(head + blob)}


def write_gltf(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None) -> dict[str, list[bytes] | Iterator[bytes | memoryview]]:
    """Encode `mesh` as a .gltf JSON file plus a .bin buffer named after it (streamed, as for .glb)."""
    bin_name = PurePath(name).with_suffix(".bin").name
    doc, blob, _ = _document(mesh, bin_name, metadata)
    return {name: [_json_bytes(doc)], bin_name: _flatten(blob)}


def _extras(doc) -> dict | None:
    extras = doc.get("asset", {}).get("extras") if isinstance(doc, dict) else None
    return extras if isinstance(extras, dict) else None


def read_glb_metadata(path: Path) -> dict | None:
    """The ``asset.extras`` that `write_glb` recorded, from the JSON chunk alone (the mesh is not decoded)."""
    with open(path, "rb") as fh:
        head = fh.read(20)
        if len(head) < 20 or head[:4] != b"glTF":
            return None
        length, kind = struct.unpack("<I4s", head[12:20])
        if kind != b"JSON" or length > 1 << 26:
            return None
        return _extras(json.loads(fh.read(length)))


def read_gltf_metadata(path: Path) -> dict | None:
    """The ``asset.extras`` that `write_gltf` recorded."""
    with open(path, "rb") as fh:
        return _extras(json.loads(fh.read(1 << 26)))


register_writer("glb", ".glb", write_glb, read_metadata=read_glb_metadata)
register_writer("gltf", ".gltf", write_gltf, read_metadata=read_gltf_metadata)
