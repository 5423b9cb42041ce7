"""File formats: a registry of readers (by extension) and writers (by format name).

Each format module registers itself on import; `load` and `save` are the only entry points the
pipeline uses, and `save` is the only function that touches the output disk.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import EmptyMeshError, InputError, LimitError, OutputError, ParseError, UnknownFormatError
from ..types import CubeMesh, LoadOptions, QuadMesh, SourceMesh
from .atomic import write_files_atomically
from .dependencies import recording
from .policy import applying

Reader = Callable[[Path, LoadOptions], SourceMesh]
#: A writer turns a mesh into {file name: bytes, or an iterable of bytes-like chunks}; the first entry is the
#: main file. Chunks may be made as they are asked for (the file is written as they come).
Writer = Callable[[CubeMesh | QuadMesh, str], dict[str, bytes | Iterable]]


@dataclass(frozen=True)
class ReaderFormat:
    name: str
    extensions: tuple[str, ...]
    read: Reader


@dataclass(frozen=True)
class WriterFormat:
    name: str
    extension: str
    write: Writer
    #: "mesh": the writer takes a CubeMesh; "blocks": a BlockList (voxel formats)
    takes: str = "mesh"


_READERS: dict[str, ReaderFormat] = {}
_WRITERS: dict[str, WriterFormat] = {}


def register_reader(name: str, extensions: tuple[str, ...], read: Reader) -> None:
    """Register a reader for file names ending in `extensions` (lower case, with the dot)."""
    for ext in extensions:
        if ext in _READERS:
            raise ValueError(f"a reader for {ext} is registered already ({_READERS[ext].name})")
    fmt = ReaderFormat(name, extensions, read)
    for ext in extensions:
        _READERS[ext] = fmt


def register_writer(name: str, extension: str, write: Writer, takes: str = "mesh") -> None:
    """Register a writer under `name`, the format that files ending in `extension` get.

    `takes` is "mesh" (the writer gets a CubeMesh) or "blocks" (a BlockList: voxel formats).
    """
    if name in _WRITERS:
        raise ValueError(f"a writer named {name} is registered already")
    _WRITERS[name] = WriterFormat(name, extension, write, takes)


def reader_extensions() -> list[str]:
    return sorted(_READERS)


def writer_names() -> list[str]:
    return sorted(_WRITERS)


def writer_for(output: Path, format_name: str | None = None) -> WriterFormat:
    """The writer for `format_name`, or else for the extension of `output`."""
    if format_name is not None:
        if format_name not in _WRITERS:
            raise UnknownFormatError(f"unknown output format {format_name!r}; choose one of {', '.join(writer_names())}")
        return _WRITERS[format_name]
    ext = output.suffix.lower()
    for fmt in _WRITERS.values():
        if fmt.extension == ext:
            return fmt
    known = ", ".join(f.extension for f in _WRITERS.values())
    raise UnknownFormatError(
        f"cannot tell the output format from the extension {ext or '(none)'!r}; use one of {known} or --format",
        path=str(output),
    )


def load(path: str | os.PathLike, options: LoadOptions = LoadOptions()) -> SourceMesh:
    """Read any supported model file into a validated `SourceMesh`.

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, corrupt content, or no triangles.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in _READERS:
        raise UnknownFormatError(
            f"unknown input format {ext or '(no extension)'!r}; supported: {', '.join(reader_extensions())}",
            path=str(path),
        )
    if not path.exists():
        raise InputError("no such file; check the path", path=str(path))
    if not path.is_file():
        raise InputError("not a regular file; give a model file", path=str(path))
    try:
        with recording() as deps, applying(options):
            mesh = _READERS[ext].read(path, options)
        mesh = replace(mesh, companions=tuple(deps.found), missing_companions=tuple(deps.missing))
    except InputError as err:
        raise err.with_path(str(path)) from None
    except (OSError, MemoryError) as err:
        raise InputError(f"cannot read the file ({err.__class__.__name__}: {err})", path=str(path)) from None
    if len(mesh.faces) > options.max_triangles:
        raise LimitError(f"the model has {len(mesh.faces):,} triangles, more than --max-triangles "
                         f"{options.max_triangles:,}; raise it if the machine has the memory", path=str(path))
    return validate_source(mesh, str(path))


def validate_source(mesh: SourceMesh, path: str) -> SourceMesh:
    """Check the invariants every reader must meet; return the mesh with unused vertices kept."""
    n = len(mesh.vertices)
    if len(mesh.faces) == 0:
        raise EmptyMeshError("the model has no triangles; nothing to voxelize", path=path)
    if mesh.faces.min() < 0 or mesh.faces.max() >= n:
        raise ParseError(
            f"a face refers to vertex {int(mesh.faces.max())} but the model has only {n} vertices; "
            "the file is corrupt, re-export it",
            path=path,
        )
    finite = np.isfinite(mesh.vertices)
    finite = finite if finite.all() else finite.all(axis=1)
    if not finite.all() and not finite[mesh.faces].all():  # unused vertices may be anything
        bad = int((~finite[mesh.faces]).any(axis=1).sum())
        raise ParseError(
            f"{bad} triangle(s) have non-finite (NaN or infinite) coordinates; the file is corrupt, re-export it",
            path=path,
        )
    assert mesh.face_material.shape == (len(mesh.faces),)
    assert 0 <= mesh.face_material.min() and mesh.face_material.max() < len(mesh.materials)
    return mesh


def save(mesh, output: str | os.PathLike, format_name: str | None = None) -> list[Path]:
    """Write `mesh` (a CubeMesh, or a BlockList for voxel formats) to `output` atomically, with any
    side files beside it; return the paths written."""
    output = Path(output)
    fmt = writer_for(output, format_name)
    try:  # writers may encode lazily, while the file is written
        return write_files_atomically(output.parent, fmt.write(mesh, output.name))
    except MemoryError:
        raise OutputError("not enough memory to encode the output; use a larger --block-size", path=str(output)) from None


# Import the format modules so they register themselves.
from . import gltf_read, gltf_write, obj, obj_write, ply_read, ply_write, stl_read, voxel_write  # noqa: E402,F401
