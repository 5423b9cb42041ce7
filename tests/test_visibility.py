"""Blocks take the colour of the surface seen from outside (issue 15, item 1): layered models whose hidden
layers share cells with the visible ones, worked out by hand."""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from voxelize_cli import _kernels
from voxelize_cli.data import Material, SourceMesh
from voxelize_cli.options import GridOptions
from voxelize_cli.voxelizers import kernels, visibility
from voxelize_cli.voxelizers.solid import voxelize_solid
from voxelize_cli.voxelizers.surface import voxelize_surface
from voxelize_cli.voxelizers.visibility import exposed_faces

RED, YELLOW, GREEN = (255, 0, 0, 255), (255, 255, 0, 255), (0, 255, 0, 255)


def layered(boxes, textured=()) -> SourceMesh:
    """Closed axis-aligned boxes, one material each: boxes = [((lo), (hi), rgba bytes), ...]. The materials
    named in `textured` take their colour from a 1 x 1 texture instead of their base colour."""
    vertices, faces, material, materials = [], [], [], []
    for i, (lo, hi, rgba) in enumerate(boxes):
        box = trimesh.creation.box(bounds=(lo, hi))
        faces.append(box.faces + sum(len(v) for v in vertices))
        vertices.append(box.vertices)
        material += [i] * len(box.faces)
        linear = ((np.array(rgba[:3]) / 255.0) ** 2.2).tolist() + [1.0]  # bytes 0 and 255 decode exactly
        if i in textured:
            materials.append(Material(f"m{i}", np.ones(4), texture=np.array(rgba, np.uint8).reshape(1, 1, 4)))
        else:
            materials.append(Material(f"m{i}", np.array(linear)))
    vertices = np.concatenate(vertices)
    return SourceMesh(vertices=vertices, faces=np.concatenate(faces).astype(np.int64),
                      uv=np.full((len(vertices), 2), 0.5) if textured else None, vertex_colors=None,
                      face_material=np.array(material, np.int32), materials=tuple(materials))


def colours_by_cell(grid) -> dict:
    return {tuple(c): tuple(int(v) for v in rgba) for c, rgba in zip(grid.cells.tolist(), grid.colors)}


# A bottle's neck (yellow, cells z = 0..5) with a closed cap (red) over its top half (cells z = 3..5): in
# blocks of 1 both pass through the cells z = 3..5, whose every exposed face looks at the cap first.
NECK = ((-0.3, -0.3, -0.3), (1.3, 1.3, 5.3), YELLOW)
CAP = ((-0.4, -0.4, 2.6), (1.4, 1.4, 5.4), RED)


@pytest.mark.parametrize("color_mode", ["average", "dominant"])
@pytest.mark.parametrize("textured", [(), (1,), (0, 1)])
def test_the_cap_hides_the_neck_inside_it(color_mode, textured):
    mesh = layered([NECK, CAP], textured)
    grid = voxelize_surface(mesh, GridOptions(block_size=1.0, color_mode=color_mode))
    expected = {(x, y, z): YELLOW if z < 3 else RED for x in (0, 1) for y in (0, 1) for z in range(6)}
    assert colours_by_cell(grid) == expected
    every = voxelize_surface(mesh, GridOptions(block_size=1.0, color_mode=color_mode, color_source="all"))
    mixed = colours_by_cell(every)
    assert set(mixed) == set(expected)
    if color_mode == "average":  # every surface in the cell: the neck's yellow bleeds into the cap's blocks
        assert all(mixed[c] == YELLOW if c[2] < 3 else mixed[c][1] > 0 for c in expected)


def test_a_label_over_a_body_shows_with_the_body_faces_it_leaves_open():
    # A blue body [-0.3, 1.3]^3 and a red label sheet just outside its +x face (x = 1.4, y, z in
    # [-0.4, 1.4]). In the blocks x = 1 the label hides the body's +x face; the body's faces at the block's
    # other exposed sides (y and z: 0.8 x 0.8 each) are seen beside the label's 0.9 x 0.9 piece.
    blue = (0, 0, 255, 255)
    body = layered([((-0.3, -0.3, -0.3), (1.3, 1.3, 1.3), blue)])
    label = np.array([[1.4, -0.4, -0.4], [1.4, 1.4, -0.4], [1.4, 1.4, 1.4], [1.4, -0.4, 1.4]])
    mesh = SourceMesh(vertices=np.r_[body.vertices, label], faces=np.r_[body.faces, [[8, 9, 10], [8, 10, 11]]],
                      uv=None, vertex_colors=None, face_material=np.r_[body.face_material, [1, 1]].astype(np.int32),
                      materials=(*body.materials, Material("label", np.array([1.0, 0, 0, 1]))))
    from voxelize_cli.colors import linear_to_rgba_bytes

    def mix(label_area, body_area):
        return tuple(int(v) for v in linear_to_rgba_bytes(
            np.array([[label_area, 0, body_area, label_area + body_area]]) / (label_area + body_area))[0])

    for source, body_area in (("visible", 2 * 0.64), ("all", 3 * 0.64)):
        got = colours_by_cell(voxelize_surface(mesh, GridOptions(block_size=1.0, color_source=source)))
        assert got == {(x, y, z): blue if x == 0 else mix(0.81, body_area)
                       for x in (0, 1) for y in (0, 1) for z in (0, 1)}, source


