"""A batch's plan: which files to convert and where to, and which outputs are up to date already.

The plan is deterministic (folders walked in sorted order), every job is independent (so the output of a
file does not depend on ``--jobs``), and `batch.convert_many` reports in plan order.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .api import output_name
from .errors import OptionError, VoxelizeWarning
from .io import reader_extensions, writer_for
from .io.companions import FileIdentity
from .io.registry import read_metadata


@dataclass(frozen=True)
class Job:
    """One input file and the output it goes to."""

    input: Path
    output: Path


def _walk(folder: str) -> Iterator[str]:
    """Supported model files under `folder`, recursively, in sorted order, a folder's files before its folders
    (symlinked folders not followed, hidden ones skipped), as `folder` joined with their names. One directory
    read a folder (`os.scandir`, whose entries know their type): no system call a file, but for symlinks."""
    extensions = set(reader_extensions())
    try:
        entries = sorted(os.scandir(folder), key=lambda entry: entry.name)
    except OSError:  # unreadable, or gone meanwhile: as os.walk, nothing from it
        return
    folders = []
    for entry in entries:
        try:
            is_folder = entry.is_dir()
        except OSError:  # a symlink loop: a file to judge below
            is_folder = False
        if is_folder:
            if not entry.name.startswith(".") and not entry.is_symlink():
                folders.append(entry.path)
            continue
        if os.path.splitext(entry.name)[1].lower() not in extensions or ".voxel." in entry.name:  # ours: no input
            continue
        if entry.is_symlink() and not os.path.exists(entry.path):
            warnings.warn(f"{entry.path}: a symlink loop or a symlink to nothing; skipped", VoxelizeWarning,
                          stacklevel=2)
            continue
        yield entry.path
    for path in folders:
        yield from _walk(path)


def _real(path: str, folders: dict[str, str]) -> str:
    """``os.path.realpath(path)``, each folder's own kept in `folders`: one lstat for the file instead of one
    for every component of its path (a batch plans thousands of files in a few folders)."""
    folder, name = os.path.split(path)
    if name in ("", ".", ".."):
        return os.path.realpath(path)
    real = folders.get(folder)
    if real is None:
        real = folders[folder] = os.path.realpath(folder or os.curdir)
    full = os.path.join(real, name)
    return os.path.realpath(full) if os.path.islink(full) else full


def _inside(path: str, folder: str) -> bool:
    """Whether real path `path` lies below real path `folder` (``folder in path.parents``, by their text)."""
    return path.startswith(folder.rstrip(os.sep) + os.sep)


def plan(inputs: list[str], output: str | None = None, out_dir: str | None = None,
         format_name: str | None = None) -> list[Job]:
    """The jobs for the command line's inputs: files as given, folders walked for model files.

    Outputs: `output` (one input only), else under `out_dir` mirroring each file's place below
    the folder it was found in (a file given directly goes to the top of `out_dir`), else beside
    the input as ``<stem>.voxel.<ext>``. Files inside `out_dir` are never inputs.

    Paths are handled as text with each folder read and resolved once (`_walk`, `_real`): 100,000 files in
    100 folders plan in about 4 s (`bench/bench_plan.py`), most of it building the jobs' Paths.

    Raises
    ------
    OptionError
        ``-o`` with several inputs, or two inputs that would write the same output.
    """
    extension = writer_for(Path("x.glb"), format_name).extension
    target_dir = os.path.realpath(out_dir) if out_dir is not None else None
    found: list[tuple[str, str | None]] = []  # (file, the folder it was found in), as pathlib would spell them
    for raw in inputs:
        if os.path.isdir(raw):
            top = str(Path(raw))
            found += [(p, top) for p in _walk(top)]
        else:
            found.append((str(Path(raw)), None))
    folders: dict[str, str] = {}
    if target_dir is not None:
        found = [(p, root) for p, root in found if not _inside(_real(p, folders), target_dir)]
    unique: list[tuple[str, str | None]] = []
    seen_inputs = set()
    for path, root in found:  # a file named twice (or found twice) is converted once
        key = os.path.normcase(os.path.abspath(path))
        if key not in seen_inputs:
            seen_inputs.add(key)
            unique.append((path, root))
    found = unique
    if output is not None:
        if len(inputs) > 1 or len(found) != 1:
            raise OptionError(f"-o names one output, but several inputs were given ({len(found)} model files); "
                              "use --out-dir")
        return [Job(Path(found[0][0]), Path(output))]
    jobs: list[Job] = []
    seen: dict[str, str] = {}
    places: dict[tuple[str, str | None], str] = {}
    folder_paths: dict[str, Path] = {}

    def path_in(folder: str, name: str) -> Path:  # a Path made from its folder's: pathlib parses just the name
        parent = folder_paths.get(folder)
        if parent is None:
            parent = folder_paths[folder] = Path(folder)
        return parent / name

    for path, root in found:
        folder, name = os.path.split(path)
        stem = name if name.endswith(".") else os.path.splitext(name)[0]  # as pathlib's stem
        if target_dir is None:
            target = os.path.join(folder, output_name(stem, extension))
        else:
            place = places.get((folder, root))
            if place is None:  # the folder's place below --out-dir, as found below its root
                relative = os.path.relpath(folder or os.curdir, root) if root is not None else os.curdir
                place = places[folder, root] = target_dir if relative == os.curdir else os.path.join(target_dir,
                                                                                                       relative)
            target = os.path.join(place, output_name(stem, extension))
            if not _inside(_real(target, folders), target_dir):
                raise OptionError(f"{path} would be written outside --out-dir ({target}); refusing")
        key = os.path.normcase(os.path.abspath(target))
        if key in seen:
            raise OptionError(f"{seen[key]} and {path} would both write {target}; rename one or convert them apart")
        seen[key] = path
        jobs.append(Job(path_in(folder, name), path_in(*os.path.split(target))))
    return jobs


def up_to_date(job: Job, fingerprint: str, extra_outputs: tuple[Path, ...] = ()) -> bool:
    """Whether `job.output` was made by these options from the input and companions as they are now.

    The output must record the same options fingerprint, the input's present size and SHA-256, the
    same of every companion file it records (MTL, textures, buffers), and none of the files it recorded
    as missing may have appeared since; file times are not trusted (``cp -p``, ``tar``, ``rsync -a`` and
    artifact caches restore old ones). `extra_outputs` (a preview picture) must exist too.
    """
    try:
        if any(not p.is_file() for p in extra_outputs):
            return False
        meta = read_metadata(job.output)
        if meta is None or meta.get("options") != fingerprint:
            return False
        folder = job.input.parent
        if not _same_content(job.input, meta["input"]):
            return False
        # (glTF drops empty lists from its extras, as pygltflib did)
        if not all(_same_content(folder / c["path"], c) for c in meta.get("companions", [])):
            return False
        return not any((folder / name).exists() for name in meta.get("missing", []))
    except (OSError, TypeError, KeyError, AttributeError, ValueError):  # an older or foreign record: convert
        return False


def _same_content(path: Path, recorded: dict) -> bool:
    """Whether the file at `path` has the recorded size and SHA-256 (the size first: no hashing when it
    differs)."""
    if not isinstance(recorded, dict) or path.stat().st_size != recorded["size"]:
        return False
    return FileIdentity.of_file(path).sha256 == recorded["sha256"]


__all__ = ["Job", "plan", "up_to_date"]
