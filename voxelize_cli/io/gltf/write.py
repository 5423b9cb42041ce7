"""glTF 2.0 writers: binary .glb and .gltf with a .bin beside it (Khronos glTF 2.0 spec), core glTF only:
the mesh laid out by `layout` (shared vertices, no normals, primitives of uint16 indices), positions as
float32, colours as normalized unsigned shorts.

The JSON is built from plain dicts (importing pygltflib, and dataclasses_json and marshmallow with it, cost
70 ms of every conversion), keys in pygltflib's order with its defaults.
"""

from __future__ import annotations

import copy
import json
import struct
from pathlib import Path, PurePath

import numpy as np

from ... import __version__
from ...colors import SRGB_BYTE_TO_LINEAR
from ...data import CubeMesh, QuadMesh
from ...errors import FormatLimitError
from ..registry import beyond_float64, register_writer
from .layout import layout

_FLOAT, _USHORT = 5126, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: (256,) float32: the linear value of each sRGB byte, as a material's base colour holds it
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
#: (256,) uint16: the same as a normalized unsigned short (value / 65535). Every sRGB byte comes back from it
#: exactly (the nearest sRGB byte of value / 65535 is the byte, with 0.023 of a step to spare); a normalized
#: unsigned byte would merge 73 of the 256, the darkest, into their neighbours.
_SRGB_TO_LINEAR_U16 = np.round(SRGB_BYTE_TO_LINEAR * 65535).astype("<u2")


def _material(name: str, rgb: list[float]) -> dict:
    return {"pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "emissiveFactor": [0.0, 0.0, 0.0], "alphaMode": "OPAQUE", "doubleSided": False, "name": name}


def _color_rows(colors: np.ndarray) -> np.ndarray:
    """COLOR_0 as normalized unsigned shorts (`_SRGB_TO_LINEAR_U16`): (v, 4) rows of 8 bytes (an attribute's
    rows are 4-byte aligned), the fourth short unused."""
    rows = np.zeros((len(colors), 4), "<u2")
    rows[:, :3] = _SRGB_TO_LINEAR_U16[colors[:, :3]]
    return rows


def _document(mesh: CubeMesh | QuadMesh, bin_uri: str | None, metadata: dict | None) -> tuple[dict, list[memoryview], int]:
    """The glTF document for `mesh`, its binary buffer as chunks (joining would copy it), and the buffer's size.

    One mesh whose primitives are the pieces of `layout.layout`: POSITION (float32), COLOR_0 when the vertices
    have more than one colour (else that colour is the material's, as COLOR_0 would have given it), and
    uint16 indices; one material, white unless it holds the one colour.
    """
    shape = layout(mesh)
    rgb = [1.0, 1.0, 1.0] if shape.color is None else [float(c) for c in _SRGB_TO_LINEAR_F4[shape.color[:3]]]
    chunks: list[memoryview] = []
    views: list[dict] = []
    accessors: list[dict] = []
    size = 0

    def add(data: np.ndarray, component: int, kind: str, target: int, *, stride: int | None = None,
            normalized: bool = False) -> int:
        """Append `data` as a buffer view and an accessor of its rows; the accessor's index."""
        nonlocal size
        chunks.append(memoryview(b"\0" * (-size % 4)))
        size += len(chunks[-1])
        view = {"buffer": 0, "byteOffset": size, "byteLength": data.nbytes, "target": target}
        if stride is not None:
            view["byteStride"] = stride
        views.append(view)
        chunks.append(np.ascontiguousarray(data).data.cast("B"))
        size += data.nbytes
        accessor = {"bufferView": len(views) - 1, "byteOffset": 0, "componentType": component,
                    "normalized": normalized, "count": len(data), "type": kind}
        if kind == "VEC3" and component == _FLOAT:  # POSITION: per column (an axis-0 reduction is slower)
            accessor["max"] = [float(data[:, a].max()) for a in range(3)]
            accessor["min"] = [float(data[:, a].min()) for a in range(3)]
        accessors.append(accessor)
        return len(accessors) - 1

    primitives = []
    for piece in shape.pieces:
        attributes = {"POSITION": add(piece.positions.astype("<f4", copy=False), _FLOAT, "VEC3", _ARRAY_BUFFER)}
        if piece.colors is not None:
            attributes["COLOR_0"] = add(_color_rows(piece.colors), _USHORT, "VEC3", _ARRAY_BUFFER, stride=8,
                                        normalized=True)
        indices = add(piece.triangles.astype("<u2", copy=False).reshape(-1), _USHORT, "SCALAR",
                      _ELEMENT_ARRAY_BUFFER)
        primitives.append({"attributes": attributes, "indices": indices, "mode": 4, "material": 0})
    chunks.append(memoryview(b"\0" * (-size % 4)))
    size += len(chunks[-1])
    doc = {
        "accessors": accessors,
        "asset": {"extras": copy.deepcopy(metadata) if metadata else None, "generator": f"voxelize {__version__}",
                  "version": "2.0"},
        "bufferViews": views,
        "buffers": [{"uri": bin_uri, "byteLength": size}],
        "materials": [_material("voxels", rgb)],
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


def write_glb(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as one .glb file: 12-byte header, JSON chunk, BIN chunk, each 4-byte aligned."""
    doc, blob, blob_size = _document(mesh, None, metadata)
    body = _json_bytes(doc)
    body += b" " * (-len(body) % 4)
    length = 12 + 8 + len(body) + 8 + blob_size
    check_glb_length(length)
    head = [struct.pack("<4sII", b"glTF", 2, length), struct.pack("<I4s", len(body), b"JSON"), body,
            struct.pack("<I4s", blob_size, b"BIN\x00")]
    return {name: [*head, *blob]}


def write_gltf(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as a .gltf JSON file plus a .bin buffer named after it."""
    bin_name = PurePath(name).with_suffix(".bin").name
    doc, blob, _ = _document(mesh, bin_name, metadata)
    return {name: [_json_bytes(doc)], bin_name: list(blob)}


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
