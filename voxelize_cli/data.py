"""The data that flows through the pipeline: SourceMesh -> VoxelGrid (or the shader mode's BlockList) ->
QuadMesh or CubeMesh.

All arrays are numpy arrays; nothing here mutates its input.
Grid convention everywhere: cell ``k`` (an integer triple) is the cube of edge ``s`` centred on
``k * s``, covering ``[(k - 0.5) s, (k + 0.5) s]`` on each axis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .gather import in_row_ranges

#: Texture wrap modes, as glTF samplers name them.
WRAP_MODES = ("repeat", "clamp", "mirror")
#: their numbers in compiled code and shaders (0 repeat, 1 clamp, 2 mirror)
WRAP_CODES = {mode: i for i, mode in enumerate(WRAP_MODES)}


@dataclass(frozen=True, eq=False)
class Material:
    """One surface colour source.

    Attributes
    ----------
    name : str
        The material's name in the file ("" when it had none).
    base_color : (4,) float64
        Linear RGBA factor (glTF ``baseColorFactor``, OBJ ``Kd`` decoded from sRGB).
    texture : (h, w, 4) uint8 or None
        sRGB-encoded RGBA texels, row 0 at the top of the image (where uv v = 0).
    wrap : (str, str)
        Wrap mode for u and v, each one of `WRAP_MODES`.
    texture_path : str or None
        Where the texture came from, for messages.
    """

    name: str
    base_color: np.ndarray
    texture: np.ndarray | None = None
    wrap: tuple[str, str] = ("repeat", "repeat")
    texture_path: str | None = None


@dataclass(frozen=True, eq=False)
class SourceMesh:
    """World-space triangles with everything needed to colour them.

    Attributes
    ----------
    vertices : (n, 3) float64
        Positions, node transforms already applied.
    faces : (m, 3) int64
        Vertex indices, counter-clockwise seen from the front.
    uv : (n, 2) float64 or None
        Texture coordinates in image convention: (0, 0) is the top-left corner of the image,
        v grows downwards (glTF's convention; OBJ's v is flipped on load). Texture transforms
        are already applied.
    vertex_colors : (n, 4) float64 or None
        Linear RGBA per vertex.
    face_material : (m,) int32
        Index into `materials` for each face.
    materials : tuple of Material
        At least one.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    vertex_colors: np.ndarray | None
    face_material: np.ndarray
    materials: tuple[Material, ...]

    @property
    def triangles(self) -> np.ndarray:
        """(m, 3, 3) float64: the corner positions of every face."""
        return self.vertices[self.faces]


@dataclass(frozen=True, eq=False)
class BlockList:
    """Blocks as the shader mode draws them: one per kept triangle, duplicates allowed.

    Attributes
    ----------
    centers : (k, 3) float64
        Where each cube is drawn (grid centre plus the anti-z-fighting nudge).
    cells : (k, 3) int64
        The grid cell of each block.
    colors : (k, 4) uint8
        sRGB-encoded RGBA per block.
    block_size : float
        Edge length ``s`` of every block.
    stats : mapping of str to int
        Counts for the report (``triangles``, ``discarded``).
    """

    centers: np.ndarray
    cells: np.ndarray
    colors: np.ndarray
    block_size: float
    stats: Mapping[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.cells)

    def center_points(self) -> np.ndarray:
        """(k, 3) float64: where each cube is drawn (as `VoxelGrid.center_points`)."""
        return self.centers


