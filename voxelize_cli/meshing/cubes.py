"""The Voxel Shader's block geometry: every block as 6 quads (24 vertices, 12 triangles)."""

from __future__ import annotations

import numpy as np

from ..data import Blocks, QuadMesh, VoxelGrid


def _cube_corners() -> np.ndarray:
    """Unit cube centred on the origin: 6 faces of 4 corners (24, 3), faces in `FACE_NORMALS` order.

    Each face's corners go around (-,-), (+,-), (+,+), (-,+) in its (u, v) axes with
    u x v = the outward normal, so both triangles of `QUAD_TRIANGLES` are counter-clockwise seen from outside.
    """
    axes = np.eye(3)
    # (normal, u, v) for +X, -X, +Y, -Y, +Z, -Z
    frames = [(0, 1, 2, 1), (0, 2, 1, -1), (1, 2, 0, 1), (1, 0, 2, -1), (2, 0, 1, 1), (2, 1, 0, -1)]
    corners = []
    for n, u, v, sign in frames:
        normal = axes[n] * sign
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            corners.append(normal / 2 + axes[u] * du / 2 + axes[v] * dv / 2)
    return np.array(corners)


CUBE_CORNERS = _cube_corners()


def mesh_cubes(blocks: Blocks) -> QuadMesh:
    """Emit a full cube for every block, in block order: 6 quads, in the template's order.

    Parameters
    ----------
    blocks : VoxelGrid or BlockList
        ``center_points()`` (k, 3), ``colors (k, 4)``, ``block_size``.

    Returns
    -------
    QuadMesh
        ``6 k`` quads: ``24 k`` vertices and ``12 k`` triangles.
    """
    k = len(blocks)
    s = blocks.block_size
    positions = (blocks.center_points()[:, None, :] + CUBE_CORNERS[None] * s).astype(np.float32).reshape(-1, 3)
    # grid blocks' corners lie on the half-block lattice; the Voxel Shader's cubes are nudged off it
    return QuadMesh(positions=positions, directions=np.tile(np.arange(6, dtype=np.uint8), k),
                    quad_colors=np.repeat(blocks.colors, 6, axis=0), whole_cubes=True,
                    grid=s / 2 if isinstance(blocks, VoxelGrid) else None)
