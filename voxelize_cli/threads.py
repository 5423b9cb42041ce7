"""How many threads the compiled kernels and the OBJ parser may use."""

from __future__ import annotations

import os


def worker_threads() -> int:
    """The CPUs this process may run on, or ``VOXELIZE_THREADS`` when it is set to a positive number."""
    wanted = os.environ.get("VOXELIZE_THREADS", "")
    if wanted.isdigit() and int(wanted) > 0:
        return int(wanted)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
