"""Polygon triangulation for faces with more than three corners (OBJ quads and n-gons)."""

from __future__ import annotations

import numpy as np

from ..errors import ParseError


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


#: faces with more corners are triangulated only when convex (as a fan)
MAX_EARCUT_CORNERS = 100_000


def _convex(flat: np.ndarray) -> bool:
    """Whether the closed 2-D polygon (k, 2) goes once around, turning one way only: convex and simple.

    A corner that turns the other way by less than a millionth of the polygon's size (rounded coordinates
    along a smooth curve zig-zag like that) counts as straight: the fan's slivers there are thinner than that.
    """
    edge = np.roll(flat, -1, axis=0) - flat
    following = np.roll(edge, -1, axis=0)
    cross = edge[:, 0] * following[:, 1] - edge[:, 1] * following[:, 0]
    dot = (edge * following).sum(axis=1)
    turning = np.arctan2(cross, dot).sum()
    if not abs(abs(turning) - 2 * np.pi) < 1e-6:
        return False
    chord = np.linalg.norm(edge + following, axis=1)  # from a corner's predecessor to its successor
    depth = np.abs(cross) / np.where(chord > 0, chord, np.inf)  # how far the corner stands off that chord
    against = cross * np.sign(turning) < 0
    return bool((depth[against] <= 1e-6 * np.ptp(flat, axis=0).max()).all())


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
        Triangles wound like the polygon. A degenerate polygon (no area) falls back to a fan, and so does
        a convex one of more than `MAX_EARCUT_CORNERS` corners.

    Raises
    ------
    ParseError
        A concave polygon of more than `MAX_EARCUT_CORNERS` corners.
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
    if len(polygon) > MAX_EARCUT_CORNERS:  # earcut slows down past linear there (a million corners: a minute)
        if not _convex(flat):
            raise ParseError(f"a concave face with {len(polygon):,} corners: voxelize ear-clips faces of up to "
                             f"{MAX_EARCUT_CORNERS:,} corners, or convex ones of any size; split it in the modeller")
        return polygon[fan]  # a convex polygon's fan lies inside it and winds like it
    local = mapbox_earcut.triangulate_float64(np.ascontiguousarray(flat), np.array([len(polygon)], dtype=np.uint32))
    if len(local) != 3 * (len(polygon) - 2):
        return polygon[fan]
    local = local.reshape(-1, 3).astype(np.int64)
    # Earcut's winding in the projected plane is arbitrary; restore the polygon's own.
    tri_normals = np.cross(pts[local[:, 1]] - pts[local[:, 0]], pts[local[:, 2]] - pts[local[:, 0]])
    flip = tri_normals @ normal < 0
    local[flip] = local[flip][:, ::-1]
    return polygon[local]


#: polygons of these sizes are triangulated in batches (`triangulate_polygons`)
BATCH_SIZES = range(5, 9)


def _ear_order(k: int, forward: bool) -> tuple[np.ndarray, np.ndarray]:
    """The ears mapbox-earcut cuts from a k-gon whose every ear test passes, and the turns it tests.

    Earcut links the corners in a ring (forward, or backward when the ring winds the other way), starts
    at the last corner it linked, cuts (prev, ear, next) when the ear's turn is convex and no reflex
    corner lies inside, and moves on to next. When every turn it meets is strictly convex, every ear
    test passes and the order below is the one it takes (checked against mapbox-earcut in the tests).

    Returns
    -------
    ears : (k - 2, 3) int64
        The triangles, as corner positions, in earcut's order.
    turns : (t, 3) int64
        Every (prev, corner, next) whose turn the ear tests compute along the way.
    """
    following = {i: (i + 1) % k if forward else (i - 1) % k for i in range(k)}
    preceding = {b: a for a, b in following.items()}
    ear = k - 1 if forward else 0
    ears, turns = [], []
    while preceding[ear] != following[ear]:
        a, b, c = preceding[ear], ear, following[ear]
        turns.append((a, b, c))
        p = following[c]
        while p != a:  # the other corners, which must not be reflex for the ear to pass unseen
            turns.append((preceding[p], p, following[p]))
            p = following[p]
        ears.append((a, b, c))
        following[a], preceding[c] = c, a
        ear = c
    return np.array(ears, np.int64), np.array(turns, np.int64)


_EAR_ORDERS = {(k, forward): _ear_order(k, forward) for k in BATCH_SIZES for forward in (True, False)}


