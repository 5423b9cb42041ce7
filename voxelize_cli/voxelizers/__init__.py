"""Voxelization strategies, chosen by name (``--mode``)."""

from __future__ import annotations

from collections.abc import Callable

from .shader import voxelize_shader

#: mode name -> function(SourceMesh, options) -> blocks
VOXELIZERS: dict[str, Callable] = {"shader": voxelize_shader}