def _strictly_increasing(cells: np.ndarray, rows: int = 1 << 18) -> bool:
    """Whether (k, 3) int64 cells are distinct and in (x, y, z) order: each row later than the one before, in
    slices of at most `rows` (the temporaries stay a few MB), the slices on all threads."""
    broken: list[int] = []

    def check(lo: int, hi: int) -> None:
        for start in range(lo, hi, rows):
            part = cells[start:min(start + rows, hi) + 1]  # each slice's last row against the next slice's first
            d = part[1:] - part[:-1]
            if not ((d[:, 0] > 0) | ((d[:, 0] == 0) & ((d[:, 1] > 0) | ((d[:, 1] == 0) & (d[:, 2] > 0))))).all():
                broken.append(start)
                return

    in_row_ranges(check, len(cells) - 1)
    return not broken


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """One block per grid cell, as the surface and solid modes make them (the shader mode's blocks, which
    may share cells, are a `BlockList`). Checked on construction, so what takes a VoxelGrid need not check.

    Attributes
    ----------
    cells : (k, 3) int64
        Distinct cells in (x, y, z) order; cell c is the cube of edge `block_size` centred on c x block_size.
    colors : (k, 4) uint8
        sRGB-encoded RGBA per block.
    block_size : float
        Edge length ``s`` of every block (> 0).
    stats : mapping of str to int
        Counts for the report (``triangles``, ``surface_blocks``, ...).
    """

    cells: np.ndarray
    colors: np.ndarray
    block_size: float
    stats: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        cells, colors = self.cells, self.colors
        if cells.dtype != np.int64 or cells.ndim != 2 or cells.shape[1] != 3:
            raise ValueError(f"VoxelGrid cells must be (k, 3) int64, not {cells.shape} {cells.dtype}")
        if colors.dtype != np.uint8 or colors.shape != (len(cells), 4):
            raise ValueError(f"VoxelGrid colors must be ({len(cells)}, 4) uint8, not {colors.shape} {colors.dtype}")
        if not (np.isfinite(self.block_size) and self.block_size > 0):
            raise ValueError(f"VoxelGrid block_size must be positive, not {self.block_size}")
        if len(cells) > 1 and not _strictly_increasing(cells):
            raise ValueError("VoxelGrid cells must be distinct and in (x, y, z) order")

    def __len__(self) -> int:
        return len(self.cells)

    def center_points(self) -> np.ndarray:
        """(k, 3) float64: the centres of the cells, cells x block_size."""
        return self.cells * self.block_size


class _InModelSpace:
    """Where a mesh's positions sit in model space: ``offset + scale x positions``.

    Positions are float32; a mesh far from the origin (or of extreme block sizes) keeps them exact in a
    local frame, in blocks from a cell near it, and writers put the frame in the file (a glTF node's
    translation and scale) or write model-space float64 (PLY doubles, OBJ text).
    """

    positions: np.ndarray
    offset: tuple[float, float, float]
    scale: float
    grid: float | None

    @property
    def framed(self) -> bool:
        """Whether the positions are in a local frame (not model space)."""
        return self.scale != 1.0 or any(self.offset)

    def world_positions(self) -> np.ndarray:
        """(p, 3) float64: the positions in model space."""
        if not self.framed:
            return self.positions.astype(np.float64)
        return np.asarray(self.offset) + self.scale * self.positions.astype(np.float64)


@dataclass(frozen=True, eq=False)
class CubeMesh(_InModelSpace):
    """Triangles on shared vertices, each triangle with its own colour (the watertight mesh): no normals,
    as the faces are flat and glTF readers compute flat normals. Meshes whose vertices carry colour and
    normal are a `QuadMesh`; writers take either (`Mesh`), and read what each has through the methods both
    define (`triangle_colors`, `vertex_colors`, `vertex_normals`).

    Attributes
    ----------
    positions : (p, 3) float32
    indices : (t, 3) uint32
        Counter-clockwise seen from outside.
    face_colors : (t, 4) uint8
        sRGB-encoded RGBA per triangle.
    offset, scale
        The positions' frame: model space is ``offset + scale x positions`` (see `_InModelSpace`).
    grid : float or None
        Every position is an integer times this (in the frame's units): half a block, as corners lie on
        the lattice of the cells' corners and centres. None: not known to be (a writer that quantizes
        positions keeps them as they are).
    """

    positions: np.ndarray
    indices: np.ndarray
    face_colors: np.ndarray | None  # None only within the glTF writer, which moves the colours to the vertices
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    grid: float | None = None

    @property
    def triangle_count(self) -> int:
        return len(self.indices)

    def triangle_colors(self) -> np.ndarray:
        """(t, 4) uint8 sRGB RGBA of each triangle."""
        assert self.face_colors is not None, "a CubeMesh whose colours moved to its vertices (the glTF writer's)"
        return self.face_colors

    def vertex_colors(self) -> None:
        """None: the colours are per triangle."""
        return None

    def vertex_normals(self) -> None:
        """None: readers compute the flat faces' normals."""
        return None


