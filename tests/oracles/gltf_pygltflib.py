"""The glTF writers as voxelize had them, built on pygltflib, kept as a test oracle.

The code of voxelize_cli/io/gltf_write.py at 050c920 with absolute imports and without registration;
the tests check that today's writer (plain dicts and json, no pygltflib import) writes the same bytes.
"""

from __future__ import annotations

import struct
from pathlib import PurePath

import numpy as np
import pygltflib as g

from voxelize_cli import __version__
from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
from voxelize_cli.data import CubeMesh
from voxelize_cli.errors import FormatLimitError

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _material(name: str, rgb: list[float]) -> g.Material:
    return g.Material(name=name, pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorFactor=[*rgb, 1.0], metallicFactor=0.0, roughnessFactor=1.0))


def _primitive_faces(mesh: CubeMesh) -> list[tuple[np.ndarray, g.Material]]:
    """(triangle indices (t, 3), material) per primitive.

    Vertex colours: one primitive with a white material, so the colours show as they are.
    Colours per triangle: one primitive per distinct colour (in packed-RGBA order), sharing the
    vertices, each with that colour (linear) as its base colour.
    """
    face_colors = getattr(mesh, "face_colors", None)  # a QuadMesh has colours per vertex only
    if face_colors is None:
        return [(mesh.indices, _material("voxels", [1.0, 1.0, 1.0]))]
    packed = np.ascontiguousarray(face_colors, dtype=np.uint8).view(">u4").reshape(-1)
    order = np.argsort(packed, kind="stable")
    starts = np.flatnonzero(np.r_[True, packed[order][1:] != packed[order][:-1]])
    out = []
    for start, stop in zip(starts, np.r_[starts[1:], len(order)]):
        rgba = face_colors[order[start]]
        rgb = [float(c) for c in SRGB_BYTE_TO_LINEAR[rgba[:3]]]
        out.append((mesh.indices[np.sort(order[start:stop])], _material("#" + bytes(rgba[:3]).hex(), rgb)))
    return out


def _document(mesh: CubeMesh, bin_uri: str | None, metadata: dict | None) -> tuple[g.GLTF2, list[bytes | memoryview]]:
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
    normals, vertex_colors = getattr(mesh, "normals", None), getattr(mesh, "colors", None)  # a QuadMesh's
    if normals is not None:
        attributes["NORMAL"] = len(arrays)
        arrays.append((np.ascontiguousarray(normals, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER))
    if vertex_colors is not None:
        attributes["COLOR_0"] = len(arrays)
        colors = _SRGB_TO_LINEAR_F4[np.ascontiguousarray(vertex_colors[:, :3])]
        arrays.append((np.ascontiguousarray(colors, dtype="<f4"), _FLOAT, "VEC3", _ARRAY_BUFFER))
    primitives, materials = [], []
    for faces, material in _primitive_faces(mesh):
        primitives.append(g.Primitive(attributes=g.Attributes(**attributes), indices=len(arrays),
                                      material=len(materials), mode=4))
        materials.append(material)
        arrays.append((np.ascontiguousarray(faces.reshape(-1), dtype=index_dtype), index_type, "SCALAR",
                       _ELEMENT_ARRAY_BUFFER))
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
        asset=g.Asset(version="2.0", generator=f"voxelize {__version__}",
                      extras=dict(metadata) if metadata else None),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="voxels")],
        meshes=[g.Mesh(name="voxels", primitives=primitives)],
        materials=materials,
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


def write_glb(mesh: CubeMesh, name: str, metadata: dict | None = None) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as one .glb file: 12-byte header, JSON chunk, BIN chunk, each 4-byte aligned."""
    doc, blob = _document(mesh, None, metadata)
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


def write_gltf(mesh: CubeMesh, name: str, metadata: dict | None = None) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as a .gltf JSON file plus a .bin buffer named after it."""
    bin_name = PurePath(name).with_suffix(".bin").name
    doc, blob = _document(mesh, bin_name, metadata)
    return {name: [_json_bytes(doc)], bin_name: blob}

