"""Colour palettes: reduce block colours to N (``--palette N``) or map them to a given palette
(``--palette-file``), by distance in OKLab (a perceptual space), deterministically.

Reduction: Pillow's median cut proposes N colours from the block colours, then a few rounds of
k-means in OKLab (each block to the nearest palette colour, each palette colour to the mean of its
blocks) refine them. The error reported is the mean OKLab distance between a block's colour and
its palette colour, times 100 (about one unit per just-noticeable difference).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .colors import SRGB_BYTE_TO_LINEAR, rgb_keys
from .errors import InputError, OptionError, VoxelizeWarning
from .threads import worker_threads

_KMEANS_ROUNDS = 8
_CHUNK_VALUES = 1 << 22  # point-centre distances at once (a (chunk, centres, 3) float64 difference: 100 MB)
_BRUTE_FORCE_CENTRES = 256
#: the most colours Pillow's median cut gives at once
_PILLOW_COLORS = 256


def oklab(rgb: np.ndarray) -> np.ndarray:
    """(n, 3) sRGB bytes to (n, 3) OKLab (Ottosson 2020)."""
    lin = SRGB_BYTE_TO_LINEAR[np.asarray(rgb, np.uint8)]
    m1 = np.array([[0.4122214708, 0.5363325363, 0.0514459929],
                   [0.2119034982, 0.6806995451, 0.1073969566],
                   [0.0883024619, 0.2817188376, 0.6299787005]])
    m2 = np.array([[0.2104542553, 0.7936177850, -0.0040720468],
                   [1.9779984951, -2.4285922050, 0.4505937099],
                   [0.0259040371, 0.7827717662, -0.8086757660]])
    return np.cbrt(lin @ m1.T) @ m2.T


def nearest(points: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest centre and the distance, for each point: by brute force for up to
    `_BRUTE_FORCE_CENTRES` centres (ties: the lower index), else by a k-d tree (scipy's; exact, ties as it
    finds them), in chunks of at most `_CHUNK_VALUES` distances."""
    if len(centres) > _BRUTE_FORCE_CENTRES:
        from scipy.spatial import cKDTree

        dist, found = cKDTree(centres).query(points, workers=worker_threads())  # the same answer on any number
        return found.astype(np.int64), dist
    index = np.empty(len(points), np.int64)
    dist = np.empty(len(points))
    chunk = max(1, _CHUNK_VALUES // max(1, len(centres)))
    for start in range(0, len(points), chunk):
        part = points[start:start + chunk]
        d2 = ((part[:, None, :] - centres[None]) ** 2).sum(axis=2)
        index[start:start + len(part)] = np.argmin(d2, axis=1)
        dist[start:start + len(part)] = np.sqrt(d2[np.arange(len(part)), index[start:start + len(part)]])
    return index, dist


def _to_bytes(lab: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """OKLab centres back to sRGB bytes by picking the closest original colour (so no colour is invented
    outside the gamut): the block colour nearest each centre."""
    index, _ = nearest(lab, oklab(fallback))
    return fallback[index]


def reduce_colors(colors: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Reduce (k, 4) uint8 RGBA block colours to at most `n` RGB colours (alpha is kept per block).

    Returns
    -------
    colors : (k, 4) uint8
        Each block's palette colour.
    palette : (p, 3) uint8
        The colours used, p <= n, in order of first use by the blocks.
    error : float
        Mean OKLab distance x 100 between old and new colours.
    """
    if n < 1:
        raise OptionError(f"--palette must be at least 1, not {n}")
    rgb = np.ascontiguousarray(colors[:, :3])
    unique, inverse, counts = np.unique(rgb, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    if len(unique) <= n:
        palette_rgb = unique
    else:
        centres = oklab(_median_cut(unique, counts, n))
        points = oklab(unique)
        for _ in range(_KMEANS_ROUNDS):  # weighted k-means in OKLab
            label, _ = nearest(points, centres)
            sums = np.zeros_like(centres)
            np.add.at(sums, label, points * counts[:, None])
            total = np.bincount(label, weights=counts, minlength=len(centres))
            keep = total > 0
            centres = sums[keep] / total[keep, None]
        palette_rgb = np.unique(_to_bytes(centres, unique), axis=0)
    return map_to_palette(colors, palette_rgb)


def _median_cut(unique: np.ndarray, counts: np.ndarray, n: int) -> np.ndarray:
    """At most `n` proposal colours, (p, 3) uint8, for the (k, 3) distinct colours `unique` (each weighted by
    its count, (k,)): Pillow's median cut for up to 256; past that, each of its 256 boxes is cut again into its
    share of the `n`: one colour, and of the rest its part by its distinct colours (largest remainders)."""
    from PIL import Image

    # median cut on the distinct colours, each repeated by its count (capped, to bound the image)
    weights = np.minimum(counts, 64)
    pixels = np.repeat(unique, weights, axis=0)
    image = Image.fromarray(pixels[None].astype(np.uint8), "RGB")
    cut = min(n, _PILLOW_COLORS)
    quantized = image.quantize(colors=cut, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    proposal = np.array((quantized.getpalette() or [])[: 3 * cut], np.uint8).reshape(-1, 3)
    labels = np.asarray(quantized).reshape(-1)
    used = np.unique(labels)
    if n <= _PILLOW_COLORS:
        return proposal[used]
    box = labels[np.cumsum(weights) - weights]  # the box of each distinct colour (its first pixel's)
    sizes = np.bincount(box, minlength=cut)[used]
    # one colour a box, and the rest by the largest remainders (ties: the earlier box): n in all
    extra = (n - len(used)) * sizes
    shares = 1 + extra // len(unique)
    left = (n - len(used)) - int((extra // len(unique)).sum())
    shares[np.argsort(-(extra % len(unique)), kind="stable")[:left]] += 1
    parts = []
    for label, share in zip(used.tolist(), shares.tolist()):
        inside = box == label
        members = unique[inside]
        parts.append(members if share >= len(members) else _median_cut(members, counts[inside], share))
    return np.concatenate(parts)


def map_to_palette(colors: np.ndarray, palette_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Each block to the nearest palette colour in OKLab; as `reduce_colors` returns."""
    rgb = np.ascontiguousarray(colors[:, :3])
    unique, inverse = np.unique(rgb, axis=0, return_inverse=True)
    index, dist = nearest(oklab(unique), oklab(palette_rgb))
    inverse = inverse.reshape(-1)
    out = colors.copy()
    out[:, :3] = palette_rgb[index][inverse]
    error = float(dist[inverse].mean() * 100) if len(colors) else 0.0
    used_order = np.unique(index[inverse], return_index=True)
    first_use = used_order[0][np.argsort(used_order[1], kind="stable")]
    return out, palette_rgb[first_use], error


def worst_channel_error(before: np.ndarray, after: np.ndarray) -> int:
    """The largest change of any block's R, G or B byte (0..255) between (k, 4) uint8 colours `before` and
    `after`: a mean error near 0 can hide single blocks far off."""
    if len(before) == 0:
        return 0
    return int(np.abs(before[:, :3].astype(np.int16) - after[:, :3].astype(np.int16)).max())


def distinct_rgb(colors: np.ndarray) -> int:
    """How many distinct RGB colours (k, 4) uint8 `colors` hold (alpha aside)."""
    return len(np.unique(rgb_keys(colors)))


def fit_colors(colors: np.ndarray, limit: int, holder: str) -> np.ndarray:
    """(k, 4) uint8 `colors` with at most `limit` distinct RGB colours, for a format that holds no more
    (`holder`, such as ".vox"): as they are, or reduced as ``--palette`` reduces them, with a warning that says
    how far they moved."""
    count = distinct_rgb(colors)
    if count <= limit:
        return colors
    reduced, _, error = reduce_colors(colors, limit)
    worst = worst_channel_error(colors, reduced)
    warnings.warn(f"{holder} holds {limit} colours; the blocks' {count:,} colours were reduced (mean error "
                  f"{error:.1f}, the worst block {worst}/255 off in a channel); use --palette N to choose",
                  VoxelizeWarning, stacklevel=2)
    return reduced


def read_palette_file(path: str | Path) -> np.ndarray:
    """(p, 3) uint8: the distinct colours of an image, in row-major order of first appearance."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            pixels = np.asarray(img.convert("RGB")).reshape(-1, 3)
    except (OSError, UnidentifiedImageError, Image.DecompressionBombError) as err:
        raise InputError(f"cannot read the palette image ({err.__class__.__name__}); give a PNG of the colours",
                         path=str(path)) from None
    _, first = np.unique(pixels, axis=0, return_index=True)
    palette = pixels[np.sort(first)]
    if len(palette) > 4096:
        raise InputError(f"the palette image has {len(palette):,} colours; a palette has at most 4,096",
                         path=str(path))
    return palette
