"""Typed numpy front ends to the compiled inner loops of surface voxelization (``_kernels.c``).

Everything works in grid units: vertices divided by the block size, so that cell ``k`` is the
closed cube ``[k - 0.5, k + 0.5]^3``. Cells are packed into int64 keys
``((x - ox) * dy + (y - oy)) * dz + (z - oz)`` for an `origin` (ox, oy, oz) and extent `dims`
(dx, dy, dz) that cover every triangle's bounding box.
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike

from .. import _kernels
from ..data import WRAP_CODES

#: textured pieces below which a second thread costs more than it saves
_PIECES_PER_THREAD = 2000


def _f64(a: ArrayLike) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a: ArrayLike) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def _use(use: np.ndarray | None) -> np.ndarray:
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
    return _kernels.surface_hits(_f64(points), _i64(faces), int(start), int(stop), *_frame(origin, dims), mode,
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
    keys = _i64(keys)
    unique, inverse, first = np.empty(len(keys), np.int64), np.empty(len(keys), np.int64), np.empty(len(keys), np.int64)
    k = _kernels.rank_keys(keys, unique, inverse, first)
    return unique[:k], inverse, first[:k]


def piece_samples(points: np.ndarray, faces: np.ndarray, tri: np.ndarray, block: np.ndarray, cells: np.ndarray,
                  spacing: float):
    """Stratified samples of each piece (a face clipped to a cell), at most `spacing` apart.

    Each fan triangle of the clipped polygon is split into n*n equal sub-triangles
    (n = ceil(longest edge / spacing)) and sampled at their centroids, each sample weighing its
    sub-triangle's area. Deterministic: no random numbers.

    Parameters
    ----------
    points, faces
        As for `surface_hits`.
    tri, block : (h,) int64
        Each piece's face, and its block: an index into `cells`.
    cells : (k, 3) int64
        Each block's cell.
    spacing : float
        In grid units, > 0.

    Returns
    -------
    piece : (q,) int64
        Index into `tri` of each sample; non-decreasing.
    bary : (q, 3) float64
        Barycentric coordinates in the sample's face.
    weight : (q,) float64
    """
    piece, bary, weight = _kernels.piece_samples(_f64(points), _i64(faces), _i64(tri), _i64(block), _i64(cells),
                                                 float(spacing))
    return np.frombuffer(piece, np.int64), np.frombuffer(bary, np.float64).reshape(-1, 3), \
        np.frombuffer(weight, np.float64)


def accumulate_plain(tri: np.ndarray, block: np.ndarray, area: np.ndarray, centroid: np.ndarray,
                     face_material: np.ndarray, faces: np.ndarray, base: np.ndarray, skip: np.ndarray,
                     vertex_colors: np.ndarray | None, k: int,
                     use: np.ndarray | None = None, first_block: int = 0,
                     into: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted colour sums per block of the untextured pieces (exact: the colour at the centroid), for
    the k blocks from `first_block` (the pieces of other blocks are passed over).

    Parameters
    ----------
    tri, block : (h,) int64
    area : (h,) float64
    centroid : (h, 2) float64
    face_material : (m,) integer
    faces : (m, 3) int64
    base : (materials, 4) float64
        Linear base colour of each material.
    skip : (materials,) bool
        Materials whose pieces are coloured elsewhere (sampled).
    vertex_colors : (n, 4) float64 or None
        Linear, finite.
    k : int
        Number of blocks summed.
    use : (h,) bool or None
        Which pieces count; None: all.
    first_block : int
        The block of the sums' first row.
    into : ((k, 4) float64, (k,) float64) or None
        Sums and weights to add to (in place) instead of new zeros: one window of blocks after another can
        reuse the same memory, whose pages are then already the process's.

    Returns
    -------
    sums : (k, 4) float64
        Sum of area x linear RGBA; row r: block first_block + r.
    weights : (k,) float64
        Sum of area.
    """
    sums, weights = (np.zeros((k, 4)), np.zeros(k)) if into is None else into
    vc = np.zeros((0, 4)) if vertex_colors is None else _f64(vertex_colors)
    _kernels.accumulate_plain(_i64(tri), _i64(block), _f64(area), _f64(centroid), _i64(face_material), _i64(faces),
                              _f64(base), np.ascontiguousarray(skip, dtype=np.uint8), vc, _use(use), sums, weights,
                              first_block)
    return sums, weights