def shells(colours) -> SourceMesh:
    """Closed cube shells around cell (0, 0, 0), one a cell further out each, colours[i] at half-width 0.4 + i:
    shell i passes through exactly the cells whose largest coordinate (in magnitude) is i."""
    return layered([((-0.4 - i,) * 3, (0.4 + i,) * 3, rgba) for i, rgba in enumerate(colours)])


def test_blocks_without_an_exposed_face_keep_their_own_surface_colour():
    mesh = shells([GREEN, YELLOW, RED])
    grid = voxelize_surface(mesh, GridOptions(block_size=1.0))
    assert len(grid.cells) == 5**3  # three shells fill the 5 x 5 x 5 cells
    exposed = exposed_faces(grid.cells)
    ring = np.abs(grid.cells).max(axis=1)
    assert ((exposed != 0) == (ring == 2)).all()  # only the outer shell's blocks border the outside
    expected = np.array([GREEN, YELLOW, RED], np.uint8)[ring]  # each ring holds one shell
    assert (grid.colors == expected).all()
    every = voxelize_surface(mesh, GridOptions(block_size=1.0, color_source="all"))
    assert (every.colors == expected).all()


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 50), st.lists(st.integers(0, 49), max_size=300))
def test_group_by_is_a_stable_argsort(k, values):
    group = np.array([v % k for v in values], np.int64)
    start, order = np.empty(k + 1, np.int64), np.empty(len(group), np.int64)
    _kernels.group_by(group, start, order)
    assert order.tolist() == np.argsort(group, kind="stable").tolist()
    assert start.tolist() == [0, *np.cumsum(np.bincount(group, minlength=k)).tolist()]


def test_solid_mode_colours_its_surface_the_same_way():
    grid = voxelize_solid(layered([NECK, CAP]), GridOptions(block_size=1.0, mode="solid"))
    assert colours_by_cell(grid) == {(x, y, z): YELLOW if z < 3 else RED for x in (0, 1) for y in (0, 1)
                                     for z in range(6)}


def hollow_box_cells() -> np.ndarray:
    """The 26 cells around (0, 0, 0), in (x, y, z) order: a closed shell of blocks, empty inside."""
    cells = np.array([(x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)])
    return cells[np.abs(cells).max(axis=1) == 1]


def test_exposed_faces_of_a_hollow_shell():
    cells = hollow_box_cells()
    exposed = dict(zip(map(tuple, cells.tolist()), exposed_faces(cells).tolist()))
    assert exposed[(1, 0, 0)] == 0b000010  # +x only: the empty cell inside is not the outside
    assert exposed[(-1, 0, 0)] == 0b000001
    assert exposed[(0, 0, 1)] == 0b100000
    assert exposed[(1, 1, 1)] == 0b101010  # a corner: +x, +y, +z


def test_exposed_faces_of_hollow_shells_far_apart_need_no_grid():
    # two hollow shells 10^6 cells apart: a box of 10^18 cells, which no grid could hold; each shell's inner
    # faces still do not count
    shell = hollow_box_cells()
    cells = np.concatenate([shell, shell + 10**6])
    started = time.process_time()
    exposed = exposed_faces(cells)
    assert time.process_time() - started < 3
    np.testing.assert_array_equal(exposed[:26], exposed_faces(shell))
    np.testing.assert_array_equal(exposed[26:], exposed_faces(shell))
    assert dict(zip(map(tuple, shell.tolist()), exposed[26:].tolist()))[(1, 0, 0)] == 0b000010


@settings(max_examples=150, deadline=None)
@given(st.tuples(st.integers(1, 7), st.integers(1, 7), st.integers(1, 140)), st.floats(0.1, 0.9), st.integers(0, 2**32 - 1))
def test_exposed_faces_are_the_faces_on_the_dense_flood(shape, density, seed):
    # oracle: flood_outside on a byte grid of the box plus a margin; a face is exposed when its neighbour is
    # a cell the flood reached. Rows of up to 142 cells: the flood on bits reads 64 cells a word, and rows
    # start anywhere in a word
    rng = np.random.default_rng(seed)
    occupied = rng.random(shape) < density
    occupied.flat[rng.integers(occupied.size)] = True
    cells = np.argwhere(occupied) - 3
    origin = cells.min(axis=0) - 1
    dims = tuple(cells.max(axis=0) - origin + 2)
    grid = np.zeros(dims, np.uint8)
    local = cells - origin
    grid[tuple(local.T)] = 1
    kernels.flood_outside(grid, dims)
    expected = np.zeros(len(cells), np.uint8)
    for bit, (axis, step) in enumerate(visibility.FACES):
        neighbour = local.copy()
        neighbour[:, axis] += step
        expected |= (grid[tuple(neighbour.T)] == 2).astype(np.uint8) << bit
    np.testing.assert_array_equal(exposed_faces(cells), expected)
    with pytest.MonkeyPatch.context() as patch:  # the same faces from the cells alone, as for a box past the grid
        patch.setattr(visibility, "FLOOD_CELLS", 0)
        np.testing.assert_array_equal(exposed_faces(cells), expected)