def triangulate_polygons(positions: np.ndarray, polygons: np.ndarray) -> np.ndarray:
    """`triangulate_polygon` of many k-gons at once (k in `BATCH_SIZES`), with the same result.

    Polygons of no area get the fan, as there. Strictly convex ones (in the projection earcut sees)
    get the ears earcut would cut (`_ear_order`), computed with its own arithmetic; any other polygon
    goes to `triangulate_polygon` one at a time.

    Parameters
    ----------
    positions : (n, 3) float64
    polygons : (m, k) int64

    Returns
    -------
    (m (k - 2), 3) int64
        Each polygon's triangles in turn.
    """
    m, k = polygons.shape
    pts = positions[polygons]
    nxt = np.roll(pts, -1, axis=1)
    # Newell's normal, summed along each row as np.sum sums one polygon's terms
    normal = np.stack([
        np.sum((pts[:, :, 1] - nxt[:, :, 1]) * (pts[:, :, 2] + nxt[:, :, 2]), axis=1),
        np.sum((pts[:, :, 2] - nxt[:, :, 2]) * (pts[:, :, 0] + nxt[:, :, 0]), axis=1),
        np.sum((pts[:, :, 0] - nxt[:, :, 0]) * (pts[:, :, 1] + nxt[:, :, 1]), axis=1),
    ], axis=1)
    out = np.empty((m, k - 2, 3), np.int64)
    fan = np.stack([np.zeros(k - 2, np.int64), np.arange(1, k - 1), np.arange(2, k)], axis=1)
    flat_polygon = ~np.isfinite(normal).all(axis=1) | ~normal.any(axis=1)
    out[flat_polygon] = polygons[flat_polygon][:, fan]
    done = flat_polygon.copy()
    rest = np.flatnonzero(~flat_polygon)
    # the plane earcut sees: the two axes left when the normal's largest one is dropped (selections, no arithmetic)
    kept = pts[rest] if len(rest) < m else pts
    dropped = np.argmax(np.abs(normal[rest]), axis=1)[:, None]
    x = np.where(dropped == 0, kept[:, :, 1], kept[:, :, 0])
    y = np.where(dropped == 2, kept[:, :, 1], kept[:, :, 2])
    winding = np.zeros(len(rest))  # earcut's sum, term by term in its order
    for i in range(k):
        j = (i - 1) % k
        winding = winding + (x[:, j] - x[:, i]) * (y[:, i] + y[:, j])
    for forward in (True, False):
        ears, turns = _EAR_ORDERS[(k, forward)]
        group = np.flatnonzero((winding > 0) == forward)
        gx, gy = (x, y) if len(group) == len(rest) else (x[group], y[group])
        (xp, xq, xr), (yp, yq, yr) = ([g[:, turns[:, i]] for i in range(3)] for g in (gx, gy))
        area = (yq - yp) * (xr - xq) - (xq - xp) * (yr - yq)
        last, after = (k - 1, k - 2) if forward else (0, k - 1)  # earcut drops a last corner equal to the next
        repeated = (gx[:, last] == gx[:, after]) & (gy[:, last] == gy[:, after])
        convex = (area < 0).all(axis=1) & ~repeated
        chosen = rest[group[convex]]
        chosen_pts = pts[chosen]
        corner = [chosen_pts[:, :, i] for i in range(3)]  # (c, k) per axis
        n = normal[chosen]
        a, b, c = ([axis[:, ears[:, i]] for axis in corner] for i in range(3))  # (c, k - 2) per axis
        u, w = [b[i] - a[i] for i in range(3)], [c[i] - a[i] for i in range(3)]
        tri_normal = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]]
        along = tri_normal[0] * n[:, :1] + tri_normal[1] * n[:, 1:2] + tri_normal[2] * n[:, 2:]
        # the sign decides the winding; leave the rare nearly edge-on triangle to the one-by-one path
        scale = (tri_normal[0] ** 2 + tri_normal[1] ** 2 + tri_normal[2] ** 2) * (n ** 2).sum(axis=1)[:, None]
        sure = (along * along > 1e-18 * scale).all(axis=1)
        chosen, along = chosen[sure], along[sure]
        local = np.broadcast_to(ears, (len(chosen), k - 2, 3)).copy()
        local[along < 0] = local[along < 0][:, ::-1]
        out[chosen] = np.take_along_axis(polygons[chosen], local.reshape(len(chosen), 3 * (k - 2)),
                                         axis=1).reshape(-1, k - 2, 3)
        done[chosen] = True
    for left in np.flatnonzero(~done):
        out[left] = triangulate_polygon(positions, polygons[left])
    return out.reshape(-1, 3)
