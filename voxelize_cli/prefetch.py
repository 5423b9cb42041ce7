"""Reading and parsing the one model of a command while the rest of voxelize is still being imported.

A one-file conversion spends its first tenths of a second importing numpy and the pipeline, on one core.
The compiled OBJ parser needs neither, so the command starts a `ReadAhead` of the file first, and passes it
down with the conversion (``convert(..., read_ahead=...)``, then `io.read_model` and the reader's
`io.companions.ModelFiles`): the OBJ reader takes its bytes and parse when they are of the same file,
unchanged since (`ReadAhead.take_bytes`, `ReadAhead.take_obj_parse`). Anything else, or anything that fails
here, and the reader reads and parses as it always does: the result is the same either way, only earlier.

This module imports nothing of numpy's, nor anything that does.
"""

from __future__ import annotations

import os
import threading

from . import _parsers
from .threads import worker_threads

#: distinct mtllib names an OBJ reader reads (here: what the parse read ahead is asked for)
MAX_LIBRARIES = 1000


def _stamp(result: os.stat_result) -> tuple[int, ...]:
    """What changes when a file is replaced or written to: device, inode, size, modification and change
    times (ns)."""
    return (result.st_dev, result.st_ino, result.st_size, result.st_mtime_ns, result.st_ctime_ns)


class ReadAhead:
    """One OBJ file read, then parsed, in a daemon thread (begun when made); what it read is taken once."""

    def __init__(self, path: str, threads: int | None = None):
        self.threads = worker_threads() if threads is None else threads
        self.stamp: tuple[int, ...] | None = None
        self.data: bytes | None = None  # read, not yet taken
        self.taken: bytes | None = None  # given to the reader by `take_bytes`
        self.parsed = None
        self._forgotten = False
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
        if self._forgotten:  # the file changed while it was parsed: nobody will take the parse
            self.parsed = None

    def take_bytes(self, path: os.PathLike | str) -> bytes | None:
        """The bytes read ahead, if `path` is still the file read (same inode, size and times); None
        otherwise. Taken once."""
        self.read_done.wait()
        try:
            same = self.data is not None and _stamp(os.stat(path)) == self.stamp
        except OSError:
            same = False
        data, self.data = self.data, None
        if not same:
            self.forget()
            return None
        self.taken = data
        return data

    def take_obj_parse(self, data: bytes, max_libraries: int):
        """What ``_parsers.parse_obj(data, max_libraries, threads)`` returns (for any number of threads: the
        parse does not depend on it), if the thread parsed these very bytes (as `take_bytes` gave them) with
        that `max_libraries`; None otherwise. Waits for the parse."""
        if self.taken is not data:
            return None
        self.thread.join()
        parsed = self.parsed if max_libraries == MAX_LIBRARIES else None
        self.forget()
        return parsed

    def forget(self) -> None:
        """Drop what was read ahead (its memory goes with it once the reader is done)."""
        self._forgotten = True
        self.data = self.taken = self.parsed = None
