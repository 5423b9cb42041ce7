"""Rows of big arrays gathered on all threads: ``np.take`` of row ranges into one output, in a thread pool
(numpy lets go of the GIL while it copies). Fancy indexing of a 2-D array (``a[rows]``) takes several times
as long as ``np.take(a, rows, axis=0)`` even on one thread (5 M rows of 3 float32: 0.37 s against 0.17), so
small inputs take `np.take` too; the result is the same either way."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .threads import worker_threads

#: rows below which a gather stays on the calling thread (a pool costs more than it saves)
GRAIN_ROWS = 1 << 17


def in_row_ranges(work: Callable[[int, int], None], n: int, threads: int | None = None) -> None:
    """``work(start, stop)`` over consecutive ranges covering ``range(n)``, four a thread, on up to `threads`
    threads (default `threads.worker_threads`), each at least `GRAIN_ROWS` rows; on this thread when that
    leaves one. `work` must write disjoint memory."""
    threads = worker_threads() if threads is None else threads
    threads = min(threads, n // GRAIN_ROWS)
    if threads < 2:
        work(0, n)
        return
    from concurrent.futures import ThreadPoolExecutor

    bounds = np.linspace(0, n, 4 * threads + 1).astype(np.int64).tolist()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(lambda i: work(bounds[i], bounds[i + 1]), range(len(bounds) - 1)))


def take_rows(a: np.ndarray, rows: np.ndarray, threads: int | None = None) -> np.ndarray:
    """``a[rows]`` for a (n, ...) array and (m,) integer rows, each in range (not checked: an index out of range
    is clipped to it): a new (m, ...) array of a's dtype."""
    out = np.empty((len(rows), *a.shape[1:]), a.dtype)

    def part(start: int, stop: int) -> None:  # "clip": `out` unbuffered (numpy buffers it with "raise"); the
        np.take(a, rows[start:stop], axis=0, out=out[start:stop], mode="clip")  # rows are in range, so alike

    in_row_ranges(part, len(rows), threads)
    return out


def concatenate(parts: list[np.ndarray], threads: int | None = None) -> np.ndarray:
    """``np.concatenate(parts)`` of (n_i, ...) arrays of one dtype, the parts copied into place on all threads."""
    if len(parts) == 1:
        return parts[0]
    starts = np.cumsum([0] + [len(p) for p in parts]).tolist()
    out = np.empty((starts[-1], *parts[0].shape[1:]), parts[0].dtype)
    threads = worker_threads() if threads is None else threads
    if threads < 2 or starts[-1] < 2 * GRAIN_ROWS:
        return np.concatenate(parts, out=out)
    from concurrent.futures import ThreadPoolExecutor

    def place(i: int) -> None:
        out[starts[i]:starts[i + 1]] = parts[i]

    with ThreadPoolExecutor(min(threads, len(parts))) as pool:
        list(pool.map(place, range(len(parts))))
    return out
