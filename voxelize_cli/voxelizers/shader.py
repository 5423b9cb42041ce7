"""The Voxel Shader algorithm (a GPU geometry shader), run on the CPU: one block per kept triangle."""

from __future__ import annotations

import numpy as np

from ..colors import linear_to_rgba_bytes
from ..data import BlockList, SourceMesh
from ..options import ShaderOptions
from .block_colors import corner_colors
from .grid import check_block_size, check_max_blocks


def discard_mask(triangles: np.ndarray, block_size: float) -> np.ndarray:
    """The Voxel Shader's discard test, exactly as written, for every triangle.

    ``dist2 > distAvg * (trisInBlock / (trisInBlock * 0.7))`` with ``dist2`` the distance from the
    centroid to its snapped grid centre, ``distAvg`` the mean corner-to-centroid distance and
    ``trisInBlock = s^2 / area`` (Heron's formula). A zero-area triangle makes the ratio NaN, and
    NaN comparisons are false, so it is never discarded (as on the GPU).

    Parameters
    ----------
    triangles : (m, 3, 3) float64
    block_size : float

    Returns
    -------
    (m,) bool
        True where the triangle's block is discarded.
    """
    centre = triangles.mean(axis=1)
    snapped = np.round(centre / block_size) * block_size
    dist2 = np.linalg.norm(centre - snapped, axis=1)
    dist_avg = np.linalg.norm(triangles - centre[:, None, :], axis=2).mean(axis=1)
    a = np.linalg.norm(triangles[:, 1] - triangles[:, 0], axis=1)
    b = np.linalg.norm(triangles[:, 2] - triangles[:, 1], axis=1)
    c = np.linalg.norm(triangles[:, 0] - triangles[:, 2], axis=1)
    half = (a + b + c) / 2
    with np.errstate(invalid="ignore", divide="ignore"):
        tri_surface = np.sqrt(half * (half - a) * (half - b) * (half - c))
        quad_surface = block_size * block_size
        tris_in_block = quad_surface / tri_surface
        return dist2 > dist_avg * (tris_in_block / (tris_in_block * 0.7))


def voxelize_shader(mesh: SourceMesh, options: ShaderOptions) -> BlockList:
    """Snap every triangle's centroid to the grid and emit a block there, as the Voxel Shader does.

    Rounding is numpy's round-half-to-even (a centroid exactly between two cells goes to the even
    one). Each block's colour is the mean, in linear light, of the surface colour at its
    triangle's three corners. Each block is moved by ``(c - p) * offset_scale`` so that coincident
    blocks never share a plane. Duplicate blocks in one cell are kept: that is what the shader draws.
    """
    s = float(options.block_size)
    triangles = mesh.triangles
    check_block_size(s, triangles.reshape(-1, 3))
    centre = triangles.mean(axis=1)
    cells_f = np.round(centre / s)
    discarded = discard_mask(triangles, s) if options.discard else np.zeros(len(triangles), bool)
    kept = np.flatnonzero(~discarded)
    check_max_blocks(len(kept), options.max_blocks)
    cells = cells_f[kept].astype(np.int64)
    snapped = cells * s
    centers = snapped + (centre[kept] - snapped) * options.offset_scale
    diffuse = None if options.diffuse_color is None else np.asarray(options.diffuse_color, dtype=np.float64)
    colors = corner_colors(mesh, texture=options.texture, diffuse=diffuse, faces=kept).mean(axis=1)
    return BlockList(
        centers=centers,
        cells=cells,
        colors=linear_to_rgba_bytes(colors),
        block_size=s,
        stats={"triangles": len(triangles), "discarded": int(discarded.sum())},
    )
