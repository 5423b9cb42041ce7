"""Surface colour: bilinear texture sampling with GPU wrap modes, times material and vertex colour."""

from __future__ import annotations

import numpy as np

from ..colors import SRGB_BYTE_TO_LINEAR, linear_to_rgba_bytes
from ..types import GridOptions, SourceMesh
from .grid import pack_cells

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


def sample_nearest(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """The texel under each uv (no filtering, so no colour that the texture does not hold).

    Parameters and returns as `sample_bilinear`.
    """
    h, w = texture.shape[:2]
    uv = np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)
    x = wrap_indices(np.floor(np.clip(uv[:, 0] * w, -2.0**40, 2.0**40)).astype(np.int64), w, wrap[0])
    y = wrap_indices(np.floor(np.clip(uv[:, 1] * h, -2.0**40, 2.0**40)).astype(np.int64), h, wrap[1])
    t = texture[y, x]
    out = SRGB_BYTE_TO_LINEAR[t]
    out[:, 3] = t[:, 3] / 255.0
    return out


def base_colors(mesh: SourceMesh, use_texture: bool, diffuse: np.ndarray | None) -> np.ndarray:
    """(materials, 4) float64 linear base colour of each material, `diffuse` applied where no texture is sampled."""
    bases = np.array([m.base_color for m in mesh.materials], dtype=np.float64)
    if diffuse is not None:
        untextured = [not use_texture or m.texture is None or mesh.uv is None for m in mesh.materials]
        bases[np.array(untextured)] = diffuse
    return bases


def surface_colors(mesh: SourceMesh, tri: np.ndarray, bary: np.ndarray, *, use_texture: bool = True,
                   diffuse: np.ndarray | None = None, filtered: bool = True) -> np.ndarray:
    """Linear RGBA of the surface at points inside triangles.

    Parameters
    ----------
    tri : (q,) int64
        Face of each point.
    bary : (q, 3) float64
        Barycentric coordinates of each point in its face.
    filtered : bool
        True: bilinear texture filtering and interpolated vertex colours. False: the nearest
        texel and the nearest corner's vertex colour, so only colours of the source appear.

    Returns
    -------
    (q, 4) float64
    """
    mat = mesh.face_material[tri]
    out = base_colors(mesh, use_texture, diffuse)[mat]
    if not use_texture:
        return out
    corners = mesh.faces[tri]
    if mesh.uv is not None:
        uv = np.einsum("qk,qkj->qj", bary, mesh.uv[corners])
        sample = sample_bilinear if filtered else sample_nearest
        for m, material in enumerate(mesh.materials):  # a loop over materials, not faces
            if material.texture is None:
                continue
            sel = np.flatnonzero(mat == m)
            if len(sel):
                out[sel] *= sample(material.texture, uv[sel], material.wrap)
    if mesh.vertex_colors is not None:
        vc = np.nan_to_num(mesh.vertex_colors[corners], nan=1.0, posinf=1.0, neginf=0.0)
        if filtered:
            out *= np.einsum("qk,qkj->qj", bary, vc)
        else:
            out *= vc[np.arange(len(tri)), np.argmax(bary, axis=1)]
    return out


