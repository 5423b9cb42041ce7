"""Texture images: finding the file a material names, and decoding it to RGBA texels."""

from __future__ import annotations

import io
import struct
import warnings
from pathlib import Path

import numpy as np

from ..errors import VoxelizeWarning
from .dependencies import note
from .policy import current, external_reason


def decode_image(data: bytes) -> np.ndarray:
    """Decode PNG/JPEG/... bytes to (h, w, 4) uint8 RGBA, row 0 at the top.

    Raises
    ------
    OSError, ValueError, Image.DecompressionBombError
        When Pillow cannot decode the data.
    """
    from PIL import Image  # only models with textures pay for Pillow

    limit = current().max_texture_pixels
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


def _find_file(folder: Path, raw: str) -> Path | None:
    cleaned = raw.strip().strip('"').replace("\\", "/")
    if not cleaned:
        return None
    candidate = Path(cleaned) if Path(cleaned).is_absolute() else folder / cleaned
    if candidate.is_file():
        return candidate
    insensitive = _match_case_insensitively(folder, Path(cleaned))
    if insensitive is not None:
        return insensitive
    bare = folder / Path(cleaned).name
    if bare.is_file():
        return bare
    return _match_case_insensitively(folder, Path(Path(cleaned).name))


def find_file(folder: Path, raw: str) -> Path | None:
    """Find the file a model names, forgiving Windows separators and case mismatches.

    Tries, in order: the path as written (``\\`` read as ``/``) relative to `folder`, the same
    path matched case-insensitively component by component, and the bare file name in `folder`.
    Each lookup is noted in `dependencies` (for incremental batches).
    """
    if "\0" in raw:  # no file system takes it; a corrupt name is a file not found
        return None
    refused = external_reason(folder, raw)
    if refused is not None:
        warnings.warn(f"{refused}; use --allow-external-paths to read it", VoxelizeWarning, stacklevel=2)
        return None
    found = _find_file(folder, raw)
    cleaned = raw.strip().strip('"').replace("\\", "/")
    if cleaned:
        note(found if found is not None else (Path(cleaned) if Path(cleaned).is_absolute() else folder / cleaned),
             found is not None)
    return found


def _match_case_insensitively(folder: Path, relative: Path) -> Path | None:
    if relative.is_absolute():
        return None
    current = folder
    for part in relative.parts:
        if part in (".", ""):
            continue
        if part == "..":
            current = current.parent
            continue
        try:
            matches = sorted(p for p in current.iterdir() if p.name.lower() == part.lower())
        except OSError:
            return None
        if not matches:
            return None
        current = matches[0]
    return current if current.is_file() else None


def load_texture(folder: Path, raw: str, material: str) -> tuple[np.ndarray | None, str]:
    """Load the texture `raw` named by `material`, warning (not failing) when it cannot be used.

    Returns
    -------
    texels : (h, w, 4) uint8 or None
        None when the file is missing or unreadable; a `VoxelizeWarning` says so.
    tried : str
        The path that was used or tried, for messages.
    """
    found = find_file(folder, raw)
    tried = str(found if found is not None else folder / raw.replace("\\", "/"))
    if found is None and external_reason(folder, raw) is not None:
        return None, tried  # find_file has said why
    if found is None:
        warnings.warn(
            f"texture not found for material {material!r}: {tried}; using the material colour instead",
            VoxelizeWarning,
            stacklevel=2,
        )
        return None, tried
    return decode_texture_bytes(found.read_bytes(), material, tried), tried


def decode_texture_bytes(data: bytes, material: str, where: str) -> np.ndarray | None:
    """`decode_image`, turning any failure into a warning and None."""
    try:
        return decode_image(data)
    except Exception as err:  # Pillow raises many types for bad images; all mean the same here.
        warnings.warn(
            f"cannot read the texture of material {material!r} ({where}: {err.__class__.__name__}: {err}); "
            "using the material colour instead",
            VoxelizeWarning,
            stacklevel=2,
        )
        return None
