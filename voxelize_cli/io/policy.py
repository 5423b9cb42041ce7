"""What a load may touch: files outside the model's folder, and how big a texture may be.

`io.load` applies the caller's `LoadOptions` for the duration of a read; `textures.find_file` and
`textures.decode_image` consult them, so every reader obeys the same rules.
"""

from __future__ import annotations

import contextlib
import re
from contextvars import ContextVar
from pathlib import Path

from ..data import LoadOptions

_DEFAULT = LoadOptions()
_CURRENT: ContextVar[LoadOptions | None] = ContextVar("voxelize_load_policy", default=None)
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+:")  # file:, http:, ... (two letters or more: not a drive)


@contextlib.contextmanager
def applying(options: LoadOptions):
    token = _CURRENT.set(options)
    try:
        yield
    finally:
        _CURRENT.reset(token)


def current() -> LoadOptions:
    return _CURRENT.get() or _DEFAULT


def external_reason(folder: Path, raw: str) -> str | None:
    """Why a reference `raw` in a model in `folder` is refused (None: allowed).

    Refused unless ``allow_external_paths``: URIs with a scheme (``file:``, ``http:``), absolute
    paths and drive letters, and relative paths that leave the folder (``..``, or a symlink that
    points out of it).
    """
    if current().allow_external_paths or "\0" in raw:
        return None
    cleaned = raw.strip().strip('"').replace("\\", "/")
    if _SCHEME.match(cleaned):
        return f"refused {raw!r}: a URI, not a file beside the model"
    if Path(cleaned).is_absolute() or re.match(r"^[A-Za-z]:", cleaned):
        return f"refused {raw!r}: an absolute path, outside the model's folder"
    base = folder.resolve()
    target = (base / cleaned).resolve()
    if target != base and base not in target.parents:
        return f"refused {raw!r}: it leads outside the model's folder"
    return None
