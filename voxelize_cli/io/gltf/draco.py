"""KHR_draco_mesh_compression: a primitive whose attributes and triangles are one Draco bitstream, decoded by
DracoPy (the optional extra ``draco``: ``pip install 'voxelize-cli[draco]'``; Google's Draco decoder, fuzzed
in OSS-Fuzz, in seung-lab's Python bindings), imported only when such a file is read."""

from __future__ import annotations

import numpy as np

from ...errors import MissingDependencyError, ParseError, install_hint

#: what to install to read Draco-compressed glTF
INSTALL_HINT = install_hint("draco") + ", which brings DracoPy"

#: Draco's data types (draco::DataType) that hold integers, with the largest value of each (for `normalized`)
_INTEGER_TOP = {1: 127, 2: 255, 3: 32767, 4: 65535, 5: 2147483647, 6: 4294967295}


class DracoPrimitive:
    """One decoded Draco bitstream: its triangles and its attributes by Draco's unique id."""

    def __init__(self, code: bytes, where: str):
        try:
            import DracoPy
        except ImportError:
            raise MissingDependencyError(f"{where} is compressed with KHR_draco_mesh_compression: reading it needs "
                                         f"Draco's decoder, {INSTALL_HINT}") from None
        try:
            mesh = DracoPy.decode(code)
        except Exception as err:  # noqa: BLE001 - DracoPy raises its own types for every bad bitstream
            raise ParseError(f"{where}: its Draco bitstream does not decode ({err.__class__.__name__}); "
                             "the file is corrupt") from None
        faces = getattr(mesh, "faces", None)
        if faces is None:
            raise ParseError(f"{where}: its Draco bitstream is a point cloud, not triangles")
        self.where = where
        self.triangles = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.vertex_count = len(np.asarray(mesh.points).reshape(-1, 3))
        self._attributes = {a["unique_id"]: a for a in mesh.attributes}

    def attribute(self, unique_id, accessor: dict, name: str) -> np.ndarray:
        """(n, k) float64 values of the attribute with Draco id `unique_id`, as `accessor` (the glTF accessor
        that describes it) says to read them: a normalized integer type in [0, 1] (or [-1, 1])."""
        found = self._attributes.get(unique_id) if type(unique_id) is int else None
        if found is None:
            raise ParseError(f"{self.where}: {name} names Draco attribute {str(unique_id)[:20]}, which the bitstream "
                             "does not hold; the file is corrupt")
        values = np.asarray(found["data"]).reshape(self.vertex_count, -1)
        top = _INTEGER_TOP.get(found.get("data_type"))
        out = values.astype(np.float64)
        if accessor.get("normalized") and top is not None:
            out = np.maximum(out / top, -1.0)
        return out
