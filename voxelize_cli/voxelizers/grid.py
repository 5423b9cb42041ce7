"""The block grid shared by every mode: block-size checks, unpacking cell keys, used vertices, threads."""

from __future__ import annotations

import weakref

import numpy as np

from ..errors import LimitError, OptionError


def check_block_size(s: float, vertices: np.ndarray) -> None:
    """Refuse a block size that is not positive and finite, or so small that cell indices would overflow.

    Parameters
    ----------
    s : float
    vertices : (n, 3) float64
        The positions that will be snapped to the grid.
    """
    if not np.isfinite(s) or s <= 0:
        raise OptionError(f"--block-size must be a positive number, not {s}")
    if np.abs(vertices).max() / s >= 2**40:
        raise OptionError(f"--block-size {s} is too small for a model of this size; use a larger one")


#: mesh -> its used-vertex mask, so that the stages of one conversion scatter the faces once
_USED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def used_vertices(mesh) -> np.ndarray:
    """(n,) bool: the vertices that faces use (the others may be anything, even NaN). Read-only."""
    used = _USED.get(mesh)
    if used is None:
        used = np.zeros(len(mesh.vertices), bool)
        used[mesh.faces.ravel()] = True
        used.flags.writeable = False
        _USED[mesh] = used
    return used


def used_points(mesh, points: np.ndarray | None = None) -> np.ndarray:
    """The rows of `points` (default: the mesh's vertices) that faces use; no copy when they all are."""
    points = mesh.vertices if points is None else points
    used = used_vertices(mesh)
    return points if used.all() else points[used]


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis minimum and maximum of (n, 3) points or cells: a pass over each column in place, three times
    as fast as ``min(axis=0)`` (which works row by row) and with no copy (12.5 M cells: 0.14 s against 0.45 s)."""
    columns = [points[:, i] for i in range(points.shape[1])]
    return np.array([c.min() for c in columns]), np.array([c.max() for c in columns])


def padded_frame(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(origin, dims) of the box around (k, 3) cells with one empty cell of margin all round: every cell's
    neighbours lie inside it, and its corner cell (0, 0, 0) is outside the blocks."""
    lo, hi = bounds(cells)
    origin = lo - 1
    return origin, hi - origin + 2


#: the least keys a thread of the compiled sorts and unpacking takes (fewer keys: fewer threads)
GRAIN_KEYS = 65536


def distinct(values: np.ndarray) -> np.ndarray:
    """Sorted distinct values of a (h,) integer array: ``np.unique`` without its import of numpy.ma (tens of
    milliseconds of start-up). Cell keys (int64) take a compiled radix sort (Spot's 907k piece keys at 512: 12
    ms, numpy's sort 53) and drop their repeats in place (4 M keys in 5 ms instead of 30 with a mask; a view of
    the sorted copy); other dtypes take numpy's sort and keep their dtype, with no widened copy (12.5 M colour
    keys of uint32 would take 100 MB more in int64)."""
    from .. import _kernels
    from ..threads import worker_threads

    if values.dtype == np.int64 and values.ndim == 1:
        ordered = np.empty_like(values)
        _kernels.sort_keys(np.ascontiguousarray(values), ordered, worker_threads(), GRAIN_KEYS)
        return ordered[:_kernels.drop_repeats(ordered)]
    ordered = np.sort(values)
    return ordered[np.r_[True, ordered[1:] != ordered[:-1]]] if len(ordered) else ordered


def unpack_keys(keys: np.ndarray, origin: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """(n,) int64 keys ``((x - ox) * dy + (y - oy)) * dz + (z - oz)``, as the compiled kernels pack them, to
    (n, 3) int64 cells, for `origin` (ox, oy, oz) and extent `dims` (dx, dy, dz)."""
    from .. import _kernels
    from ..threads import worker_threads

    out = np.empty((len(keys), 3), np.int64)
    _kernels.unpack_keys(np.ascontiguousarray(keys, np.int64), tuple(int(v) for v in origin),
                         tuple(int(v) for v in dims), out, worker_threads(), GRAIN_KEYS)
    return out


def check_max_blocks(count: float, max_blocks: int, prefix: str = "", detail: str = "") -> None:
    """Refuse a result of `count` blocks over `max_blocks` (``--max-blocks``), in one wording everywhere:
    "the output would have {prefix}{count} blocks{detail}, more than --max-blocks ..."."""
    if count > max_blocks:
        raise LimitError(f"the output would have {prefix}{int(count):,} blocks{detail}, more than --max-blocks "
                         f"{max_blocks:,}; use a larger --block-size or raise --max-blocks")
