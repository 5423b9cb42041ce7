"""Solid voxelization: the surface blocks plus every cell they enclose."""

from __future__ import annotations

import numpy as np

from ..data import GridOptions, SourceMesh, VoxelGrid
from ..errors import LimitError
from . import kernels
from .block_colors import uniform_color
from .grid import check_block_size, check_max_blocks, used_points
from .surface import grid_frame, voxelize_surface

#: the memory the fill may use (a third of the 24 GiB machines we test on), in bytes
SOLID_MEMORY_BUDGET = 8 << 30
#: bytes per cell of the dense grid: the fill's byte and a mask of it; interior colours add the nearest
#: surface block's index (int32), the distance transform's input and its three int32 indices
FILL_BYTES_PER_CELL, COLOR_BYTES_PER_CELL = 2, 18
SURFACE, OUTSIDE = 1, 2  # cells of the fill's grid (0: empty)


def solid_bytes(dims, colored: bool) -> float:
    """The bytes the fill's dense grid of `dims` cells needs (with `colored`: the interior colours too)."""
    return float(np.prod(np.asarray(dims, np.float64))) * (FILL_BYTES_PER_CELL + (COLOR_BYTES_PER_CELL if colored else 0))


def check_solid_memory(dims, colored: bool) -> None:
    """Refuse a fill that would need more than `SOLID_MEMORY_BUDGET` bytes."""
    need = solid_bytes(dims, colored)
    if need > SOLID_MEMORY_BUDGET:
        cells = float(np.prod(np.asarray(dims, np.float64)))
        why = ", with its interior colours" if colored else ""
        raise LimitError(f"--mode solid needs about {need / 2**30:,.1f} GiB for its {dims[0]:,} x {dims[1]:,} x "
                         f"{dims[2]:,} grid ({cells:,.0f} cells{why}), more than {SOLID_MEMORY_BUDGET >> 30} GiB; "
                         "use a larger --block-size or --mode surface")


def enclosed_volume(mesh: SourceMesh) -> float | None:
    """The volume a closed, consistently wound mesh encloses (divergence theorem), or None for any other mesh.

    Closed and consistent: every directed edge a -> b appears exactly once, and so does b -> a.
    """
    faces = mesh.faces
    n = np.int64(len(mesh.vertices))
    edges = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    forward = np.sort(edges[:, 0] * n + edges[:, 1])
    if len(forward) == 0 or (forward[1:] == forward[:-1]).any():
        return None
    backward = edges[:, 1] * n + edges[:, 0]
    at = np.searchsorted(forward, backward)
    if (at >= len(forward)).any() or (forward[np.minimum(at, len(forward) - 1)] != backward).any():
        return None
    a, b, c = (mesh.vertices[faces[:, i]] for i in range(3))
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def check_solid_limits(mesh: SourceMesh, options: GridOptions) -> None:
    """Refuse, before any voxel work, a solid run that must exceed the memory budget or --max-blocks.

    The grid is bounded by the cells of the model's bounding box (plus a margin); the block count from
    below by the enclosed volume / s^3 when the mesh is closed (every point inside lies in a surface or an
    interior block). Open meshes are judged after the fill, as before.
    """
    s = float(options.block_size)
    points = used_points(mesh)
    check_block_size(s, points)
    dims = grid_frame(points / s)[1] + 2  # the surface's cells lie in the frame; one cell of margin all round
    check_solid_memory(dims, uniform_color(mesh, options) is None)
    if np.prod(dims.astype(np.float64)) <= options.max_blocks:
        return  # even a full grid would fit
    volume = enclosed_volume(mesh)
    if volume is not None:
        check_max_blocks(volume / s**3, options.max_blocks, prefix="at least ",
                         detail=f" (the closed model encloses {volume:.4g} cubic units)")


def voxelize_solid(mesh: SourceMesh, options: GridOptions) -> VoxelGrid:
    """Surface blocks plus interior cells, each interior cell coloured like its nearest surface block.

    A cell is interior when a flood of empty cells from outside the bounding box (6-connected)
    does not reach it; this works on meshes that are not watertight as long as the block shell
    is closed. The flood runs on a byte a cell (`kernels.flood_outside`), and the blocks are counted
    (and refused past --max-blocks) before any of them is made.
    """
    check_solid_limits(mesh, options)
    surface = voxelize_surface(mesh, options)
    s = surface.block_size
    origin = surface.cells.min(axis=0) - 1  # one empty cell of margin all round: the outside
    dims = surface.cells.max(axis=0) - origin + 2  # inside the frame that check_solid_limits budgeted
    local = surface.cells - origin
    grid = np.zeros(tuple(dims), dtype=np.uint8)  # 0 empty, 1 surface, 2 outside
    grid[tuple(local.T)] = SURFACE
    # 6-connectivity: empty cells connect through faces only, so a closed shell of blocks (which may
    # touch only along edges diagonally) still keeps the outside out.
    outside = kernels.flood_outside(grid, tuple(dims))
    total = grid.size - outside
    check_max_blocks(total, options.max_blocks)
    solid = np.flatnonzero(grid.reshape(-1) != OUTSIDE)  # in (x, y, z) order, as the cells are sorted
    cells = np.column_stack(np.unravel_index(solid, tuple(dims))) + origin
    colors = _solid_colors(surface, grid, local, solid)
    return VoxelGrid(cells=cells, colors=colors, block_size=s,
                     stats={**surface.stats, "interior_blocks": total - len(surface)})


def _solid_colors(surface: VoxelGrid, grid: np.ndarray, local: np.ndarray, solid: np.ndarray) -> np.ndarray:
    """(k, 4) uint8: the colour of each solid cell (flat indices `solid` into `grid`): its surface block's,
    or, inside, its nearest surface block's (exact Euclidean distance; one colour everywhere needs none)."""
    colors = surface.colors
    if len(solid) == len(surface):  # nothing inside: the surface blocks, in their (sorted) order
        return colors
    if (colors == colors[0]).all():
        return np.repeat(colors[:1], len(solid), axis=0)
    from scipy import ndimage  # imported here: it takes a fifth of a second and only this case needs it

    index = np.full(grid.shape, -1, dtype=np.int32 if len(surface) < 2**31 else np.int64)
    index[tuple(local.T)] = np.arange(len(surface))
    nearest = ndimage.distance_transform_edt(grid != SURFACE, return_distances=False, return_indices=True)
    near = nearest.reshape(3, -1)[:, solid]
    del nearest
    return colors[index[tuple(near)]]
