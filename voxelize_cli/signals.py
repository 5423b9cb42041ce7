"""Ctrl-C and SIGTERM: the exceptions they become, and how a pool of processes or threads takes them safely."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

from .errors import Terminated


def raise_terminated(signum, frame) -> None:
    """The SIGTERM handler of a run: the signal unwinds whatever runs, as Ctrl-C does."""
    raise Terminated


class DeferredStops:
    """A ``with`` block in which SIGINT and SIGTERM are only recorded; `check()` raises them.

    A signal handler that raises unwinds the main thread wherever it is, also between two lock
    acquisitions inside ``concurrent.futures`` or Dask's ``as_completed``. A lock left held there stops
    the pool's own thread for good, and shutting the pool down then waits forever (CI saw a batch hang
    after SIGTERM this way). A loop that waits on a pool therefore runs in this block and calls `check()`
    between its waits, where it holds no lock. The stop raised is the one a handler would have raised:
    KeyboardInterrupt for SIGINT, `Terminated` for SIGTERM (the first one asked for wins).

    Outside the main thread nothing changes: Python runs signal handlers in the main thread only. A
    signal the process ignores (SIGINT under ``nohup`` or ``&``) stays ignored. On the way out the
    handlers come back, and a stop asked for after the last `check()` is raised then, unless the block
    is already leaving with an exception.
    """

    def __init__(self) -> None:
        self.asked: int | None = None
        self._previous: dict[int, Callable[[int, FrameType | None], Any] | int | None] = {}

    def __enter__(self) -> DeferredStops:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                previous = signal.getsignal(signum)
                if previous is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._record)
        return self

    def _record(self, signum, frame) -> None:
        if self.asked is None:
            self.asked = signum

    def check(self) -> None:
        """Raise the stop asked for, if any: KeyboardInterrupt (SIGINT) or `Terminated` (SIGTERM)."""
        if self.asked is not None:
            raise Terminated if self.asked == signal.SIGTERM else KeyboardInterrupt

    def __exit__(self, kind, error, trace) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
        if kind is None:
            self.check()


__all__ = ["raise_terminated", "DeferredStops"]
