"""Wavefront OBJ: the reader (with MTL materials, textures, vertex colours, n-gons, negative indices), the
companion files a model names (`companion_files`), and the writer (OBJ + MTL + palette PNG).

The writer puts the block mesh with UVs into a small palette texture, so colours survive in tools that
ignore vertex colours. Each distinct colour is a 4 x 4 patch of the palette image (so bilinear filtering
and the first mip levels keep it pure), and every corner of a face points at the centre of its colour's
patch. OBJ's v axis points up the image, so v = 1 - row / height.
"""

from __future__ import annotations

import io
import json
import math
import os
import warnings
from pathlib import Path, PurePath

import numpy as np

from .. import __version__, _parsers
from ..colors import srgb_to_linear
from ..data import FACE_NORMALS, Material, Mesh, QuadMesh, SourceMesh
from ..errors import ParseError, VoxelizeError, VoxelizeWarning
from ..gather import take_rows
from ..prefetch import MAX_LIBRARIES as _MAX_LIBRARIES  # distinct mtllib names read per OBJ
from ..threads import worker_threads
from ..voxelizers.kernels import rank_keys
from .companions import ModelFiles
from .mtl import MtlMaterial, read_mtl
from .registry import register_reader, register_writer, world_positions
from .text import utf8_bytes
from .textures import load_textures
from .triangulate import BATCH_SIZES, triangulate_polygon, triangulate_polygons, triangulate_quads


def _error(kind: str, line: int, what: str | None, value: int, count: int, text: bytes | None,
           path: Path) -> ParseError:
    """The one-line error for the first problem the compiled parser found."""
    shown = "" if text is None else text.decode("utf-8", errors="replace")
    if kind == "count":
        widths = "3 or 4 or 6 or 7" if what == "v" else "1 or 2 or 3"
        return ParseError(f"a '{what}' line has {value} numbers (expected {widths})", path=str(path), line=line)
    if kind == "number":
        return ParseError(f"cannot read the numbers of this '{what}' line: {shown.strip()!r}", path=str(path), line=line)
    if kind == "corner":
        return ParseError(f"cannot read the face corner {shown!r}", path=str(path), line=line)
    if kind == "zero":
        return ParseError(f"{what} index 0 is not valid (OBJ indices start at 1)", path=str(path), line=line)
    if kind == "huge":
        return ParseError(f"{what} index {int(shown)} is far beyond any real model; the file is corrupt", path=str(path), line=line)
    if kind == "range":
        return ParseError(f"a face refers to {what} {value + 1} (counting from 1) but only {count} are defined; "
                          "the file is corrupt, re-export it", path=str(path), line=line)
    return ParseError(f"more than {value:,} different materials; the file is corrupt", path=str(path), line=line)


def read_obj(path: Path, files: ModelFiles) -> SourceMesh:
    """Read an OBJ file and its MTL libraries into a `SourceMesh`.

    The statements are parsed in compiled code (`voxelize_cli._parsers.parse_obj`); the MTL libraries,
    textures and polygon triangulation are read and done here.
    """
    data = utf8_bytes(files.read_model(), "OBJ file")  # (a UTF-16 file's new bytes are not what was read ahead)
    ahead = files.read_ahead  # parsed while voxelize was starting?
    result = ahead.take_obj_parse(data, _MAX_LIBRARIES) if ahead is not None else None
    if result is None:
        result = _parsers.parse_obj(data, _MAX_LIBRARIES, worker_threads())
    del data
    error, skipped_count, skipped, libraries = result[:4]
    # Warnings and MTL libraries in file order, as a reader going line by line meets them; all of them come
    # before an error (the parser stops at a bad face line; v and vt lines are judged at the end).
    events = sorted([(line, corners, None) for line, corners in skipped] +
                    [(line, 0, raw) for line, raw in libraries], key=lambda event: event[0])
    library: dict[str, MtlMaterial] = {}
    libraries_read = 0
    for line, corners, raw in events:
        if raw is None:
            warnings.warn(f"line {line}: a face with {corners} corner(s) was skipped", VoxelizeWarning, stacklevel=2)
        elif libraries_read == _MAX_LIBRARIES:  # the parser keeps one name past the cap, to say so
            warnings.warn(f"more than {_MAX_LIBRARIES} different mtllib names; the rest are ignored",
                          VoxelizeWarning, stacklevel=2)
        else:
            libraries_read += 1
            library.update(_read_libraries(files, os.fsdecode(raw)))  # a name's bytes, as the disk has them
    if skipped_count > len(skipped):
        warnings.warn(f"{skipped_count - len(skipped):,} more faces with fewer than 3 corners were skipped",
                      VoxelizeWarning, stacklevel=2)
    if error is not None:
        kind, line, what, value, count, text = error
        raise _error(kind, line, what, value, count, text, path)
    blocks, names, has_colors = result[4:]
    positions, rgb, vt, corners, sizes, face_mat, uniq_v, uniq_vt, uniq_mat = (
        np.frombuffer(block, dtype=dtype).reshape(shape)
        for block, dtype, shape in zip(blocks, _COLUMNS, _SHAPES))
    used = {raw.decode("utf-8", errors="replace"): i for i, raw in enumerate(names)}
    vt = np.nan_to_num(vt, nan=0.0)
    colors = None
    # 'v x y z r g b [a]': colours are 0..1 sRGB (as MeshLab and Blender write them).
    if has_colors:
        colors = np.concatenate([srgb_to_linear(np.clip(rgb, 0, 1)), np.ones((len(rgb), 1))], axis=1)
    return _assemble(positions, vt, colors, corners, sizes, face_mat, uniq_v, uniq_vt, uniq_mat, used, library,
                     files)


