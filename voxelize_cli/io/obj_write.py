"""OBJ + MTL + palette PNG writer: the block mesh with UVs into a small palette texture, so colours
survive in tools that ignore vertex colours.

Each distinct colour is a 4 x 4 patch of the palette image (so bilinear filtering and the first
mip levels keep it pure), and every corner of a face points at the centre of its colour's patch.
OBJ's v axis points up the image, so v = 1 - row / height.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path, PurePath

import numpy as np

from .. import __version__
from ..data import Mesh
from .registry import register_writer, world_positions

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


def _lines(prefix: str, values: np.ndarray, fmt: str) -> str:
    out = io.StringIO()
    np.savetxt(out, values, fmt=prefix + " " + fmt)
    return out.getvalue()


def write_obj(mesh: Mesh, name: str, metadata: dict | None = None) -> dict[str, bytes]:
    """Encode `mesh` as name.obj + name.mtl + name_palette.png."""
    from PIL import Image

    stem = PurePath(name).stem
    mtl_name, png_name = f"{stem}.mtl", f"{stem}_palette.png"
    face_rgb = mesh.triangle_colors()[:, :3]
    keys = (face_rgb[:, 0].astype(np.int64) << 16) | (face_rgb[:, 1].astype(np.int64) << 8) | face_rgb[:, 2]
    unique, face_palette = np.unique(keys, return_inverse=True)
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
    positions = (world_positions(mesh), "%.17g %.17g %.17g") if mesh.framed else (mesh.positions, "%.9g %.9g %.9g")
    parts = [header, _lines("v", *positions), _lines("vt", uv, "%.6f %.6f")]
    vertex_normals = mesh.vertex_normals()
    if vertex_normals is not None:
        normals, normal_index = np.unique(np.round(vertex_normals, 6), axis=0, return_inverse=True)
        parts.append(_lines("vn", normals, "%.6g %.6g %.6g"))
        n = normal_index.reshape(-1)[mesh.indices] + 1
        faces = np.stack([v, t, n], axis=2).reshape(len(v), 9)
        parts.append(_lines("f", faces, "%d/%d/%d %d/%d/%d %d/%d/%d"))
    else:
        faces = np.stack([v, t], axis=2).reshape(len(v), 6)
        parts.append(_lines("f", faces, "%d/%d %d/%d %d/%d"))
    mtl = f"# made by voxelize {__version__}\nnewmtl palette\nKd 1 1 1\nKa 0 0 0\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {png_name}\n"
    return {name: "".join(parts).encode("ascii"), mtl_name: mtl.encode("ascii"), png_name: png.getvalue()}


def read_obj_metadata(path: Path) -> dict | None:
    """The metadata comment that `write_obj` put in the first lines."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16).decode("utf-8", "replace")
    for line in head.splitlines()[:8]:
        if line.startswith(OBJ_TAG):
            return json.loads(line[len(OBJ_TAG):])
    return None


register_writer("obj", ".obj", write_obj, read_metadata=read_obj_metadata)
