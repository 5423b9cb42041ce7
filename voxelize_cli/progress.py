"""What a run tells its user on stderr: a progress bar on a terminal, plain lines otherwise.

Each file gets one line when it is done, on a terminal as elsewhere. On a terminal, one more line below
them is redrawn in place: files done of the total, the ETA, and the file at work with its stage and the
seconds it has taken so far (redrawn every second while a long stage runs); warnings and errors print above
it and stay. Elsewhere (logs, CI, Makefiles) a conversion that passes one second prints its stages as it
reaches them. ``quiet`` keeps only warnings and errors.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

from .api import FileReport
from .errors import printable

STAGE_AFTER_SECONDS = 1.0
#: how often the terminal's line is redrawn while a stage runs (its clock ticks)
TICK_SECONDS = 1.0


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class Progress:
    """Progress of a batch of `total` files (plus `skipped` already counted as done)."""

    def __init__(self, names: list[str], *, quiet: bool = False, verbose: bool = False,
                 stream: TextIO | None = None, tty: bool | None = None):
        self.stream = stream or sys.stderr
        self.names = names
        self.quiet, self.verbose = quiet, verbose
        self.tty = (self.stream.isatty() if tty is None else tty) and not quiet
        self.done = [False] * len(names)
        self.started = time.monotonic()
        self.file_started = self.started
        self.stage_name = ""
        self._drawn = False
        self._lock = threading.RLock()  # the ticker draws from its own thread
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None

    def _tick(self) -> None:
        while not self._stop.wait(TICK_SECONDS):
            with self._lock:
                if self.stage_name:
                    self._draw()

    def _print(self, line: str) -> None:
        with self._lock:
            if self._drawn:
                self.stream.write("\r\x1b[2K")
                self._drawn = False
            self.stream.write(printable(line) + "\n")
            self.stream.flush()

    def _draw(self) -> None:
        if not self.tty:
            return
        with self._lock:
            count = sum(self.done)
            total = len(self.names)
            elapsed = time.monotonic() - self.started
            eta = f" ETA {_duration(elapsed / count * (total - count))}" if 0 < count < total else ""
            current = next((self.names[i] for i, d in enumerate(self.done) if not d), "")
            stage = f" ({self.stage_name}, {time.monotonic() - self.file_started:.0f} s)" if self.stage_name else ""
            width = 24
            filled = int(width * count / total) if total else width
            bar = "#" * filled + "-" * (width - filled)
            self.stream.write("\r\x1b[2K" + printable(f"[{bar}] {count}/{total}{eta} {current}{stage}")[:200])
            self.stream.flush()
            self._drawn = True

    def start(self) -> None:
        self.file_started = time.monotonic()
        self._draw()

    def stage(self, name: str) -> None:
        """A single conversion reached stage `name`."""
        self.stage_name = name
        if self.tty:
            self._draw()
            if self._ticker is None:
                self._ticker = threading.Thread(target=self._tick, name="voxelize-progress", daemon=True)
                self._ticker.start()
        elif not self.quiet and time.monotonic() - self.file_started > STAGE_AFTER_SECONDS:
            current = next((self.names[i] for i, d in enumerate(self.done) if not d), "")
            self._print(f"  {current}: {name} ({time.monotonic() - self.file_started:.1f} s)")

    def file_done(self, index: int, report: FileReport) -> None:
        with self._lock:
            self._file_done(index, report)

    def _file_done(self, index: int, report: FileReport) -> None:
        self.done[index] = True
        self.stage_name = ""
        for message in report.warnings:
            self._print(f"voxelize: warning: {report.input}: {message}")
        if report.status == "failed":
            self._print(f"voxelize: error: {report.error}")
        if report.preview_error:
            self._print(f"voxelize: error: {report.preview_error} (the mesh {report.output} was written)")
        if not self.quiet and report.status != "failed":
            self._print(self.line(report))
        if self.verbose and report.status == "converted":
            mesh = (f", mesh {report.mesh} ({report.triangles_vs_cubes:.1%} of the triangles of cubes)"
                    if report.mesh else "")
            error = (f" (palette error {report.color_error:.1f}, the worst block {report.color_error_max}/255 off)"
                     if report.color_error is not None else "")
            worker = f", on the Dask worker {report.worker}" if report.worker else ""
            self._print(f"  mode {report.mode}, block size {report.block_size:g}, {report.triangles:,} source triangles, "
                        f"{report.discarded:,} discarded{mesh}, {report.colors:,} colours{error}{worker}")
        self.file_started = time.monotonic()
        self._draw()

    @staticmethod
    def line(report: FileReport) -> str:
        if report.status == "skipped":
            return f"{report.input} -> {report.output}: up to date, skipped"
        what = (f"{report.output_triangles:,} triangles" if report.output_triangles is not None
                else f"{report.colors:,} colours")
        blocks = f"{report.blocks:,} block{'' if report.blocks == 1 else 's'}"
        return f"{report.input} -> {report.output}: {blocks}, {what} ({report.seconds:.2f} s)"

    def finish(self, reports: list[FileReport]) -> None:
        """The summary (for more than one file): counts, and every failure with its reason."""
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
        if self._drawn:
            self.stream.write("\r\x1b[2K")
            self._drawn = False
        if len(reports) <= 1 or self.quiet:
            self.stream.flush()
            return
        counts = {s: sum(r.status == s for r in reports) for s in ("converted", "skipped", "failed", "not run")}
        not_run = f", {counts['not run']} not converted (interrupted)" if counts["not run"] else ""
        warned = sum(len(r.warnings) for r in reports)
        said = f", {warned} warning{'' if warned == 1 else 's'}" if warned else ""
        self._print(f"{counts['converted']} converted, {counts['skipped']} skipped (up to date), "
                    f"{counts['failed']} failed{not_run}{said} ({_duration(time.monotonic() - self.started)})")
        for r in reports:
            if r.status == "failed":
                self._print(f"  failed: {r.error}")
