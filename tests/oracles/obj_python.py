"""The pure-Python OBJ reader that voxelize used before its compiled parser, kept as a test oracle.

It is the code of voxelize_cli/io/obj.py at 050c920, with package-relative imports made absolute;
the tests check that the compiled reader gives the same `SourceMesh` (and the same errors).
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from voxelize_cli.colors import srgb_to_linear
from voxelize_cli.data import SourceMesh
from voxelize_cli.errors import ParseError, VoxelizeWarning
from voxelize_cli.io.companions import ModelFiles
from voxelize_cli.io.mtl import MtlMaterial
from voxelize_cli.io.obj import _materials, _read_libraries  # MTL and textures: not what the oracle checks
from voxelize_cli.io.triangulate import triangulate_polygon, triangulate_quads

_MAX_LIBRARIES = 1000  # distinct mtllib names read per OBJ


def _parse_rows(rows: list[str], linenos: list[int], path: Path, what: str, widths: tuple[int, ...]) -> np.ndarray:
    """Parse whitespace-separated float rows; each row must have one of `widths` values.

    Returns (len(rows), max(widths)) float64 with missing trailing values NaN.
    """
    width = max(widths)
    out = np.full((len(rows), width), np.nan)
    split = [r.split() for r in rows]
    lengths = np.fromiter((len(s) for s in split), dtype=np.int64, count=len(split))
    for n in np.unique(lengths):
        sel = np.flatnonzero(lengths == n)
        if n not in widths:
            raise ParseError(f"a '{what}' line has {n} numbers (expected {' or '.join(map(str, widths))})",
                             path=str(path), line=linenos[sel[0]])
        try:
            out[sel, :n] = np.array([split[i] for i in sel], dtype=np.float64)
        except ValueError:
            for i in sel:  # slow path, only to name the bad line
                try:
                    [float(t) for t in split[i]]
                except ValueError:
                    raise ParseError(f"cannot read the numbers of this '{what}' line: {rows[i].strip()!r}",
                                     path=str(path), line=linenos[i]) from None
            raise
    return out


class _Faces:
    """Face corners as the file lists them, before triangulation."""

    def __init__(self) -> None:
        self.v: list[int] = []
        self.vt: list[int] = []
        self.sizes: list[int] = []
        self.material: list[int] = []
        self.lines: list[int] = []


def _resolve(idx: int, count: int, path: Path, lineno: int, what: str) -> int:
    """1-based (or negative, relative) OBJ index to a 0-based one."""
    if abs(idx) > 2**62:  # later arrays are int64: an absurd index is corruption, not an overflow
        raise ParseError(f"{what} index {idx} is far beyond any real model; the file is corrupt",
                         path=str(path), line=lineno)
    if idx > 0:
        return idx - 1
    if idx < 0:
        return count + idx
    raise ParseError(f"{what} index 0 is not valid (OBJ indices start at 1)", path=str(path), line=lineno)


def read_obj(path: Path, files: ModelFiles) -> SourceMesh:
    """Read an OBJ file and its MTL libraries into a `SourceMesh`."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    v_rows: list[str] = []
    v_lines: list[int] = []
    vt_rows: list[str] = []
    vt_lines: list[int] = []
    faces = _Faces()
    library: dict[str, MtlMaterial] = {}
    libraries_seen: set[str] = set()
    used: dict[str, int] = {}  # material name -> index in order of first use
    current = used.setdefault("", 0)
    n_v = n_vt = 0
    pending = ""
    for lineno, raw in enumerate(io.StringIO(text, newline=None), 1):  # lazily: no list of every line
        raw = raw.rstrip("\n")
        if raw.endswith("\\"):
            pending += raw[:-1] + " "
            continue
        line = pending + raw
        pending = ""
        hash_at = line.find("#")
        if hash_at >= 0:
            line = line[:hash_at]
        parts = line.split(None, 1)
        if not parts:
            continue
        key = parts[0]
        rest = parts[1] if len(parts) > 1 else ""
        if key == "v":
            v_rows.append(rest)
            v_lines.append(lineno)
            n_v += 1
        elif key == "vt":
            vt_rows.append(rest)
            vt_lines.append(lineno)
            n_vt += 1
        elif key == "f":
            corners = rest.split()
            if len(corners) < 3:
                warnings.warn(f"line {lineno}: a face with {len(corners)} corner(s) was skipped", VoxelizeWarning, stacklevel=2)
                continue
            for corner in corners:
                fields = corner.split("/")
                try:
                    vi = int(fields[0])
                    ti = int(fields[1]) if len(fields) > 1 and fields[1] else None
                except ValueError:
                    raise ParseError(f"cannot read the face corner {corner!r}", path=str(path), line=lineno) from None
                faces.v.append(_resolve(vi, n_v, path, lineno, "vertex"))
                faces.vt.append(-1 if ti is None else _resolve(ti, n_vt, path, lineno, "texture coordinate"))
            faces.sizes.append(len(corners))
            faces.material.append(current)
            faces.lines.append(lineno)
        elif key == "usemtl":
            current = used.setdefault(rest.strip(), len(used))
        elif key == "mtllib":
            name = rest.strip()
            if name not in libraries_seen:  # a library named again is read once (files repeat it, hostile ones
                libraries_seen.add(name)     # millions of times)
                if len(libraries_seen) > _MAX_LIBRARIES:
                    if len(libraries_seen) == _MAX_LIBRARIES + 1:
                        warnings.warn(f"more than {_MAX_LIBRARIES} different mtllib names; the rest are ignored",
                                      VoxelizeWarning, stacklevel=2)
                    continue
                library.update(_read_libraries(files, name))
    vertices6 = _parse_rows(v_rows, v_lines, path, "v", (3, 4, 6, 7)) if v_rows else np.zeros((0, 7))
    vt = _parse_rows(vt_rows, vt_lines, path, "vt", (1, 2, 3))[:, :2] if vt_rows else np.zeros((0, 2))
    vt = np.nan_to_num(vt, nan=0.0)
    positions = vertices6[:, :3]
    colors = None
    # 'v x y z r g b [a]': colours are 0..1 sRGB (as MeshLab and Blender write them).
    has_rgb = ~np.isnan(vertices6[:, 5]) if len(vertices6) else np.zeros(0, bool)
    if has_rgb.any():
        rgb = np.where(has_rgb[:, None], vertices6[:, 3:6], 1.0)
        colors = np.concatenate([srgb_to_linear(np.clip(rgb, 0, 1)), np.ones((len(rgb), 1))], axis=1)
    return _assemble(path, positions, vt, colors, faces, used, library, files)


