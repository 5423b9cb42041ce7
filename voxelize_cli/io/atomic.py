"""The one place that writes output files: temp file in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from ..errors import OutputError


def write_files_atomically(folder: Path, files: dict[str, bytes | Iterable]) -> list[Path]:
    """Write every `{name: data}` into `folder`, each replaced atomically.

    `data` is bytes or an iterable of bytes-like chunks (written in order as they come, never joined in memory).

    All files are written to temporary names first and renamed only when all writes succeeded, so a
    failure leaves no partial file and never replaces an existing good one. Side files are renamed
    before the main (first) file, so a reader that sees the main file finds its companions.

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
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
            temps.append((name, Path(tmp)))
            with os.fdopen(fd, "wb") as fh:
                for chunk in [data] if isinstance(data, (bytes, bytearray, memoryview)) else data:
                    fh.write(chunk)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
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