#: dtypes and row shapes of the parser's columns, in its order
_COLUMNS = (np.float64, np.float64, np.float64, np.int64, np.int64, np.int32, np.int64, np.int64, np.int32)
_SHAPES = ((-1, 3), (-1, 3), (-1, 2), (-1,), (-1,), (-1,), (-1,), (-1,), (-1,))


def _library_names(files: ModelFiles, rest: str) -> list[str]:
    """The MTL files an `mtllib` line names: several, or one whose name has spaces (when that file is there)."""
    return [rest] if files.find(rest) else rest.split()


def _read_libraries(files: ModelFiles, rest: str) -> dict[str, MtlMaterial]:
    """Read the MTL files an `mtllib` line names."""
    out: dict[str, MtlMaterial] = {}
    for name in _library_names(files, rest):
        found = files.find(name)
        if found is None:
            warnings.warn(f"material library not found: {files.folder / name}; "
                          "materials fall back to white", VoxelizeWarning, stacklevel=3)
            continue
        out.update(read_mtl(found, files.read_bytes(found)))
    return out


def _assemble(positions: np.ndarray, vt: np.ndarray, colors: np.ndarray | None, corners: np.ndarray,
              sizes: np.ndarray, face_mat: np.ndarray, uniq_v: np.ndarray, uniq_vt: np.ndarray,
              uniq_mat: np.ndarray, used: dict[str, int], library: dict[str, MtlMaterial],
              files: ModelFiles) -> SourceMesh:
    """The `SourceMesh` from the parser's unwelded corners.

    Parameters
    ----------
    positions : (n, 3) float64
    vt : (t, 2) float64
        OBJ texture coordinates (v = 0 at the image bottom).
    colors : (n, 4) float64 or None
        Linear RGBA per OBJ vertex.
    corners : (c,) int64
        Each face corner's output vertex, faces end to end.
    sizes : (f,) int64
        Corners per face.
    face_mat : (f,) int32
        Material per face, an index into `used`.
    uniq_v, uniq_vt, uniq_mat : (k,) int64, int64, int32
        Each output vertex's position, texture coordinate (-1: none) and material.
    used, library
        Material names in first-use order (index: material number), and the MTL definitions read.
    files : ModelFiles
        Where the textures are found and recorded.
    """
    has_uv = len(vt) > 0 and bool((uniq_vt >= 0).any())
    vertices = take_rows(positions, uniq_v)  # the parser's indices are in range
    uv = None
    materials = _materials(used, library, files)
    if has_uv:
        uv_obj = np.where(uniq_vt[:, None] >= 0, vt[np.maximum(uniq_vt, 0)], 0.0)
        scale = np.array([m.uv_scale for m in materials[1]])[uniq_mat]
        offset = np.array([m.uv_offset for m in materials[1]])[uniq_mat]
        uv_obj = uv_obj * scale + offset
        uv = np.stack([uv_obj[:, 0], 1.0 - uv_obj[:, 1]], axis=1)  # OBJ v=0 is the image bottom
    vcolors = take_rows(colors, uniq_v) if colors is not None else None

    tris, tri_face = _triangulate(vertices, corners, sizes)
    return SourceMesh(
        vertices=vertices,
        faces=tris,
        uv=uv,
        vertex_colors=vcolors,
        face_material=face_mat if tri_face is None else face_mat[tri_face],
        materials=materials[0],
    )


