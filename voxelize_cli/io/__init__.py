"""File formats: `load` and `save`, the only entry points the pipeline uses (`save` is the only function
that touches the output disk). The formats register themselves in `registry` on import.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..data import LoadOptions, SourceMesh
from ..errors import EmptyMeshError, InputError, LimitError, OutputError, ParseError

# The format modules register themselves in the registry on import.
from . import gltf_read, gltf_write, obj, obj_write, ply_read, ply_write, stl_read, voxel_write  # noqa: F401
from .atomic import write_files_atomically
from .dependencies import recording
from .policy import applying
from .registry import reader_extensions, reader_for, register_reader, register_writer, writer_for, writer_names

__all__ = ["load", "save", "validate_source", "reader_extensions", "writer_names", "writer_for", "register_reader",
           "register_writer"]


def load(path: str | os.PathLike, options: LoadOptions = LoadOptions()) -> SourceMesh:
    """Read any supported model file into a validated `SourceMesh`.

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
    try:
        with recording() as deps, applying(options):
            mesh = fmt.read(path, options)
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
