"""The files a model pulls in beside itself (MTL libraries, textures, glTF buffers): finding them, the
rule for what a load may open, and the record of what it read and what it looked for in vain.

Every reader finds and reads companion files through the one `ModelFiles` of its load (no global
state): `io.read_model` makes it, hands it to the reader, and returns what it recorded with the mesh.
"""

from __future__ import annotations

import hashlib
import re
import threading
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..data import SourceMesh
from ..errors import VoxelizeWarning
from ..options import LoadOptions
from ..prefetch import ReadAhead

_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+:")  # file:, http:, ... (two letters or more: not a drive)
_HINT = "; use --allow-external-paths to read it"


@dataclass(frozen=True)
class FileIdentity:
    """What a file held when it was read: its size in bytes and the SHA-256 of its content (hex)."""

    size: int
    sha256: str

    @classmethod
    def of_bytes(cls, data: bytes) -> FileIdentity:
        return cls(len(data), hashlib.sha256(data).hexdigest())

    @classmethod
    def of_file(cls, path: Path, chunk: int = 1 << 20) -> FileIdentity:
        """Hash `path` in chunks (hashlib lets other threads run meanwhile)."""
        digest, size = hashlib.sha256(), 0
        with open(path, "rb") as f:
            while block := f.read(chunk):
                digest.update(block)
                size += len(block)
        return cls(size, digest.hexdigest())


@dataclass(frozen=True)
class LoadedModel:
    """A model as `io.read_model` read it: the mesh, and every file it came from.

    Attributes
    ----------
    mesh : SourceMesh
    identity : FileIdentity
        Of the model file itself.
    companions : mapping of Path to FileIdentity
        The companion files read (MTL, textures, buffers), in the order first read.
    missing : tuple of Path
        Companion files the model names that were not found.
    """

    mesh: SourceMesh
    identity: FileIdentity
    companions: Mapping[Path, FileIdentity]
    missing: tuple[Path, ...]


def clean_reference(raw: str) -> str:
    """A reference as a path: surrounding blanks and quotes dropped, Windows separators read as ``/``."""
    return raw.strip().strip('"').replace("\\", "/")


