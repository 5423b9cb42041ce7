"""File formats: `load` and `save`, the only entry points the pipeline uses (`save` is the only function
that touches the output disk). The formats register themselves in `registry` on import.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..data import Blocks, Mesh, SourceMesh
from ..errors import EmptyMeshError, InputError, LimitError, OutputError, ParseError, VoxelizeError
from ..options import LoadOptions
from ..prefetch import ReadAhead

# The format modules register themselves in the registry on import (the order of their writers is the order
# an unknown extension's message lists them in).
from . import gltf, obj, ply, threemf, stl, voxel_write  # noqa: F401  # isort: skip
from .atomic import refuse_replacing, write_files_atomically
from .companions import FileIdentity, LoadedModel, ModelFiles
from .registry import reader_extensions, reader_for, register_reader, register_writer, writer_for, writer_names

__all__ = ["load", "read_model", "companion_files", "save", "validate_source", "LoadedModel", "FileIdentity", "reader_extensions", "writer_names", "writer_for", "register_reader",
           "register_writer"]


def companion_files(path: str | os.PathLike, options: LoadOptions = LoadOptions()) -> list[Path]:
    """The files the model at `path` will read (its MTL, textures, buffers), as its format finds them from the
    model's bytes (`registry.ReaderFormat.companions`), without reading its geometry; refusals and misses are
    left to the reader to report.

    Raises
    ------
    OSError, VoxelizeError
        The model cannot be read, or its format is unknown.
    """
    path = Path(path)
    fmt = reader_for(path)
    if fmt.companions is None:
        return []
    import warnings

    from ..errors import VoxelizeWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VoxelizeWarning)
        return fmt.companions(path, path.read_bytes(), ModelFiles(path, options))


def load(path: str | os.PathLike, options: LoadOptions = LoadOptions()) -> SourceMesh:
    """Read any supported model file into a validated `SourceMesh` (`read_model` says which files it read).

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, corrupt content, or no triangles.
    """
    return read_model(path, options).mesh


def read_model(path: str | os.PathLike, options: LoadOptions = LoadOptions(),
               read_ahead: ReadAhead | None = None) -> LoadedModel:
    """Read any supported model file: the validated `SourceMesh`, and the identity of the file and of every
    companion file it read (MTL, textures, buffers), and those it named but lacked. `read_ahead`: the file
    read (and parsed) ahead, used if it is still this file (`prefetch.ReadAhead`).

    Raises
    ------
    InputError
        Missing or unreadable file, unknown extension, corrupt content, or no triangles.
    """
    path = Path(path)
    fmt = reader_for(path)
    if not path.exists():
        raise InputError("no such file; check the path", path=str(path))
    if not path.is_file():
        raise InputError("not a regular file; give a model file", path=str(path))
    files = ModelFiles(path, options, read_ahead)
    try:
        mesh = fmt.read(path, files)
        identity = files.model_identity()
    except VoxelizeError as err:
        raise err.with_path(str(path)) from None
    except (OSError, MemoryError) as err:
        raise InputError(f"cannot read the file ({err.__class__.__name__}: {err})", path=str(path)) from None
    if len(mesh.faces) > options.max_triangles:
        raise LimitError(f"the model has {len(mesh.faces):,} triangles, more than --max-triangles "
                         f"{options.max_triangles:,}; raise it if the machine has the memory", path=str(path))
    return LoadedModel(validate_source(mesh, str(path)), identity, dict(files.read), tuple(files.missing))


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


def save(mesh: Mesh | Blocks, output: str | os.PathLike, format_name: str | None = None,
         metadata: dict | None = None, protected: Iterable[Path] = (), writer_options: dict | None = None,
         ) -> list[Path]:
    """Write `mesh` (a QuadMesh or CubeMesh, or a VoxelGrid for voxel formats) to `output` atomically, with
    any side files beside it, and `metadata` where the format has room; return the paths written.
    `writer_options` (such as ``unit``) go to the formats that take them.

    Raises `OutputError`, before anything is written, when the output or a side file (a glTF's .bin, an
    OBJ's .mtl) would replace one of the `protected` files (the input and the files it read).
    """
    output = Path(output)
    fmt = writer_for(output, format_name)
    fmt.check_takes(mesh)
    try:  # writers may encode lazily, while the file is written
        chosen = {k: v for k, v in (writer_options or {}).items() if k in fmt.options}
        files = fmt.write(mesh, output.name, metadata, **chosen)
        refuse_replacing(output.parent, files, protected)
        return write_files_atomically(output.parent, files)
    except MemoryError:
        raise OutputError("not enough memory to encode the output; use a larger --block-size", path=str(output)) from None
