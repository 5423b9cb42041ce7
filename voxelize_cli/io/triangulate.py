"""Polygon triangulation for faces with more than three corners (OBJ quads and n-gons)."""

from __future__ import annotations

import numpy as np


def triangulate_quads(positions: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Split each quad along the diagonal that keeps both halves facing the same way.

    Parameters
    ----------
    positions : (n, 3) float64
    quads : (q, 4) int64
        Corner indices in order.

    Returns
    -------
    (2q, 3) int64
        Two triangles per quad, in the quads' order; for a concave quad the diagonal through its
        reflex corner, otherwise the diagonal from the first corner (as most exporters assume).
    """
    a, b, c, d = (positions[quads[:, i]] for i in range(4))
    n1 = np.cross(b - a, c - a)
    n2 = np.cross(c - a, d - a)
    use_ac = np.einsum("ij,ij->i", n1, n2) >= 0
    tris = np.empty((len(quads), 2, 3), dtype=np.int64)
    ac = quads[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 2, 3)
    bd = quads[:, [1, 2, 3, 1, 3, 0]].reshape(-1, 2, 3)
    tris[:] = np.where(use_ac[:, None, None], ac, bd)
    return tris.reshape(-1, 3)


def triangulate_polygon(positions: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Triangulate one planar (possibly concave) polygon by ear clipping in its own plane.

    Parameters
    ----------
    positions : (n, 3) float64
    polygon : (k,) int64
        Corner indices in order, k >= 3.

    Returns
    -------
    (k - 2, 3) int64
        Triangles wound like the polygon. A degenerate polygon (no area) falls back to a fan.
    """
    pts = positions[polygon]
    # Newell's method: a robust normal for any simple polygon.
    nxt = np.roll(pts, -1, axis=0)
    normal = np.array([
        np.sum((pts[:, 1] - nxt[:, 1]) * (pts[:, 2] + nxt[:, 2])),
        np.sum((pts[:, 2] - nxt[:, 2]) * (pts[:, 0] + nxt[:, 0])),
        np.sum((pts[:, 0] - nxt[:, 0]) * (pts[:, 1] + nxt[:, 1])),
    ])
    fan = np.stack([np.zeros(len(polygon) - 2, np.int64), np.arange(1, len(polygon) - 1), np.arange(2, len(polygon))], axis=1)
    if not np.isfinite(normal).all() or not normal.any():
        return polygon[fan]
    import mapbox_earcut  # only files with n-gons need it

    drop = int(np.argmax(np.abs(normal)))
    flat = np.delete(pts, drop, axis=1)
    local = mapbox_earcut.triangulate_float64(np.ascontiguousarray(flat), np.array([len(polygon)], dtype=np.uint32))
    if len(local) != 3 * (len(polygon) - 2):
        return polygon[fan]
    local = local.reshape(-1, 3).astype(np.int64)
    # Earcut's winding in the projected plane is arbitrary; restore the polygon's own.
    tri_normals = np.cross(pts[local[:, 1]] - pts[local[:, 0]], pts[local[:, 2]] - pts[local[:, 0]])
    flip = tri_normals @ normal < 0
    local[flip] = local[flip][:, ::-1]
    return polygon[local]
