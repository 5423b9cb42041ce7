"""Typed numpy front ends to the compiled colour loops (``_kernels_colors.c``): stratified samples of a
piece, the colour sums of plain and textured pieces over a window of blocks, the texture table they read,
the bilinear sampler and the sRGB encoding of the means. Grid units and keys as in `kernels`.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import _kernels
from ..data import WRAP_CODES
from .kernels import as_f64, as_i64, in_block_ranges, use_mask


def piece_samples(points: np.ndarray, faces: np.ndarray, tri: np.ndarray, block: np.ndarray, cells: np.ndarray,
                  spacing: float):
    """Stratified samples of each piece (a face clipped to a cell), at most `spacing` apart.

    Each fan triangle of the clipped polygon is split into n*n equal sub-triangles
    (n = ceil(longest edge / spacing)) and sampled at their centroids, each sample weighing its
    sub-triangle's area. Deterministic: no random numbers.

    Parameters
    ----------
    points, faces
        As for `surface_hits`.
    tri, block : (h,) int64
        Each piece's face, and its block: an index into `cells`.
    cells : (k, 3) int64
        Each block's cell.
    spacing : float
        In grid units, > 0.

    Returns
    -------
    piece : (q,) int64
        Index into `tri` of each sample; non-decreasing.
    bary : (q, 3) float64
        Barycentric coordinates in the sample's face.
    weight : (q,) float64
    """
    piece, bary, weight = _kernels.piece_samples(as_f64(points), as_i64(faces), as_i64(tri), as_i64(block), as_i64(cells),
                                                 float(spacing))
    return np.frombuffer(piece, np.int64), np.frombuffer(bary, np.float64).reshape(-1, 3), \
        np.frombuffer(weight, np.float64)


def accumulate_plain(tri: np.ndarray, block: np.ndarray, area: np.ndarray, centroid: np.ndarray,
                     face_material: np.ndarray, faces: np.ndarray, base: np.ndarray, skip: np.ndarray,
                     vertex_colors: np.ndarray | None, k: int,
                     use: np.ndarray | None = None, first_block: int = 0,
                     into: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted colour sums per block of the untextured pieces (exact: the colour at the centroid), for
    the k blocks from `first_block` (the pieces of other blocks are passed over).

    Parameters
    ----------
    tri, block : (h,) int64
    area : (h,) float64
    centroid : (h, 2) float64
    face_material : (m,) integer
    faces : (m, 3) int64
    base : (materials, 4) float64
        Linear base colour of each material.
    skip : (materials,) bool
        Materials whose pieces are coloured elsewhere (sampled).
    vertex_colors : (n, 4) float64 or None
        Linear, finite.
    k : int
        Number of blocks summed.
    use : (h,) bool or None
        Which pieces count; None: all.
    first_block : int
        The block of the sums' first row.
    into : ((k, 4) float64, (k,) float64) or None
        Sums and weights to add to (in place) instead of new zeros: one window of blocks after another can
        reuse the same memory, whose pages are then already the process's.

    Returns
    -------
    sums : (k, 4) float64
        Sum of area x linear RGBA; row r: block first_block + r.
    weights : (k,) float64
        Sum of area.
    """
    sums, weights = (np.zeros((k, 4)), np.zeros(k)) if into is None else into
    vc = np.zeros((0, 4)) if vertex_colors is None else as_f64(vertex_colors)
    _kernels.accumulate_plain(as_i64(tri), as_i64(block), as_f64(area), as_f64(centroid), as_i64(face_material), as_i64(faces),
                              as_f64(base), np.ascontiguousarray(skip, dtype=np.uint8), vc, use_mask(use), sums, weights,
                              first_block)
    return sums, weights


