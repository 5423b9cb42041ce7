"""The console script's entry point: Ctrl-C or SIGTERM at any moment, even while the CLI's modules are
still being imported, ends the run with one line and the shell's usual code (130, 143), no traceback."""

from __future__ import annotations

import os
import signal
import sys

from .errors import how_stopped
from .signals import raise_terminated


def main(argv: list[str] | None = None) -> int:
    """The command with `argv` (default: the process's own arguments); as the console script (no `argv`),
    the process ends here, without the interpreter's teardown."""
    _fill_closed_streams()
    try:
        signal.signal(signal.SIGTERM, raise_terminated)
        from .cli import main as run  # imports numpy-free click code: a few tenths of a second to interrupt

        code = run(argv)
    except KeyboardInterrupt as stop:  # before the CLI's own handling is imported
        line, code = how_stopped(stop)
        sys.stderr.write(line + "\n")
    if argv is None:
        _exit_now(code)
    return code


def _fill_closed_streams() -> None:
    """Give a closed standard stream (``>&-``, ``2>&-``) the null device: the run does its work whatever the
    streams are, and what cannot be printed is dropped. Filling descriptors 0-2 also keeps a file opened
    later (an output) from taking one of them, where a child process would print into it."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            os.open(os.devnull, os.O_RDWR)  # the lowest free descriptor: this one
    if sys.stdout is None:
        sys.stdout = open(os.devnull, "w")
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w")
    if sys.stdin is None:
        sys.stdin = open(os.devnull)


def _exit_now(code: int) -> None:
    """End the process at once, as a normal exit would but without tearing down every module and object:
    that teardown (a garbage collection of everything, the arrays given back) is tens of milliseconds, up
    to a fifth of a small conversion's time. Exit handlers run and the standard streams are flushed; every
    output is written and closed by now. If another thread still runs, the normal exit waits for it."""
    import threading

    if any(t is not threading.main_thread() and not t.daemon and t.is_alive() for t in threading.enumerate()):
        return
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: what was to be said cannot be said
            pass
    os._exit(code)
