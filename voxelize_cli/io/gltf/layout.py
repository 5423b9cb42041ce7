"""How a mesh is laid out for glTF: each vertex once for each colour it has (identical ones shared), no
normals (the faces are flat, and readers compute flat normals where NORMAL is absent: glTF 2.0, 3.7.2.1),
cut into primitives ("pieces") of at most 65,535 vertices, so that every index is an unsigned short.

A big mesh is cut along x: its quads (or triangles) are put in order of slabs across the model first, so a
piece is a slab of the surface and shares few vertices with the next one (about 1% of the vertices are
written twice, for the dragon at 256 blocks; cut in the meshers' order, a piece would reach most of them).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ... import _meshing
from ...colors import rgba_keys, rgba_of_keys
from ...data import QUAD_TRIANGLES, CubeMesh, QuadMesh

#: the most vertices a piece holds: indices 0 .. 65534 (65535 is the primitive restart value, which glTF
#: forbids in indices)
MAX_PIECE_VERTICES = 65535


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
    """The glTF layout of `mesh` (its triangles in order, but for a big mesh, whose pieces are slabs)."""
    colors: np.ndarray | None
    if isinstance(mesh, QuadMesh):
        positions, colors, triangles = _welded_quads(mesh)
        if len(positions) > MAX_PIECE_VERTICES:
            corners = mesh.positions.reshape(-1, 4, 3)
            positions, colors, triangles = _welded_quads(mesh, _slab_order(corners[:, :, 0].mean(axis=1)))
    else:
        split, colors = split_by_color(mesh)
        positions, triangles = np.ascontiguousarray(split.positions, np.float32), split.indices.astype(np.uint32)
        if len(positions) > MAX_PIECE_VERTICES:
            triangles = triangles[_slab_order(positions[triangles][:, :, 0].mean(axis=1))]
            positions, colors, triangles = _in_order_of_use(positions, colors, triangles)
    color = None
    if colors is not None and len(colors) and (colors == colors[0]).all():
        color, colors = colors[0].copy(), None
    return Layout(_cut(positions, colors, triangles), color)


def _slab_order(x: np.ndarray) -> np.ndarray:
    """A stable order of rows by `x` in 65,536 bins (a radix sort of uint16 keys, linear in the rows):
    slabs across the model."""
    lo, hi = float(x.min()), float(x.max())
    scale = 65535.0 / (hi - lo) if hi > lo else 0.0
    return np.argsort(((x.astype(np.float64) - lo) * scale).astype(np.uint16), kind="stable")


def _welded_quads(mesh: QuadMesh, order: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quads (in `order`, else as they are) with their corners welded where position and colour are
    equal (`_meshing.weld_corners`), within each cube only for `QuadMesh.whole_cubes`: (u, 3) float32
    positions and (u, 4) uint8 colours in order of first use, and (2 q, 3) uint32 triangles."""
    corners = np.ascontiguousarray(mesh.positions, dtype=np.float32).reshape(-1, 4, 3)
    colors = np.ascontiguousarray(mesh.quad_colors, dtype=np.uint8)
    # what besides the position tells two corners apart: the colour, or for whole cubes the cube
    keys = (np.arange(mesh.quad_count, dtype=np.uint32) // 6 if mesh.whole_cubes
            else colors.view(np.uint32).reshape(-1))
    if order is not None:
        corners, colors, keys = corners[order], colors[order], keys[order]
    flat = np.ascontiguousarray(corners.reshape(-1, 3))
    first, inverse = _meshing.weld_corners(flat.view(np.uint32), np.ascontiguousarray(keys), 4)
    first = np.frombuffer(first, np.int64)
    triangles = np.frombuffer(inverse, np.uint32).reshape(-1, 4)[:, QUAD_TRIANGLES.reshape(-1)].reshape(-1, 3)
    return flat[first], colors[first // 4], triangles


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
    unique, inverse = np.unique(pairs, return_inverse=True)
    vertex = (unique >> 32).astype(np.int64)
    colors = rgba_of_keys((unique & 0xFFFFFFFF).astype(np.uint64))
    split = replace(mesh, positions=mesh.positions[vertex], indices=inverse.reshape(-1, 3).astype(np.uint32),
                    face_colors=None)
    return split, colors


def _in_order_of_use(positions: np.ndarray, colors: np.ndarray | None,
                     triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """The vertices renumbered in the order the triangles first use them (every vertex is used)."""
    used, first = np.unique(triangles.reshape(-1), return_index=True)
    order = used[np.argsort(first, kind="stable")]
    rank = np.empty(len(positions), np.uint32)
    rank[order] = np.arange(len(order), dtype=np.uint32)
    return positions[order], None if colors is None else colors[order], rank[triangles]


def _cut(positions: np.ndarray, colors: np.ndarray | None, triangles: np.ndarray) -> list[Piece]:
    """Runs of the triangles (vertices numbered in order of first use) of at most `MAX_PIECE_VERTICES`
    vertices each: a run ends where the triangles reach the next `span` new vertices, and a run that also
    reaches too many earlier ones makes all runs shorter."""
    if len(positions) <= MAX_PIECE_VERTICES:
        return [Piece(positions, colors, triangles.astype(np.uint16))]
    reach = np.maximum.accumulate(triangles.max(axis=1))  # (t,) the highest vertex used so far
    span = MAX_PIECE_VERTICES - MAX_PIECE_VERTICES // 32
    while True:
        bounds = [0, *np.searchsorted(reach, np.arange(span, len(positions), span)).tolist(), len(triangles)]
        pieces = []
        for start, stop in zip(bounds, bounds[1:]):
            if start == stop:
                continue
            run = triangles[start:stop]
            used = np.unique(run)
            if len(used) > MAX_PIECE_VERTICES:
                break
            pieces.append(Piece(positions[used], None if colors is None else colors[used],
                                np.searchsorted(used, run).astype(np.uint16)))
        else:
            return pieces
        span = max(1, span * 7 // 8)
