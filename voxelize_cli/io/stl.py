"""STL: the reader (binary and ASCII), straight into numpy: one triangle per facet, three vertices of its own.

Binary: an 80-byte header, a uint32 facet count, then 50 bytes a facet (normal, three corners as
float32, a uint16 attribute); a file whose length matches its count is binary, whatever its header says
(many binary files start with "solid"). ASCII: the three numbers after every ``vertex`` keyword, read by
the compiled line reader. As trimesh reads them: no vertices are merged, facet normals and attributes
are not used (the winding gives the front), and there are no colours.

The writer: binary STL of the watertight mesh (`registry.WriterFormat.watertight`), float32 model-space
corners and unit normals; no colour and no unit (slicers take millimetres), no room for metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import __version__, _meshing, _parsers
from ..data import CubeMesh, Material, SourceMesh
from ..errors import FormatLimitError, ParseError
from ..gather import in_row_ranges, take_rows
from ..threads import worker_threads
from .companions import ModelFiles
from .registry import register_reader, register_writer, world_positions

_FACET = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _binary_corners(data: bytes) -> np.ndarray | None:
    """(3 t, 3) float64 corners of a binary STL, or None when the length does not match a binary file."""
    if len(data) < 84:
        return None
    count = int(np.frombuffer(data, "<u4", 1, 80)[0])
    if len(data) - 84 != count * _FACET.itemsize:
        return None
    return np.frombuffer(data, _FACET, count, 84)["corners"].reshape(-1, 3).astype(np.float64)


def read_stl(path: Path, files: ModelFiles) -> SourceMesh:
    """Read a binary or ASCII STL file."""
    data = files.read_model()
    corners = _binary_corners(data)
    if corners is None:
        if not data.lstrip()[:5].lower() == b"solid":
            raise ParseError("not an STL file: too short or long for its facet count, and not ASCII ('solid ...'); "
                             "it is truncated or corrupt")
        block, count = _parsers.stl_vertices(data)
        if count is None:
            raise ParseError("a 'vertex' line does not hold three numbers; the file is corrupt", line=block)
        if count % 3:
            raise ParseError(f"{count:,} vertices, not a multiple of 3: a facet is cut short; the file is corrupt")
        corners = np.frombuffer(block, np.float64).reshape(-1, 3)
    faces = np.arange(len(corners), dtype=np.int64).reshape(-1, 3)
    return SourceMesh(vertices=corners, faces=faces, uv=None, vertex_colors=None,
                      face_material=np.zeros(len(faces), np.int32),
                      materials=(Material(name="", base_color=np.ones(4)),))


#: where blocks touch only along an edge or at a corner, each block's copy of the shared vertices moves this
#: much of a block into its own block: STL has no indices, so a slicer tells vertices apart by position alone
CONTACT_GAP = 1e-4
#: the gap must be this many float32 steps at least, or the positions are refused (too far from the origin)
_GAP_STEPS = 4


def stl_positions(mesh: CubeMesh) -> np.ndarray:
    """(p, 3) float64 model-space positions to write, each vertex at a float32 position of its own, in which
    every triangle keeps an area.

    The watertight mesh gives blocks that touch only along an edge or at a corner their own copies of the
    vertices there (by index); by position those copies coincide, and a slicer, which welds by position, sees
    four faces on an edge. Each copy moves `CONTACT_GAP` of a block into its own block (against the sum of
    its faces' normals), so that the file means the same closed solids by position. A mesh with no such
    vertices is written as it is.

    Raises
    ------
    FormatLimitError
        When float32 cannot keep the vertices apart (blocks tiny for their distance from the origin).
    """
    positions = world_positions(mesh)
    ids, first = float32_rows(positions)
    shared = np.bincount(ids, minlength=len(first))[ids] > 1
    if shared.any():
        block = 2.0 * float(mesh.grid) * float(mesh.scale) if mesh.grid is not None else 0.0
        around = np.zeros_like(positions)  # the sum of each vertex's faces' normals (area-weighted)
        normals = _normals(_corners(positions, mesh.indices))
        for k in range(3):
            np.add.at(around, mesh.indices[:, k], normals)
        length = np.linalg.norm(around[shared], axis=1, keepdims=True)
        step = np.spacing(np.abs(positions[shared]).max(axis=1, keepdims=True).astype(np.float32))
        gap = CONTACT_GAP * block
        if not (length > 0).all() or (gap < _GAP_STEPS * step.astype(np.float64)).any():
            raise _too_close(int(shared.sum()))
        positions = positions.copy()
        positions[shared] -= gap * around[shared] / length
        merged = len(positions) - len(float32_rows(positions)[1])
        if merged:
            raise _too_close(merged)
    stored = positions.astype(np.float32).astype(np.float64)
    if not (np.linalg.norm(_normals(_corners(stored, mesh.indices)), axis=1) > 0).all():
        raise _too_close(0)
    return positions


def float32_rows(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (n, 3) positions as float32, equal rows numbered in order of first occurrence (compiled, on all
    threads; 0.0 and -0.0 are one, as np.unique has them): (n,) uint32 numbers and (u,) int64 first rows."""
    stored = np.ascontiguousarray(positions, np.float32) + np.float32(0.0)  # -0.0 + 0.0 is 0.0
    ids = np.empty(len(stored), np.uint32)
    (first,) = _meshing.number_rows(stored.view(np.uint32), ids, worker_threads())
    return ids, np.frombuffer(first, np.int64)


def _certify_by_position(stored: np.ndarray, indices: np.ndarray) -> None:
    """`FormatLimitError` unless the triangles, their vertices welded by float32 position as a slicer welds
    them, are a closed 2-manifold that manifold3d takes (what the file means, not what the indices meant)."""
    import manifold3d  # only printing outputs need it

    from ..meshing.certify import error_name

    ids, first = float32_rows(stored)  # the welded vertices (in order of first use; the verdict is the same)
    unique, welded = stored[first], take_rows(ids, indices.reshape(-1)).reshape(-1, 3)
    try:
        solid = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.ascontiguousarray(unique, np.float32),
                                                    tri_verts=np.ascontiguousarray(welded)))
        status = solid.status()
    except getattr(manifold3d, "ManifoldError", ()) as err:
        status = err.code
    if status != manifold3d.Error.NoError or not solid.volume() > 0:
        raise FormatLimitError(f"the STL's triangles, welded by position as slicers read them, are not a closed "
                               f"solid ({error_name(status)}); write .3mf, which keeps its vertices by index")


