"""Lean block meshes: only the faces between a block and an empty cell, merged or made watertight.

- ``culled``: every exposed block face as a quad (4 vertices of its own, so colour and normal are
  per face);
- ``greedy``: exposed faces merged, plane by plane, into rectangles of one colour: maximal runs
  along a row, and runs of the same extent and colour in consecutive rows into one rectangle;
- ``watertight``: the culled faces with shared vertices, a closed oriented 2-manifold: where blocks
  meet only along an edge or at a corner, each block gets its own copy of the shared edge or
  vertex. Colours are per triangle.

The work is done in compiled code (``_meshing.c``), in time linear in the blocks.
"""

from __future__ import annotations

import numpy as np

from .. import _meshing
from ..data import BlockList, CubeMesh, QuadMesh
from ..errors import LimitError


def _cells(blocks: BlockList) -> np.ndarray:
    cells = np.ascontiguousarray(blocks.cells, dtype=np.int64)
    if len(cells):
        extent = (cells.max(axis=0) - cells.min(axis=0) + 3).astype(np.float64)
        if np.prod(2 * extent + 1) * 8 >= 2.0**63:
            raise LimitError("the blocks span too large a grid to mesh; use a larger --block-size")
    return cells


def _packed_colors(colors: np.ndarray) -> np.ndarray:
    """(k, 4) uint8 RGBA as (k,) uint32, for comparing colours in one go."""
    return np.ascontiguousarray(colors, dtype=np.uint8).view(np.uint32).reshape(-1)


def _unpacked(packed: bytes) -> np.ndarray:
    """`_packed_colors` undone: (q,) uint32 bytes as (q, 4) uint8."""
    return np.frombuffer(packed, np.uint8).reshape(-1, 4)


def block_quads(blocks: BlockList, merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exposed faces of the blocks, merged into one-colour rectangles when `merge`.

    Returns
    -------
    corners : (q, 4, 3) int64
        Corners in doubled coordinates (cell c spans 2c - 1 .. 2c + 1), counter-clockwise from outside.
    dirs : (q,) uint8
        Face direction, 0..5 for +X, -X, +Y, -Y, +Z, -Z.
    colors : (q, 4) uint8
        The colour of the quad's blocks.
    """
    corners, dirs, colors = _meshing.block_faces(_cells(blocks), _packed_colors(blocks.colors), merge)
    return np.frombuffer(corners, np.int64).reshape(-1, 4, 3), np.frombuffer(dirs, np.uint8), _unpacked(colors)


def _mesh_quads(blocks: BlockList, merge: bool) -> QuadMesh:
    # The compiled mesher writes float32 positions itself (corner x s / 2, rounded as numpy rounds), so
    # the int64 corners and a float64 copy of them (192 bytes a quad) are never made.
    positions, dirs, colors = _meshing.block_faces(_cells(blocks), _packed_colors(blocks.colors), merge,
                                                   blocks.block_size / 2)
    return QuadMesh(positions=np.frombuffer(positions, np.float32).reshape(-1, 3),
                    directions=np.frombuffer(dirs, np.uint8), quad_colors=_unpacked(colors))


def mesh_culled(blocks: BlockList) -> QuadMesh:
    """Only the faces between a block and an empty cell; 4 vertices and 2 triangles each."""
    return _mesh_quads(blocks, merge=False)


def mesh_greedy(blocks: BlockList) -> QuadMesh:
    """Culled faces merged into maximal one-colour rectangles, plane by plane."""
    return _mesh_quads(blocks, merge=True)


def mesh_watertight(blocks: BlockList) -> CubeMesh:
    """A closed, oriented 2-manifold of the culled faces: shared vertices, colour per triangle.

    Every edge belongs to exactly two triangles; there are no T-junctions (all faces are unit
    squares on the grid) and no zero-area triangles; the enclosed volume is blocks x s^3.
    """
    points, quads, _, block = _meshing.watertight_faces(_cells(blocks))
    points = np.frombuffer(points, np.int64).reshape(-1, 3)
    quads = np.frombuffer(quads, np.int64).reshape(-1, 4)
    block = np.frombuffer(block, np.int64)
    indices = quads[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3).astype(np.uint32)
    return CubeMesh(positions=(points * (blocks.block_size / 2)).astype(np.float32), indices=indices,
                    face_colors=np.repeat(blocks.colors[block], 2, axis=0))
