"""Colour encodings: sRGB bytes (what images and PLY store) and linear floats (what glTF and averaging use)."""

from __future__ import annotations

import re

import numpy as np

from .errors import OptionError


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Decode sRGB values in [0, 1] to linear light (IEC 61966-2-1), any shape, float64."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Encode linear values in [0, 1] as sRGB in [0, 1], any shape, float64."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def srgb_byte_thresholds() -> np.ndarray:
    """(255,) float64, rising: entry b - 1 is the least linear value that `linear_to_rgba_bytes` encodes as
    byte b or more, so that a value's byte is how many thresholds it reaches (the compiled encoder's rule: the
    same bytes without the temporary arrays). Found by bisection on the bits of the floats in [0, 1]."""
    def byte(c: np.ndarray) -> np.ndarray:
        return np.rint(linear_to_srgb(c) * 255.0)

    want = np.arange(1, 256)
    lo, hi = np.zeros(255, np.int64), np.full(255, np.float64(1.0).view(np.int64))  # byte(lo) < want <= byte(hi)
    while (hi - lo > 1).any():
        mid = (lo + hi) // 2  # non-negative floats order as their bits do
        reached = byte(mid.view(np.float64)) >= want
        lo, hi = np.where(reached, lo, mid), np.where(reached, mid, hi)
    return hi.view(np.float64)


#: (256,) float64: linear value of each sRGB byte, for gathering texels without a float copy.
SRGB_BYTE_TO_LINEAR = srgb_to_linear(np.arange(256) / 255.0)


def rgba_bytes_to_linear(rgba: np.ndarray) -> np.ndarray:
    """(..., 4) uint8 sRGB RGBA to (..., 4) float64 linear RGBA (alpha is stored linear)."""
    out = SRGB_BYTE_TO_LINEAR[rgba]
    out[..., 3] = rgba[..., 3] / 255.0
    return out


def linear_to_rgba_bytes(rgba: np.ndarray) -> np.ndarray:
    """(..., 4) float linear RGBA to (..., 4) uint8 sRGB RGBA, rounded to nearest."""
    rgba = np.asarray(rgba, dtype=np.float64)
    out = np.empty(rgba.shape, dtype=np.uint8)
    out[..., :3] = np.rint(linear_to_srgb(rgba[..., :3]) * 255.0)
    out[..., 3] = np.rint(np.clip(rgba[..., 3], 0.0, 1.0) * 255.0)
    return out


def rgb_keys(rgb: np.ndarray) -> np.ndarray:
    """(k, 3) (or the first 3 of (k, 4)) uint8 colours as (k,) int64 keys R << 16 | G << 8 | B."""
    rgb = rgb[:, :3].astype(np.int64)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def rgba_keys(rgba: np.ndarray) -> np.ndarray:
    """(..., 4) uint8 RGBA as (...) uint32 keys R << 24 | G << 16 | B << 8 | A: one number a colour, ordered
    by red, then green, blue and alpha (the order of glTF primitives and of dominant-colour ties)."""
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    return rgba.view(">u4").reshape(rgba.shape[:-1]).astype(np.uint32)


def rgba_of_keys(keys: np.ndarray) -> np.ndarray:
    """`rgba_keys` undone: (...) integer keys to (..., 4) uint8 RGBA."""
    return np.ascontiguousarray(np.asarray(keys).astype(">u4")).view(np.uint8).reshape(*np.shape(keys), 4)


def finite_vertex_colors(colors: np.ndarray) -> np.ndarray:
    """Vertex colours with NaN and +inf read as 1 (no tint) and -inf as 0, as every consumer reads them."""
    return np.nan_to_num(colors, nan=1.0, posinf=1.0, neginf=0.0)


_HEX = re.compile(r"^#?([0-9a-fA-F]{6})$")


def parse_hex_color(text: str) -> np.ndarray:
    """'#rrggbb' (sRGB, as colour pickers show it) to (4,) float64 linear RGBA."""
    m = _HEX.match(text.strip())
    if not m:
        raise OptionError(f"colour {text!r} is not of the form '#rrggbb' (for example '#ff8800')")
    rgb = np.array([int(m.group(1)[i : i + 2], 16) for i in (0, 2, 4)], dtype=np.uint8)
    return rgba_bytes_to_linear(np.append(rgb, 255).astype(np.uint8))
