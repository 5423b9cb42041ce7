"""The one place that writes output files: temp file in the same folder, then rename."""

from __future__ import annotations

import os
import stat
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
            same = any(same_file(target, p) for p in protected)
        if same:
            raise OutputError(f"writing {name} would replace a file that {what} reads; choose another -o "
                              "(or another output folder)", path=str(target))


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether `a` and `b` are one file (a link, another spelling); False when either is not there."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


#: the longest name a file system commonly allows, in bytes (ext4, XFS, APFS, NTFS in UTF-16 units)
NAME_MAX = 255
#: a name longer than this (in bytes) stands in temp names as its start and a hash (room for the rest)
_TEMP_STEM_BYTES = 120


def check_name_fits(folder: Path, name: str) -> None:
    """`OutputError` naming the fix when `name` is longer than `folder`'s file system allows."""
    size = len(os.fsencode(name))
    try:
        most = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        most = NAME_MAX
    if size > most:
        raise OutputError(f"the output name is {size} bytes, more than the {most} the file system allows; "
                          "choose a shorter -o (or rename the input)", path=str(Path(folder) / name))


def _temp_stem(name: str) -> str:
    """`name` as its temp files spell it: itself, or when long its first bytes and a hash of it, so that a
    temp name fits wherever the name itself does."""
    raw = os.fsencode(name)
    if len(raw) <= _TEMP_STEM_BYTES:
        return name
    import hashlib

    start = raw[:_TEMP_STEM_BYTES - 17].decode("utf-8", "ignore")  # whole characters only
    return f"{start}~{hashlib.sha256(raw).hexdigest()[:16]}"


def _temp_prefix(name: str) -> str:
    """Temp files are ``.<name>.<host>.<pid>.<random>.tmp`` (a long name shortened, `_temp_stem`): who made one
    tells whether it is stale."""
    return f".{_temp_stem(name)}.{_host()}.{os.getpid()}."


def _host() -> str:
    name = os.uname().nodename if hasattr(os, "uname") else os.environ.get("COMPUTERNAME", "")  # no socket import
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:64] or "host"


def remove_stale_temps(folder: Path, name: str) -> None:
    """Remove temp files of `name` that a killed writer left (SIGKILL, power loss): made on this machine by
    a process that no longer runs, or on any machine more than a day ago. Live writers' files stay."""
    prefix, host = f".{_temp_stem(name)}.", _host()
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


def _is_stream(path: Path) -> bool:
    """Whether `path` is a FIFO or a character device (``/dev/null``, ``/dev/stdout``): written into, never
    replaced."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)


def _stream_into(path: Path, data: bytes | Iterable[Chunk]) -> None:
    """Write `data` into the FIFO or device at `path` as it comes (no temp file: it cannot be renamed onto)."""
    try:
        with open(path, "ab") as fh:  # append: never truncate what the device or pipe already holds
            for chunk in [data] if isinstance(data, (bytes, bytearray, memoryview)) else data:
                fh.write(chunk)
    except OSError as err:
        raise OutputError(f"cannot write into it ({err.strerror or err})", path=str(path)) from None


def write_files_atomically(folder: Path, files: Mapping[str, bytes | Iterable[Chunk]]) -> list[Path]:
    """Write every `{name: data}` into `folder`, each replaced atomically.

    A FIFO or character device is not replaced: a single file is streamed into it (no atomicity there), and
    several files (a glTF and its .bin) are refused.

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
    for name in files:
        check_name_fits(folder, name)
    special = [name for name in files if _is_stream(folder / name)]
    if special:
        if len(files) > 1:
            raise OutputError(f"{special[0]} is a FIFO or a device, which can take one file, but this output is "
                              f"{len(files)} ({', '.join(files)}); write to a regular file, or use a single-file "
                              "format (glb, ply, stl, 3mf, vox, binvox, npz)", path=str(folder / special[0]))
        _stream_into(folder / special[0], files[special[0]])
        return [folder / special[0]]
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
