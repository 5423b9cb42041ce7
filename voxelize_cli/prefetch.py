"""Reading and parsing the one model of a command while the rest of voxelize is still being imported.

A one-file conversion spends its first tenths of a second importing numpy and the pipeline, on one core.
The compiled OBJ parser needs neither, so the command starts it on the file in a thread first (`start_obj`),
and the OBJ reader takes the bytes and the parse when they are of the same file, unchanged since
(`take_bytes`, `take_obj_parse`). Anything else, or anything that fails here, and the reader reads and
parses as it always does: the result is the same either way, only earlier.

This module imports nothing of numpy's, nor anything that does.
"""

from __future__ import annotations

import os
import threading

from . import _parsers
from .threads import worker_threads

#: distinct mtllib names an OBJ reader reads (here: what the prefetched parse was asked for)
MAX_LIBRARIES = 1000


def _stamp(result: os.stat_result) -> tuple[int, ...]:
    """What changes when a file is replaced or written to: device, inode, size, modification and change
    times (ns)."""
    return (result.st_dev, result.st_ino, result.st_size, result.st_mtime_ns, result.st_ctime_ns)


class _Prefetch:
    """One file read, then parsed, in a daemon thread."""

    def __init__(self, path: str, threads: int):
        self.threads = threads
        self.stamp: tuple[int, ...] | None = None
        self.data: bytes | None = None  # read, not yet taken
        self.taken: bytes | None = None  # given to the reader by `take_bytes`
        self.parsed = None
        self.read_done = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(path,), name="voxelize-prefetch", daemon=True)
        self.thread.start()

    def _run(self, path: str) -> None:
        try:
            with open(path, "rb") as handle:
                stamp = _stamp(os.fstat(handle.fileno()))
                data = handle.read()
            self.stamp, self.data = stamp, data
        except Exception:  # noqa: BLE001 - the reader will meet the same problem and report it
            return
        finally:
            self.read_done.set()
        try:
            self.parsed = _parsers.parse_obj(data, MAX_LIBRARIES, self.threads)
        except Exception:  # noqa: BLE001 - likewise: the reader parses again and raises
            self.parsed = None


_pending: _Prefetch | None = None


def start_obj(path: str) -> None:
    """Begin reading and parsing the OBJ file `path` in a thread (once per process)."""
    global _pending
    if _pending is None:
        _pending = _Prefetch(path, worker_threads())


def take_bytes(path: os.PathLike | str) -> bytes | None:
    """The bytes read ahead of `path`, if the file is still the one read (same inode, size and times);
    None otherwise. Taken once."""
    pending = _pending
    if pending is None:
        return None
    pending.read_done.wait()
    try:
        same = pending.data is not None and _stamp(os.stat(path)) == pending.stamp
    except OSError:
        same = False
    data, pending.data = pending.data, None
    if not same:
        _forget()
        return None
    pending.taken = data
    return data


def take_obj_parse(data: bytes, max_libraries: int):
    """What ``_parsers.parse_obj(data, max_libraries, threads)`` returns (for any number of threads: the
    parse does not depend on it), if the thread parsed these very bytes (as `take_bytes` gave them) with
    that `max_libraries`; None otherwise. Waits for the parse."""
    pending = _pending
    if pending is None or pending.taken is not data:
        return None
    pending.thread.join()
    parsed = pending.parsed if max_libraries == MAX_LIBRARIES else None
    _forget()
    return parsed


def _forget() -> None:
    """Drop what was read ahead (its memory goes with it once the reader is done)."""
    global _pending
    if _pending is not None:
        _pending.data = _pending.taken = _pending.parsed = None
    _pending = None
