"""The seed's block geometry: every block as 6 quads (24 vertices, 12 triangles)."""

from __future__ import annotations

import numpy as np

from ..types import BlockList, CubeMesh


def _cube_template() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit cube centred on the origin: corners (24, 3), normals (24, 3), triangles (12, 3).

    Each face's corners go around (-,-), (+,-), (+,+), (-,+) in its (u, v) axes with
    u x v = the outward normal, so both triangles are counter-clockwise seen from outside.
    """
    axes = np.eye(3)
    # (normal, u, v) for +X, -X, +Y, -Y, +Z, -Z
    frames = [(0, 1, 2, 1), (0, 2, 1, -1), (1, 2, 0, 1), (1, 0, 2, -1), (2, 0, 1, 1), (2, 1, 0, -1)]
    corners, normals, tris = [], [], []
    for face, (n, u, v, sign) in enumerate(frames):
        normal = axes[n] * sign
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            corners.append(normal / 2 + axes[u] * du / 2 + axes[v] * dv / 2)
            normals.append(normal)
        base = 4 * face
        tris += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return np.array(corners), np.array(normals), np.array(tris)


CUBE_CORNERS, CUBE_NORMALS, CUBE_TRIANGLES = _cube_template()


def mesh_cubes(blocks: BlockList) -> CubeMesh:
    """Emit a full cube for every block, in block order.

    Parameters
    ----------
    blocks : BlockList
        ``centers (k, 3)``, ``colors (k, 4)``, ``block_size``.

    Returns
    -------
    CubeMesh
        ``24 k`` vertices and ``12 k`` triangles.
    """
    k = len(blocks)
    s = blocks.block_size
    positions = (blocks.centers[:, None, :] + CUBE_CORNERS[None] * s).astype(np.float32).reshape(-1, 3)
    normals = np.broadcast_to(CUBE_NORMALS.astype(np.float32), (k, 24, 3)).reshape(-1, 3)
    colors = np.repeat(blocks.colors, 24, axis=0)
    indices = (CUBE_TRIANGLES[None].astype(np.uint32) + (24 * np.arange(k, dtype=np.uint32))[:, None, None]).reshape(-1, 3)
    return CubeMesh(positions=positions, normals=normals, colors=colors, indices=indices)
