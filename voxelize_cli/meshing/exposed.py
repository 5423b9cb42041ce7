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
from ..data import Blocks, CubeMesh, QuadMesh
from ..errors import LimitError
from ..gather import in_row_ranges, take_rows
from ..threads import worker_threads
from ..voxelizers.grid import bounds

#: the least cells a thread of the compiled mesher takes (fewer blocks: fewer threads, one under twice this)
GRAIN_CELLS = 65536


def _cells(blocks: Blocks) -> np.ndarray:
    cells = np.ascontiguousarray(blocks.cells, dtype=np.int64)
    if len(cells):
        lo, hi = bounds(cells)
        extent = (hi - lo + 3).astype(np.float64)
        if np.prod(2 * extent + 1) * 8 >= 2.0**63:
            raise LimitError("the blocks span too large a grid to mesh; use a larger --block-size")
    return cells


def _packed_colors(colors: np.ndarray) -> np.ndarray:
    """(k, 4) uint8 RGBA as (k,) uint32, for comparing colours in one go."""
    return np.ascontiguousarray(colors, dtype=np.uint8).view(np.uint32).reshape(-1)


def _unpacked(packed: bytes) -> np.ndarray:
    """`_packed_colors` undone: (q,) uint32 bytes as (q, 4) uint8."""
    return np.frombuffer(packed, np.uint8).reshape(-1, 4)


