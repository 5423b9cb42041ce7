"""How many threads a run's compiled kernels, the OBJ parser and the thread pools may use: the run's own number
(`run_threads`, which `api.convert`, the batch's workers and ``voxelize --threads`` set), else
``VOXELIZE_THREADS`` when it is a positive number, else the CPUs this process may run on. The stages ask
`worker_threads` on the thread that runs the conversion; no stage reads the environment itself."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

_RUN_THREADS: ContextVar[int | None] = ContextVar("voxelize_run_threads", default=None)


def available_threads() -> int:
    """``VOXELIZE_THREADS`` when it is set to a positive number, else the CPUs this process may run on."""
    wanted = os.environ.get("VOXELIZE_THREADS", "")
    if wanted.isdigit() and int(wanted) > 0:
        return int(wanted)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def worker_threads() -> int:
    """The threads the running conversion may use: its own number (`run_threads`), else `available_threads`."""
    chosen = _RUN_THREADS.get()
    return chosen if chosen is not None else available_threads()


@contextmanager
def run_threads(threads: int | None) -> Iterator[None]:
    """Within the block, on this thread, `worker_threads` is `threads` (None: as outside the block)."""
    if threads is not None and threads < 1:
        raise ValueError(f"threads must be at least 1, not {threads}")
    token = _RUN_THREADS.set(threads if threads is not None else _RUN_THREADS.get())
    try:
        yield
    finally:
        _RUN_THREADS.reset(token)