def texture_table(materials, textured: np.ndarray, face_material: np.ndarray, uv: np.ndarray,
                  base: np.ndarray) -> tuple:
    """The textures and what the compiled loops look up in them, as `surface_hits` and `accumulate_textured`
    take them: (face_material, uv, skip, base, texels, offset, width, height, wrap_u, wrap_v, lut).

    Parameters
    ----------
    materials : sequence of Material
    textured : (materials,) bool
        The materials that sample their texture; the others are skipped.
    face_material : (m,) integer
    uv : (n, 2) float64
        Per vertex, image convention.
    base : (materials, 4) float64
        Linear material colour, which tints the texture.
    """
    from ..colors import SRGB_BYTE_TO_LINEAR

    chunks, offset, width, height, wrap_u, wrap_v = [], [], [], [], [], []
    size = 0
    for material, sampled in zip(materials, textured):
        texture = np.ascontiguousarray(material.texture, np.uint8) if sampled else np.zeros((1, 1, 4), np.uint8)
        chunks.append(texture.reshape(-1))
        offset.append(size)
        size += texture.size
        height.append(texture.shape[0])
        width.append(texture.shape[1])
        wrap_u.append(WRAP_CODES.get(material.wrap[0], 0))
        wrap_v.append(WRAP_CODES.get(material.wrap[1], 0))
    return (as_i64(face_material), as_f64(uv), np.ascontiguousarray(~np.asarray(textured, bool), dtype=np.uint8),
            as_f64(base), np.concatenate(chunks), as_i64(offset), as_i64(width), as_i64(height), as_i64(wrap_u),
            as_i64(wrap_v), as_f64(SRGB_BYTE_TO_LINEAR))


def face_texels(table: tuple, faces: np.ndarray) -> np.ndarray:
    """(m,) float64: each face's area in texels of its texture in a `texture_table` (0 where its material
    samples none; not finite counts as 2^62), what shading its pieces costs beyond clipping them."""
    face_material, uv, skip, _, _, _, width, height = table[:8]
    corners = uv[faces]  # (m, 3, 2)
    with np.errstate(all="ignore"):
        e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
        uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        texels = uv_area * (width * height)[face_material] * (skip[face_material] == 0)
    return np.where(np.isfinite(texels), np.minimum(texels, 2.0**62), 2.0**62)


def accumulate_textured(points: np.ndarray, faces: np.ndarray, tri: np.ndarray, cells: np.ndarray, block: np.ndarray,
                        spacing: float, face_material: np.ndarray,
                        uv: np.ndarray, materials, base: np.ndarray, textured: np.ndarray,
                        vertex_colors: np.ndarray | None, sums: np.ndarray, weights: np.ndarray,
                        threads: int = 1, use: np.ndarray | None = None, shaded: np.ndarray | None = None,
                        first_block: int = 0, table: tuple | None = None, parts_per_thread: int = 4,
                        work: int | None = None, block_pieces=None) -> None:
    """Add the textured pieces' mean colours, weighted by their areas, into `sums` and `weights`.

    The colour is the material's texture, filtered bilinearly in linear light with its wrap modes (as
    `sample_bilinear`), times the material colour and the interpolated vertex colour. Without vertex
    colours a piece's mean is exact: its polygon in texture space is cut along the squares between texel
    centres, inside each of which the filtered texture is bilinear, and each part adds its texels by its
    moments. With vertex colours, over more than 256 such squares, or mapped onto a line of the texture,
    the piece is sampled as `piece_samples` samples it (finer where the texture is: two texels apart), each
    sample weighing its share of the piece's area.

    Parameters
    ----------
    points, faces, tri, block, cells, spacing
        As for `piece_samples`.
    face_material : (m,) integer
    uv : (n, 2) float64
        Per vertex, image convention.
    materials : sequence of Material
    base : (materials, 4) float64
    textured : (materials,) bool
        The materials to sample; pieces of the others are left alone.
    vertex_colors : (n, 4) float64 or None
        Linear, finite.
    sums : (k, 4) float64, weights : (k,) float64
        Added to in place; row r: block first_block + r (the pieces of other blocks are passed over).
    threads : int
        Threads to share the work (the result is the same for any number).
    use : (h,) bool or None
        Which pieces count (None: all).
    shaded : (h, 5) float64 or None
        The pieces' `surface_hits` shade from the same materials, base and textured (no vertex colours):
        the exact means are taken from it, not found again. The sums are the same either way.
    first_block : int
        The block of the sums' first row.
    table : tuple or None
        `texture_table(materials, textured, face_material, uv, base)` where the caller has it already (one
        window of blocks after another need not build it again).
    parts_per_thread : int
        Block ranges a thread (`in_block_ranges`): fewer for a window of a few of the blocks, since each
        range's call checks and walks all the pieces.
    work : int or None
        With `shaded`: how many pieces of the sums' blocks have a shade of -1 (to be sampled), where the
        caller knows; None: counted here, a pass over all the pieces.
    block_pieces : callable or None
        ``block_pieces()``: (k,) int64, the pieces of each of the sums' blocks, asked for only where several
        threads share the work (or there are no shades); None: counted here.
    """
    vc = np.zeros((0, 4)) if vertex_colors is None else as_f64(vertex_colors)
    block = as_i64(block)
    arguments = (
        as_f64(points), as_i64(faces), as_i64(tri), as_i64(cells), block,
        texture_table(materials, textured, face_material, uv, base) if table is None else table, vc,
        use_mask(use),
        np.zeros((0, 5)) if shaded is None else as_f64(shaded),
        sums, weights, float(spacing))
    # Every call walks the pieces in order and sums only its own blocks, so each block adds its samples in
    # the same order as one thread would: the colours do not depend on the ranges (in two halves, Spot's
    # took 72 and 86 ms; four ranges a thread even that out). Shaded pieces only add their shades: one call,
    # unless many are left to be sampled (each call checks and walks all the pieces).
    rows = len(weights)
    if block_pieces is None or (shaded is not None and work is None):  # counted here: a pass over the pieces
        pieces_of, sampled_of = window_counts(block, None if shaded is None else as_f64(shaded), first_block, rows)
        block_pieces = block_pieces or (lambda: pieces_of)
        work = int(sampled_of.sum()) if work is None else work
    # with shades, the pieces to be sampled decide the threads; without, all the pieces (each is sampled)
    in_block_ranges(lambda *a: _kernels.accumulate_textured(*a[:-2], a[-2] + first_block, a[-1] + first_block,
                                                             first_block),
                     arguments, rows, None if shaded is not None else int(block_pieces().sum()), threads,
                     lambda: np.r_[0, np.cumsum(block_pieces())], work=work if shaded is not None else None,
                     parts_per_thread=parts_per_thread)


