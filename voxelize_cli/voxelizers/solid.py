"""Solid voxelization: the surface blocks plus every cell they enclose."""

from __future__ import annotations

import numpy as np

from ..errors import LimitError
from ..types import BlockList, GridOptions, SourceMesh
from .surface import voxelize_surface

_MAX_DENSE_CELLS = 1 << 30



def voxelize_solid(mesh: SourceMesh, options: GridOptions) -> BlockList:
    """Surface blocks plus interior cells, each interior cell coloured like its nearest surface block.

    A cell is interior when a flood of empty cells from outside the bounding box (6-connected)
    does not reach it; this works on meshes that are not watertight as long as the block shell
    is closed.
    """
    from scipy import ndimage  # imported here: it takes a fifth of a second and only this mode needs it

    surface = voxelize_surface(mesh, options)
    s = surface.block_size
    origin = surface.cells.min(axis=0) - 1  # one empty cell of margin all round: the outside
    dims = surface.cells.max(axis=0) - origin + 2
    volume = int(np.prod(dims))
    if volume > _MAX_DENSE_CELLS:
        raise LimitError(f"--mode solid needs a {dims[0]} x {dims[1]} x {dims[2]} grid ({volume:,} cells), "
                         f"more than {_MAX_DENSE_CELLS:,}; use a larger --block-size or --mode surface")
    local = surface.cells - origin
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[tuple(local.T)] = True
    # 6-connectivity: empty cells connect through faces only, so a closed shell of blocks (which may
    # touch only along edges diagonally) still keeps the outside out.
    labels, _ = ndimage.label(~occupied, structure=ndimage.generate_binary_structure(3, 1))
    outside = labels[0, 0, 0]  # the margin corner is always empty and outside
    interior = (labels != outside) & ~occupied
    del labels
    inner = np.argwhere(interior)
    if len(inner) + len(surface) > options.max_blocks:
        raise LimitError(f"the output would have {len(inner) + len(surface):,} blocks, more than --max-blocks "
                         f"{options.max_blocks:,}; use a larger --block-size or raise --max-blocks")
    index = np.full(tuple(dims), -1, dtype=np.int64)
    index[tuple(local.T)] = np.arange(len(surface))
    colors = surface.colors
    if len(inner):
        # nearest surface block of every cell (exact Euclidean distance transform)
        nearest = ndimage.distance_transform_edt(~occupied, return_distances=False, return_indices=True)
        near = nearest[:, inner[:, 0], inner[:, 1], inner[:, 2]].T
        del nearest
        colors = np.concatenate([colors, surface.colors[index[tuple(near.T)]]])
    cells = np.concatenate([surface.cells, inner + origin])
    order = np.lexsort((cells[:, 2], cells[:, 1], cells[:, 0]))  # canonical (x, y, z) order
    cells, colors = cells[order], colors[order]
    return BlockList(centers=cells * s, cells=cells, colors=colors, block_size=s,
                     stats={**surface.stats, "interior_blocks": len(inner)})
