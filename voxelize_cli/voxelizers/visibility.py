"""Which surface each block shows: the faces of the blocks that border the outside and the pieces seen
through them.

A layered asset (a cap over a bottle's neck, a label over a body, clothing over skin) has surfaces that
nobody sees inside the cells of the visible ones; a block takes the colour of what is seen from outside.
A block with no face on the outside (the inner layer of a surface two blocks thick, a hidden part's own
blocks) shows nothing, and keeps the colour of all the surface inside it: nobody sees it, and that is what
a cut through the model would show.
"""

from __future__ import annotations

import numpy as np

from ..threads import worker_threads
from . import kernels
from .grid import padded_frame

#: up to this many cells (256 MiB: two bits a cell) in the blocks' bounding box (plus a margin), the outside
#: is found by a flood of the box's cells (`kernels.outside_faces`), several times as fast as from the cells
#: alone (`kernels.interior_runs`), which needs no grid and does the larger boxes; both find the same cells
FLOOD_CELLS = 1 << 30
#: (axis, step) of the six faces of a cell, in the order of the `exposed` bits: -x, +x, -y, +y, -z, +z
FACES = ((0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1))


def exposed_faces(cells: np.ndarray) -> np.ndarray:
    """Which faces of each block border the outside: the empty cells from which a path of 6-connected empty
    cells leads beyond the blocks' bounding box (those a flood from beyond the box reaches, the cells that
    `kernels.interior_runs` does not list), so a hollow model's inner faces never count, however large.

    Parameters
    ----------
    cells : (k, 3) int64
        Distinct, in (x, y, z) order.

    Returns
    -------
    (k,) uint8
        Bit i set: face `FACES[i]` is exposed.
    """
    exposed = np.zeros(len(cells), np.uint8)
    if len(cells) == 0:
        return exposed
    origin, dims = padded_frame(cells)  # every neighbour has a key
    keys = _keys(cells, origin, dims)  # rising: the cells are in (x, y, z) order
    strides = (int(dims[1] * dims[2]), int(dims[2]), 1)
    if float(np.prod(dims.astype(np.float64))) <= FLOOD_CELLS:
        kernels.outside_faces(keys, dims, exposed)  # cell (0, 0, 0) lies in the margin: outside
        return exposed
    runs = kernels.interior_runs(cells)
    first = _keys(runs[:, :3], origin, dims)  # a run's cells have the consecutive keys first .. last
    last = first + (runs[:, 3] - runs[:, 2])
    for bit, (axis, step) in enumerate(FACES):
        neighbour = keys + step * strides[axis]
        empty = _find(keys, neighbour) < 0
        if len(runs):
            run = np.searchsorted(first, neighbour, side="right") - 1  # the last run starting at or before it
            empty &= ~((run >= 0) & (neighbour <= last[np.maximum(run, 0)]))
        exposed |= empty.view(np.uint8) << np.uint8(bit)
    return exposed


def visible_pieces(pieces, cells: np.ndarray, exposed: np.ndarray) -> np.ndarray:
    """(h,) bool: the pieces (`surface.SurfacePieces`) seen through their block's exposed faces
    (`kernels.piece_visibility`)."""
    return kernels.piece_visibility(pieces.points, pieces.faces, pieces.tri, pieces.block, pieces.area,
                                    pieces.centroid, cells, exposed, threads=worker_threads())


def _keys(cells: np.ndarray, origin: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """(n,) int64 row-major keys of (n, 3) int64 cells inside the frame at `origin` of `dims` (x slowest), so
    that cells in (x, y, z) order have rising keys. Worked out in the one array it returns: the cells less
    the origin, and each step's products, would be as large again as the cells (Spot at 512: 35 MB)."""
    keys = cells[:, 0] - origin[0]
    keys *= dims[1]
    keys += cells[:, 1]
    keys -= origin[1]
    keys *= dims[2]
    keys += cells[:, 2]
    keys -= origin[2]
    return keys


def _find(keys: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """(n,) int64: the index of each of `wanted` among the sorted, non-empty `keys`, or -1."""
    at = np.minimum(np.searchsorted(keys, wanted), len(keys) - 1)
    return np.where(keys[at] == wanted, at, -1)
