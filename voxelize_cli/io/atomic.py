"""The one place that writes output files: temp file in the same folder, then rename."""

from __future__ import annotations

import os
import re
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


#: `-o -`: the standard output
STDOUT_NAME = "-"

_DESCRIPTOR = re.compile(r"/(?:dev/fd|proc/(?:self|thread-self|(\d+))/fd)/(\d+)")


def descriptor_of(path: str | os.PathLike) -> int | None:
    """The open file descriptor of this process that `path` names, or None: ``-`` is 1; ``/dev/fd/N``,
    ``/proc/self/fd/N`` (and this process's own /proc/PID), and any symlink that leads to one
    (``/dev/stdout`` -> ``/proc/self/fd/1``) are N. Writing such a path writes into the descriptor: renaming
    a temp file onto it would replace the symlink (``/dev/stdout`` made a regular file, as root) and leave
    the descriptor empty."""
    text = os.fspath(path)
    if text == STDOUT_NAME:
        return 1
    current = os.path.abspath(text)
    for _ in range(40):  # symlink hops, as the kernel allows
        match = _DESCRIPTOR.fullmatch(current)
        if match is not None and match[1] in (None, str(os.getpid())):
            return int(match[2])
        try:
            target = os.readlink(current)
        except OSError:  # not a symlink (or not there): a plain path
            return None
        current = os.path.normpath(os.path.join(os.path.dirname(current), target))
    return None


def is_stream(path: str | os.PathLike) -> bool:
    """Whether `path` is written into rather than replaced: a FIFO, a character device (``/dev/null``), or a
    descriptor of this process (`descriptor_of`: ``-``, ``/dev/stdout``). Such an output is never read back
    (it is never up to date) and takes one file."""
    if descriptor_of(path) is not None:
        return True
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode)


def _chunks(data: bytes | Iterable[Chunk]) -> Iterable[Chunk]:
    return [data] if isinstance(data, (bytes, bytearray, memoryview)) else data


def _stream_into(path: Path, data: bytes | Iterable[Chunk]) -> None:
    """Write `data` into the FIFO, device or descriptor at `path` as it comes (no temp file: it cannot be
    renamed onto), from the descriptor's own position (``> out.glb``) and never truncating it."""
    descriptor = descriptor_of(path)
    try:
        # a descriptor's dup (closed after, the descriptor itself stays); a path appended to: never truncated
        with os.fdopen(os.dup(descriptor), "wb") if descriptor is not None else open(path, "ab") as fh:
            for chunk in _chunks(data):
                fh.write(chunk)
    except OSError as err:
        raise OutputError(f"cannot write into it ({err.strerror or err})", path=str(path)) from None


def write_files_atomically(folder: Path, files: Mapping[str, bytes | Iterable[Chunk]]) -> list[Path]:
    """Write every `{name: data}` into `folder`, each replaced atomically.

    A FIFO, character device or descriptor (`is_stream`; ``-`` in the current folder is the standard output) is
    not replaced: a single file is streamed into it (no atomicity there), and several files (a glTF and its
    .bin) are refused.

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

    def target(name: str) -> Path:  # `-o -` is the standard output, not a file named -
        return Path(STDOUT_NAME) if name == STDOUT_NAME and folder == Path(".") else folder / name

    special = [name for name in files if is_stream(target(name))]
    if special:
        if len(files) > 1:
            raise OutputError(f"{special[0]} is a FIFO, a device or a descriptor, which can take one file, but this "
                              f"output is {len(files)} ({', '.join(files)}); write to a regular file, or use a "
                              "single-file format (glb, ply, stl, 3mf, vox, binvox, npz)", path=str(target(special[0])))
        _stream_into(target(special[0]), files[special[0]])
        return [target(special[0])]
    if not folder.is_dir():
        raise OutputError("the output folder does not exist; create it first", path=str(folder))
    for name in files:
        check_name_fits(folder, name)
    temps: list[tuple[str, Path]] = []
    try:
        for name, data in files.items():
            remove_stale_temps(folder, name)
            fd, made = tempfile.mkstemp(prefix=_temp_prefix(name), suffix=".tmp", dir=folder)
            temps.append((name, Path(made)))
            with os.fdopen(fd, "wb") as fh:
                for chunk in _chunks(data):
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
