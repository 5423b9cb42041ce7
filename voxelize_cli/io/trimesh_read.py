"""PLY files other than plain triangle meshes (`ply`), through trimesh: the general fallback.

Vertex or face colours are kept.
"""

from __future__ import annotations

import io
import logging

import numpy as np

from ..colors import rgba_bytes_to_linear
from ..data import Material, SourceMesh
from ..errors import ParseError


def read_with_trimesh(data: bytes, file_type: str) -> SourceMesh:
    """Read the bytes of a PLY file (or any format trimesh reads); colours (sRGB bytes in the file) become linear
    vertex colours.

    trimesh gets the bytes, not the path, and no materials: it opens no other file (a PLY's ``comment
    TextureFile`` would otherwise be opened past the path policy; a FIFO of that name blocked forever).
    """
    import trimesh  # imported here: it is slow to import and only these formats need it

    logging.getLogger("trimesh").setLevel(logging.ERROR)
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=file_type, process=False, force="mesh", skip_materials=True)
    except Exception as err:  # trimesh raises anything from ValueError to struct.error on bad files
        raise ParseError(f"cannot parse the file ({err.__class__.__name__}: {str(err)[:100]}); "
                         "it is corrupt or not a mesh") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise ParseError("the file holds no triangle mesh (points or an empty scene)")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    colors = None
    visual = mesh.visual  # colours per vertex or per face; a texture's kind is "texture" (not read here)
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "vertex":
        colors = rgba_bytes_to_linear(np.asarray(visual.vertex_colors, dtype=np.uint8))
    elif isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "face":
        # One colour per face: give every face its own three vertices to carry it.
        face_colors = rgba_bytes_to_linear(np.asarray(visual.face_colors, dtype=np.uint8))
        vertices = vertices[faces].reshape(-1, 3)
        colors = np.repeat(face_colors, 3, axis=0)
        faces = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
    return SourceMesh(
        vertices=vertices,
        faces=faces,
        uv=None,
        vertex_colors=colors,
        face_material=np.zeros(len(faces), np.int32),
        materials=(Material(name="", base_color=np.ones(4)),),
    )

