"""The numpy bilinear sampler that the compiled one replaced in production (voxelize_cli.voxelizers.kernels
.sample_bilinear): the oracle the tests hold it to, bit for bit."""

from __future__ import annotations

import numpy as np

from voxelize_cli.colors import SRGB_BYTE_TO_LINEAR
from voxelize_cli.voxelizers.block_colors import wrap_indices

_CHUNK = 1 << 18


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
