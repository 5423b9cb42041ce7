"""A batch's plan: which files to convert and where to, and which outputs are up to date already.

The plan is deterministic (folders walked in sorted order), every job is independent (so the output of a
file does not depend on ``--jobs``), and `batch.convert_many` reports in plan order.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path

from .api import output_name
from .errors import OptionError, VoxelizeWarning
from .io import reader_extensions, writer_for
from .io.atomic import is_stream
from .io.companions import FileIdentity
from .io.registry import read_metadata


class Job:
    """One input file and the output it goes to.

    Kept as the paths' text (a plan of 100,000 jobs makes no `Path` until one is asked for); `input` and
    `output` are the `Path` of each, made once.
    """

    __slots__ = ("input_text", "output_text", "__dict__")

    def __init__(self, input: str | os.PathLike, output: str | os.PathLike):
        self.input_text, self.output_text = os.fspath(input), os.fspath(output)

    @cached_property
    def input(self) -> Path:
        return Path(self.input_text)

    @cached_property
    def output(self) -> Path:
        return Path(self.output_text)

    def __eq__(self, other: object) -> bool:  # as the Paths compare ("./m.obj" is "m.obj")
        return isinstance(other, Job) and (self.input, self.output) == (other.input, other.output)

    def __hash__(self) -> int:
        return hash((self.input, self.output))

    def __repr__(self) -> str:
        return f"Job({self.input_text!r}, {self.output_text!r})"

    def __reduce__(self):  # the text travels to worker processes, not the Paths made from it
        return Job, (self.input_text, self.output_text)


#: a folder's model files as a plan finds them: the folder, the folder it was found in (None: the file was
#: named itself), and each file's name, stem and whether it is a symlink (None: not known yet)
_Group = tuple[str, str | None, list[tuple[str, str, bool | None]]]


#: whether the file system folds case (Windows): names are compared as ``os.path.normcase`` spells them
CASE_FOLDS = os.path.normcase("Aa") != "Aa"


def _stem(name: str) -> str:
    """``os.path.splitext(name)[0]``, as pathlib's stem (a name ending in "." keeps it)."""
    return name if name.endswith(".") else os.path.splitext(name)[0]


def _prefix(folder: str) -> str:
    """What joins a bare name onto `folder` (``os.path.join(folder, name) == _prefix(folder) + name``)."""
    return folder if not folder or folder.endswith(os.sep) else folder + os.sep


def _walk(folder: str, root: str, extensions: frozenset[str]) -> Iterator[_Group]:
    """Model files (of `extensions`) under `folder`, recursively, a folder at a time in sorted order, a
    folder's files before its folders (symlinked folders not followed, hidden ones skipped). One directory
    read a folder (`os.scandir`, whose entries know their type): no system call a file, but for symlinks."""
    try:
        entries = sorted(os.scandir(folder), key=lambda entry: entry.name)
    except OSError:  # unreadable, or gone meanwhile: as os.walk, nothing from it
        return
    folders: list[str] = []
    files: list[tuple[str, str, bool | None]] = []
    for entry in entries:
        try:
            is_folder = entry.is_dir()
        except OSError:  # a symlink loop: a file to judge below
            is_folder = False
        if is_folder:
            if not entry.name.startswith(".") and not entry.is_symlink():
                folders.append(entry.path)
            continue
        name = entry.name
        dot = name.rfind(".")  # os.path.splitext's extension, without its calls: not from leading dots
        if dot <= 0 or name[dot:].lower() not in extensions or ".voxel." in name or not name[:dot].strip("."):
            continue  # not a model file, or one of ours (no input)
        stem = name[:dot]
        link = entry.is_symlink()
        if link and not os.path.exists(entry.path):
            warnings.warn(f"{entry.path}: a symlink loop or a symlink to nothing; skipped", VoxelizeWarning,
                          stacklevel=2)
            continue
        files.append((name, stem, link))
    if files:
        yield folder, root, files
    for path in folders:
        yield from _walk(path, root, extensions)


class _Folders:
    """What a plan asks of its folders, each asked once (a batch plans thousands of files in a few folders):
    absolute and real paths, whether a folder lies below `target_dir`, and the names in it that are symlinks."""

    def __init__(self, target_dir: str | None) -> None:
        self.target_dir = target_dir
        self._links: dict[str, frozenset[str]] = {}
        self._absolute: dict[str, str] = {}
        self._inside: dict[str, bool] = {}

    def absolute(self, folder: str) -> str:
        """``os.path.normcase(os.path.abspath(folder))`` (the current folder for "")."""
        absolute = self._absolute.get(folder)
        if absolute is None:
            absolute = self._absolute[folder] = os.path.normcase(os.path.abspath(folder or os.curdir))
        return absolute

    def inside(self, folder: str) -> bool:
        """Whether every file of `folder` that is not a symlink really lies below `target_dir` (a file's real
        path is its folder's joined with its name)."""
        assert self.target_dir is not None
        inside = self._inside.get(folder)
        if inside is None:
            real = os.path.realpath(folder or os.curdir)
            inside = self._inside[folder] = real == self.target_dir or _inside(real, self.target_dir)
        return inside

    def link_inside(self, folder: str, name: str) -> bool:
        """Whether the symlink `name` in `folder` leads below `target_dir`."""
        assert self.target_dir is not None
        return _inside(os.path.realpath(_prefix(folder) + name), self.target_dir)

    def symlinks(self, folder: str) -> frozenset[str]:
        """The names in `folder` that are symlinks, from one read of it (none if it is not there yet)."""
        links = self._links.get(folder)
        if links is None:
            try:
                with os.scandir(folder or os.curdir) as entries:
                    links = frozenset(entry.name for entry in entries if entry.is_symlink())
            except OSError:
                links = frozenset()
            self._links[folder] = links
        return links