def _assemble(path: Path, positions: np.ndarray, vt: np.ndarray, colors: np.ndarray | None,
              faces: _Faces, used: dict[str, int], library: dict[str, MtlMaterial],
              files: ModelFiles) -> SourceMesh:
    corner_v = np.asarray(faces.v, dtype=np.int64)
    corner_vt = np.asarray(faces.vt, dtype=np.int64)
    sizes = np.asarray(faces.sizes, dtype=np.int64)
    face_mat = np.asarray(faces.material, dtype=np.int64)
    line_of_face = np.asarray(faces.lines, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    corner_face = np.repeat(np.arange(len(sizes)), sizes)

    for idx, count, lowest, what in ((corner_v, len(positions), 0, "vertex"),
                                     (corner_vt, len(vt), -1, "texture coordinate")):
        bad = (idx >= count) | (idx < lowest)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise ParseError(f"a face refers to {what} {int(idx[first]) + 1} (counting from 1) but only {count} are defined; "
                             "the file is corrupt, re-export it", path=str(path), line=int(line_of_face[corner_face[first]]))

    # Unweld: one output vertex per distinct (position, uv, material) corner, in first-use order.
    has_uv = len(vt) > 0 and bool((corner_vt >= 0).any())
    key = np.stack([corner_v, corner_vt if has_uv else np.zeros_like(corner_v), face_mat[corner_face]], axis=1)
    uniq, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    uniq = uniq[order]
    corner_out = rank[inverse.reshape(-1)]

    vertices = positions[uniq[:, 0]]
    uv = None
    materials = _materials(used, library, files)
    if has_uv:
        uv_obj = np.where(uniq[:, 1:2] >= 0, vt[np.maximum(uniq[:, 1], 0)], 0.0)
        scale = np.array([m.uv_scale for m in materials[1]])[uniq[:, 2]]
        offset = np.array([m.uv_offset for m in materials[1]])[uniq[:, 2]]
        uv_obj = uv_obj * scale + offset
        uv = np.stack([uv_obj[:, 0], 1.0 - uv_obj[:, 1]], axis=1)  # OBJ v=0 is the image bottom
    vcolors = colors[uniq[:, 0]] if colors is not None else None

    tris, tri_face = _triangulate(vertices, corner_out, sizes, starts)
    return SourceMesh(
        vertices=vertices,
        faces=tris,
        uv=uv,
        vertex_colors=vcolors,
        face_material=face_mat[tri_face].astype(np.int32),
        materials=materials[0],
    )


def _triangulate(vertices: np.ndarray, corners: np.ndarray, sizes: np.ndarray, starts: np.ndarray):
    """Triangles (t, 3) and the polygon each came from (t,), in the file's face order."""
    pieces: list[tuple[np.ndarray, np.ndarray]] = []
    tri_sel = np.flatnonzero(sizes == 3)
    if len(tri_sel):
        pieces.append((corners[starts[tri_sel, None] + np.arange(3)], tri_sel))
    quad_sel = np.flatnonzero(sizes == 4)
    if len(quad_sel):
        quads = corners[starts[quad_sel, None] + np.arange(4)]
        pieces.append((triangulate_quads(vertices, quads), np.repeat(quad_sel, 2)))
    for f in np.flatnonzero(sizes > 4):  # n-gons are rare; ear clipping each one is fine
        poly = corners[starts[f]: starts[f] + sizes[f]]
        pieces.append((triangulate_polygon(vertices, poly), np.full(sizes[f] - 2, f)))
    if not pieces:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    tris = np.concatenate([p[0] for p in pieces])
    src = np.concatenate([p[1] for p in pieces])
    order = np.argsort(src, kind="stable")
    return tris[order], src[order]
