"""The error tree: every user-facing failure is a `VoxelizeError` with a message that says what to do.

Broken invariants inside voxelize stay plain assertions (bugs, with a traceback).
"""

from __future__ import annotations

import os
import re


def printable(text: str) -> str:
    """`text` with its control characters (newline, CR, ESC, DEL, C1) and undecodable bytes of file names
    (lone surrogates) escaped as ``\\n``, ``\\x1b``, ``\\udce9``...: a name is data, and printed raw it would
    reach the terminal as a command."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() or c == " " else c.encode("unicode_escape", "backslashreplace")
                   .decode("ascii") for c in text)


class VoxelizeError(Exception):
    """A failure the user can act on.

    Parameters
    ----------
    message : str
        What went wrong and what to do about it, in one line.
    path : str or None
        The file concerned; it is put in front of the message.
    line : int or None
        The 1-based line of a text file, when known.
    """

    exit_code = 1

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None):
        self.message = message
        self.path = path
        self.line = line
        super().__init__(self.one_line())

    def one_line(self) -> str:
        where = ""
        if self.path is not None:
            where = f"{self.path}:{self.line}: " if self.line is not None else f"{self.path}: "
        return " ".join((where + self.message).split())

    def with_path(self, path: str) -> VoxelizeError:
        """The same error, naming `path` if it named no file yet."""
        if self.path is None:
            self.path = path
            self.args = (self.one_line(),)
        return self


class InputError(VoxelizeError):
    """The input file cannot be used."""


class UnknownFormatError(InputError):
    """No reader (or writer) for this file name."""


class ParseError(InputError):
    """The file is corrupt or not what its extension says."""


class MissingResourceError(InputError):
    """A file the input needs (buffer, image) is missing."""


class EmptyMeshError(InputError):
    """The input has no triangles to voxelize."""


class LimitError(VoxelizeError):
    """The job would exceed a resource limit; the message names the override."""


class OptionError(VoxelizeError):
    """An impossible combination or value of options.

    The library's checks name the options by their fields: the message writes each of `fields` as
    ``{name}`` (``"{block_size} must be positive"``), shown as the name itself (``block_size``,
    ``PreviewOptions.size``), and the command line shows its flag there instead (`with_flag`). Text that is
    not ours (a path) goes in `values`, written as ``{key}`` too: filled in one pass, it is never read for
    placeholders itself.
    """

    exit_code = 2

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 fields: tuple[str, ...] = (), values: dict[str, str] | None = None):
        self.template, self.fields, self.values = message, fields, dict(values or {})
        self._flags: dict[str, str] = {}
        super().__init__(self._filled({}), path=path, line=line)

    def _filled(self, flags: dict[str, str]) -> str:
        def fill(match: re.Match) -> str:
            name = match.group(1)
            if name in self.fields:
                return flags.get(name, name)
            return self.values.get(name, match.group(0))

        return re.sub(r"\{([\w.]+)\}", fill, self.template)

    def with_flag(self, flags: dict[str, str]) -> OptionError:
        """The same error, naming each field by the flag that `flags` (or an earlier call's) gives for it (the
        field where none)."""
        self._flags.update(flags)
        self.message = self._filled(self._flags)
        self.args = (self.one_line(),)
        return self


class OutputError(VoxelizeError):
    """The output cannot be written."""


class FormatLimitError(OutputError):
    """The output format cannot hold this result."""


class MissingDependencyError(VoxelizeError):
    """An optional extra is not installed."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, ``docker stop``, a CI cancel button): handled like Ctrl-C, exit 143."""


def how_stopped(stop: KeyboardInterrupt) -> tuple[str, int]:
    """The one line and the exit code of a run that Ctrl-C (130) or SIGTERM (`Terminated`, 143) stopped: the
    shell's own codes, 128 + the signal's number."""
    if isinstance(stop, Terminated):
        return "voxelize: terminated", 143
    return "voxelize: interrupted", 130


class VoxelizeWarning(UserWarning):
    """Something was lost or replaced (a texture, a material); the run goes on."""


def wants_traceback() -> bool:
    """Whether a bug's traceback is to be printed with its one line: ``VOXELIZE_TRACEBACK`` set (not to 0),
    which ``-v`` sets for the run and its workers."""
    return os.environ.get("VOXELIZE_TRACEBACK", "") not in ("", "0")


def install_hint(extra: str) -> str:
    """How to install the optional extra `extra`, from the package index and from a checkout (where the first
    fails until the package is on an index)."""
    return f"pip install 'voxelize-cli[{extra}]' (in a checkout of voxelize: pip install '.[{extra}]')"
