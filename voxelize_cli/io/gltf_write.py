"""glTF 2.0 writers: binary .glb and .gltf with a .bin beside it (Khronos glTF 2.0 spec).

The JSON is built from plain dicts: importing pygltflib (and dataclasses_json, marshmallow) cost 70 ms of
every conversion. Keys come in pygltflib's order with its defaults, so the bytes are what voxelize wrote
with pygltflib before (tests/oracles/gltf_pygltflib.py is the oracle).
"""

from __future__ import annotations

import copy
import json
import struct
from pathlib import PurePath

import numpy as np

from .. import __version__
from ..colors import SRGB_BYTE_TO_LINEAR
from ..errors import FormatLimitError
from ..types import CubeMesh
from . import register_writer

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _material(name: str, rgb: list[float]) -> dict:
    return {"pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "emissiveFactor": [0.0, 0.0, 0.0], "alphaMode": "OPAQUE", "doubleSided": False, "name": name}


def _primitive_faces(mesh: CubeMesh) -> list[tuple[np.ndarray, dict]]:
    """(triangle indices (t, 3), material) per primitive.

    Vertex colours: one primitive with a white material, so the colours show as they are.
    Colours per triangle: one primitive per distinct colour (in packed-RGBA order), sharing the
    vertices, each with that colour (linear) as its base colour.
    """
    if mesh.face_colors is None:
        return [(mesh.indices, _material("voxels", [1.0, 1.0, 1.0]))]
    packed = np.ascontiguousarray(mesh.face_colors, dtype=np.uint8).view(">u4").reshape(-1)
    order = np.argsort(packed, kind="stable")
    starts = np.flatnonzero(np.r_[True, packed[order][1:] != packed[order][:-1]])
    out = []
    for start, stop in zip(starts, np.r_[starts[1:], len(order)]):
        rgba = mesh.face_colors[order[start]]
        rgb = [float(c) for c in SRGB_BYTE_TO_LINEAR[rgba[:3]]]
        out.append((mesh.indices[np.sort(order[start:stop])], _material("#" + bytes(rgba[:3]).hex(), rgb)))
    return out


def _document(mesh: CubeMesh, bin_uri: str | None) -> tuple[dict, list[bytes | memoryview]]:
    """The glTF document for `mesh` and its binary buffer, as chunks (joining would copy it).

    One mesh: POSITION, NORMAL and COLOR_0 (VEC3 float, linear light, decoded from the blocks'
    sRGB colours) when the mesh has them, and indices (uint16 when they fit, else uint32) per
    primitive (`_primitive_faces`).
    """
    n_vertices = len(mesh.positions)
    index_type, index_dtype = (_USHORT, "<u2") if n_vertices < 65535 else (_UINT, "<u4")
    positions = np.ascontiguousarray(mesh.positions, dtype="<f4")
    arrays = [(positions, _FLOAT, "VEC3", _ARRAY_BUFFER)]
    attributes = {"POSITION": 0}
    if mesh.normals is not None:
        attributes["NORMAL"] = len(arrays)
        arrays.append((np.ascontiguousarray(mesh.normals, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER))
    if mesh.colors is not None:
        attributes["COLOR_0"] = len(arrays)
        colors = _SRGB_TO_LINEAR_F4[np.ascontiguousarray(mesh.colors[:, :3])]
        arrays.append((np.ascontiguousarray(colors, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER))
    primitives, materials = [], []
    for faces, material in _primitive_faces(mesh):
        primitives.append({"attributes": dict(attributes), "indices": len(arrays), "mode": 4,
                           "material": len(materials)})
        materials.append(material)
        arrays.append((np.ascontiguousarray(faces.reshape(-1), dtype=index_dtype), index_type, "SCALAR",
                       _ELEMENT_ARRAY_BUFFER))
    chunks: list[bytes | memoryview] = []
    size = 0
    views, accessors = [], []
    for i, (arr, component, kind, target) in enumerate(arrays):
        chunks.append(b"\0" * (-size % 4))
        size += len(chunks[-1])
        views.append({"buffer": 0, "byteOffset": size, "byteLength": arr.nbytes, "target": target})
        chunks.append(memoryview(arr).cast("B"))
        size += arr.nbytes
        accessor = {"bufferView": i, "byteOffset": 0, "componentType": component, "normalized": False,
                    "count": len(arr), "type": kind}
        if i == 0:  # per column: an axis-0 reduction of millions of rows is several times slower
            accessor["max"] = [float(arr[:, a].max()) for a in range(3)]
            accessor["min"] = [float(arr[:, a].min()) for a in range(3)]
        accessors.append(accessor)
    chunks.append(b"\0" * (-size % 4))
    size += len(chunks[-1])
    doc = {
        "accessors": accessors,
        "asset": {"extras": copy.deepcopy(mesh.metadata) if mesh.metadata else None, "generator": f"voxelize {__version__}",
                  "version": "2.0"},
        "bufferViews": views,
        "buffers": [{"uri": bin_uri, "byteLength": size}],
        "materials": materials,
        "meshes": [{"primitives": primitives, "name": "voxels"}],
        "nodes": [{"mesh": 0, "name": "voxels"}],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
    }
    return doc, chunks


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


def write_glb(mesh: CubeMesh, name: str) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as one .glb file: 12-byte header, JSON chunk, BIN chunk, each 4-byte aligned."""
    doc, blob = _document(mesh, bin_uri=None)
    body = _json_bytes(doc)
    body += b" " * (-len(body) % 4)
    blob_size = sum(len(memoryview(c)) for c in blob)
    length = 12 + 8 + len(body) + 8 + blob_size
    check_glb_length(length)
    return {name: [
        struct.pack("<4sII", b"glTF", 2, length),
        struct.pack("<I4s", len(body), b"JSON"), body,
        struct.pack("<I4s", blob_size, b"BIN\x00"), *blob,
    ]}


def write_gltf(mesh: CubeMesh, name: str) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as a .gltf JSON file plus a .bin buffer named after it."""
    bin_name = PurePath(name).with_suffix(".bin").name
    doc, blob = _document(mesh, bin_uri=bin_name)
    return {name: [_json_bytes(doc)], bin_name: blob}


register_writer("glb", ".glb", write_glb)
register_writer("gltf", ".gltf", write_gltf)