def _corners(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(t, 3, 3) the triangles' corners: ``positions[indices]``, gathered on all threads."""
    return take_rows(positions, indices.reshape(-1)).reshape(-1, 3, 3)


def _normals(corners: np.ndarray) -> np.ndarray:
    """(t, 3) the cross products of (t, 3, 3) triangles' edges: normals, twice the area long (row ranges on all
    threads: each row's numbers are np.cross's)."""
    out = np.empty((len(corners), 3), corners.dtype)

    def part(lo: int, hi: int) -> None:
        c = corners[lo:hi]
        out[lo:hi] = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])

    in_row_ranges(part, len(corners))
    return out


def _too_close(merged: int) -> FormatLimitError:
    what = f"{merged:,} of the mesh's vertices fall onto others" if merged else "triangles lose their area"
    return FormatLimitError(f"STL holds float32 positions, in which {what} (blocks too small for their distance "
                            "from the origin); use a larger --block-size, move the model near the origin, or write "
                            ".3mf")


def write_stl(mesh: CubeMesh, name: str, metadata: dict | None = None) -> dict[str, list]:
    """Encode `mesh` as binary STL (float32 model-space corners, `stl_positions`, unit normals; no colour)."""
    positions = stl_positions(mesh)
    _certify_by_position(positions.astype(np.float32), mesh.indices)
    corners = _corners(positions, mesh.indices)
    normals = _normals(corners)
    triangles = np.zeros(len(mesh.indices), _FACET)

    def facets(lo: int, hi: int) -> None:
        unit = normals[lo:hi]
        unit /= np.linalg.norm(unit, axis=1, keepdims=True)
        triangles["normal"][lo:hi] = unit
        triangles["corners"][lo:hi] = corners[lo:hi]

    in_row_ranges(facets, len(triangles))
    header = f"voxelize {__version__} watertight mesh".encode("ascii").ljust(80, b" ")
    return {name: [header, np.uint32(len(triangles)).tobytes(), triangles.data.cast("B")]}


register_reader("stl", (".stl",), read_stl)
register_writer("stl", ".stl", write_stl, takes=(CubeMesh,), watertight=True)
