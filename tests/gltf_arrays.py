"""The tests' own reading of our glTF files, by the spec rather than by our reader: pygltflib parses the JSON,
the arrays are read with the accessor rules (byteStride, component types, normalized), the node's transform is
applied in float64, and EXT_meshopt_compression views are decoded with meshoptimizer's own decoder."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib

#: glTF componentType -> numpy dtype
COMPONENTS = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
WIDTHS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}


@dataclass
class GltfMesh:
    """The one mesh of a file, its primitives joined.

    Attributes
    ----------
    stored : (v, 3) float32 or integers
        POSITION as the file stores it.
    positions : (v, 3) float64
        The node's translation + scale x `stored`: where a reader puts the vertices.
    colors : (v, 3) uint16 or None
        COLOR_0 as normalized shorts.
    triangles : (t, 3) int64
        Into the joined vertices.
    base_color : list of float
    doc : pygltflib.GLTF2
    """

    stored: np.ndarray
    positions: np.ndarray
    colors: np.ndarray | None
    triangles: np.ndarray
    base_color: list
    doc: pygltflib.GLTF2

    def float32_positions(self) -> np.ndarray:
        """`positions` rounded to float32: what a float32 file of the mesh holds (for a mesh in model space)."""
        return self.positions.astype(np.float32)

    def corner_triangles(self) -> np.ndarray:
        """(t, 3, 3) float64 corners of each triangle, each rotated to start at its smallest corner (the
        meshopt codec may rotate a triangle) and the triangles sorted: a set to compare, whatever the order."""
        corners = self.positions[self.triangles]
        return canonical_triangles(corners)


def canonical_triangles(corners: np.ndarray) -> np.ndarray:
    """(t, 3, k) triangles' corners (any values, such as positions or positions with colours), each rotated (its
    winding kept) to start at its smallest corner, then sorted: a set to compare, whatever the order."""
    corners = np.ascontiguousarray(corners)
    t, k = len(corners), corners.shape[-1] if corners.ndim == 3 else 1
    _, ids = np.unique(corners.reshape(3 * t, k), axis=0, return_inverse=True)  # each corner's rank
    ids = ids.reshape(t, 3)
    roll = (np.argmin(ids, axis=1)[:, None] + np.arange(3)) % 3
    rolled, rolled_ids = corners.reshape(t, 3, k)[np.arange(t)[:, None], roll], ids[np.arange(t)[:, None], roll]
    return rolled[np.lexsort(rolled_ids.T[::-1])]


def gltf_mesh(path: Path) -> GltfMesh:
    path = Path(path)
    doc = pygltflib.GLTF2().load(str(path))
    blob = doc.binary_blob()
    if blob is None:
        blob = (path.parent / doc.buffers[0].uri).read_bytes()
    parts = [_primitive(doc, blob, prim) for prim in doc.meshes[0].primitives]
    offsets = np.cumsum([0] + [len(p) for p, _, _ in parts])
    stored = np.concatenate([p for p, _, _ in parts])
    colors = None if parts[0][1] is None else np.concatenate([c for _, c, _ in parts])
    triangles = np.concatenate([t.astype(np.int64) + offset for (_, _, t), offset in zip(parts, offsets)])
    node = doc.nodes[0]
    scale = np.asarray(node.scale if node.scale is not None else [1.0] * 3, np.float64)
    translation = np.asarray(node.translation if node.translation is not None else [0.0] * 3, np.float64)
    positions = translation + scale * stored.astype(np.float64)
    material = doc.materials[doc.meshes[0].primitives[0].material].pbrMetallicRoughness.baseColorFactor
    return GltfMesh(stored, positions, colors, triangles, material, doc)


def _view_bytes(doc, blob: bytes, index: int) -> bytes:
    """A buffer view's bytes, decoded when it is EXT_meshopt_compression's."""
    view = doc.bufferViews[index]
    ext = (view.extensions or {}).get("EXT_meshopt_compression")
    if ext is None:
        assert view.buffer == 0
        return blob[view.byteOffset or 0:(view.byteOffset or 0) + view.byteLength]
    import meshoptimizer

    data = blob[ext.get("byteOffset", 0):ext.get("byteOffset", 0) + ext["byteLength"]]
    count, stride = ext["count"], ext["byteStride"]
    assert count * stride == view.byteLength and doc.buffers[view.buffer].uri is None
    if ext["mode"] == "ATTRIBUTES":
        assert ext.get("filter", "NONE") == "NONE" and data[0] == 0xA0  # the vertex codec's version 0
        out = meshoptimizer.decode_vertex_buffer(count, stride, data)
        return np.ascontiguousarray(out).view(np.uint8).tobytes()[:count * stride]
    assert ext["mode"] == "TRIANGLES" and data[0] == 0xE1  # the index codec's version 1
    out = meshoptimizer.decode_index_buffer(count, stride, data)
    return np.ascontiguousarray(out).view(np.uint8).tobytes()[:count * stride]


def _read(doc, blob: bytes, index: int) -> np.ndarray:
    acc = doc.accessors[index]
    view = doc.bufferViews[acc.bufferView]
    dtype, width = np.dtype(COMPONENTS[acc.componentType]), WIDTHS[acc.type]
    stride = view.byteStride or width * dtype.itemsize
    data = _view_bytes(doc, blob, acc.bufferView)
    rows = np.frombuffer(data, np.uint8, count=stride * acc.count, offset=acc.byteOffset or 0)
    return rows.reshape(acc.count, stride)[:, :width * dtype.itemsize].copy().view(dtype)


def _primitive(doc, blob: bytes, prim) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    positions = _read(doc, blob, prim.attributes.POSITION)
    acc = doc.accessors[prim.attributes.POSITION]
    np.testing.assert_array_equal(acc.min, positions.min(axis=0))  # the bounds a reader trusts
    np.testing.assert_array_equal(acc.max, positions.max(axis=0))
    colors = None if prim.attributes.COLOR_0 is None else _read(doc, blob, prim.attributes.COLOR_0)
    assert doc.accessors[prim.indices].componentType == 5123  # uint16, always
    return positions, colors, _read(doc, blob, prim.indices).reshape(-1, 3)