def texture_table(materials, textured: np.ndarray, face_material: np.ndarray, uv: np.ndarray,
                  base: np.ndarray) -> tuple:
    """The textures and what the compiled loops look up in them, as `surface_hits` and `accumulate_textured`
    take them: (face_material, uv, skip, base, texels, offset, width, height, wrap_u, wrap_v, lut).

    Parameters
    ----------
    materials : sequence of Material
    textured : (materials,) bool
        The materials that sample their texture; the others are skipped.
    face_material : (m,) integer
    uv : (n, 2) float64
        Per vertex, image convention.
    base : (materials, 4) float64
        Linear material colour, which tints the texture.
    """
    from ..colors import SRGB_BYTE_TO_LINEAR

    chunks, offset, width, height, wrap_u, wrap_v = [], [], [], [], [], []
    size = 0
    for material, sampled in zip(materials, textured):
        texture = np.ascontiguousarray(material.texture, np.uint8) if sampled else np.zeros((1, 1, 4), np.uint8)
        chunks.append(texture.reshape(-1))
        offset.append(size)
        size += texture.size
        height.append(texture.shape[0])
        width.append(texture.shape[1])
        wrap_u.append(WRAP_CODES.get(material.wrap[0], 0))
        wrap_v.append(WRAP_CODES.get(material.wrap[1], 0))
    return (_i64(face_material), _f64(uv), np.ascontiguousarray(~np.asarray(textured, bool), dtype=np.uint8),
            _f64(base), np.concatenate(chunks), _i64(offset), _i64(width), _i64(height), _i64(wrap_u),
            _i64(wrap_v), _f64(SRGB_BYTE_TO_LINEAR))


def face_texels(table: tuple, faces: np.ndarray) -> np.ndarray:
    """(m,) float64: each face's area in texels of its texture in a `texture_table` (0 where its material
    samples none; not finite counts as 2^62), what shading its pieces costs beyond clipping them."""
    face_material, uv, skip, _, _, _, width, height = table[:8]
    corners = uv[faces]  # (m, 3, 2)
    with np.errstate(all="ignore"):
        e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
        uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        texels = uv_area * (width * height)[face_material] * (skip[face_material] == 0)
    return np.where(np.isfinite(texels), np.minimum(texels, 2.0**62), 2.0**62)


