"""Meshing strategies from blocks to triangles, chosen by name (``--mesh``)."""

from __future__ import annotations

from collections.abc import Callable

from ..data import Blocks, CubeMesh, QuadMesh
from .cubes import mesh_cubes
from .exposed import mesh_culled, mesh_greedy, mesh_watertight

#: mesher name -> function(blocks) -> QuadMesh
MESHERS: dict[str, Callable[[Blocks], QuadMesh]] = {"cubes": mesh_cubes, "culled": mesh_culled, "greedy": mesh_greedy}
#: the mesher for ``--watertight``
WATERTIGHT: Callable[[Blocks], CubeMesh] = mesh_watertight
#: meshers that need one block per cell (not the shader mode's overlapping blocks)
ONE_BLOCK_PER_CELL = ("culled", "greedy")
