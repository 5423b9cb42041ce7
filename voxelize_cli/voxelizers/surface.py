"""Exact surface voxelization: every grid cell whose cube intersects a triangle, once.

Triangle/box overlap is the separating-axis test of Akenine-Moeller (13 axes: the box's 3 face
normals, the triangle's normal and the 9 cross products of triangle edges with box axes), run in
compiled code (`kernels`) on the cells of each triangle's bounding box that lie near its plane.
A triangle that only touches a cell (a shared face, edge or corner) counts as intersecting it,
unless the cell lies outside the triangle's box (``floor(corner + 0.5)`` per axis): a vertex exactly
on a cell face belongs to the cell above.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..colors import linear_to_rgba_bytes
from ..data import SourceMesh, VoxelGrid
from ..errors import LimitError
from ..gather import concatenate
from ..options import GridOptions
from ..threads import worker_threads
from . import color_kernels, kernels
from .block_colors import block_colors, shade_table, uniform_color
from .grid import bounds, check_block_size, check_max_blocks, distinct, unpack_keys, used_points
from .visibility import exposed_faces, visible_pieces

_FACES_PER_THREAD = 2000  # below this, starting threads costs more than it saves
# the cells a face meets, at most: sqrt(3) per unit of area and 3 per unit of its box's longest side, plus 1
_CELLS_PER_AREA, _CELLS_PER_SIDE = np.sqrt(3), 3
_CELLS_PER_THREAD = 5000  # likewise in estimated cells, for a model of few large triangles
_WEIGHED_FACES = 1 << 16  # up to this many faces, the slices are cut by each face's estimated cells
# What a texel of a face costs its shading, in cells: the milk truck at 512 took 0.32 us a cell and 0.1 us a
# texel. A piece over more than 256 texel cells is sampled instead, so a face's texels count up to 256 a cell.
_TEXEL_COST, _TEXELS_PER_CELL = 0.3, 256


def grid_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest cell (3,) and extent (3,) of the cells that any triangle's bounding box covers.

    Parameters
    ----------
    points : (n, 3) float64
        The vertices that faces use, in grid units.
    """
    lo, hi = bounds(points)
    origin = np.floor(lo + 0.5).astype(np.int64)
    dims = np.floor(hi + 0.5).astype(np.int64) - origin + 1
    if np.prod(dims.astype(np.float64)) >= 2.0**62:
        raise LimitError(f"the model spans {dims[0]:,} x {dims[1]:,} x {dims[2]:,} blocks, too many to index; "
                         "use a larger --block-size (or remove stray far-away geometry)")
    return origin, dims


@dataclass(frozen=True, eq=False)
class SurfacePieces:
    """The parts of the surface inside each cell: one piece per (triangle, cell) pair that meet.

    Attributes
    ----------
    points : (n, 3) float64
        Vertices in grid units (block size 1).
    faces : (m, 3) integer
    tri : (h,) int64
        Triangle of each piece, non-decreasing.
    area : (h,) float64
        Area of the piece in grid units (0: the triangle only touches the cell).
    centroid : (h, 2) float64
        Barycentric (b1, b2) of the piece's centroid in its triangle.
    block : (h,) int64
        Index of each piece's cell in `cells`.
    cells : (k, 3) int64
        Each block's cell: the distinct cells in (x, y, z) order (the pieces' packed keys, ranked, are not
        kept: a piece's cell is ``cells[block]``).
    origin, dims : (3,) int64
    shade : (h, 5) float64 or None
        Each piece's share of its texture (`kernels.surface_hits`), where the colours will want it.
    """

    points: np.ndarray
    faces: np.ndarray
    tri: np.ndarray
    area: np.ndarray
    centroid: np.ndarray
    block: np.ndarray
    cells: np.ndarray
    origin: np.ndarray
    dims: np.ndarray
    shade: np.ndarray | None = None