def _triangulate(vertices: np.ndarray, corners: np.ndarray, sizes: np.ndarray):
    """Triangles (t, 3) and the polygon each came from (t,) (None: triangle i is face i), in the file's face
    order.

    Parameters
    ----------
    vertices : (n, 3) float64
    corners : (c,) int64
        Corner vertex indices, faces end to end.
    sizes : (f,) int64
        Each face's corner count.
    """
    if len(sizes) and (sizes == 3).all():  # the common case: the corners are the triangles
        return corners.reshape(-1, 3), None
    starts = np.cumsum(sizes) - sizes  # each face's first corner
    counts = sizes - 2
    first = np.cumsum(counts) - counts  # each face's first triangle
    tris = np.empty((int(counts.sum()), 3), dtype=np.int64)
    tri_sel = np.flatnonzero(sizes == 3)
    tris[first[tri_sel]] = corners[starts[tri_sel, None] + np.arange(3)]
    quad_sel = np.flatnonzero(sizes == 4)
    if len(quad_sel):
        halves = triangulate_quads(vertices, corners[starts[quad_sel, None] + np.arange(4)]).reshape(-1, 2, 3)
        tris[first[quad_sel]] = halves[:, 0]
        tris[first[quad_sel] + 1] = halves[:, 1]
    for k in BATCH_SIZES:  # 5 to 8 corners: all the faces of one size at once
        sel = np.flatnonzero(sizes == k)
        if len(sel):
            pieces = triangulate_polygons(vertices, corners[starts[sel, None] + np.arange(k)]).reshape(-1, k - 2, 3)
            tris[first[sel, None] + np.arange(k - 2)] = pieces
    for f in np.flatnonzero(sizes > BATCH_SIZES[-1]):  # larger n-gons are rare: one at a time
        tris[first[f]: first[f] + counts[f]] = triangulate_polygon(vertices, corners[starts[f]: starts[f] + sizes[f]])
    return tris, np.repeat(np.arange(len(sizes)), counts)


def _materials(used: dict[str, int], library: dict[str, MtlMaterial], files: ModelFiles):
    """Our `Material` list in `used` order, and the MTL entries behind them (for UV options). The textures are
    decoded together (`load_textures`, on all threads), the warnings given material by material."""
    defs = [library.get(name) or MtlMaterial(name=name, folder=Path(".")) for name in used]
    wanted = {i: (mtl.folder, mtl.map_kd, mtl.name) for i, mtl in enumerate(defs) if mtl.map_kd and files.options.texture}
    loaded = dict(zip(wanted, load_textures(files, list(wanted.values()))))
    out: list[Material] = []
    for i, (name, mtl) in enumerate(zip(used, defs)):
        if name and name not in library:
            warnings.warn(f"material {name!r} is not defined in any mtllib; using white", VoxelizeWarning, stacklevel=3)
        texture, tried, problem = loaded.get(i, (None, None, None))
        if problem is not None:
            warnings.warn(problem, VoxelizeWarning, stacklevel=3)
        # A texture replaces Kd (as Blender's importer does); Kd stays the colour without one.
        base = np.array([*((1.0, 1.0, 1.0) if texture is not None else mtl.kd), mtl.opacity], dtype=np.float64)
        wrap = ("clamp", "clamp") if mtl.clamp else ("repeat", "repeat")
        out.append(Material(name=name, base_color=base, texture=texture, wrap=wrap, texture_path=tried))
    return tuple(out), defs


def companion_files(path: Path, data: bytes, files: ModelFiles) -> list[Path]:
    """The files that reading the OBJ `data` may open, found as `read_obj` finds them: the MTL libraries that
    the parser names (`_parsers.obj_libraries`, the same walk over the same lines) and, when textures are read,
    every library's ``map_Kd`` image."""
    found: list[Path] = []
    try:
        data = utf8_bytes(data, "OBJ file")
    except ParseError:
        return []  # the reader says what is wrong with it
    for raw in _parsers.obj_libraries(data, _MAX_LIBRARIES):
        for name in _library_names(files, os.fsdecode(raw)):
            library = files.find(name)
            if library is None or library in found:
                continue
            found.append(library)
            if not files.options.texture:
                continue
            try:
                materials = read_mtl(library, library.read_bytes())
            except (VoxelizeError, OSError, ValueError):
                continue  # the worker's reader says what is wrong with it
            for material in materials.values():
                texture = files.locate_texture(material.map_kd, material.folder)[0] if material.map_kd else None
                if texture is not None and texture not in found:
                    found.append(texture)
    return found


OBJ_TAG = "# voxelize-metadata "

_PATCH = 4