def accumulate_textured(points: np.ndarray, faces: np.ndarray, tri: np.ndarray, cells: np.ndarray, block: np.ndarray,
                        spacing: float, face_material: np.ndarray,
                        uv: np.ndarray, materials, base: np.ndarray, textured: np.ndarray,
                        vertex_colors: np.ndarray | None, sums: np.ndarray, weights: np.ndarray,
                        threads: int = 1, use: np.ndarray | None = None, shaded: np.ndarray | None = None,
                        first_block: int = 0, table: tuple | None = None, parts_per_thread: int = 4,
                        work: int | None = None, block_pieces=None) -> None:
    """Add the textured pieces' mean colours, weighted by their areas, into `sums` and `weights`.

    The colour is the material's texture, filtered bilinearly in linear light with its wrap modes (as
    `sample_bilinear`), times the material colour and the interpolated vertex colour. Without vertex
    colours a piece's mean is exact: its polygon in texture space is cut along the squares between texel
    centres, inside each of which the filtered texture is bilinear, and each part adds its texels by its
    moments. With vertex colours, over more than 256 such squares, or mapped onto a line of the texture,
    the piece is sampled as `piece_samples` samples it (finer where the texture is: two texels apart), each
    sample weighing its share of the piece's area.

    Parameters
    ----------
    points, faces, tri, block, cells, spacing
        As for `piece_samples`.
    face_material : (m,) integer
    uv : (n, 2) float64
        Per vertex, image convention.
    materials : sequence of Material
    base : (materials, 4) float64
    textured : (materials,) bool
        The materials to sample; pieces of the others are left alone.
    vertex_colors : (n, 4) float64 or None
        Linear, finite.
    sums : (k, 4) float64, weights : (k,) float64
        Added to in place; row r: block first_block + r (the pieces of other blocks are passed over).
    threads : int
        Threads to share the work (the result is the same for any number).
    use : (h,) bool or None
        Which pieces count (None: all).
    shaded : (h, 5) float64 or None
        The pieces' `surface_hits` shade from the same materials, base and textured (no vertex colours):
        the exact means are taken from it, not found again. The sums are the same either way.
    first_block : int
        The block of the sums' first row.
    table : tuple or None
        `texture_table(materials, textured, face_material, uv, base)` where the caller has it already (one
        window of blocks after another need not build it again).
    parts_per_thread : int
        Block ranges a thread (`_in_block_ranges`): fewer for a window of a few of the blocks, since each
        range's call checks and walks all the pieces.
    work : int or None
        With `shaded`: how many pieces of the sums' blocks have a shade of -1 (to be sampled), where the
        caller knows; None: counted here, a pass over all the pieces.
    block_pieces : callable or None
        ``block_pieces()``: (k,) int64, the pieces of each of the sums' blocks, asked for only where several
        threads share the work (or there are no shades); None: counted here.
    """
    vc = np.zeros((0, 4)) if vertex_colors is None else _f64(vertex_colors)
    block = _i64(block)
    arguments = (
        _f64(points), _i64(faces), _i64(tri), _i64(cells), block,
        texture_table(materials, textured, face_material, uv, base) if table is None else table, vc,
        _use(use),
        np.zeros((0, 5)) if shaded is None else _f64(shaded),
        sums, weights, float(spacing))
    # Every call walks the pieces in order and sums only its own blocks, so each block adds its samples in
    # the same order as one thread would: the colours do not depend on the ranges (in two halves, Spot's
    # took 72 and 86 ms; four ranges a thread even that out). Shaded pieces only add their shades: one call,
    # unless many are left to be sampled (each call checks and walks all the pieces).
    rows = len(weights)
    if block_pieces is None or (shaded is not None and work is None):  # counted here: a pass over the pieces
        pieces_of, sampled_of = window_counts(block, None if shaded is None else _f64(shaded), first_block, rows)
        block_pieces = block_pieces or (lambda: pieces_of)
        work = int(sampled_of.sum()) if work is None else work
    # with shades, the pieces to be sampled decide the threads; without, all the pieces (each is sampled)
    _in_block_ranges(lambda *a: _kernels.accumulate_textured(*a[:-2], a[-2] + first_block, a[-1] + first_block,
                                                             first_block),
                     arguments, rows, None if shaded is not None else int(block_pieces().sum()), threads,
                     lambda: np.r_[0, np.cumsum(block_pieces())], work=work if shaded is not None else None,
                     parts_per_thread=parts_per_thread)