def face_cells(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) float64: a quick estimate of the cells each face meets, as `estimated_blocks` counts them: sqrt(3)
    area plus 3 x the longest side of its box plus 1, for points (n, 3) in grid units and faces (m, 3) int64.
    Not finite (a huge or broken face) counts as 2^62."""
    corners = points[faces]  # (m, 3, 3)
    with np.errstate(all="ignore"):
        area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
        side = np.max(np.ptp(corners, axis=1), axis=1)
        cells = _CELLS_PER_AREA * area + _CELLS_PER_SIDE * side + 1
    return np.where(np.isfinite(cells), np.minimum(cells, 2.0**62), 2.0**62)


def face_work(points: np.ndarray, faces: np.ndarray, table: tuple | None = None) -> np.ndarray:
    """(m,) float64: the estimated work of each face in cells, `face_cells`, plus with a texture table that
    shades the pieces its texels (`color_kernels.face_texels`, at most `_TEXELS_PER_CELL` a cell) at `_TEXEL_COST`."""
    work = face_cells(points, faces)
    if table is not None:
        work += _TEXEL_COST * np.minimum(color_kernels.face_texels(table, faces), _TEXELS_PER_CELL * work)
    return work


def slice_bounds(points: np.ndarray, faces: np.ndarray, threads: int, table: tuple | None = None) -> np.ndarray:
    """(parts + 1,) int64 strictly rising from 0 to m (or [0, 0]): the consecutive slices of the faces that
    `_in_parallel` hands out, four a thread (one slice where there is too little work for two threads).

    Up to `_WEIGHED_FACES` faces, the slices hold equal estimated work (`face_work`). A model
    of a few large triangles (a textured box, a spider of 1,368) has its work in them, not in their number,
    and the milk truck's detailed texture lies on its last tenth of faces. Past that many faces, equal numbers
    of faces (the per-face estimate would cost more than the imbalance it fixes)."""
    m = len(faces)
    if threads < 2:
        return np.array([0, m], np.int64)
    if m <= _WEIGHED_FACES:
        cumulative = np.cumsum(face_work(points, faces, table))
        total = float(cumulative[-1]) if m else 0.0
        threads = min(threads, max(1, int(total // _CELLS_PER_THREAD)), max(1, m))
        if threads == 1:
            return np.array([0, m], np.int64)
        targets = total * np.arange(1, 4 * threads) / (4 * threads)
        inner = np.minimum(np.searchsorted(cumulative, targets, side="right"), m)
        return distinct(np.concatenate(([0], inner, [m])).astype(np.int64))  # a face heavier than a slice: fewer
    threads = min(threads, max(1, m // _FACES_PER_THREAD))
    return np.linspace(0, m, 4 * threads + 1).astype(np.int64)


def _in_parallel(work, points: np.ndarray, faces: np.ndarray, table: tuple | None = None) -> list:
    """`work(start, stop)` on consecutive slices of the faces (`slice_bounds`, by the table's texels too when
    `work` shades), in threads (the kernels release the GIL); the results in face order. The slices do not
    depend on the machine beyond the number of threads.

    Four slices a thread, taken as threads come free: triangles differ in their cells, so equal slices are not
    equal work, and a smaller slice's output grows with fewer copies (the dragon at 1024, keys only: 0.55-0.60
    s in two slices, 0.46-0.49 s in eight)."""
    threads = worker_threads()
    bounds = slice_bounds(points, faces, threads, table)
    if len(bounds) == 2:
        return [work(0, len(faces))]
    with ThreadPoolExecutor(min(threads, len(bounds) - 1)) as pool:
        return list(pool.map(lambda i: work(bounds[i], bounds[i + 1]), range(len(bounds) - 1)))


def _hits_in_parallel(points: np.ndarray, faces: np.ndarray, origin: np.ndarray, dims: np.ndarray, clip: bool,
                      table: tuple | None = None):
    """`kernels.surface_hits` on consecutive slices of the faces in threads, joined in face order.

    The output does not depend on the number of threads.
    """
    points, faces = np.ascontiguousarray(points, np.float64), np.ascontiguousarray(faces, np.int64)
    parts = _in_parallel(lambda a, b: kernels.surface_hits_raw(points, faces, origin, dims, a, b, clip, table=table),
                         points, faces, table)
    return kernels.wrap_hits(parts[0] if len(parts) == 1 else kernels.join_hits(parts, worker_threads()))


def surface_pieces(mesh: SourceMesh, s: float, table: tuple | None = None) -> tuple[SurfacePieces, np.ndarray]:
    """Every (triangle, cell) pair where the triangle meets the cell, clipped to it, and the distinct cells
    (a model of one flat colour needs only the cells: `surface_cells`).

    Parameters
    ----------
    mesh : SourceMesh
    s : float
        Block size.
    table : tuple or None
        A `color_kernels.texture_table` (`block_colors.shade_table`): the pieces are shaded by it as they are
        clipped, so the colours need not clip them again.

    Returns
    -------
    pieces : SurfacePieces
    cells : (k, 3) int64
        The distinct cells in (x, y, z) order.
    """
    points = mesh.vertices / s
    origin, dims = grid_frame(used_points(mesh, points))
    tri, key, area, centroid, *shade = _hits_in_parallel(points, mesh.faces, origin, dims, True, table)
    unique, block, _ = kernels.rank_keys(key)  # each block's first piece: only a few are wanted, later
    del key  # each piece's cell is its block's: 8 bytes a piece less from here on
    cells = unpack_keys(unique, origin, dims)
    del unique
    pieces = SurfacePieces(points=points, faces=mesh.faces, tri=tri, area=area, centroid=centroid, block=block,
                           cells=cells, origin=origin, dims=dims, shade=shade[0] if shade else None)
    return pieces, cells


def surface_cells(mesh: SourceMesh, s: float) -> np.ndarray:
    """The distinct cells (k, 3) int64, in (x, y, z) order, that the surface meets: `surface_pieces`
    without the pieces, for a model of one flat colour (no clipping, no rank of each piece)."""
    points = mesh.vertices / s
    origin, dims = grid_frame(used_points(mesh, points))
    faces = np.ascontiguousarray(mesh.faces, np.int64)
    parts = _in_parallel(lambda a, b: kernels.surface_keys(points, faces, origin, dims, a, b), points, faces)
    return unpack_keys(distinct(concatenate(parts)), origin, dims)


def estimated_blocks(mesh: SourceMesh, s: float) -> int:
    """A quick over-estimate of the surface pass's work in blocks, before any per-cell work: sqrt(3) area / s^2
    plus 3 x the triangles' lengths / s plus the triangles (a sliver or a collinear triangle has no area but
    a length: the pass walks its cells)."""
    area, extent = kernels.surface_measures(mesh.vertices, mesh.faces)
    blocks = _CELLS_PER_AREA * area / (s * s) + _CELLS_PER_SIDE * extent / s
    if not np.isfinite(blocks):  # squares past float64 (1e308) or below it (1e-310): measure in grid units
        area, extent = kernels.surface_measures(mesh.vertices / s, mesh.faces)
        blocks = _CELLS_PER_AREA * area + _CELLS_PER_SIDE * extent
    return int(min(blocks, 2.0**62)) + len(mesh.faces)


def surface_geometry(mesh: SourceMesh, options: GridOptions) -> tuple[np.ndarray, SurfacePieces | None, np.ndarray | None]:
    """The cells that the surface passes through (refused past --max-blocks), and what their colours need.

    Returns
    -------
    cells : (k, 3) int64
        Distinct, in (x, y, z) order.
    pieces : SurfacePieces or None
        None when the model has one flat colour (its pieces' areas cannot matter).
    flat : (4,) float64 or None
        That one linear colour, or None.
    """
    s = float(options.block_size)
    check_block_size(s, used_points(mesh))
    estimate = estimated_blocks(mesh, s)
    if estimate > 4 * options.max_blocks:  # an over-estimate: refuse only far past the limit
        check_max_blocks(estimate, options.max_blocks, prefix="about ")
    flat = uniform_color(mesh, options)
    if flat is None:
        pieces, cells = surface_pieces(mesh, s, shade_table(mesh, options))
    else:
        pieces, cells = None, surface_cells(mesh, s)
    check_max_blocks(len(cells), options.max_blocks)
    return cells, pieces, flat


def surface_colors(mesh: SourceMesh, options: GridOptions, cells: np.ndarray, pieces: SurfacePieces | None,
                   flat: np.ndarray | None) -> np.ndarray:
    """(k, 4) uint8 sRGB: the colour of each of `surface_geometry`'s cells, per `options.color_mode`, from the
    surface that `options.color_source` names."""
    if flat is not None:
        return np.repeat(linear_to_rgba_bytes(flat[None]), len(cells), axis=0)
    if options.color_source == "visible":
        return block_colors(mesh, pieces, len(cells), options, visible_pieces(pieces, cells, exposed_faces(cells)))
    return block_colors(mesh, pieces, len(cells), options)


def voxelize_surface(mesh: SourceMesh, options: GridOptions) -> VoxelGrid:
    """One block per cell that the surface passes through, coloured per `options.color_mode` from the surface
    that `options.color_source` names."""
    cells, pieces, flat = surface_geometry(mesh, options)
    colors = surface_colors(mesh, options, cells, pieces, flat)
    return VoxelGrid(cells=cells, colors=colors, block_size=float(options.block_size),
                     stats={"triangles": len(mesh.faces), "surface_blocks": len(cells)})