def _palette_image(palette: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(h, w, 3) uint8 image of 4 x 4 patches, and (p, 2) UVs of the patch centres (OBJ convention)."""
    side = max(1, math.ceil(math.sqrt(len(palette))))
    image = np.zeros((side * _PATCH, side * _PATCH, 3), np.uint8)
    rows, cols = np.divmod(np.arange(len(palette)), side)
    for dy in range(_PATCH):
        for dx in range(_PATCH):
            image[rows * _PATCH + dy, cols * _PATCH + dx] = palette
    size = side * _PATCH
    uv = np.column_stack([(cols * _PATCH + _PATCH / 2) / size, 1 - (rows * _PATCH + _PATCH / 2) / size])
    return image, uv


def _lines(prefix: str, values: np.ndarray, fmt: str) -> bytes:
    """Each row as ``f"{prefix} {fmt}" % tuple(row)`` and a newline, as numpy's savetxt writes them, in compiled
    code on all threads (savetxt formats a row at a time in Python: the dragon's mesh at 1024 took 44 s)."""
    kind = np.float64 if np.issubdtype(values.dtype, np.floating) else np.int64
    return _parsers.format_rows(np.ascontiguousarray(values, kind), prefix + " " + fmt, worker_threads())


def obj_side_files(name: str) -> tuple[str, str]:
    """The material library and palette image that `write_obj` writes beside `name`."""
    stem = PurePath(name).stem
    return f"{stem}.mtl", f"{stem}_palette.png"


def write_obj(mesh: Mesh, name: str, metadata: dict | None = None) -> dict[str, bytes]:
    """Encode `mesh` as name.obj + name.mtl + name_palette.png."""
    from PIL import Image

    mtl_name, png_name = obj_side_files(name)
    face_rgb = mesh.triangle_colors()[:, :3]
    keys = (face_rgb[:, 0].astype(np.int64) << 16) | (face_rgb[:, 1].astype(np.int64) << 8) | face_rgb[:, 2]
    unique, face_palette, _ = rank_keys(keys)  # np.unique's, by the threaded radix sort
    palette = np.column_stack([unique >> 16, (unique >> 8) & 255, unique & 255]).astype(np.uint8)
    image, uv = _palette_image(palette)
    png = io.BytesIO()
    Image.fromarray(image, "RGB").save(png, format="PNG")
    v = mesh.indices.astype(np.int64) + 1
    t = np.repeat(face_palette.reshape(-1, 1) + 1, 3, axis=1)
    header = f"# made by voxelize {__version__}\n"
    if metadata:
        header += OBJ_TAG + json.dumps(dict(metadata), sort_keys=True, separators=(",", ":")) + "\n"
    header += f"mtllib {mtl_name}\nusemtl palette\n"
    header_bytes = header.encode("ascii")
    positions = (world_positions(mesh), "%.17g %.17g %.17g") if mesh.framed else (mesh.positions, "%.9g %.9g %.9g")
    parts = [header_bytes, _lines("v", *positions), _lines("vt", uv, "%.6f %.6f")]
    if isinstance(mesh, QuadMesh):  # a normal a face direction: the distinct ones of the directions present
        used = np.flatnonzero(np.bincount(mesh.directions, minlength=6))
        normals, which = np.unique(np.round(FACE_NORMALS[used], 6), axis=0, return_inverse=True)
        lookup = np.zeros(6, np.int64)
        lookup[used] = which.reshape(-1)
        parts.append(_lines("vn", normals, "%.6g %.6g %.6g"))
        n = np.repeat(lookup[mesh.directions], 4)[mesh.indices] + 1  # each corner's, as np.unique of all gave
        faces = np.stack([v, t, n], axis=2).reshape(len(v), 9)
        parts.append(_lines("f", faces, "%d/%d/%d %d/%d/%d %d/%d/%d"))
    else:
        faces = np.stack([v, t], axis=2).reshape(len(v), 6)
        parts.append(_lines("f", faces, "%d/%d %d/%d %d/%d"))
    mtl = f"# made by voxelize {__version__}\nnewmtl palette\nKd 1 1 1\nKa 0 0 0\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {png_name}\n"
    return {name: b"".join(parts), mtl_name: mtl.encode("ascii"), png_name: png.getvalue()}


def read_obj_metadata(path: Path) -> dict | None:
    """The metadata comment that `write_obj` put in the first lines."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16).decode("utf-8", "replace")
    for line in head.splitlines()[:8]:
        if line.startswith(OBJ_TAG):
            return json.loads(line[len(OBJ_TAG):])
    return None


register_reader("obj", (".obj",), read_obj, companion_files)
register_writer("obj", ".obj", write_obj, read_metadata=read_obj_metadata, side_files=obj_side_files)
