"""glTF 2.0 writers: binary .glb and .gltf with a .bin beside it (Khronos glTF 2.0 spec)."""

from __future__ import annotations

import struct
from pathlib import PurePath

import numpy as np
import pygltflib as g

from .. import __version__
from ..colors import SRGB_BYTE_TO_LINEAR
from ..errors import FormatLimitError
from ..types import CubeMesh
from . import register_writer

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _document(mesh: CubeMesh, bin_uri: str | None) -> tuple[g.GLTF2, list[bytes | memoryview]]:
    """The glTF document for `mesh` and its binary buffer, as chunks (joining would copy it).

    One mesh, one primitive: POSITION, NORMAL, COLOR_0 (VEC3 float, linear light, decoded from the
    blocks' sRGB colours) and indices (uint16 when they fit, else uint32), with a white,
    non-metallic material so the vertex colours show as they are.
    """
    colors = _SRGB_TO_LINEAR_F4[np.ascontiguousarray(mesh.colors[:, :3])]
    n_vertices = len(mesh.positions)
    index_type, index_dtype = (_USHORT, "<u2") if n_vertices < 65535 else (_UINT, "<u4")
    arrays = [
        (np.ascontiguousarray(mesh.positions, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER),
        (np.ascontiguousarray(mesh.normals, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER),
        (np.ascontiguousarray(colors, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER),
        (np.ascontiguousarray(mesh.indices.reshape(-1), dtype=index_dtype), index_type, "SCALAR", _ELEMENT_ARRAY_BUFFER),
    ]
    chunks: list[bytes | memoryview] = []
    size = 0
    views, accessors = [], []
    for i, (arr, component, kind, target) in enumerate(arrays):
        chunks.append(b"\0" * (-size % 4))
        size += len(chunks[-1])
        views.append(g.BufferView(buffer=0, byteOffset=size, byteLength=arr.nbytes, target=target))
        chunks.append(memoryview(arr).cast("B"))
        size += arr.nbytes
        accessor = g.Accessor(bufferView=i, componentType=component, count=len(arr), type=kind)
        if i == 0:
            accessor.min = [float(v) for v in arr.min(axis=0)]
            accessor.max = [float(v) for v in arr.max(axis=0)]
        accessors.append(accessor)
    chunks.append(b"\0" * (-size % 4))
    size += len(chunks[-1])
    doc = g.GLTF2(
        asset=g.Asset(version="2.0", generator=f"voxelize {__version__}"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="voxels")],
        meshes=[g.Mesh(name="voxels", primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=0, NORMAL=1, COLOR_0=2), indices=3, material=0, mode=4)])],
        materials=[g.Material(name="voxels", pbrMetallicRoughness=g.PbrMetallicRoughness(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=1.0))],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=size, uri=bin_uri)],
    )
    return doc, chunks


def _json_bytes(doc: g.GLTF2) -> bytes:
    return doc.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")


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
