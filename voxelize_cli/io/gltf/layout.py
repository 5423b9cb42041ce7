"""How a mesh is laid out for glTF: each vertex once for each colour it has (identical ones shared), no
normals (the faces are flat, and readers compute flat normals where NORMAL is absent: glTF 2.0, 3.7.2.1),
cut into primitives ("pieces") of at most 65,535 vertices, so that every index is an unsigned short.

A big mesh is cut along x: its quads (or triangles) are put in order of slabs across the model first, so a
piece is a slab of the surface and shares few vertices with the next one (about 1% of the vertices are
written twice, for the dragon at 256 blocks; cut in the meshers' order, a piece would reach most of them).
The welding and the cutting are compiled (`_meshing.weld_quads`, `_meshing.cut_pieces`): linear in the
corners, a hash table and one pass.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ... import _kernels, _meshing
from ...colors import rgba_keys, rgba_of_keys
from ...data import CubeMesh, QuadMesh
from ...gather import concatenate, in_row_ranges, take_rows
from ...threads import worker_threads
from ...voxelizers.grid import GRAIN_KEYS
from ...voxelizers.kernels import rank_keys

#: quads welded together: a bigger mesh is welded a run of slabs this long at a time, the runs on all cores
#: (a vertex where two runs meet is written in both, as where two pieces meet); a constant, so the output does
#: not depend on the machine
WELD_RUN_QUADS = 1 << 20

#: the most vertices a piece holds: indices 0 .. 65534 (65535 is the primitive restart value, which glTF
#: forbids in indices)
MAX_PIECE_VERTICES = 65535
#: the least quads a thread of the compiled weld takes (a smaller mesh is welded on fewer threads)
WELD_GRAIN_QUADS = 16384


@dataclass(frozen=True)
class Piece:
    """One primitive's vertices and triangles.

    Attributes
    ----------
    positions : (v, 3) float32
    colors : (v, 4) uint8 or None
        sRGB RGBA of each vertex; None where the whole mesh has one colour (`Layout.color`) or none.
    triangles : (t, 3) uint16
        Into this piece's `positions`.
    """

    positions: np.ndarray
    colors: np.ndarray | None
    triangles: np.ndarray


@dataclass(frozen=True)
class Layout:
    """A mesh as glTF primitives: `pieces`, and `color`, the sRGB RGBA (4,) uint8 of every vertex when the
    mesh has one colour (the material's then, and no vertex carries it), or None."""

    pieces: list[Piece]
    color: np.ndarray | None


def layout(mesh: CubeMesh | QuadMesh) -> Layout:
    """The glTF layout of `mesh`: its triangles in order, but for a mesh of more than `MAX_PIECE_VERTICES`
    corners (quads) or vertices (a CubeMesh), which may need cutting, in slabs."""
    colors: np.ndarray | None
    if isinstance(mesh, QuadMesh):
        order = np.zeros(0, np.int64)
        if 4 * mesh.quad_count > MAX_PIECE_VERTICES:  # it may need cutting: in slabs
            corners = mesh.positions.reshape(-1, 4, 3)
            order = _slab_order(corners[:, 0, 0] + corners[:, 2, 0])  # opposite corners: twice the centre's x
        positions, colors, triangles = _welded_quads(mesh, order)
    else:
        split, colors = split_by_color(mesh)
        positions, triangles = np.ascontiguousarray(split.positions, np.float32), split.indices.astype(np.uint32)
        if len(positions) > MAX_PIECE_VERTICES:  # the corners' x summed in float32, as numpy sums the three
            x = take_rows(positions[:, 0], triangles.reshape(-1)).reshape(-1, 3)
            triangles = take_rows(triangles, _slab_order(x.sum(axis=1)))
    color = None
    if colors is not None and len(colors) and _all_equal(np.ascontiguousarray(colors).view(np.uint32).reshape(-1)):
        color, colors = colors[0].copy(), None
    return Layout(_cut(positions, colors, triangles), color)


def _all_equal(values: np.ndarray) -> bool:
    """Whether every one of the (n,) values equals the first, in row ranges on all threads."""
    differ: list[bool] = []
    in_row_ranges(lambda a, b: differ.append(bool((values[a:b] != values[0]).any())), len(values))
    return not any(differ)


def _slab_order(x: np.ndarray) -> np.ndarray:
    """A stable order of rows by `x` in 65,536 bins (a radix sort of uint16 keys, linear in the rows):
    slabs across the model."""
    bounds: list[tuple[float, float]] = []
    in_row_ranges(lambda a, b: bounds.append((float(x[a:b].min()), float(x[a:b].max()))), len(x))
    lo, hi = float(np.min([low for low, _ in bounds])), float(np.max([high for _, high in bounds]))  # NaN as numpy's
    scale = 65535.0 / (hi - lo) if hi > lo else 0.0
    keys = np.empty(len(x), np.int64)

    def key_rows(a: int, b: int) -> None:  # elementwise: the same keys in any ranges
        keys[a:b] = ((x[a:b].astype(np.float64) - lo) * scale).astype(np.uint16)

    in_row_ranges(key_rows, len(x))
    order = np.empty(len(x), np.int64)
    _kernels.order_keys(keys, order, worker_threads(), GRAIN_KEYS)
    return order


def _welded_quads(mesh: QuadMesh, order: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quads (in `order`; empty: as they are) with their corners welded where position and colour are
    equal (`_meshing.weld_quads`), within each cube only for `QuadMesh.whole_cubes`, `WELD_RUN_QUADS` quads
    at a time: (u, 3) float32 positions and (u, 4) uint8 colours in order of first use, and (2 q, 3) uint32
    triangles."""
    positions = np.ascontiguousarray(mesh.positions, dtype=np.float32)
    colors = np.ascontiguousarray(mesh.quad_colors, dtype=np.uint8)
    # what besides the position tells two corners apart: the colour, or for whole cubes the cube
    keys = np.ascontiguousarray(np.arange(mesh.quad_count, dtype=np.uint32) // 6 if mesh.whole_cubes
                                else colors.view(np.uint32).reshape(-1))
    bits = positions.view(np.uint32)
    threads = worker_threads()
    if len(order) <= WELD_RUN_QUADS:
        welded = [_meshing.weld_quads(bits, keys, order, threads, WELD_GRAIN_QUADS)]
    else:  # the compiled weld lets go of the GIL: the runs at once, the threads shared among them
        from concurrent.futures import ThreadPoolExecutor

        runs = [order[start:start + WELD_RUN_QUADS] for start in range(0, len(order), WELD_RUN_QUADS)]
        each = max(1, threads // len(runs))
        with ThreadPoolExecutor(min(threads, len(runs))) as pool:
            welded = list(pool.map(lambda run: _meshing.weld_quads(bits, keys, run, each, WELD_GRAIN_QUADS), runs))
    firsts = [np.frombuffer(first, np.int64) for first, _ in welded]
    if len(welded) == 1:
        first, triangles = firsts[0], np.frombuffer(welded[0][1], np.uint32).reshape(-1, 3)
    else:  # each run's vertices after the runs before it, added in row ranges on all threads
        offsets = np.cumsum([0] + [len(f) for f in firsts[:-1]]).tolist()
        parts = [np.frombuffer(t, np.uint32).reshape(-1, 3) for _, t in welded]
        starts = np.cumsum([0] + [len(t) for t in parts]).tolist()
        triangles = np.empty((starts[-1], 3), np.uint32)
        for part, offset, at in zip(parts, offsets, starts):
            def shift(a: int, b: int, part: np.ndarray = part, offset: int = offset, at: int = at) -> None:
                np.add(part[a:b], np.uint32(offset), out=triangles[at + a:at + b])

            in_row_ranges(shift, len(part), threads)
        first = concatenate(firsts, threads)
    return take_rows(positions, first, threads), take_rows(colors, first // 4, threads), triangles


def split_by_color(mesh: CubeMesh) -> tuple[CubeMesh, np.ndarray | None]:
    """A watertight mesh's colours per triangle as glTF can hold them, per vertex: each vertex copied once per
    colour of the triangles around it (one copy where they all have one colour), so that the mesh needs one
    material. The mesh's own vertices are shared only within a colour: a reader that
    merges vertices by position (Blender's import option "Merge Vertices") gets the closed surface back.

    Returns
    -------
    mesh : CubeMesh
        Without face colours; vertices in order of (vertex, packed colour).
    colors : (v, 4) uint8 or None
        sRGB RGBA of each vertex (None: the mesh had no colours per triangle).
    """
    if mesh.face_colors is None:
        return mesh, None
    corner_color = np.repeat(rgba_keys(mesh.face_colors).astype(np.int64), 3)
    pairs = mesh.indices.reshape(-1).astype(np.int64) << 32 | corner_color
    unique, inverse, _ = rank_keys(pairs)  # np.unique's, by the threaded radix sort
    vertex = (unique >> 32).astype(np.int64)
    colors = rgba_of_keys((unique & 0xFFFFFFFF).astype(np.uint64))
    split = replace(mesh, positions=mesh.positions[vertex], indices=inverse.reshape(-1, 3).astype(np.uint32),
                    face_colors=None)
    return split, colors


def _cut(positions: np.ndarray, colors: np.ndarray | None, triangles: np.ndarray) -> list[Piece]:
    """The triangles in order, in runs of at most `MAX_PIECE_VERTICES` vertices (`_meshing.cut_pieces`: a run
    ends before the triangle that would bring more), each on its own vertices."""
    if len(positions) <= MAX_PIECE_VERTICES:
        return [Piece(positions, colors, triangles.astype(np.uint16))]
    runs, starts, vertices, local = _meshing.cut_pieces(np.ascontiguousarray(triangles, np.uint32), len(positions),
                                                        MAX_PIECE_VERTICES)
    runs, starts, vertices = (np.frombuffer(a, np.int64) for a in (runs, starts, vertices))
    local = np.frombuffer(local, np.uint16).reshape(-1, 3)
    # every piece's vertices in one gather, each piece a slice of it
    positions = take_rows(positions, vertices)
    colors = None if colors is None else take_rows(colors, vertices)
    return [Piece(positions[starts[r]:starts[r + 1]], None if colors is None else colors[starts[r]:starts[r + 1]],
                  local[runs[r]:runs[r + 1]]) for r in range(len(runs) - 1)]
