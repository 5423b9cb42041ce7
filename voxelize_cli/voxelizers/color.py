"""Surface colour: bilinear texture sampling with GPU wrap modes, times material and vertex colour."""

from __future__ import annotations

import numpy as np

from ..colors import SRGB_BYTE_TO_LINEAR
from ..types import SourceMesh

_CHUNK = 1 << 18  # samples per batch: bounds the temporary texel gathers to a few tens of MB


def wrap_indices(i: np.ndarray, size: int, mode: str) -> np.ndarray:
    """Map integer texel indices onto [0, size) as a GPU sampler would.

    Parameters
    ----------
    i : (n,) int64
    size : int
    mode : {"repeat", "clamp", "mirror"}
    """
    if mode == "clamp":
        return np.clip(i, 0, size - 1)
    if mode == "mirror":
        j = np.mod(i, 2 * size)
        return np.where(j >= size, 2 * size - 1 - j, j)
    return np.mod(i, size)


def sample_bilinear(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """Sample a texture bilinearly at mip level 0, filtering in linear light.

    Parameters
    ----------
    texture : (h, w, 4) uint8
        sRGB-encoded RGBA, row 0 at the top (v = 0).
    uv : (n, 2) float64
        Image-convention coordinates: texel (x, y) has its centre at ((x + 0.5) / w, (y + 0.5) / h).
    wrap : (str, str)
        Wrap modes for u and v.

    Returns
    -------
    (n, 4) float64
        Linear RGBA.
    """
    h, w = texture.shape[:2]
    out = np.empty((len(uv), 4), dtype=np.float64)
    for start in range(0, len(uv), _CHUNK):
        part = uv[start: start + _CHUNK]
        # Clip so that absurd coordinates cannot overflow the integer texel index.
        part = np.nan_to_num(part, nan=0.0, posinf=0.0, neginf=0.0)
        x = np.clip(part[:, 0] * w - 0.5, -2.0**40, 2.0**40)
        y = np.clip(part[:, 1] * h - 0.5, -2.0**40, 2.0**40)
        x0 = np.floor(x)
        y0 = np.floor(y)
        fx = (x - x0)[:, None]
        fy = (y - y0)[:, None]
        x0 = x0.astype(np.int64)
        y0 = y0.astype(np.int64)
        xa, xb = wrap_indices(x0, w, wrap[0]), wrap_indices(x0 + 1, w, wrap[0])
        ya, yb = wrap_indices(y0, h, wrap[1]), wrap_indices(y0 + 1, h, wrap[1])

        def texel(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
            t = texture[yy, xx]
            lin = SRGB_BYTE_TO_LINEAR[t]
            lin[:, 3] = t[:, 3] / 255.0
            return lin

        top = texel(ya, xa) * (1 - fx) + texel(ya, xb) * fx
        bottom = texel(yb, xa) * (1 - fx) + texel(yb, xb) * fx
        out[start: start + len(part)] = top * (1 - fy) + bottom * fy
    return out


def corner_colors(mesh: SourceMesh, *, use_texture: bool = True, diffuse: np.ndarray | None = None,
                  faces: np.ndarray | None = None) -> np.ndarray:
    """Linear RGBA of the surface at each corner of the chosen faces.

    The colour is texture x material base colour x vertex colour (glTF's rule). With
    `use_texture` False, textures and vertex colours are ignored and every corner gets its
    material's base colour. `diffuse` replaces the base colour wherever no texture is sampled
    (every material when `use_texture` is False), as the seed's diffuse colour does.

    Parameters
    ----------
    mesh : SourceMesh
    use_texture : bool
    diffuse : (4,) float64 or None
    faces : (f,) int64 or None
        Which faces; all when None.

    Returns
    -------
    (f, 3, 4) float64
    """
    face_ids = np.arange(len(mesh.faces)) if faces is None else faces
    mat_of_face = mesh.face_material[face_ids]
    bases = np.array([m.base_color for m in mesh.materials], dtype=np.float64)
    if diffuse is not None:
        untextured = [not use_texture or m.texture is None or mesh.uv is None for m in mesh.materials]
        bases[np.array(untextured)] = diffuse
    out = np.repeat(bases[mat_of_face][:, None, :], 3, axis=1)
    if not use_texture:
        return out
    corners = mesh.faces[face_ids]
    if mesh.uv is not None:
        for m, material in enumerate(mesh.materials):  # a loop over materials, not faces
            if material.texture is None:
                continue
            sel = np.flatnonzero(mat_of_face == m)
            if len(sel) == 0:
                continue
            uv = mesh.uv[corners[sel]].reshape(-1, 2)
            out[sel] *= sample_bilinear(material.texture, uv, material.wrap).reshape(-1, 3, 4)
    if mesh.vertex_colors is not None:
        out *= np.nan_to_num(mesh.vertex_colors[corners], nan=1.0, posinf=1.0, neginf=0.0)
    return out
