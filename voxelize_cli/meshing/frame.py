"""When float32 model-space positions would lose the blocks, and the local frame that keeps them.

float32 has 24 bits: a block corner n blocks from the origin is off by up to n / 2^24 blocks, so a 1-unit
model at UTM-like coordinates (500,000, 5,000,000) comes out in slivers; blocks of 1e-40 or 1e30 units
leave float32's range. Such blocks are meshed in blocks from their lowest cell (exact in float32), and
the mesh carries the frame (`CubeMesh.offset`, `CubeMesh.scale`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..data import BlockList, VoxelGrid

#: corners up to this many blocks from the frame's origin keep 1/16 of a block in float32
_MAX_EXACT_CELLS = 1 << 20
#: block sizes (and model extents) that float32 holds with room to spare
_MIN_SIZE, _MAX_EXTENT = 1e-30, 1e30


def needs_local_frame(blocks: VoxelGrid | BlockList) -> bool:
    """Whether model-space float32 positions would be off by more than 1/16 block, or out of range."""
    if len(blocks) == 0:
        return False
    s = float(blocks.block_size)
    farthest = max(-float(blocks.cells.min()), float(blocks.cells.max())) + 1  # no |cells| copy: it was 1.6 s at 12 M
    return farthest > _MAX_EXACT_CELLS or s < _MIN_SIZE or s * farthest > _MAX_EXTENT


def to_local_frame(blocks: VoxelGrid | BlockList) -> tuple[VoxelGrid | BlockList, tuple[float, float, float], float]:
    """The blocks in blocks (size 1) from their lowest cell, and that frame: (blocks, offset, scale), where
    model space is ``offset + scale x local``."""
    origin = blocks.cells.min(axis=0)
    s = float(blocks.block_size)
    x, y, z = (float(v) for v in origin.astype(np.float64) * s)
    offset = (x, y, z)
    local: VoxelGrid | BlockList
    if isinstance(blocks, VoxelGrid):
        local = replace(blocks, cells=blocks.cells - origin, block_size=1.0)
    else:
        local = replace(blocks, cells=blocks.cells - origin, block_size=1.0,
                        centers=(blocks.centers - np.asarray(offset)) / s)
    return local, offset, s