class ModelFiles:
    """The companion files of one model being read.

    Unless ``allow_external_paths``, a load opens only files inside the model's folder: a reference
    with a URI scheme or an absolute path is refused as written, and any other is judged by the file
    it actually leads to, after every fallback lookup (case, bare name) and with symlinks resolved.

    Attributes
    ----------
    folder : Path
        The model's folder; references are relative to it (or to an MTL file's folder).
    options : LoadOptions
    read_ahead : ReadAhead or None
        The model file read (and parsed) ahead, which `read_model` and the OBJ reader take when it is of this
        very file, unchanged.
    read : dict of Path to FileIdentity
        Every companion read, in the order first read.
    missing : list of Path
        Every companion looked for and not found.
    """

    def __init__(self, model: Path, options: LoadOptions, read_ahead: ReadAhead | None = None):
        self.model = model
        self.folder = model.parent
        self.options = options
        self.read_ahead = read_ahead
        self.read: dict[Path, FileIdentity] = {}
        self.missing: list[Path] = []
        self._root = self.folder.resolve()
        self._folders: dict[str, Path] = {}  # see `resolved`
        self._model_identity: _Hashing | None = None

    def read_model(self) -> bytes:
        """The model file's bytes (what a reader parses); their identity is hashed meanwhile, in a thread."""
        data = self.read_ahead.take_bytes(self.model) if self.read_ahead is not None else None
        if data is None:
            data = self.model.read_bytes()
        self._model_identity = _Hashing(data)
        return data

    def model_identity(self) -> FileIdentity:
        """The model file's `FileIdentity`: of the bytes `read_model` gave, or else of the file now."""
        if self._model_identity is None:
            return FileIdentity.of_file(self.model)
        return self._model_identity.result()

    def _refusal(self, raw: str, base: Path) -> str | None:
        """Why the reference `raw` may not be read, judged as written (None: it may, if what it leads to is
        inside the folder too; see `locate`)."""
        if self.options.allow_external_paths or "\0" in raw:
            return None
        cleaned = clean_reference(raw)
        if _SCHEME.match(cleaned):
            return f"refused {raw!r}: a URI, not a file beside the model{_HINT}"
        if Path(cleaned).is_absolute() or re.match(r"^[A-Za-z]:", cleaned):
            return f"refused {raw!r}: an absolute path, outside the model's folder{_HINT}"
        return self._outside(raw, base / cleaned)

    def _outside(self, raw: str, target: Path) -> str | None:
        if self.options.allow_external_paths:
            return None
        target = resolved(target, self._folders)
        if target != self._root and self._root not in target.parents:
            return f"refused {raw!r}: it leads outside the model's folder{_HINT}"
        return None

    def locate(self, raw: str, base: Path | None = None) -> tuple[Path | None, str | None]:
        """Find the file the reference `raw` names, relative to `base` (the model's folder by default).

        Tries, in order: the path as written (``\\`` read as ``/``), the same path matched
        case-insensitively component by component, and the bare file name in `base`.

        Returns
        -------
        found : Path or None
            None when nothing is found or the reference is refused.
        refused : str or None
            Why the reference, or the file a fallback found for it, may not be read (with the option that
            allows it).
        """
        if "\0" in raw:  # no file system takes it; a corrupt name is a file not found
            return None, None
        base = base or self.folder
        refused = self._refusal(raw, base)
        if refused is not None:
            return None, refused
        cleaned = clean_reference(raw)
        if not cleaned:
            return None, None
        written = Path(cleaned) if Path(cleaned).is_absolute() else base / cleaned
        found = _lookup(base, cleaned)
        if found != written and written not in self.missing:
            # Missing as written (a fallback may stand in): should it appear, a later read would take it.
            self.missing.append(written)
        if found is not None:
            refused = self._outside(raw, found)  # a fallback may have found another file, or a symlink out
            return (None, refused) if refused is not None else (found, None)
        return None, None

    def locate_texture(self, raw: str, base: Path | None = None,
                       what: str | None = None) -> tuple[Path | None, str | None, str | None]:
        """`locate` for a texture, which also stands in the file of the reference's name (matched
        case-insensitively) in `base`, then in the model's folder, for a reference that is not found or is
        refused (``map_Kd C:\\Users\\...\\spot.png`` for the spot.png beside the model): a stand-in inside
        the model's folder only, unless external paths are allowed.

        Returns
        -------
        found : Path or None
        refused : str or None
            Why the reference as written may not be read (whether or not a stand-in was found).
        note : str or None
            The warning when `found` is another file than the one written (in another folder), naming the
            reference as `what` says (default: ``texture 'raw'``).
        """
        base = base or self.folder
        found, refused = self.locate(raw, base)
        cleaned = clean_reference(raw) if "\0" not in raw else ""
        name = Path(cleaned).name
        if found is None and name not in ("", ".", ".."):
            for folder in dict.fromkeys((base, self.folder)):
                found = folder / name if (folder / name).is_file() else _match_case_insensitively(folder, Path(name))
                if found is not None and self._outside(raw, found) is None:
                    break
                found = None
        written = Path(cleaned) if Path(cleaned).is_absolute() else base / cleaned
        if found is None or str(found.parent).lower() == str(written.parent).lower():
            return found, refused, None
        why = "is outside the model's folder" if refused is not None else "was not found there"
        return found, refused, f"{what or f'texture {raw!r}'} {why}; using {found}, the file of that name beside the model"

    def find(self, raw: str, base: Path | None = None) -> Path | None:
        """`locate`, warning when the reference is refused."""
        found, refused = self.locate(raw, base)
        if refused is not None:
            warnings.warn(refused, VoxelizeWarning, stacklevel=2)
        return found

    def read_bytes(self, path: Path) -> bytes:
        """The content of a companion that `locate` found, recorded with its identity."""
        data = path.read_bytes()
        self.read.setdefault(path, FileIdentity.of_bytes(data))
        return data


class _Hashing:
    """The `FileIdentity` of some bytes, computed in a thread (hashlib releases the GIL) while the reader
    parses them; small data is hashed at once."""

    def __init__(self, data: bytes, at_once: int = 1 << 20):
        self._identity: FileIdentity | None = None
        self._thread = None
        if len(data) <= at_once:
            self._identity = FileIdentity.of_bytes(data)
        else:
            self._thread = threading.Thread(target=self._run, args=(data,), daemon=True)
            self._thread.start()

    def _run(self, data: bytes) -> None:
        self._identity = FileIdentity.of_bytes(data)

    def result(self) -> FileIdentity:
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        assert self._identity is not None
        return self._identity


def resolved(path: Path, folders: dict[str, Path]) -> Path:
    """``path.resolve()``, with each folder's own resolution kept in `folders`: one lstat for the file
    instead of one for every component of its path. Keep `folders` for one model's files read at once."""
    if path.name in ("", ".", ".."):
        return path.resolve()
    key = str(path.parent)
    folder = folders.get(key)
    if folder is None:
        folder = folders[key] = path.parent.resolve()
    full = folder / path.name
    return full.resolve() if full.is_symlink() else full


def _lookup(base: Path, cleaned: str) -> Path | None:
    candidate = Path(cleaned) if Path(cleaned).is_absolute() else base / cleaned
    if candidate.is_file():
        return candidate
    insensitive = _match_case_insensitively(base, Path(cleaned))
    if insensitive is not None:
        return insensitive
    bare = base / Path(cleaned).name
    if bare.is_file():
        return bare
    return _match_case_insensitively(base, Path(Path(cleaned).name))


def _match_case_insensitively(folder: Path, relative: Path) -> Path | None:
    if relative.is_absolute():
        return None
    current = folder
    for part in relative.parts:
        if part in (".", ""):
            continue
        if part == "..":
            current = current.parent
            continue
        try:
            matches = sorted(p for p in current.iterdir() if p.name.lower() == part.lower())
        except OSError:
            return None
        if not matches:
            return None
        current = matches[0]
    return current if current.is_file() else None
