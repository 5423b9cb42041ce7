"""Typed numpy front ends to the compiled inner loops of surface voxelization (``_kernels.c``).

Everything works in grid units: vertices divided by the block size, so that cell ``k`` is the
closed cube ``[k - 0.5, k + 0.5]^3``. Cells are packed into int64 keys
``((x - ox) * dy + (y - oy)) * dz + (z - oz)`` for an `origin` (ox, oy, oz) and extent `dims`
(dx, dy, dz) that cover every triangle's bounding box.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike

from .. import _kernels
from ..threads import worker_threads
from .grid import GRAIN_KEYS

#: textured pieces below which a second thread costs more than it saves
_PIECES_PER_THREAD = 2000


def as_f64(a: ArrayLike) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def as_i64(a: ArrayLike) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def use_mask(use: np.ndarray | None) -> np.ndarray:
    """A `use` mask as the compiled loops take it: (h,) uint8 (a bool mask's own bytes), or empty for all."""
    if use is None:
        return np.zeros(0, np.uint8)
    use = np.ascontiguousarray(use)
    return use.view(np.uint8) if use.dtype == np.bool_ else np.ascontiguousarray(use, np.uint8)


def _frame(origin: np.ndarray, dims: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
    return tuple(int(x) for x in origin), tuple(int(x) for x in dims)


def surface_hits(points: np.ndarray, faces: np.ndarray, origin: np.ndarray, dims: np.ndarray,
                 start: int = 0, stop: int | None = None, clip: bool = True, table: tuple | None = None):
    """Every (triangle, cell) pair where the triangle meets the cell, with the area inside the cell.

    The overlap test is the separating-axis test of Akenine-Moeller (touching counts). Candidates
    are the cells of a triangle's bounding box (``floor(corner + 0.5)`` per axis) near its plane:
    per column along the axis where the normal is largest, a few cells, so the work grows with
    the triangle's area, not its box's volume. Each hit is clipped exactly to its cell
    (Sutherland-Hodgman) for the area and centroid of the piece inside.

    Parameters
    ----------
    points : (n, 3) float64
        Vertices in grid units; those that faces use are finite.
    faces : (m, 3) int64
    origin, dims : (3,) int64
    start, stop : int
        The slice of faces to work on (all by default).
    clip : bool
        False skips the clipping and leaves `area` and `centroid` empty (when nothing depends on them).
    table : tuple or None
        A `texture_table`: each clipped piece is shaded by it as well (`shade`).

    Returns
    -------
    tri : (h,) int64
        Face of each piece (an index into all of `faces`), non-decreasing.
    key : (h,) int64
        Packed cell of each piece.
    area : (h,) float64, or (0,) without `clip`
        Area of the face inside the cell, in grid units; 0 where it only touches the cell.
    centroid : (h, 2) float64, or (0, 2) without `clip`
        Barycentric (b1, b2) of the piece's centroid (the mean of its corners where the area is 0).
    shade : (h, 5) float64, with a `table` only
        Each piece's share of its texture: its area, then area x material colour x the exact mean of the
        texture over the piece (linear RGBA), as `accumulate_textured` adds it. The area is 0 for a piece of
        no area or of a material that samples no texture, and -1 for a piece that is to be sampled (where the
        exact mean does not apply).
    """
    return wrap_hits(surface_hits_raw(points, faces, origin, dims, start, stop, clip, table=table))


#: what the compiled loop records of each piece (its ``mode``)
KEYS_ONLY, PIECES, CLIPPED, TEXTURED = 0, 1, 2, 3


def surface_hits_raw(points: np.ndarray, faces: np.ndarray, origin: np.ndarray, dims: np.ndarray,
                     start: int = 0, stop: int | None = None, clip: bool = True, mode: int | None = None,
                     table: tuple | None = None) -> tuple:
    """`surface_hits` as the compiled loop returns it: four blocks of memory (five with a `table`), for
    `join_hits`.

    `mode` (default: TEXTURED with a `table`, else CLIPPED, or PIECES without `clip`) KEYS_ONLY records the
    keys alone and drops some repeats (see `surface_keys`); the other three blocks are then empty.
    """
    stop = len(faces) if stop is None else stop
    if mode is None:
        mode = TEXTURED if table is not None else CLIPPED if clip else PIECES
    extra = () if table is None else (table,)
    return _kernels.surface_hits(as_f64(points), as_i64(faces), int(start), int(stop), *_frame(origin, dims), mode,
                                 *extra)


def surface_keys(points: np.ndarray, faces: np.ndarray, origin: np.ndarray, dims: np.ndarray,
                 start: int = 0, stop: int | None = None) -> np.ndarray:
    """(h,) int64: the packed cells that faces[start:stop] meet, each at least once, in no useful order.

    `surface_hits` without the pieces: a key written a moment before is not written again (neighbouring
    triangles share cells), so there are far fewer than pieces; ``np.unique`` of them is the distinct cells.
    """
    return np.frombuffer(surface_hits_raw(points, faces, origin, dims, start, stop, mode=KEYS_ONLY)[1], np.int64)


def join_hits(parts: list[tuple], threads: int = 1) -> tuple:
    """Raw hits of consecutive face slices, joined in order (growing the first part's memory in place), the
    columns in up to `threads` threads: the copies are mostly the kernel's faults of new pages, which run on
    every core (Spot at 512: 63 -> 38-48 ms)."""
    columns = range(len(parts[0]))

    def join(j: int):
        return _kernels.join(parts[0][j], [part[j] for part in parts[1:]])

    if threads < 2:
        return tuple(join(j) for j in columns)
    with ThreadPoolExecutor(min(threads, len(columns))) as pool:  # the widest (the shades) first
        return tuple(reversed(list(pool.map(join, reversed(columns)))))


def wrap_hits(raw: tuple):
    """Raw hits as the arrays that `surface_hits` documents (with `shade` when they have it)."""
    tri, key, area, centroid = raw[:4]
    out = (np.frombuffer(tri, np.int64), np.frombuffer(key, np.int64), np.frombuffer(area, np.float64),
           np.frombuffer(centroid, np.float64).reshape(-1, 2))
    return out if len(raw) == 4 else (*out, np.frombuffer(raw[4], np.float64).reshape(-1, 5))


def rank_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sorted distinct keys, the rank of each key among them, and the first position of each: ``np.unique``
    with its inverse, from one stable radix sort (compiled).

    Parameters
    ----------
    keys : (h,) int64

    Returns
    -------
    unique : (k,) int64
        Rising.
    inverse : (h,) int64
        ``unique[inverse] == keys``.
    first : (k,) int64
        Smallest i with ``inverse[i] == j``.
    """
    keys = as_i64(keys)
    unique, inverse, first = np.empty(len(keys), np.int64), np.empty(len(keys), np.int64), np.empty(len(keys), np.int64)
    k = _kernels.rank_keys(keys, unique, inverse, first, worker_threads(), GRAIN_KEYS)
    return unique[:k], inverse, first[:k]


def piece_visibility(points: np.ndarray, faces: np.ndarray, tri: np.ndarray, block: np.ndarray, area: np.ndarray,
                     centroid: np.ndarray, cells: np.ndarray, exposed: np.ndarray, threads: int = 1) -> np.ndarray:
    """Which pieces are seen from outside through their block's exposed faces.

    A piece is seen when the segment from its centroid, along an axis, to one of its block's exposed faces
    crosses no other piece's triangle of that block (whatever could hide it lies in the block: the cell
    beyond an exposed face is empty) and the piece is not edge-on to that face. Blocks with no exposed face, and blocks none of whose pieces is seen,
    count all their pieces.

    Parameters
    ----------
    points : (n, 3) float64
        Grid units.
    faces : (m, 3) int64
    tri, block : (h,) int64
        Triangle and block of each piece.
    area : (h,) float64
        Pieces of area 0 (touching only) neither are seen nor hide anything.
    centroid : (h, 2) float64
        Barycentric (b1, b2) of each piece's centroid.
    cells : (k, 3) int64
        Each block's cell.
    exposed : (k,) uint8
        Bit 2a: the block's face towards -a borders the outside; bit 2a + 1: towards +a.
    threads : int
        Threads to share the blocks (the result is the same for any number).

    Returns
    -------
    (h,) bool
    """
    block = as_i64(block)
    k = len(cells)
    start, order = np.empty(k + 1, np.int64), np.empty(len(block), np.int64)
    _kernels.group_by(block, start, order)  # the pieces of each block together
    visible = np.zeros(len(block), np.uint8)
    arguments = (as_f64(points), as_i64(faces), as_i64(tri), as_f64(area), as_f64(centroid), as_i64(cells),
                 np.ascontiguousarray(exposed, np.uint8), order, start, visible)
    # each call checks all its inputs and a piece's test is quick: a range of fewer than 50,000 pieces costs
    # more than it evens out (Spot in eight ranges: 9.0 -> 10.2 ms)
    in_block_ranges(_kernels.piece_visibility, arguments, k, len(block), threads, lambda: start,
                     smallest_range=50_000)
    return visible.view(bool)


def in_block_ranges(kernel, arguments: tuple, k: int, pieces: int | None, threads: int, starts,
                     smallest_range: int = 0, work: int | None = None, parts_per_thread: int = 4) -> None:
    """``kernel(*arguments, lo, hi)`` on ranges [lo, hi) of the k blocks with about as many pieces each, up to
    `parts_per_thread` ranges a thread taken as threads come free, none of fewer than `smallest_range` pieces:
    pieces differ in their work, so equal shares of pieces are not equal shares of time. `starts()`: (k + 1,)
    int64, the pieces in blocks before each block and then all of them, asked for only with more than one
    thread. `work` (default: `pieces`) is how many pieces need real work, which decides how many threads are
    worth starting; `pieces` None: ``starts()[-1]`` (then `work` must be given). The kernels release the GIL,
    and each block's result does not depend on the ranges."""
    busy = pieces if work is None else work
    assert busy is not None  # `pieces` None comes with `work`
    threads = min(threads, max(1, busy // _PIECES_PER_THREAD))
    if threads == 1:
        kernel(*arguments, 0, k)
        return
    if pieces is None:
        pieces = int(starts()[-1])
    most = max(1, parts_per_thread)
    parts = threads * max(1, min(most, pieces // (threads * smallest_range) if smallest_range else most))
    ranges = [0, *np.searchsorted(starts(), np.arange(1, parts) * pieces / parts).tolist(), k]
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(lambda i: kernel(*arguments, ranges[i], ranges[i + 1]), range(parts)))


def surface_measures(points: np.ndarray, faces: np.ndarray) -> tuple[float, float]:
    """(sum of the areas, sum of the bounding boxes' longest sides) of the faces (m, 3) int64 into points
    (n, 3) float64."""
    return _kernels.surface_measures(as_f64(points), as_i64(faces))


def edge_sums(faces: np.ndarray) -> tuple[int, int]:
    """Sums (mod 2^64) of a mixing hash of the directed edges a -> b, b -> c, c -> a of the faces (m, 3)
    int64, and of the reversed edges. Equal multisets of edges give equal sums, so different sums prove that
    a mesh is open, with no sort (a scan, which is open, is told so at once); equal sums prove nothing."""
    return _kernels.edge_sums(as_i64(faces))


def flood_outside(grid: np.ndarray, dims: tuple[int, int, int]) -> int:
    """Turn every empty cell (0) of `grid` that 6-connected empty cells join to cell (0, 0, 0) into 2, in place.

    Parameters
    ----------
    grid : (X, Y, Z) uint8, C-contiguous
        0 empty; any other value but 2 is a wall.
    dims : (X, Y, Z)

    Returns
    -------
    int
        How many cells became 2.
    """
    return _kernels.flood_outside(grid, tuple(int(d) for d in dims))


def outside_faces(keys: np.ndarray, dims: np.ndarray, exposed: np.ndarray) -> None:
    """Set each block's bits of `exposed` for its faces whose neighbour cell is outside: joined to cell
    (0, 0, 0) by 6-connected empty cells (`flood_outside`'s outside), from a flood on a grid of two bits a
    cell of the box.

    Parameters
    ----------
    keys : (k,) int64
        Strictly rising row-major keys (x slowest) of the blocks in a box of `dims` with an empty cell of
        margin all round (`grid.padded_frame`).
    dims : (3,) int
    exposed : (k,) uint8
        Written: bit 2a, the face towards -a; bit 2a + 1, towards +a (`visibility.FACES`).
    """
    _kernels.outside_faces(as_i64(keys), tuple(int(d) for d in dims), exposed, worker_threads())


def interior_runs(cells: np.ndarray) -> np.ndarray:
    """The empty cells that `cells` enclose (no 6-connected path of empty cells leads from them past the
    cells' bounding box), as runs along z; memory grows with the cells, not with their box.

    Parameters
    ----------
    cells : (k, 3) int64
        Distinct, in (x, y, z) order.

    Returns
    -------
    (r, 4) int64
        Rows (x, y, z_first, z_last), in (x, y, z) order.
    """
    return np.frombuffer(_kernels.interior_runs(as_i64(cells)), np.int64).reshape(-1, 4)


def run_cells(runs: np.ndarray) -> int:
    """How many cells the (r, 4) runs (x, y, z_first, z_last) of `interior_runs` hold."""
    return int((runs[:, 3] - runs[:, 2] + 1).sum())


def solid_cells(cells: np.ndarray, runs: np.ndarray) -> np.ndarray:
    """(k + cells of the runs, 3) int64: `cells` and the cells of `interior_runs(cells)`, in (x, y, z) order."""
    out = np.empty((len(cells) + run_cells(runs), 3), np.int64)
    _kernels.solid_cells(as_i64(cells), as_i64(runs), out)
    return out


