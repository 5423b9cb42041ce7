"""The console script's entry point: Ctrl-C or SIGTERM at any moment, even while the CLI's modules are
still being imported, ends the run with one line and the shell's usual code (130, 143), no traceback."""

from __future__ import annotations

import signal
import sys


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, ``docker stop``, a CI cancel button): handled like Ctrl-C, exit 143."""


def _terminate(signum, frame) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    try:
        signal.signal(signal.SIGTERM, _terminate)
        from .cli import main as run  # imports numpy-free click code: a few tenths of a second to interrupt

        return run(argv)
    except Terminated:
        sys.stderr.write("voxelize: terminated\n")
        return 143
    except KeyboardInterrupt:
        sys.stderr.write("voxelize: interrupted\n")
        return 130
