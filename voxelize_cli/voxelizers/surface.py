"""Exact surface voxelization: every grid cell whose cube intersects a triangle, once.

Triangle/box overlap is the separating-axis test of Akenine-Moeller (13 axes: the box's 3 face
normals, the triangle's normal and the 9 cross products of triangle edges with box axes), run on
every (triangle, candidate cell) pair of each triangle's bounding box at once, in chunks.
A triangle that only touches a cell (a shared face, edge or corner) counts as intersecting it.
"""

from __future__ import annotations

import numpy as np

from ..errors import LimitError
from ..types import BlockList, GridOptions, SourceMesh
from .color import block_colors
from .grid import check_block_size, pack_cells, unpack_keys

_PAIRS_PER_CHUNK = 1 << 20


def candidate_ranges(grid_tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First cell (m, 3) int64 and cell counts (m, 3) of each triangle's bounding box, in grid units."""
    lo = np.floor(grid_tri.min(axis=1) + 0.5).astype(np.int64)
    hi = np.floor(grid_tri.max(axis=1) + 0.5).astype(np.int64)
    return lo, hi - lo + 1


def _min3(a, b, c):
    return np.minimum(np.minimum(a, b), c)


def _max3(a, b, c):
    return np.maximum(np.maximum(a, b), c)


def triangle_box_overlap(v: np.ndarray) -> np.ndarray:
    """Separating-axis test of triangles against the cube [-0.5, 0.5]^3.

    Parameters
    ----------
    v : (p, 3, 3) float64
        Triangle corners relative to the cell centre, in block units.

    Returns
    -------
    (p,) bool
        True where the triangle and the closed cube share a point (touching counts).
    """
    half = 0.5
    # corners as columns: c[k][axis] is an (p,) array
    c = [[v[:, k, axis] for axis in range(3)] for k in range(3)]
    hit = np.ones(len(v), dtype=bool)
    for axis in range(3):  # the box's face normals
        hit &= ~((_min3(c[0][axis], c[1][axis], c[2][axis]) > half) | (_max3(c[0][axis], c[1][axis], c[2][axis]) < -half))
    edges = [[c[(k + 1) % 3][axis] - c[k][axis] for axis in range(3)] for k in range(3)]
    for e in edges:  # the 9 directions edge x box axis
        for axis in range(3):
            j, k = (axis + 1) % 3, (axis + 2) % 3
            # a = cross(e, unit(axis)) has a[j] = e[k], a[k] = -e[j]
            p0, p1, p2 = (e[k] * c[i][j] - e[j] * c[i][k] for i in range(3))
            r = half * (np.abs(e[k]) + np.abs(e[j]))
            hit &= ~((_min3(p0, p1, p2) > r) | (_max3(p0, p1, p2) < -r))
    e0, e1 = edges[0], edges[1]
    normal = [e0[1] * e1[2] - e0[2] * e1[1], e0[2] * e1[0] - e0[0] * e1[2], e0[0] * e1[1] - e0[1] * e1[0]]
    d = normal[0] * c[0][0] + normal[1] * c[0][1] + normal[2] * c[0][2]
    hit &= np.abs(d) <= half * (np.abs(normal[0]) + np.abs(normal[1]) + np.abs(normal[2]))  # the plane
    return hit


def surface_pairs(triangles: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Every (triangle, cell) pair where the triangle intersects the cell.

    Returns
    -------
    tri : (h,) int64
    cells : (h, 3) int64
    """
    grid = triangles / s
    lo, size = candidate_ranges(grid)
    counts = size.prod(axis=1)
    ends = np.cumsum(counts)
    total = int(ends[-1]) if len(ends) else 0
    out_tri, out_cells = [], []
    for start in range(0, total, _PAIRS_PER_CHUNK):
        ids = np.arange(start, min(total, start + _PAIRS_PER_CHUNK), dtype=np.int64)
        tri = np.searchsorted(ends, ids, side="right")
        r = ids - (ends[tri] - counts[tri])
        sz = size[tri]
        local = np.stack([r // (sz[:, 1] * sz[:, 2]), (r // sz[:, 2]) % sz[:, 1], r % sz[:, 2]], axis=1)
        cells = lo[tri] + local
        hit = triangle_box_overlap(grid[tri] - cells[:, None, :])
        out_tri.append(tri[hit])
        out_cells.append(cells[hit])
    if not out_tri:
        return np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    return np.concatenate(out_tri), np.concatenate(out_cells)


def estimated_blocks(triangles: np.ndarray, s: float) -> int:
    """A quick over-estimate of surface blocks, before any per-cell work: sqrt(3) area / s^2 + triangles."""
    area = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
    return int(np.sqrt(3) * area.sum() / (s * s)) + len(triangles)


def voxelize_surface(mesh: SourceMesh, options: GridOptions) -> BlockList:
    """One block per cell that the surface passes through, coloured per `options.color_mode`."""
    s = float(options.block_size)
    check_block_size(s, mesh.vertices[mesh.faces])
    triangles = mesh.triangles
    estimate = estimated_blocks(triangles, s)
    if estimate > 4 * options.max_blocks:
        raise LimitError(f"the output would have about {estimate:,} blocks, more than --max-blocks "
                         f"{options.max_blocks:,}; use a larger --block-size or raise --max-blocks")
    tri, cells = surface_pairs(triangles, s)
    origin = cells.min(axis=0) if len(cells) else np.zeros(3, np.int64)
    dims = (cells.max(axis=0) - origin + 1) if len(cells) else np.ones(3, np.int64)
    keys, first = np.unique(pack_cells(cells, origin, dims), return_index=True)
    if len(keys) > options.max_blocks:
        raise LimitError(f"the output would have {len(keys):,} blocks, more than --max-blocks {options.max_blocks:,}; "
                         "use a larger --block-size or raise --max-blocks")
    coords = unpack_keys(keys, origin, dims)
    # np.unique's first index points at the lowest-numbered pair, hence the lowest triangle per cell
    colors = block_colors(mesh, coords, s, options, fallback_tri=tri[first])
    return BlockList(centers=coords * s, cells=coords, colors=colors, block_size=s,
                     stats={"triangles": len(triangles), "surface_blocks": len(coords)})