def window_counts(block: np.ndarray, shaded: np.ndarray | None, first_block: int = 0,
                  rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((rows,) int64, (rows,) int64): the pieces of each of the blocks first_block .. first_block + rows - 1,
    and those of them whose shade (`shaded`, (h, 5) or None: none) is -1, to be sampled. rows: None, all
    blocks from first_block up to the last piece's."""
    block = _i64(block)
    last = int(block.max(initial=-1))
    rows = max(0, last + 1 - first_block) if rows is None else rows
    whole = first_block == 0 and last < rows and int(block.min(initial=0)) >= 0  # every piece: no mask, no copy
    inside = None if whole else (block >= first_block) & (block < first_block + rows)
    pieces = np.bincount(block if whole else block[inside] - first_block, minlength=rows)
    if shaded is None:
        return pieces, np.zeros(rows, np.int64)
    sampled = shaded[:, 0] < 0
    if inside is not None:
        sampled &= inside
    return pieces, np.bincount(block[np.flatnonzero(sampled)] - first_block, minlength=rows)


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
    block = _i64(block)
    k = len(cells)
    start, order = np.empty(k + 1, np.int64), np.empty(len(block), np.int64)
    _kernels.group_by(block, start, order)  # the pieces of each block together
    visible = np.zeros(len(block), np.uint8)
    arguments = (_f64(points), _i64(faces), _i64(tri), _f64(area), _f64(centroid), _i64(cells),
                 np.ascontiguousarray(exposed, np.uint8), order, start, visible)
    # each call checks all its inputs and a piece's test is quick: a range of fewer than 50,000 pieces costs
    # more than it evens out (Spot in eight ranges: 9.0 -> 10.2 ms)
    _in_block_ranges(_kernels.piece_visibility, arguments, k, len(block), threads, lambda: start,
                     smallest_range=50_000)
    return visible.view(bool)


def _in_block_ranges(kernel, arguments: tuple, k: int, pieces: int | None, threads: int, starts,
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
    return _kernels.surface_measures(_f64(points), _i64(faces))


def edge_sums(faces: np.ndarray) -> tuple[int, int]:
    """Sums (mod 2^64) of a mixing hash of the directed edges a -> b, b -> c, c -> a of the faces (m, 3)
    int64, and of the reversed edges. Equal multisets of edges give equal sums, so different sums prove that
    a mesh is open, with no sort (a scan, which is open, is told so at once); equal sums prove nothing."""
    return _kernels.edge_sums(_i64(faces))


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
    _kernels.outside_faces(_i64(keys), tuple(int(d) for d in dims), exposed)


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
    return np.frombuffer(_kernels.interior_runs(_i64(cells)), np.int64).reshape(-1, 4)


def run_cells(runs: np.ndarray) -> int:
    """How many cells the (r, 4) runs (x, y, z_first, z_last) of `interior_runs` hold."""
    return int((runs[:, 3] - runs[:, 2] + 1).sum())


def solid_cells(cells: np.ndarray, runs: np.ndarray) -> np.ndarray:
    """(k + cells of the runs, 3) int64: `cells` and the cells of `interior_runs(cells)`, in (x, y, z) order."""
    out = np.empty((len(cells) + run_cells(runs), 3), np.int64)
    _kernels.solid_cells(_i64(cells), _i64(runs), out)
    return out


@functools.cache
def _srgb_thresholds() -> np.ndarray:
    from ..colors import srgb_byte_thresholds

    return srgb_byte_thresholds()


def encode_means(sums: np.ndarray, weights: np.ndarray, out: np.ndarray) -> None:
    """Write the sRGB RGBA bytes of each mean colour ``sums / weights`` into `out`, where ``weights > 0``
    (`colors.linear_to_rgba_bytes`, the same bytes, with no temporary arrays); other rows are left alone.

    Parameters
    ----------
    sums : (k, 4) float64
        Weighted sums of linear RGBA.
    weights : (k,) float64
    out : (k, 4) uint8
    """
    _kernels.encode_means(_f64(sums), _f64(weights), _srgb_thresholds(), out)


def sample_bilinear(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """(n, 4) float64 linear RGBA: the (h, w, 4) uint8 sRGB `texture` sampled bilinearly at (n, 2) `uv` (image
    convention) with the wrap modes of u and v, exactly as `accumulate_textured` samples it."""
    from ..colors import SRGB_BYTE_TO_LINEAR

    texture = np.ascontiguousarray(texture, np.uint8)
    uv = _f64(uv).reshape(-1, 2)
    out = np.empty((len(uv), 4))
    _kernels.sample_bilinear(texture, texture.shape[1], texture.shape[0], WRAP_CODES[wrap[0]], WRAP_CODES[wrap[1]],
                             uv, _f64(SRGB_BYTE_TO_LINEAR), out)
    return out
