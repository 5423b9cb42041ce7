"""Solid voxelization: the surface blocks plus every cell they enclose."""

from __future__ import annotations

import numpy as np

from ..data import SourceMesh, VoxelGrid
from ..errors import LimitError
from ..options import GridOptions
from . import kernels
from .block_colors import uniform_color
from .grid import check_block_size, check_max_blocks, padded_frame, used_points
from .surface import grid_frame, surface_colors, surface_geometry

#: the memory the interior colours' dense grid may use (a third of the 24 GiB machines we test on), in bytes
SOLID_MEMORY_BUDGET = 8 << 30
#: bytes per cell of the box around the blocks that interior colours take: the mask and the distance
#: transform's int8 copy of it (2), its three int32 indices (12), the nearest surface block's index (int32, 4),
#: and 2 to spare (the budget the dense fill grid had, so a refusal reads as before). The fill itself needs no
#: box (`kernels.interior_runs`), so a model of one colour needs none.
COLOR_BYTES_PER_CELL = 20


def check_solid_memory(dims) -> None:
    """Refuse interior colours whose dense grid of `dims` cells would need more than `SOLID_MEMORY_BUDGET`."""
    cells = float(np.prod(np.asarray(dims, np.float64)))
    need = cells * COLOR_BYTES_PER_CELL
    if need > SOLID_MEMORY_BUDGET:
        raise LimitError(f"--mode solid needs about {need / 2**30:,.1f} GiB for its {dims[0]:,} x {dims[1]:,} x "
                         f"{dims[2]:,} grid ({cells:,.0f} cells, with its interior colours), more than "
                         f"{SOLID_MEMORY_BUDGET >> 30} GiB; use a larger --block-size or --mode surface")


def enclosed_volume(mesh: SourceMesh) -> float | None:
    """The volume a closed, consistently wound mesh encloses (divergence theorem), or None for any other mesh.

    Closed and consistent: every directed edge a -> b appears exactly once, and so does b -> a.
    """
    faces = mesh.faces
    edges, reversed_edges = kernels.edge_sums(faces)
    if edges != reversed_edges:  # the edges and the reversed edges differ: open, told with no sort
        return None
    n = np.int64(len(mesh.vertices))
    f0, f1, f2 = (faces[:, i].astype(np.int64, copy=False) for i in range(3))
    forward = np.sort(np.concatenate([f0 * n + f1, f1 * n + f2, f2 * n + f0]))
    if len(forward) == 0 or (forward[1:] == forward[:-1]).any():
        return None
    # the reversed edges are as distinct as the edges: they are all edges exactly when both sort alike
    if not np.array_equal(forward, np.sort(np.concatenate([f1 * n + f0, f2 * n + f1, f0 * n + f2]))):
        return None
    a, b, c = (mesh.vertices[faces[:, i]] for i in range(3))
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum()) / 6.0)


def check_solid_limits(mesh: SourceMesh, options: GridOptions) -> None:
    """Refuse, before any voxel work, a solid run that must exceed the interior colours' memory budget or
    --max-blocks.

    The colours' grid is the cells of the model's bounding box (plus a margin); the block count is bounded
    from below by the enclosed volume / s^3 when the mesh is closed (every point inside lies in a surface or
    an interior block). Open meshes are judged by the fill, before any colour is worked out.
    """
    s = float(options.block_size)
    points = used_points(mesh)
    check_block_size(s, points)
    dims = grid_frame(points / s)[1] + 2  # the surface's cells lie in the frame; one cell of margin all round
    if uniform_color(mesh, options) is None:
        check_solid_memory(dims)
    if np.prod(dims.astype(np.float64)) <= options.max_blocks:
        return  # even a full grid would fit
    volume = enclosed_volume(mesh)
    if volume is not None:
        check_max_blocks(volume / s**3, options.max_blocks, prefix="at least ",
                         detail=f" (the closed model encloses {volume:.4g} cubic units)")


def voxelize_solid(mesh: SourceMesh, options: GridOptions) -> VoxelGrid:
    """Surface blocks plus interior cells, each interior cell coloured like its nearest surface block.

    A cell is interior when no path of 6-connected empty cells leads from it to beyond the blocks'
    bounding box; this works on meshes that are not watertight as long as the block shell is closed.
    The interior is found from the surface cells alone (`kernels.interior_runs`), and the blocks are
    counted (and refused past --max-blocks) before any colour is worked out or any block is made.
    """
    check_solid_limits(mesh, options)
    cells, pieces, flat = surface_geometry(mesh, options)
    runs = kernels.interior_runs(cells)
    interior = kernels.run_cells(runs)
    check_max_blocks(len(cells) + interior, options.max_blocks)
    colors = surface_colors(mesh, options, cells, pieces, flat)
    del pieces
    solid = kernels.solid_cells(cells, runs) if len(runs) else cells
    return VoxelGrid(cells=solid, colors=_solid_colors(cells, colors, solid), block_size=float(options.block_size),
                     stats={"triangles": len(mesh.faces), "surface_blocks": len(cells), "interior_blocks": interior})


def _solid_colors(cells: np.ndarray, colors: np.ndarray, solid: np.ndarray) -> np.ndarray:
    """(n, 4) uint8: the colour of each `solid` cell: its surface block's (`cells`, `colors`), or, inside, its
    nearest surface block's (exact Euclidean distance over the blocks' box; one colour everywhere needs none)."""
    if len(solid) == len(cells):  # nothing inside: the surface blocks, in their (sorted) order
        return colors
    if (colors == colors[0]).all():
        return np.repeat(colors[:1], len(solid), axis=0)
    from scipy import ndimage  # imported here: it takes a fifth of a second and only this case needs it

    origin, frame_dims = padded_frame(cells)  # inside the frame that check_solid_limits budgeted
    dims = tuple(int(d) for d in frame_dims)
    local = tuple((cells - origin).T)
    empty = np.ones(dims, bool)
    empty[local] = False
    index = np.full(dims, -1, dtype=np.int32 if len(cells) < 2**31 else np.int64)
    index[local] = np.arange(len(cells))
    nearest = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
    del empty
    near = nearest.reshape(3, -1)[:, np.ravel_multi_index(tuple((solid - origin).T), dims)]
    del nearest
    return colors[index[tuple(near)]]
