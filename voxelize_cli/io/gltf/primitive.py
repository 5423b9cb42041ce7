"""A glTF primitive's vertex attributes and triangles: read from its accessors, or from its Draco bitstream when
KHR_draco_mesh_compression compresses it (the extension object of the primitive says so, whatever the file's
extension lists say)."""

from __future__ import annotations

import numpy as np

from ...errors import ParseError
from .document import Document, checked_index, checked_object


class PrimitiveSource:
    """Where a primitive's attributes come from.

    Attributes
    ----------
    attrs : dict
        The primitive's ``attributes``: name -> accessor index.
    """

    def __init__(self, gltf: Document, prim: dict):
        self.gltf, self.prim = gltf, prim
        self.attrs = checked_object(prim.get("attributes", {}), "a primitive's attributes")
        extensions = checked_object(prim.get("extensions", {}), "a primitive's extensions")
        self.draco = None
        self.draco_ids: dict = {}
        if "KHR_draco_mesh_compression" in extensions:
            ext = checked_object(extensions["KHR_draco_mesh_compression"], "a primitive's KHR_draco_mesh_compression")
            self.draco_ids = checked_object(ext.get("attributes", {}), "KHR_draco_mesh_compression.attributes")
            data, start, length, _ = gltf.view_bytes(checked_index(ext.get("bufferView"),
                                                                   "KHR_draco_mesh_compression.bufferView"))
            from .draco import DracoPrimitive

            self.draco = DracoPrimitive(data[start:start + length], "a primitive")

    def read(self, name: str) -> np.ndarray:
        """(n, k) float64 values of attribute `name` (normalized integers in [0, 1] or [-1, 1])."""
        index = self.attrs[name]
        if self.draco is not None and name in self.draco_ids:
            # (the decoded count is the bitstream's: the reader checks that the attributes agree)
            return self.draco.attribute(self.draco_ids[name], self.gltf.get("accessors", index), name)
        return self.gltf.accessor(index).astype(np.float64)

    def faces(self, n_vertices: int) -> np.ndarray | None:
        """(t, 3) int64 triangles into the `n_vertices` vertices, or None for points and lines."""
        if self.draco is None:
            return primitive_faces(self.gltf, self.prim, n_vertices)
        if self.prim.get("mode", 4) not in (4, 5):
            raise ParseError("a Draco-compressed primitive must be of triangles (mode 4 or 5); the file is corrupt")
        faces = self.draco.triangles
        if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
            raise ParseError(f"a Draco primitive's triangle names vertex {int(faces.max())} of {n_vertices}; "
                             "the file is corrupt")
        return faces


def primitive_faces(gltf: Document, prim: dict, n_vertices: int) -> np.ndarray | None:
    """(t, 3) triangle indices of a primitive, or None for points and lines."""
    mode = prim.get("mode", 4)
    if "indices" in prim:
        idx = gltf.accessor(prim["indices"]).ravel()
        if gltf.get("accessors", prim["indices"]).get("componentType") not in (5121, 5123, 5125):
            raise ParseError("index accessor is not of an unsigned integer type")
        idx = idx.astype(np.int64)
    else:
        idx = np.arange(n_vertices, dtype=np.int64)
    if len(idx) and idx.max() >= n_vertices:
        raise ParseError(f"a primitive's index {int(idx.max())} is out of range (it has {n_vertices} vertices); "
                         "the file is corrupt, re-export it")
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:  # strip: every other triangle is wound the other way
        n = max(len(idx) - 2, 0)
        k = np.arange(n)
        tri = np.stack([idx[k], idx[k + 1], idx[k + 2]], axis=1)
        tri[1::2] = tri[1::2][:, [1, 0, 2]]
        return tri
    if mode == 6:  # fan
        n = max(len(idx) - 2, 0)
        k = np.arange(n)
        return np.stack([np.full(n, idx[0] if len(idx) else 0), idx[k + 1], idx[k + 2]], axis=1)
    return None