def _inside(path: str, folder: str) -> bool:
    """Whether real path `path` lies below real path `folder` (``folder in path.parents``, by their text)."""
    return path.startswith(folder.rstrip(os.sep) + os.sep)


def plan(inputs: list[str], output: str | None = None, out_dir: str | None = None,
         format_name: str | None = None) -> list[Job]:
    """The jobs for the command line's inputs: files as given, folders walked for model files.

    Outputs: `output` (one input only), else under `out_dir` mirroring each file's place below
    the folder it was found in (a file given directly goes to the top of `out_dir`), else beside
    the input as ``<stem>.voxel.<ext>``. A folder's files inside `out_dir` are not inputs, unless the folder
    itself is in `out_dir` (`_inputs`).

    Paths are handled as text, a folder at a time: each folder is read and resolved once (`_walk`,
    `_Folders`), and no system call is made a file but for symlinks. 100,000 files in 100 folders plan in
    about a third of a second (`bench/bench_plan.py`).

    Raises
    ------
    OptionError
        `output` with several inputs, an output that would land outside `out_dir`, or two inputs that would
        write the same output (naming the fields ``output`` and ``out_dir``).
    """
    extension = writer_for(Path("x.glb"), format_name).extension
    target_dir = os.path.realpath(out_dir) if out_dir is not None else None
    shown_dir = str(Path(out_dir)) if out_dir is not None else None  # outputs are named as the user named the folder
    folders = _Folders(target_dir)
    groups: list[_Group] = []  # as pathlib would spell them
    extensions = frozenset(reader_extensions())
    for raw in inputs:
        if os.path.isdir(raw):
            top = str(Path(raw))
            groups += _walk(top, top, extensions)
        else:
            folder, name = os.path.split(str(Path(raw)))
            groups.append((folder, None, [(name, _stem(name), None)]))
    if output is not None:
        found = [(folder, name) for folder, _, files in _inputs(groups, folders) for name, _ in files]
        if len(inputs) > 1 or len(found) != 1:
            raise OptionError(f"{{output}} names one output, but several inputs were given ({len(found)} model "
                              "files); use {out_dir}", fields=("output", "out_dir"))
        return [Job(_prefix(found[0][0]) + found[0][1], str(Path(output)))]
    jobs: list[Job] = []
    seen: dict[str, str] = {}
    for folder, root, files in _inputs(groups, folders):
        if target_dir is None or shown_dir is None:
            place = shown = folder
        else:  # the folder's place below --out-dir, as found below its root (real, and as the user spelt it)
            relative = os.path.relpath(folder or os.curdir, root) if root is not None else os.curdir
            place = target_dir if relative == os.curdir else os.path.join(target_dir, relative)
            shown = shown_dir if relative == os.curdir else os.path.join(shown_dir, relative)
        inside = target_dir is None or folders.inside(place)
        links = folders.symlinks(place) if target_dir is not None else frozenset()
        source, prefix, absolute = _prefix(folder), _prefix(place), _prefix(folders.absolute(place))
        for name, stem in files:
            target_name = output_name(stem, extension)
            path, target = source + name, _prefix(shown) + target_name
            if not (folders.link_inside(prefix, target_name) if target_name in links else inside):
                raise OptionError("{input} would be written outside {out_dir} ({target}); refusing",
                                  fields=("out_dir",), values={"input": path, "target": target})
            key = absolute + (os.path.normcase(target_name) if CASE_FOLDS else target_name)
            if key in seen:
                raise OptionError(f"{seen[key]} and {path} would both write {target}; rename one or convert them "
                                  "apart")
            seen[key] = path
            jobs.append(Job(path, target))
    return jobs


def _inputs(groups: list[_Group], folders: _Folders) -> Iterator[tuple[str, str | None, list[tuple[str, str]]]]:
    """Each group's files that are inputs, as (name, stem): none that a walk found inside --out-dir
    (`folders.target_dir`), earlier outputs that would be converted again, unless the walked folder is itself in
    --out-dir (``src --out-dir .``, ``two --out-dir two``: voxelize's own outputs, ``*.voxel.*``, are left out
    by the walk all the same); a file named directly is an input wherever it is; a file named twice (or found
    twice) once, where first found."""
    seen = set()
    for folder, root, files in groups:
        if folders.target_dir is not None and root is not None and not folders.inside(root):
            inside = folders.inside(folder)
            links = folders.symlinks(folder) if any(link is None for _, _, link in files) else frozenset()
            files = [(name, stem, link) for name, stem, link in files
                     if not (folders.link_inside(folder, name) if link or name in links else inside)]
        prefix = _prefix(folders.absolute(folder))
        kept = []
        for name, stem, _ in files:
            key = prefix + (os.path.normcase(name) if CASE_FOLDS else name)
            if key not in seen:
                seen.add(key)
                kept.append((name, stem))
        if kept:
            yield folder, root, kept


def up_to_date(job: Job, fingerprint: str, extra_outputs: tuple[Path, ...] = ()) -> bool:
    """Whether `job.output` was made by these options from the input and companions as they are now.

    The output must record the same options fingerprint, the input's present size and SHA-256, the
    same of every companion file it records (MTL, textures, buffers), and none of the files it recorded
    as missing may have appeared since; file times are not trusted (``cp -p``, ``tar``, ``rsync -a`` and
    artifact caches restore old ones). `extra_outputs` (a preview picture) must exist too.
    """
    if is_stream(job.output_text):  # a FIFO, a device, the standard output: never read back
        return False
    try:
        if any(not p.is_file() for p in extra_outputs) or not job.output.is_file():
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
