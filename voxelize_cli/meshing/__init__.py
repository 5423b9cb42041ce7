"""Meshing strategies from blocks to triangles, chosen by name (``--mesh``)."""

from __future__ import annotations

from collections.abc import Callable

from .cubes import mesh_cubes

#: mesher name -> function(blocks) -> CubeMesh
MESHERS: dict[str, Callable] = {"cubes": mesh_cubes}