def barycentric_pattern(n: int) -> np.ndarray:
    """(n*n, 3) float64: centroids of the n*n equal sub-triangles of a triangle split n times per edge."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j <= n - 1)
    down = (i + j <= n - 2)
    b1 = np.concatenate([(i[up] + 1 / 3) / n, (i[down] + 2 / 3) / n])
    b2 = np.concatenate([(j[up] + 1 / 3) / n, (j[down] + 2 / 3) / n])
    return np.stack([1 - b1 - b2, b1, b2], axis=1)


_SAMPLES_PER_BATCH = 1 << 21


def surface_samples(triangles: np.ndarray, spacing: float):
    """Deterministic stratified samples of the surface, at most `spacing` apart along every edge.

    Each triangle is split into n*n equal sub-triangles (n = ceil(longest edge / spacing)) and
    sampled at their centroids, each sample carrying an equal share of the triangle's area.

    Yields
    ------
    tri : (q,) int64
    bary : (q, 3) float64
    weight : (q,) float64
        Area per sample.
    """
    edges = np.linalg.norm(triangles - np.roll(triangles, -1, axis=1), axis=2).max(axis=1)
    n = np.maximum(1, np.ceil(edges / spacing)).astype(np.int64)
    area = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
    for level in np.unique(n):
        members = np.flatnonzero(n == level)
        pattern = barycentric_pattern(int(level))
        per_batch = max(1, _SAMPLES_PER_BATCH // len(pattern))
        for start in range(0, len(members), per_batch):
            tri = np.repeat(members[start: start + per_batch], len(pattern))
            bary = np.tile(pattern, (len(tri) // len(pattern), 1))
            yield tri, bary, area[tri] / len(pattern)


def block_colors(mesh: SourceMesh, coords: np.ndarray, s: float, options: GridOptions,
                 fallback_tri: np.ndarray) -> np.ndarray:
    """sRGB RGBA (k, 4) uint8 per surface cell, from the part of the surface inside it.

    ``average``: the area-weighted mean colour in linear light; ``dominant``: the colour that
    covers the largest area (ties go to the smaller packed colour). Samples are a quarter block apart
    (`surface_samples`). A cell that the surface only grazes, so that no sample falls in it, takes
    the colour at the centroid of the lowest-numbered triangle touching it (`fallback_tri`).
    """
    k = len(coords)
    diffuse = None if options.diffuse_color is None else np.asarray(options.diffuse_color, dtype=np.float64)
    origin = coords.min(axis=0)
    dims = coords.max(axis=0) - origin + 1
    keys = pack_cells(coords, origin, dims)
    dominant = options.color_mode == "dominant"
    sums = np.zeros((k, 4))
    weights = np.zeros(k)
    votes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    triangles = mesh.triangles
    for tri, bary, w in surface_samples(triangles, s / 4):
        points = np.einsum("qk,qkj->qj", bary, triangles[tri])
        cell = np.rint(points / s).astype(np.int64)
        inside = ((cell >= origin) & (cell < origin + dims)).all(axis=1)
        key = pack_cells(cell, origin, dims)
        idx = np.minimum(np.searchsorted(keys, key), k - 1)
        found = inside & (keys[idx] == key)  # a sample on a cell face may round into a cell the SAT kept or not
        idx, w = idx[found], w[found]
        color = surface_colors(mesh, tri[found], bary[found], use_texture=options.use_texture, diffuse=diffuse,
                               filtered=not dominant)
        weights += np.bincount(idx, weights=w, minlength=k)
        if dominant:
            rgba = linear_to_rgba_bytes(color).astype(np.uint64)
            packed = (rgba[:, 0] << 24) | (rgba[:, 1] << 16) | (rgba[:, 2] << 8) | rgba[:, 3]
            votes.append((idx, packed, w))
        else:
            for c in range(4):
                sums[:, c] += np.bincount(idx, weights=w * color[:, c], minlength=k)
    out = np.empty((k, 4), np.uint8)
    sampled = weights > 0
    if dominant and votes:
        idx = np.concatenate([v[0] for v in votes]).astype(np.uint64)
        packed = np.concatenate([v[1] for v in votes])
        w = np.concatenate([v[2] for v in votes])
        pair, inverse = np.unique((idx << np.uint64(32)) | packed, return_inverse=True)
        area = np.bincount(inverse.ravel(), weights=w)
        cell_of_pair = (pair >> np.uint64(32)).astype(np.int64)
        colour_of_pair = pair & np.uint64(0xFFFFFFFF)
        order = np.lexsort((colour_of_pair, -area, cell_of_pair))  # per cell: largest area first
        first = order[np.r_[True, cell_of_pair[order][1:] != cell_of_pair[order][:-1]]]
        best = colour_of_pair[first]
        cells_with_votes = cell_of_pair[first]
        out[cells_with_votes] = np.stack([(best >> np.uint64(sh)) & np.uint64(255) for sh in (24, 16, 8, 0)],
                                         axis=1).astype(np.uint8)
    elif not dominant:
        out[sampled] = linear_to_rgba_bytes(sums[sampled] / weights[sampled, None])
    missing = np.flatnonzero(~sampled)
    if len(missing):
        centroid = np.full((len(missing), 3), 1 / 3)
        color = surface_colors(mesh, fallback_tri[missing], centroid, use_texture=options.use_texture,
                               diffuse=diffuse, filtered=not dominant)
        out[missing] = linear_to_rgba_bytes(color)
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
    out = np.repeat(base_colors(mesh, use_texture, diffuse)[mat_of_face][:, None, :], 3, axis=1)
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
