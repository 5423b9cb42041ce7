"""Texture images: finding the file a material names, and decoding it to RGBA texels."""

from __future__ import annotations

import io
import struct
import warnings
from pathlib import Path

import numpy as np

from ..errors import VoxelizeWarning
from .companions import ModelFiles


def decode_image(data: bytes, limit: int) -> np.ndarray:
    """Decode PNG/JPEG/... bytes to (h, w, 4) uint8 RGBA, row 0 at the top, refusing an image of more
    than `limit` pixels before decoding it.

    Raises
    ------
    OSError, ValueError, Image.DecompressionBombError
        When Pillow cannot decode the data.
    """
    from PIL import Image  # only models with textures pay for Pillow

    try:
        opened = _open_image(data)
    except Image.DecompressionBombError:  # Pillow's own guard, far above ours: the same message
        raise ValueError(f"the image is larger than --max-texture-pixels {limit:,}") from None
    with opened as img:
        if img.width * img.height > limit:  # before decoding: the header alone tells
            raise ValueError(f"{img.width} x {img.height} pixels, more than --max-texture-pixels {limit:,}")
        img.load()
        if img.mode in ("I;16", "I;16B", "I;16L", "I"):
            # 16-bit grey: keep the high byte rather than let convert() clip to white.
            grey = (np.asarray(img, dtype=np.uint32) >> 8).astype(np.uint8)
            img = Image.fromarray(grey, mode="L")
        rgba = img.convert("RGBA")
    return np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8))


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _open_image(data: bytes):
    """A lazily decoded Pillow image of `data`. PNG (what most textures are) is opened by its own plugin:
    `Image.open` of bytes first imports five format plugins (a tenth of a run on a small model)."""
    from PIL import Image

    if not data.startswith(_PNG_SIGNATURE):
        return Image.open(io.BytesIO(data))
    from PIL import PngImagePlugin

    try:
        return PngImagePlugin.PngImageFile(io.BytesIO(data))
    except (SyntaxError, IndexError, TypeError, struct.error) as err:  # what Image.open reports as unidentified
        raise OSError(f"cannot identify the PNG image ({err})") from None


def load_texture(files: ModelFiles, base: Path, raw: str, material: str) -> tuple[np.ndarray | None, str]:
    """Load the texture `raw` (relative to `base`) named by `material`, warning (not failing) when it
    cannot be used.

    Returns
    -------
    texels : (h, w, 4) uint8 or None
        None when the file is missing, refused or unreadable; a `VoxelizeWarning` says so.
    tried : str
        The path that was used or tried, for messages.
    """
    found, refused = files.locate(raw, base)
    tried = str(found if found is not None else base / raw.replace("\\", "/"))
    if refused is not None:
        warnings.warn(refused, VoxelizeWarning, stacklevel=2)
        return None, tried
    if found is None:
        warnings.warn(
            f"texture not found for material {material!r}: {tried}; using the material colour instead",
            VoxelizeWarning,
            stacklevel=2,
        )
        return None, tried
    return decode_texture_bytes(files.read_bytes(found), material, tried, files.options.max_texture_pixels), tried


def decode_texture_bytes(data: bytes, material: str, where: str, limit: int) -> np.ndarray | None:
    """`decode_image`, turning any failure into a warning and None."""
    try:
        return decode_image(data, limit)
    except Exception as err:  # Pillow raises many types for bad images; all mean the same here.
        warnings.warn(
            f"cannot read the texture of material {material!r} ({where}: {err.__class__.__name__}: {err}); "
            "using the material colour instead",
            VoxelizeWarning,
            stacklevel=2,
        )
        return None
