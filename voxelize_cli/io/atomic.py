"""The one place that writes output files: temp file in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterable, Mapping
from pathlib import Path

from ..errors import OutputError

#: a temp file of a writer on another machine (a shared folder) is stale only after this long
_STALE_ELSEWHERE_SECONDS = 24 * 3600


#: a bytes-like piece of a file, as writers give them
Chunk = bytes | bytearray | memoryview


def refuse_replacing(folder: Path, names: Iterable[str], protected: Iterable[Path], what: str = "the input") -> None:
    """Raise `OutputError` when writing any of `names` into `folder` would replace one of the `protected`
    files (the input and the files it read or looked for): the same path, or the same file by another
    name (a hard link, another case on a case-insensitive disk)."""
    protected = [Path(p) for p in protected]
    keys = {os.path.normcase(os.path.abspath(p)) for p in protected}
    for name in names:
        target = Path(folder) / name
        same = os.path.normcase(os.path.abspath(target)) in keys
        if not same and target.exists():
            same = any(_same_file(target, p) for p in protected)
        if same:
            raise OutputError(f"writing {name} would replace a file that {what} reads; choose another -o "
                              "(or another output folder)", path=str(target))


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _temp_prefix(name: str) -> str:
    """Temp files are ``.<name>.<host>.<pid>.<random>.tmp``: who made one tells whether it is stale."""
    return f".{name}.{_host()}.{os.getpid()}."


def _host() -> str:
    name = os.uname().nodename if hasattr(os, "uname") else os.environ.get("COMPUTERNAME", "")  # no socket import
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:64] or "host"


def remove_stale_temps(folder: Path, name: str) -> None:
    """Remove temp files of `name` that a killed writer left (SIGKILL, power loss): made on this machine by
    a process that no longer runs, or on any machine more than a day ago. Live writers' files stay."""
    prefix, host = f".{name}.", _host()
    try:
        entries = [e for e in os.scandir(folder) if e.name.startswith(prefix) and e.name.endswith(".tmp")]
    except OSError:
        return
    for entry in entries:
        parts = entry.name[len(prefix):].split(".")
        try:
            age = time.time() - entry.stat(follow_symlinks=False).st_mtime
            mine = len(parts) == 4 and parts[0] == host and parts[1].isdigit()
            if (mine and not _running(int(parts[1]))) or age > _STALE_ELSEWHERE_SECONDS:
                os.unlink(entry.path)
        except OSError:
            continue


def _running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # alive, another user's
        return True
    return True


def write_files_atomically(folder: Path, files: Mapping[str, bytes | Iterable[Chunk]]) -> list[Path]:
    """Write every `{name: data}` into `folder`, each replaced atomically.

    `data` is bytes or an iterable of bytes-like chunks (written in order as they come, never joined in memory).

    All files are written to temporary names first and renamed only when all writes succeeded, so a
    failure leaves no partial file and never replaces an existing good one. Side files are renamed
    before the main (first) file, so a reader that sees the main file finds its companions. Temp files
    that a killed writer of the same names left behind are removed first (`remove_stale_temps`).

    Returns
    -------
    list of Path
        The final paths, main file first.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError("the output folder does not exist; create it first", path=str(folder))
    temps: list[tuple[str, Path]] = []
    try:
        for name, data in files.items():
            remove_stale_temps(folder, name)
            fd, made = tempfile.mkstemp(prefix=_temp_prefix(name), suffix=".tmp", dir=folder)
            temps.append((name, Path(made)))
            with os.fdopen(fd, "wb") as fh:
                chunks: Iterable[Chunk] = [data] if isinstance(data, (bytes, bytearray, memoryview)) else data
                for chunk in chunks:
                    fh.write(chunk)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(made, 0o644)
        for name, tmp in reversed(temps):
            os.replace(tmp, folder / name)
    except OSError as err:
        for _, tmp in temps:
            tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write the output ({err.strerror or err}); check the folder's permissions and free space",
                          path=str(folder / next(iter(files)))) from None
    except BaseException:
        for _, tmp in temps:
            tmp.unlink(missing_ok=True)
        raise
    return [folder / name for name in files]
