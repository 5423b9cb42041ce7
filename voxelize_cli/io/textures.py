"""Texture images: finding the file a material names, and decoding it to RGBA texels."""

from __future__ import annotations

import hashlib
import io
import struct
import threading
import warnings
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import VoxelizeWarning
from ..threads import worker_threads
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


def locate_texture(files: ModelFiles, base: Path, raw: str, material: str) -> tuple[bytes | None, str, str | None]:
    """The bytes of the texture `raw` (relative to `base`) named by `material`, the path used or tried (for
    messages), and what to warn of (None: nothing): the file is missing or refused, or another file of its
    name stands in for it (`ModelFiles.locate_texture`)."""
    found, refused, note = files.locate_texture(raw, base, f"texture {raw!r} of material {material!r}")
    tried = str(found if found is not None else base / raw.replace("\\", "/"))
    if found is None:
        if refused is not None:
            return None, tried, refused
        return None, tried, f"texture not found for material {material!r}: {tried}; using the material colour instead"
    return files.read_bytes(found), tried, note


def load_textures(files: ModelFiles, wanted: list[tuple[Path, str, str]]) -> list[tuple[np.ndarray | None, str, str | None]]:
    """The textures that materials name, each (base folder, texture name, material) of `wanted` as
    `locate_texture` finds it and `decode_texture` decodes it, the decodes on all threads (Pillow lets go of
    the GIL: a model's five JPEG textures one after another were half of its run at 128).

    Returns
    -------
    list of (texels, tried, problem)
        In `wanted` order: (h, w, 4) uint8 texels or None, the path used or tried, and the warning to give
        (the caller gives them, so that they come in the order of its materials whatever the threads do).
    """
    located = [locate_texture(files, *request) for request in wanted]

    def decode(i: int) -> tuple[np.ndarray | None, str, str | None]:
        data, tried, note = located[i]
        if data is None:
            return None, tried, note
        texels, problem = decode_texture(data, wanted[i][2], tried, files.options.max_texture_pixels)
        return texels, tried, "; ".join(said for said in (note, problem) if said) or None

    decodes = sum(data is not None for data, _, _ in located)
    threads = min(worker_threads(), decodes)
    if threads < 2:
        return [decode(i) for i in range(len(wanted))]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(decode, range(len(wanted))))


class _SharedDecodes:
    """Textures decoded once for all the models of a batch that use the same image (an asset kit's models
    share one atlas): kept by the SHA-256 of the image's bytes (so only the very same bytes find one) and the
    pixel limit, read-only, the most recently used first, `max_bytes` of texels in all. Off until `keep`."""

    def __init__(self) -> None:
        self.max_bytes = 0
        self._texels: OrderedDict[tuple[str, int], np.ndarray] = OrderedDict()
        self._lock = threading.Lock()

    def keep(self, max_bytes: int) -> None:
        with self._lock:
            self.max_bytes = max_bytes
            self._trim()

    def get(self, key: tuple[str, int]) -> np.ndarray | None:
        with self._lock:
            texels = self._texels.get(key)
            if texels is not None:
                self._texels.move_to_end(key)
            return texels

    def put(self, key: tuple[str, int], texels: np.ndarray) -> None:
        if texels.nbytes > self.max_bytes:
            return
        texels.flags.writeable = False  # shared by the models that use it
        with self._lock:
            self._texels[key] = texels
            self._trim()

    def _trim(self) -> None:
        total = sum(t.nbytes for t in self._texels.values())
        while total > self.max_bytes:
            _, dropped = self._texels.popitem(last=False)
            total -= dropped.nbytes


_shared = _SharedDecodes()
SHARED_TEXTURE_BYTES = 64 << 20  # what a batch worker keeps: a 4096 x 4096 texture, or four of 2048 x 2048


def share_decoded_textures(max_bytes: int = SHARED_TEXTURE_BYTES) -> None:
    """From now on, keep up to `max_bytes` of decoded textures in this process for the models read after
    (a batch's workers); 0 turns it off and lets them go."""
    _shared.keep(max_bytes)


def decode_texture_bytes(data: bytes, material: str, where: str, limit: int) -> np.ndarray | None:
    """`decode_texture`, its problem given as a warning."""
    texels, problem = decode_texture(data, material, where, limit)
    if problem is not None:
        warnings.warn(problem, VoxelizeWarning, stacklevel=2)
    return texels


def decode_texture(data: bytes, material: str, where: str, limit: int) -> tuple[np.ndarray | None, str | None]:
    """`decode_image`, any failure turned into None and what to warn of (else None); while
    `share_decoded_textures` is on, a texture that this process has decoded from the same bytes already is not
    decoded again. Safe on any thread: it warns of nothing itself."""
    key = None
    if _shared.max_bytes > 0:
        key = (hashlib.sha256(data).hexdigest(), limit)
        texels = _shared.get(key)
        if texels is not None:
            return texels, None
    try:
        texels = decode_image(data, limit)
        if key is not None:
            _shared.put(key, texels)
        return texels, None
    except Exception as err:  # Pillow raises many types for bad images; all mean the same here.
        return None, (f"cannot read the texture of material {material!r} ({where}: {err.__class__.__name__}: {err}); "
                      "using the material colour instead")
