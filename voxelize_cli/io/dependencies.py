"""Which files a model pulled in (MTL, textures, buffers) and which it looked for in vain.

Every reader finds companion files through `textures.find_file`, which notes each lookup here
while `recording()` is active; `io.load` records around the reader, and incremental batches
compare the files' times with the output's.
"""

from __future__ import annotations

import contextlib
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Dependencies:
    """Companion files of one model: those read, and those looked for but missing."""

    found: list[Path] = field(default_factory=list)
    missing: list[Path] = field(default_factory=list)


_CURRENT: ContextVar[Dependencies | None] = ContextVar("voxelize_dependencies", default=None)


@contextlib.contextmanager
def recording():
    """Collect the lookups of the code inside the block into the `Dependencies` it yields."""
    deps = Dependencies()
    token = _CURRENT.set(deps)
    try:
        yield deps
    finally:
        _CURRENT.reset(token)


def note(path: Path, found: bool) -> None:
    """Record a lookup of `path` (no-op outside `recording`)."""
    deps = _CURRENT.get()
    if deps is not None:
        target = deps.found if found else deps.missing
        if path not in target:
            target.append(path)