def block_quads(blocks: Blocks, merge: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def _mesh_quads(blocks: Blocks, merge: bool) -> QuadMesh:
    # The compiled mesher writes float32 positions itself (corner x s / 2, rounded as numpy rounds), so
    # the int64 corners and a float64 copy of them (192 bytes a quad) are never made.
    positions, dirs, colors = _meshing.block_faces(_cells(blocks), _packed_colors(blocks.colors), merge,
                                                   blocks.block_size / 2, worker_threads(), GRAIN_CELLS)
    return QuadMesh(positions=np.frombuffer(positions, np.float32).reshape(-1, 3),
                    directions=np.frombuffer(dirs, np.uint8), quad_colors=_unpacked(colors),
                    grid=blocks.block_size / 2)


def mesh_culled(blocks: Blocks) -> QuadMesh:
    """Only the faces between a block and an empty cell; 4 vertices and 2 triangles each."""
    return _mesh_quads(blocks, merge=False)


def mesh_greedy(blocks: Blocks) -> QuadMesh:
    """Culled faces merged into maximal one-colour rectangles, plane by plane."""
    return _mesh_quads(blocks, merge=True)


def mesh_watertight(blocks: Blocks) -> CubeMesh:
    """A closed, oriented 2-manifold of the culled faces: shared vertices, colour per triangle.

    Every edge belongs to exactly two triangles and every vertex's triangles make one fan; there are no
    T-junctions and no zero-area triangles; the enclosed volume is blocks x s^3.

    Around each lattice point the faces are grouped into fans (`_meshing.watertight_faces`): two faces
    that share an edge there are in one fan, and where two blocks meet only along an edge (four faces on
    it) each block's two faces pair. That makes every vertex manifold. An edge-contact edge whose ends both
    close into one fan (the blocks are joined around both ends, as where full layers cap the edge) would
    still carry the four faces on one pair of vertices: each block's pair gets a vertex of its own at the
    edge's midpoint (`_split_shared_edges`), so the two copies of the edge are distinct.
    """
    points, quads, _, block, contact = _meshing.watertight_faces(_cells(blocks), worker_threads(), GRAIN_CELLS // 2)
    points = np.frombuffer(points, np.int64).reshape(-1, 3)
    quads = np.frombuffer(quads, np.int64).reshape(-1, 4)
    block = np.frombuffer(block, np.int64)
    contact = np.frombuffer(contact, np.uint8)
    points, indices, triangle_quad = _split_shared_edges(points, quads, block, contact)
    quad_colors = take_rows(blocks.colors, block)
    positions = np.empty(points.shape, np.float32)

    def scale(lo: int, hi: int) -> None:  # (points x s / 2) in float64, then float32, in row ranges
        positions[lo:hi] = points[lo:hi] * (blocks.block_size / 2)

    in_row_ranges(scale, len(points))
    return CubeMesh(positions=positions, indices=indices,
                    face_colors=np.repeat(quad_colors, 2, axis=0) if triangle_quad is None else quad_colors[triangle_quad],
                    grid=blocks.block_size / 2)


def _split_shared_edges(points: np.ndarray, quads: np.ndarray, block: np.ndarray, contact: np.ndarray):
    """Triangles of the quads, each quad as two, except quads with an edge that four quads share by their
    vertex indices: those get a vertex at that edge's midpoint (one per block: a block's two quads there
    share it) and one at their own centre, and become a fan of triangles around the centre.

    Parameters
    ----------
    points : (n, 3) int64
        Doubled lattice coordinates (every midpoint and face centre is a lattice point too).
    quads : (q, 4) int64
        Vertex indices, counter-clockwise from outside.
    block : (q,) int64
    contact : (q,) uint8
        Bit e: edge e (corner e to e + 1) is where two blocks touch along an edge only (four quads on it).

    Returns
    -------
    points : (n', 3) int64
        `points` and the new vertices after them.
    indices : (t, 3) uint32
    triangle_quad : (t,) int64 or None
        The quad of each triangle; None when every quad is two triangles (quad i: triangles 2i, 2i + 1).
    """
    n, q = len(points), len(quads)
    plain = quads[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 3)
    candidates = np.flatnonzero(contact)
    start, end = quads[candidates], np.roll(quads[candidates], -1, axis=1)  # edge e: corner e to corner e + 1
    key = np.minimum(start, end) * n + np.maximum(start, end)  # (c, 4): undirected edges
    at_contact = (contact[candidates, None] >> np.arange(4, dtype=np.uint8)) & 1 == 1
    keys, counts = np.unique(key[at_contact], return_counts=True)
    split_keys = keys[counts > 2]  # a contact edge whose two pairs of quads got the same two vertices
    if len(split_keys) == 0:
        return points, plain.astype(np.uint32), None
    split = at_contact & np.isin(key, split_keys)  # (c, 4)
    rows = np.flatnonzero(split.any(axis=1))
    touched = candidates[rows]  # the quads to re-triangulate; below, arrays of theirs are indexed 0..len - 1
    start, end, key, split = start[rows], end[rows], key[rows], split[rows]
    local, corner = np.nonzero(split)  # one midpoint per (edge, block)
    if n + len(local) + len(touched) >= 2**32:
        raise LimitError("the watertight mesh needs more than 2^32 vertices; use a larger --block-size")
    groups, group = np.unique(np.column_stack([key[local, corner], block[touched[local]]]), axis=0,
                              return_inverse=True)
    group = group.reshape(-1)
    first = np.zeros(len(groups), np.int64)
    first[group[::-1]] = np.arange(len(group))[::-1]  # a quad-edge of each group
    midpoints = (points[start[local[first], corner[first]]] + points[end[local[first], corner[first]]]) // 2
    mid_id = np.full((len(touched), 4), -1, np.int64)
    mid_id[local, corner] = n + group
    centre_id = n + len(groups) + np.arange(len(touched))
    centres = points[quads[touched]].sum(axis=1) // 4
    # each touched quad as a ring of up to 8 vertices (corner, then the midpoint of the edge after it, if any)
    ring = np.stack([quads[touched], mid_id], axis=2).reshape(len(touched), 8)
    present = ring >= 0
    position = np.cumsum(present, axis=1) - 1
    size = present.sum(axis=1)
    at, slot = np.nonzero(present)
    compact = np.empty((len(touched), 8), np.int64)
    compact[at, position[at, slot]] = ring[at, slot]
    following = (position[at, slot] + 1) % size[at]
    fan = np.column_stack([centre_id[at], compact[at, position[at, slot]], compact[at, following]])
    # every quad's triangles in quad order: the others as two, the touched ones as their fan
    keep = np.ones(q, bool)
    keep[touched] = False
    triangle_quad = np.r_[np.repeat(np.flatnonzero(keep), 2), touched[at]]
    order = np.argsort(triangle_quad, kind="stable")
    indices = np.r_[plain.reshape(q, 2, 3)[keep].reshape(-1, 3), fan][order]
    return np.r_[points, midpoints, centres], indices.astype(np.uint32), triangle_quad[order]
