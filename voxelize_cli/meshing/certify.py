"""A watertight mesh is certified before it is written: manifold3d must take it as a manifold (every edge
in two triangles, consistently oriented, by its own vertex indices) enclosing blocks x s^3."""

from __future__ import annotations

import math

import numpy as np

from ..data import CubeMesh
from ..errors import OutputError


def certify_manifold(mesh: CubeMesh, blocks: int, block_size: float) -> None:
    """Raise `OutputError` unless manifold3d reports `mesh` a manifold without error whose volume is
    `blocks` x `block_size`^3 (in model units: the mesh's positions are scaled by ``mesh.scale``)."""
    import manifold3d  # imported here: only watertight outputs need it

    try:
        solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.ascontiguousarray(mesh.positions, np.float32),
                                                    tri_verts=np.ascontiguousarray(mesh.indices, np.uint32)))
        status = solid.status()
    except getattr(manifold3d, "ManifoldError", ()) as err:  # 4.0 raises where older releases returned the status
        status = err.code
    if status != manifold3d.Error.NoError:
        raise OutputError(f"the watertight mesh failed manifold3d's check ({error_name(status)}), so it was not "
                          "written; this is a bug in voxelize: please report it with the model and options")
    # in the mesh's frame: a model-space volume of 10^300-unit blocks is past float64 (OverflowError)
    volume = solid.volume()
    expected = blocks * (block_size / mesh.scale) ** 3
    if not math.isclose(volume, expected, rel_tol=1e-6):
        raise OutputError(f"the watertight mesh encloses {volume:.6g} cubic units, not the blocks' {expected:.6g} "
                          "(in its frame), so it was not written; this is a bug in voxelize: please report it with "
                          "the model and options")


def error_name(status) -> str:
    """The name of a `manifold3d.Error` ("NotManifold"): its ``name`` where the release has one (3.x and
    newer), else the last part of its repr (2.x prints ``manifold3d.Error.NotManifold`` and has no ``name``)."""
    return getattr(status, "name", None) or str(status).rsplit(".", 1)[-1]