def window_counts(block: np.ndarray, shaded: np.ndarray | None, first_block: int = 0,
                  rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """((rows,) int64, (rows,) int64): the pieces of each of the blocks first_block .. first_block + rows - 1,
    and those of them whose shade (`shaded`, (h, 5) or None: none) is -1, to be sampled. rows: None, all
    blocks from first_block up to the last piece's."""
    block = as_i64(block)
    last = int(block.max(initial=-1))
    rows = max(0, last + 1 - first_block) if rows is None else rows
    whole = first_block == 0 and last < rows and int(block.min(initial=0)) >= 0  # every piece: no mask, no copy
    inside = None if whole else (block >= first_block) & (block < first_block + rows)
    pieces = np.bincount(block if whole else block[inside] - first_block, minlength=rows)
    if shaded is None:
        return pieces, np.zeros(rows, np.int64)
    sampled = shaded[:, 0] < 0
    if inside is not None:
        sampled &= inside
    return pieces, np.bincount(block[np.flatnonzero(sampled)] - first_block, minlength=rows)


@functools.cache
def _srgb_thresholds() -> np.ndarray:
    from ..colors import srgb_byte_thresholds

    return srgb_byte_thresholds()


def encode_means(sums: np.ndarray, weights: np.ndarray, out: np.ndarray) -> None:
    """Write the sRGB RGBA bytes of each mean colour ``sums / weights`` into `out`, where ``weights > 0``
    (`colors.linear_to_rgba_bytes`, the same bytes, with no temporary arrays); other rows are left alone.

    Parameters
    ----------
    sums : (k, 4) float64
        Weighted sums of linear RGBA.
    weights : (k,) float64
    out : (k, 4) uint8
    """
    _kernels.encode_means(as_f64(sums), as_f64(weights), _srgb_thresholds(), out)


def sample_bilinear(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """(n, 4) float64 linear RGBA: the (h, w, 4) uint8 sRGB `texture` sampled bilinearly at (n, 2) `uv` (image
    convention) with the wrap modes of u and v, exactly as `accumulate_textured` samples it."""
    from ..colors import SRGB_BYTE_TO_LINEAR

    texture = np.ascontiguousarray(texture, np.uint8)
    uv = as_f64(uv).reshape(-1, 2)
    out = np.empty((len(uv), 4))
    _kernels.sample_bilinear(texture, texture.shape[1], texture.shape[0], WRAP_CODES[wrap[0]], WRAP_CODES[wrap[1]],
                             uv, as_f64(SRGB_BYTE_TO_LINEAR), out)
    return out
