"""Voxelization strategies, chosen by name (``--mode``)."""

from __future__ import annotations

from collections.abc import Callable

from ..choices import DEFAULT_MODE
from .shader import voxelize_shader
from .solid import voxelize_solid
from .surface import voxelize_surface

#: mode name -> function(SourceMesh, options) -> BlockList; the first is the default
VOXELIZERS: dict[str, Callable] = {"surface": voxelize_surface, "solid": voxelize_solid, "shader": voxelize_shader}
__all__ = ["DEFAULT_MODE", "VOXELIZERS"]