#: the outward unit normal of each face direction 0..5: +X, -X, +Y, -Y, +Z, -Z (an axis times the sign, so the
#: negative ones have -0.0 components: the bytes voxelize has always written)
FACE_NORMALS = (np.repeat(np.eye(3), 2, axis=0) * np.array([1.0, -1.0] * 3)[:, None]).astype(np.float32)
#: the two triangles of a quad whose corners go counter-clockwise from outside
QUAD_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


@dataclass(frozen=True, eq=False)
class QuadMesh(_InModelSpace):
    """Quads with four vertices of their own, one face direction and one colour each: the layout of
    the cubes, culled and greedy meshes (vertices that carry their normal and colour; the shared-vertex
    layout is `CubeMesh`).

    The per-vertex arrays of that layout (`normals`, `colors`, `indices`) are made on first use;
    a writer that streams takes them a slice of quads at a time (`normals_of`, ...) instead.

    Attributes
    ----------
    positions : (4 q, 3) float32
        Quad i's corners are rows 4 i .. 4 i + 3, counter-clockwise seen from outside.
    directions : (q,) uint8
        Face direction 0..5 (`FACE_NORMALS`).
    quad_colors : (q, 4) uint8
        sRGB-encoded RGBA per quad.
    offset, scale, grid
        As `CubeMesh`.
    whole_cubes : bool
        The quads are whole cubes, six a block in a row (`meshing.cubes`), which may touch or coincide (the
        Voxel Shader's blocks): a writer that shares vertices shares them within a cube only, so that no two
        of its triangles become one (readers such as Blender drop a face whose corners another has).
    """

    positions: np.ndarray
    directions: np.ndarray
    quad_colors: np.ndarray
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    grid: float | None = None
    whole_cubes: bool = False

    @property
    def quad_count(self) -> int:
        return len(self.directions)

    @property
    def triangle_count(self) -> int:
        return 2 * len(self.directions)

    def normals_of(self, start: int, stop: int) -> np.ndarray:
        """(4 (stop - start), 3) float32: the normal at each corner of quads start..stop."""
        return np.repeat(FACE_NORMALS[self.directions[start:stop]], 4, axis=0)

    def colors_of(self, start: int, stop: int) -> np.ndarray:
        """(4 (stop - start), 4) uint8: the colour at each corner of quads start..stop."""
        return np.repeat(self.quad_colors[start:stop], 4, axis=0)

    def indices_of(self, start: int, stop: int) -> np.ndarray:
        """(2 (stop - start), 3) uint32: the triangles of quads start..stop, into all of `positions`."""
        first = 4 * np.arange(start, stop, dtype=np.uint32)
        return (QUAD_TRIANGLES[None] + first[:, None, None]).reshape(-1, 3)

    @cached_property
    def normals(self) -> np.ndarray:
        """(4 q, 3) float32, unit length, outward."""
        return self.normals_of(0, self.quad_count)

    @cached_property
    def colors(self) -> np.ndarray:
        """(4 q, 4) uint8 sRGB-encoded RGBA per vertex."""
        return self.colors_of(0, self.quad_count)

    @cached_property
    def indices(self) -> np.ndarray:
        """(2 q, 3) uint32."""
        return self.indices_of(0, self.quad_count)

    def triangle_colors(self) -> np.ndarray:
        """(2 q, 4) uint8 sRGB RGBA of each triangle (its quad's)."""
        return np.repeat(self.quad_colors, 2, axis=0)

    def vertex_colors(self) -> np.ndarray:
        """`colors`: (4 q, 4) uint8 sRGB RGBA per vertex."""
        return self.colors

    def vertex_normals(self) -> np.ndarray:
        """`normals`: (4 q, 3) float32."""
        return self.normals


#: what voxelizers make: one block per cell (surface, solid), or the Voxel Shader algorithm's blocks
Blocks = VoxelGrid | BlockList
#: what meshers make and mesh writers take
Mesh = QuadMesh | CubeMesh
