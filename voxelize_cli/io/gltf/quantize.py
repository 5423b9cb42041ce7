"""Positions as integers (KHR_mesh_quantization): a voxel mesh's corners are grid points, so each is stored
exactly as its integer coordinates on the half-block lattice (`CubeMesh.grid`), in 8 or 16 bits, and the
node's scale and translation put them back in place.

Exact means: a reader that applies the node's transform in float64 gets the positions today's float32 file
holds (for a mesh in a local frame, far from the origin, the float64 model-space positions that file's node
gives). Each piece's integers are checked so before they are used; where they would not be (positions off the
lattice, as the Voxel Shader's nudged cubes are, or a lattice wider than 16 bits), the mesh keeps float
positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...data import CubeMesh, QuadMesh

#: the accessor component types POSITION may have with KHR_mesh_quantization, smallest first:
#: (glTF componentType, numpy dtype of a component, bytes of a padded VEC3 row)
_INTEGER_TYPES = ((5121, "u1", 4), (5120, "i1", 4), (5123, "<u2", 8), (5122, "<i2", 8))


@dataclass(frozen=True)
class GridPositions:
    """A piece's positions as lattice integers.

    Attributes
    ----------
    rows : (v, 4) uint8, int8, uint16 or int16
        The integer coordinates, a fourth unused component padding each row to 4-byte alignment.
    component : int
        The glTF componentType of `rows`.
    """

    rows: np.ndarray
    component: int


@dataclass(frozen=True)
class GridFrame:
    """The node transform that turns lattice integers into positions: ``translation + scale x integers``."""

    translation: tuple[float, float, float]
    scale: float


def grid_positions(mesh: CubeMesh | QuadMesh, pieces: list[np.ndarray],
                   ) -> tuple[list[GridPositions], GridFrame] | None:
    """The pieces' positions as lattice integers, and the frame that places them; None when they are not
    exactly so (see the module's docstring).

    Parameters
    ----------
    mesh : CubeMesh or QuadMesh
        Its `grid` (the lattice step), `offset` and `scale`.
    pieces : list of (v, 3) float32
        The positions of each primitive, in the mesh's frame.
    """
    if mesh.grid is None or not pieces or not all(len(p) for p in pieces):
        return None
    step = float(mesh.grid)
    integers = [np.rint(p.astype(np.float64) / step) for p in pieces]
    lows = np.array([_columns(q, np.min) for q in integers])  # (pieces, 3)
    highs = np.array([_columns(q, np.max) for q in integers])
    lo, hi = lows.min(axis=0), highs.max(axis=0)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        return None
    # as they are where every piece fits a type; else from the lowest corner, if the lattice is 16 bits wide
    fits = all(_component(float(a.min()), float(b.max())) for a, b in zip(lows, highs))
    shift = np.zeros(3) if fits else lo
    if (hi - shift).max() > 65535:
        return None
    scale = float(mesh.scale) * step
    offset = np.asarray(mesh.offset, dtype=np.float64)
    translation = offset + scale * shift
    out = []
    for piece, q, low, high in zip(pieces, integers, lows - shift, highs - shift):
        q -= shift
        decoded = q * scale
        decoded += translation
        if mesh.framed:
            exact = np.array_equal(decoded, offset + float(mesh.scale) * piece.astype(np.float64))
        else:
            exact = np.array_equal(decoded.astype(np.float32), piece)
        component = _component(float(low.min()), float(high.max()))
        if not exact or component is None:
            return None
        code, dtype, _ = component
        rows = np.zeros((len(q), 4), dtype)
        rows[:, :3] = q
        out.append(GridPositions(rows, code))
    x, y, z = (float(v) for v in translation)
    return out, GridFrame((x, y, z), scale)


def _columns(values: np.ndarray, reduce) -> list[float]:
    """`reduce` (np.min, np.max) of each column of (n, 3) `values` (an axis-0 reduction is five times slower)."""
    return [float(reduce(values[:, a])) for a in range(values.shape[1])]


def _component(lo: float, hi: float) -> tuple[int, str, int] | None:
    """The smallest integer type of `_INTEGER_TYPES` that holds lo .. hi, or None."""
    for code, dtype, stride in _INTEGER_TYPES:
        info = np.iinfo(dtype)
        if info.min <= lo and hi <= info.max:
            return code, dtype, stride
    return None
