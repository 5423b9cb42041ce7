"""The format registry (in the manner of Pillow's register_open / register_save): each format module
declares its reader (by extension) or its writer (by name), what the writer consumes, and how to read
back the metadata voxelize wrote into its files. `io.load` and `io.save` look formats up here.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..data import BlockList, CubeMesh, QuadMesh, VoxelGrid
from ..errors import FormatLimitError, UnknownFormatError
from .atomic import Chunk

if TYPE_CHECKING:
    import numpy as np

    from ..data import SourceMesh
    from .companions import ModelFiles

#: A reader turns a model's path into a SourceMesh, reading every companion file (MTL, textures, buffers)
#: through `ModelFiles`, which applies the LoadOptions and the path policy and records what was read.
Reader = Callable[[Path, "ModelFiles"], "SourceMesh"]
#: The files a model file names and its reader would open (found through `ModelFiles`, as the reader finds
#: them), from the model's bytes without parsing its geometry: what a cluster's worker needs beside it.
CompanionFinder = Callable[[Path, bytes, "ModelFiles"], "list[Path]"]
#: A writer's files: {file name: bytes, or an iterable of bytes-like chunks}; the first entry is the main file.
#: Chunks may be made as they are asked for (the file is written as they come).
Files = Mapping[str, bytes | Iterable[Chunk]]
#: A writer: write(mesh or blocks, file name, metadata or None, **its options) -> Files.
Writer = Callable[..., Files]
#: what a writer takes: triangles (the default), or the blocks themselves (voxel formats)
MESHES: tuple[type, ...] = (QuadMesh, CubeMesh)
BLOCKS: tuple[type, ...] = (VoxelGrid, BlockList)
#: reads back the metadata dict voxelize wrote into a file of the format, or None
MetadataReader = Callable[[Path], dict | None]


@dataclass(frozen=True)
class ReaderFormat:
    name: str
    extensions: tuple[str, ...]
    read: Reader
    #: the companion files a model of the format names; None: it names none
    companions: CompanionFinder | None = None


@dataclass(frozen=True)
class WriterFormat:
    name: str
    extension: str
    write: Writer
    #: the types the writer takes: `MESHES` (a QuadMesh or CubeMesh) or `BLOCKS` (a VoxelGrid, or shader blocks
    #: one per cell)
    takes: tuple[type, ...] = MESHES
    #: how to read back the metadata (options fingerprint, companions) from a file it wrote; None: no room
    read_metadata: MetadataReader | None = None
    #: the format holds printable solids: always the watertight mesh (as --watertight gives)
    watertight: bool = False
    #: keyword options of `write` beyond the mesh, name and metadata (from `save`'s writer_options)
    options: tuple[str, ...] = ()
    #: the most distinct RGB colours the format holds (None: any number); the pipeline reduces more to these
    max_colors: int | None = None
    #: the names of the files the writer writes beside the main one (a glTF's .bin), from the main one's name
    side_files: Callable[[str], tuple[str, ...]] | None = None

    def file_names(self, name: str) -> tuple[str, ...]:
        """Every file the writer writes for the main file `name`: that name, then its side files."""
        return (name, *(self.side_files(name) if self.side_files is not None else ()))

    @property
    def takes_mesh(self) -> bool:
        """Whether the writer takes triangles (else the blocks)."""
        return all(issubclass(t, MESHES) for t in self.takes)

    def check_takes(self, data: Any) -> None:
        """TypeError unless `data` is of a type the writer takes."""
        if not isinstance(data, self.takes):
            raise TypeError(f"the {self.name} writer takes {' or '.join(t.__name__ for t in self.takes)}, "
                            f"not {type(data).__name__}")


_READERS: dict[str, ReaderFormat] = {}
_WRITERS: dict[str, WriterFormat] = {}


def register_reader(name: str, extensions: tuple[str, ...], read: Reader,
                    companions: CompanionFinder | None = None) -> None:
    """Register a reader for file names ending in `extensions` (lower case, with the dot), and the finder of
    the companion files its models name (None: they name none)."""
    for ext in extensions:
        if ext in _READERS:
            raise ValueError(f"a reader for {ext} is registered already ({_READERS[ext].name})")
    fmt = ReaderFormat(name, extensions, read, companions)
    for ext in extensions:
        _READERS[ext] = fmt


def register_writer(name: str, extension: str, write: Writer, takes: tuple[type, ...] = MESHES,
                    read_metadata: MetadataReader | None = None, watertight: bool = False,
                    options: tuple[str, ...] = (), max_colors: int | None = None,
                    side_files: Callable[[str], tuple[str, ...]] | None = None) -> None:
    """Register a writer under `name`, the format that files ending in `extension` get.

    `takes` is `MESHES` or `BLOCKS` (voxel formats); `read_metadata` reads back what `write` recorded;
    `watertight`: the format always gets the watertight mesh; `options`: the keyword options `write` takes;
    `max_colors`: the most colours the format holds (`api.convert` reduces more to these first); `side_files`:
    the names of the files `write` writes beside the main one.
    """
    if name in _WRITERS:
        raise ValueError(f"a writer named {name} is registered already")
    _WRITERS[name] = WriterFormat(name, extension, write, takes, read_metadata, watertight, options, max_colors,
                                  side_files)


def reader_extensions() -> list[str]:
    return sorted(_READERS)


def writer_names() -> list[str]:
    return sorted(_WRITERS)


def writer_formats() -> list[WriterFormat]:
    """Every registered writer, in the order registered."""
    return list(_WRITERS.values())


def reader_for(path: Path) -> ReaderFormat:
    """The reader for the extension of `path`."""
    ext = path.suffix.lower()
    if ext not in _READERS:
        raise UnknownFormatError(
            f"unknown input format {ext or '(no extension)'!r}; supported: {', '.join(reader_extensions())}",
            path=str(path),
        )
    return _READERS[ext]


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
    if not ext:
        from .atomic import is_stream

        if is_stream(output):  # `-o -`, /dev/stdout, a FIFO: the default format, GLB
            return _WRITERS["glb"]
    known = ", ".join(f.extension for f in _WRITERS.values())
    raise UnknownFormatError(
        f"cannot tell the output format from the extension {ext or '(none)'!r}; use one of {known} or --format",
        path=str(output),
    )


def world_positions(mesh) -> np.ndarray:
    """(p, 3) float64 model-space positions of a mesh, for formats without a transform; refuses coordinates
    that even float64 cannot hold."""
    import numpy as np  # not at import: the registry is read by --help

    positions = mesh.world_positions()
    if not np.isfinite(positions).all():
        raise beyond_float64()
    return positions


def beyond_float64() -> FormatLimitError:
    """The error for model-space coordinates that overflow even float64."""
    return FormatLimitError("the model's coordinates are beyond 64-bit floats at this block size; scale the "
                            "model down or use a larger --block-size")


def read_metadata(path: Path) -> dict | None:
    """The metadata dict that voxelize wrote into `path` (by its extension's format), or None: another
    format, a file voxelize did not write, or one that cannot be read."""
    for fmt in _WRITERS.values():
        if fmt.extension == path.suffix.lower() and fmt.read_metadata is not None:
            try:
                found = fmt.read_metadata(path)
            except (OSError, ValueError, UnicodeDecodeError, KeyError):
                return None
            return found if isinstance(found, dict) else None
    return None
