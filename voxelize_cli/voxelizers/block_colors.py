"""Surface colour: bilinear texture sampling with GPU wrap modes, times material and vertex colour."""

from __future__ import annotations

import numpy as np

from ..colors import SRGB_BYTE_TO_LINEAR, finite_vertex_colors, linear_to_rgba_bytes, rgba_keys, rgba_of_keys
from ..data import SourceMesh
from ..options import GridOptions
from ..threads import worker_threads
from . import color_kernels
from .grid import used_vertices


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
    """Sample a texture bilinearly at mip level 0, filtering in linear light (compiled: the one sampler that
    the textured block colours, shader mode and touched cells all use; tests/oracles/sampling.py is its
    numpy twin).

    Parameters
    ----------
    texture : (h, w, 4) uint8
        sRGB-encoded RGBA, row 0 at the top (v = 0).
    uv : (n, 2) float64
        Image-convention coordinates: texel (x, y) has its centre at ((x + 0.5) / w, (y + 0.5) / h).
        Non-finite coordinates read as 0.
    wrap : (str, str)
        Wrap modes for u and v.

    Returns
    -------
    (n, 4) float64
        Linear RGBA.
    """
    return color_kernels.sample_bilinear(texture, uv, wrap)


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


def base_colors(mesh: SourceMesh, texture: bool, diffuse: np.ndarray | None) -> np.ndarray:
    """(materials, 4) float64 linear base colour of each material, `diffuse` applied where no texture is sampled."""
    bases = np.array([m.base_color for m in mesh.materials], dtype=np.float64)
    if diffuse is not None:
        untextured = [not texture or m.texture is None or mesh.uv is None for m in mesh.materials]
        bases[np.array(untextured)] = diffuse
    return bases


