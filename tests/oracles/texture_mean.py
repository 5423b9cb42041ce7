"""The exact mean of the bilinear texture over a triangle in texture space, computed the slow, plain way: the
triangle clipped to every texel cell (Sutherland-Hodgman), each part's integrals of 1, X, Y and X Y taken
from its corners, and the cell's four texels weighted by them. The compiled kernels integrate along the
edges instead (Green's theorem); this is the oracle they are held to."""

from __future__ import annotations

import math

import numpy as np

from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
from voxelize_cli.voxelizers.block_colors import wrap_indices


def _clip(polygon: list[tuple[float, float]], axis: int, line: float, keep_below: bool) -> list[tuple[float, float]]:
    """The part of polygon where coordinate `axis` is <= line (keep_below) or >= line."""
    out = []
    for a, b in zip(polygon, polygon[1:] + polygon[:1]):
        da, db = a[axis] - line, b[axis] - line
        if not keep_below:
            da, db = -da, -db
        if da <= 0:
            out.append(a)
        if (da < 0 < db) or (db < 0 < da):
            f = da / (da - db)
            out.append((a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])))
    return out


def _moments(polygon: list[tuple[float, float]], ox: float, oy: float) -> tuple[float, float, float, float]:
    """Signed integrals of 1, X, Y and X Y over polygon, X = x - ox and Y = y - oy."""
    a = mx = my = mxy = 0.0
    for (x0, y0), (x1, y1) in zip(polygon, polygon[1:] + polygon[:1]):
        x0, y0, x1, y1 = x0 - ox, y0 - oy, x1 - ox, y1 - oy
        c = x0 * y1 - x1 * y0
        a += c
        mx += (x0 + x1) * c
        my += (y0 + y1) * c
        mxy += (x0 * y1 + 2 * x0 * y0 + 2 * x1 * y1 + x1 * y0) * c
    return a / 2, mx / 6, my / 6, mxy / 24


def exact_triangle_mean(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str]) -> np.ndarray:
    """(4,) linear RGBA: the mean over the triangle with corner uvs (3, 2) of the bilinear field that the
    sampler evaluates (texel centres at integers of x = u w - 0.5, y = v h - 0.5), for texture (h, w, 4)."""
    h, w = texture.shape[:2]
    linear = SRGB_BYTE_TO_LINEAR[texture]
    linear[..., 3] = texture[..., 3] / 255.0
    corners = [(u * w - 0.5, v * h - 0.5) for u, v in uv]
    xs, ys = [c[0] for c in corners], [c[1] for c in corners]
    total, area = np.zeros(4), 0.0
    for i in range(math.floor(min(xs)), math.floor(max(xs)) + 1):
        column = _clip(_clip(corners, 0, i, False), 0, i + 1, True)
        for j in range(math.floor(min(ys)), math.floor(max(ys)) + 1):
            part = _clip(_clip(column, 1, j, False), 1, j + 1, True)
            if len(part) < 3:
                continue
            m1, mx, my, mxy = _moments(part, i, j)
            xa, xb = wrap_indices(np.array([i, i + 1]), w, wrap[0])
            ya, yb = wrap_indices(np.array([j, j + 1]), h, wrap[1])
            f00, f01, f10, f11 = linear[ya, xa], linear[ya, xb], linear[yb, xa], linear[yb, xb]
            total += f00 * m1 + (f01 - f00) * mx + (f10 - f00) * my + (f00 - f01 - f10 + f11) * mxy
            area += m1
    return total / area