def surface_colors(mesh: SourceMesh, tri: np.ndarray, bary: np.ndarray, *, texture: bool = True,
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
    out = base_colors(mesh, texture, diffuse)[mat]
    if not texture:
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
        vc = finite_vertex_colors(mesh.vertex_colors[corners])
        if filtered:
            out *= np.einsum("qk,qkj->qj", bary, vc)
        else:
            out *= vc[np.arange(len(tri)), np.argmax(bary, axis=1)]
    return out


_PIECES_PER_CHUNK = 1 << 21  # dominant colours: bounds the per-piece temporaries (colours, samples) to ~200 MB


def _textured(mesh: SourceMesh, texture: bool) -> np.ndarray:
    """(materials,) bool: which materials sample a texture."""
    return np.array([texture and mesh.uv is not None and m.texture is not None for m in mesh.materials])


def _bary(b12: np.ndarray) -> np.ndarray:
    """(q, 2) barycentric (b1, b2) to (q, 3) (b0, b1, b2)."""
    return np.column_stack([1.0 - b12[:, 0] - b12[:, 1], b12])


def _pack_rgba(color: np.ndarray) -> np.ndarray:
    """(q, 4) linear RGBA to the (q,) uint64 keys of their sRGB bytes (`colors.rgba_keys`)."""
    return rgba_keys(linear_to_rgba_bytes(color)).astype(np.uint64)


def uniform_color(mesh: SourceMesh, options: GridOptions) -> np.ndarray | None:
    """(4,) linear RGBA when every face has the same flat colour (no texture, one colour everywhere), else None."""
    diffuse = None if options.diffuse_color is None else np.asarray(options.diffuse_color, dtype=np.float64)
    used = np.flatnonzero(np.bincount(mesh.face_material, minlength=len(mesh.materials)))
    if _textured(mesh, options.texture)[used].any():
        return None
    bases = base_colors(mesh, options.texture, diffuse)[used]
    if not (bases == bases[0]).all():
        return None
    color = bases[0].copy()
    if options.texture and mesh.vertex_colors is not None:
        vc = finite_vertex_colors(mesh.vertex_colors[used_vertices(mesh)])
        if not (vc == vc[0]).all():
            return None
        color *= vc[0]
    return color


def shade_table(mesh: SourceMesh, options: GridOptions) -> tuple | None:
    """The `color_kernels.texture_table` that the surface pass shades its pieces by (`surface.surface_pieces`), when
    `block_colors` will want the shades: average colours of textured materials without vertex colours."""
    textured = _textured(mesh, options.texture)
    if options.color_mode != "average" or not textured.any() or mesh.vertex_colors is not None:
        return None
    diffuse = None if options.diffuse_color is None else np.asarray(options.diffuse_color, dtype=np.float64)
    assert mesh.uv is not None  # a material is textured only where the mesh has uv (`_textured`)
    return color_kernels.texture_table(mesh.materials, textured, mesh.face_material, mesh.uv,
                                 base_colors(mesh, options.texture, diffuse))


def block_colors(mesh: SourceMesh, pieces, k: int, options: GridOptions, visible: np.ndarray | None = None) -> np.ndarray:
    """sRGB RGBA (k, 4) uint8 per surface cell, from the part of the surface inside it.

    Each piece (a triangle clipped exactly to a cell) weighs its area; with `visible`, only the pieces
    seen from outside count (`visibility.visible_pieces`). ``average``: the
    area-weighted mean colour in linear light. An untextured piece's mean colour is the colour at
    its centroid (material colour times linearly interpolated vertex colour: exact); a textured
    piece's mean of the bilinear texture is integrated exactly, or sampled where that does not apply
    (`color_kernels.accumulate_textured`; `color_kernels.piece_samples` for dominant colours).
    ``dominant``: the colour covering the largest area (ties go to the smaller packed colour),
    from nearest texels and nearest-corner vertex colours, so no colour is invented. A cell that
    the surface only touches (area 0) takes the colour of its lowest-numbered triangle's piece.

    Parameters
    ----------
    mesh : SourceMesh
    pieces : surface.SurfacePieces
    k : int
        Number of blocks.
    options : GridOptions
    visible : (h,) bool or None
        Which pieces count; None: all.
    """
    diffuse = None if options.diffuse_color is None else np.asarray(options.diffuse_color, dtype=np.float64)
    dominant = options.color_mode == "dominant"
    texture = options.texture

    def colors_at(tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
        return surface_colors(mesh, tri, bary, texture=texture, diffuse=diffuse, filtered=not dominant)

    textured = _textured(mesh, texture)
    # pieces whose colour varies in a way the centroid does not capture are sampled
    varies = textured.copy()
    if dominant and texture and mesh.vertex_colors is not None:
        varies[:] = True  # the nearest corner's colour changes inside a piece
    if dominant:
        weights = np.zeros(k)
        votes: list[tuple[np.ndarray, np.ndarray]] = []  # (block << 32 | colour, area), reduced per chunk
        area = pieces.area if visible is None else np.where(visible, pieces.area, 0.0)
        sampled_tri = varies[mesh.face_material]

        def vote(block: np.ndarray, weight: np.ndarray, color: np.ndarray) -> None:
            weights[:] += np.bincount(block, weights=weight, minlength=k)
            pair, inverse = np.unique((block.astype(np.uint64) << np.uint64(32)) | _pack_rgba(color),
                                      return_inverse=True)
            votes.append((pair, np.bincount(inverse.ravel(), weights=weight)))

        for start in range(0, len(pieces.tri), _PIECES_PER_CHUNK):
            part = slice(start, start + _PIECES_PER_CHUNK)
            tri, block = pieces.tri[part], pieces.block[part]
            sampled = sampled_tri[tri]
            plain = np.flatnonzero(~sampled)
            if len(plain):
                vote(block[plain], area[part][plain], colors_at(tri[plain], _bary(pieces.centroid[part][plain])))
            chosen = np.flatnonzero(sampled if visible is None else sampled & visible[part])
            if len(chosen):
                which, bary, weight = color_kernels.piece_samples(pieces.points, pieces.faces, tri[chosen], block[chosen],
                                                            pieces.cells, 0.25)
                vote(block[chosen][which], weight, colors_at(tri[chosen][which], bary))
    out = np.empty((k, 4), np.uint8)
    if dominant:
        if votes:
            pair = np.concatenate([v[0] for v in votes])
            area = np.concatenate([v[1] for v in votes])
            pair, inverse = np.unique(pair, return_inverse=True)
            area = np.bincount(inverse.ravel(), weights=area)
            cell_of_pair = (pair >> np.uint64(32)).astype(np.int64)
            colour_of_pair = pair & np.uint64(0xFFFFFFFF)
            order = np.lexsort((colour_of_pair, -area, cell_of_pair))  # per cell: largest area first
            first = order[np.r_[True, cell_of_pair[order][1:] != cell_of_pair[order][:-1]]]
            out[cell_of_pair[first]] = rgba_of_keys(colour_of_pair[first])
        touched = np.flatnonzero(weights <= 0)
    else:  # average: untextured pieces at their centroids, textured ones sampled, all in compiled passes
        touched = _average_colors(mesh, pieces, options, visible, varies, textured, diffuse, out)
    if len(touched):
        first = first_pieces(pieces.block, touched, k)
        out[touched] = linear_to_rgba_bytes(colors_at(pieces.tri[first], _bary(pieces.centroid[first])))
    return out


_BLOCKS_PER_WINDOW = 1 << 18  # average colours: the blocks summed at a time (40 bytes each: 10 MiB)


def _average_colors(mesh: SourceMesh, pieces, options: GridOptions, visible: np.ndarray | None, varies: np.ndarray,
                    textured: np.ndarray, diffuse: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """`block_colors`' average colours into out (k, 4) uint8, a window of `_BLOCKS_PER_WINDOW` blocks at a
    time: each window's sums (every piece passed over but its own blocks') are encoded before the next is
    summed, so the sums never take 40 bytes for every block at once. Each block adds the same values in the
    same order as in one window. Returns the blocks of no weight (touched only), rising."""
    texture = options.texture
    vc = np.zeros((0, 4)) if mesh.vertex_colors is None or not texture else \
        finite_vertex_colors(mesh.vertex_colors)
    bases = base_colors(mesh, texture, diffuse)
    k, untouched = len(out), []
    uv = mesh.uv if textured.any() else None  # a material is textured only where the mesh has uv (`_textured`)
    table = None if uv is None else color_kernels.texture_table(mesh.materials, textured, mesh.face_material, uv, bases)
    # four ranges a thread in all, as in one window (a range's call walks all the pieces)
    parts_per_thread = max(1, round(4 * min(k, _BLOCKS_PER_WINDOW) / max(k, 1)))
    # what the threads' shares need, found without a per-block array unless several threads share a window
    sampled = None if pieces.shade is None else np.sort(pieces.block[np.flatnonzero(pieces.shade[:, 0] < 0)])
    per_block: list = []

    def block_pieces(lo: int, rows: int) -> np.ndarray:
        if not per_block:
            per_block.append(np.bincount(pieces.block, minlength=k))
        return per_block[0][lo:lo + rows]

    used = np.bincount(mesh.face_material, minlength=len(mesh.materials)) > 0
    plain = not varies[used].all()  # else no piece is coloured at its centroid: no walk for that
    window_sums, window_weights = np.empty((min(k, _BLOCKS_PER_WINDOW), 4)), np.empty(min(k, _BLOCKS_PER_WINDOW))
    for lo in range(0, k, _BLOCKS_PER_WINDOW):  # one buffer for every window: its pages fault in once
        rows = min(k - lo, _BLOCKS_PER_WINDOW)
        sums, weights = window_sums[:rows], window_weights[:rows]
        sums[:] = 0
        weights[:] = 0
        if plain:
            color_kernels.accumulate_plain(pieces.tri, pieces.block, pieces.area, pieces.centroid, mesh.face_material,
                                     mesh.faces, bases, varies, vc, rows, use=visible, first_block=lo,
                                     into=(sums, weights))
        if table is not None and uv is not None:
            color_kernels.accumulate_textured(pieces.points, pieces.faces, pieces.tri, pieces.cells, pieces.block, 0.25,
                                        mesh.face_material, uv, mesh.materials, bases, textured,
                                        None if len(vc) == 0 else vc, sums, weights,
                                        threads=worker_threads(), use=visible, shaded=pieces.shade, first_block=lo,
                                        table=table, parts_per_thread=parts_per_thread,
                                        work=None if sampled is None else int(np.searchsorted(sampled, lo + rows) -
                                                                              np.searchsorted(sampled, lo)),
                                        block_pieces=lambda lo=lo, rows=rows: block_pieces(lo, rows))
        color_kernels.encode_means(sums, weights, out[lo:lo + rows])
        untouched.append(lo + np.flatnonzero(weights <= 0))
    return np.concatenate(untouched) if untouched else np.zeros(0, np.int64)


def first_pieces(block: np.ndarray, blocks: np.ndarray, k: int) -> np.ndarray:
    """(b,) int64: the first piece (the lowest-numbered, so of the lowest triangle) of each of `blocks`.

    Parameters
    ----------
    block : (h,) int64
        Block of each piece, in [0, k).
    blocks : (b,) int64
        Distinct, rising, each with a piece.
    k : int
        Number of blocks.
    """
    wanted = np.zeros(k, bool)
    wanted[blocks] = True
    hit = np.flatnonzero(wanted[block])  # the pieces of those blocks, in order
    _, at = np.unique(block[hit], return_index=True)  # each block's first occurrence
    return hit[at]


def corner_colors(mesh: SourceMesh, *, texture: bool = True, diffuse: np.ndarray | None = None,
                  faces: np.ndarray | None = None) -> np.ndarray:
    """Linear RGBA of the surface at each corner of the chosen faces.

    The colour is texture x material base colour x vertex colour (glTF's rule). With
    `texture` False, textures and vertex colours are ignored and every corner gets its
    material's base colour. `diffuse` replaces the base colour wherever no texture is sampled
    (every material when `texture` is False), as the Voxel Shader's diffuse colour does.

    Parameters
    ----------
    mesh : SourceMesh
    texture : bool
    diffuse : (4,) float64 or None
    faces : (f,) int64 or None
        Which faces; all when None.

    Returns
    -------
    (f, 3, 4) float64
    """
    face_ids = np.arange(len(mesh.faces)) if faces is None else faces
    mat_of_face = mesh.face_material[face_ids]
    out = np.repeat(base_colors(mesh, texture, diffuse)[mat_of_face][:, None, :], 3, axis=1)
    if not texture:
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
        out *= finite_vertex_colors(mesh.vertex_colors[corners])
    return out
