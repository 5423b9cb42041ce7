"""Voxel outputs (.vox, .binvox, .npz, .obj + palette) read back by readers we did not write, and palettes."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ROOT
from PIL import Image

from voxelize_cli import save
from voxelize_cli.api import ConvertOptions, apply_palette, convert
from voxelize_cli.data import VoxelGrid
from voxelize_cli.errors import FormatLimitError
from voxelize_cli.meshing import MESHERS
from voxelize_cli.palette import map_to_palette, reduce_colors

RED, GREEN, BLUE = (255, 0, 0, 255), (0, 200, 0, 255), (0, 0, 255, 255)
# an asymmetric "L" of arms along +x (3 blocks), +y (up, 3 blocks) and +z (2 blocks), each arm its own colour
L_CELLS = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (0, 1, 0), (0, 2, 0), (0, 0, 1)]
L_COLORS = [RED, RED, RED, GREEN, GREEN, BLUE]


def blocks_of(cells, colors, s=0.5) -> VoxelGrid:
    order = sorted(range(len(cells)), key=lambda i: cells[i])
    cells = np.array([cells[i] for i in order], np.int64) + np.array([5, -3, 7])  # away from the origin
    return VoxelGrid(cells=cells, colors=np.array([colors[i] for i in order], np.uint8), block_size=s)


def read_vox(path: Path):
    """A .vox reader written from the format description (not from our writer): world voxels and palette.

    Returns {(X, Y, Z): rgba} in MagicaVoxel's z-up axes, the number of models, and the used indices.
    """
    data = path.read_bytes()
    assert data[:4] == b"VOX " and struct.unpack("<i", data[4:8])[0] == 150
    chunks = []

    def walk(pos, end):
        while pos < end:
            tag = data[pos:pos + 4]
            n, m = struct.unpack("<ii", data[pos + 4:pos + 12])
            chunks.append((tag, data[pos + 12:pos + 12 + n]))
            walk(pos + 12 + n, pos + 12 + n + m)
            pos += 12 + n + m

    assert data[8:12] == b"MAIN"
    n, m = struct.unpack("<ii", data[12:20])
    walk(20 + n, 20 + n + m)

    def read_string(buf, at):
        size = struct.unpack("<i", buf[at:at + 4])[0]
        return buf[at + 4:at + 4 + size].decode(), at + 4 + size

    def read_dict(buf, at):
        count = struct.unpack("<i", buf[at:at + 4])[0]
        at += 4
        out = {}
        for _ in range(count):
            key, at = read_string(buf, at)
            out[key], at = read_string(buf, at)
        return out, at

    sizes, voxels, transforms, shapes, palette = [], [], {}, {}, None
    for tag, body in chunks:
        if tag == b"SIZE":
            sizes.append(struct.unpack("<iii", body))
        elif tag == b"XYZI":
            count = struct.unpack("<i", body[:4])[0]
            voxels.append(np.frombuffer(body[4:4 + 4 * count], np.uint8).reshape(-1, 4))
        elif tag == b"nTRN":
            node = struct.unpack("<i", body[:4])[0]
            _, at = read_dict(body, 4)
            child, _, _, frames = struct.unpack("<iiii", body[at:at + 16])
            frame, _ = read_dict(body, at + 16)
            transforms[child] = tuple(int(v) for v in frame.get("_t", "0 0 0").split())
        elif tag == b"nSHP":
            node = struct.unpack("<i", body[:4])[0]
            _, at = read_dict(body, 4)
            shapes[struct.unpack("<i", body[at + 4:at + 8])[0]] = node
        elif tag == b"RGBA":
            palette = np.frombuffer(body, np.uint8).reshape(256, 4)
    world, used = {}, set()
    for model, (size, vox) in enumerate(zip(sizes, voxels)):
        t = np.array(transforms[shapes[model]])
        corner = t - np.array(size) // 2
        for x, y, z, i in vox.tolist():
            used.add(i)
            world[tuple((corner + (x, y, z)).tolist())] = tuple(palette[i - 1].tolist())
    return world, len(sizes), used, palette


def ours_from_vox(point):
    """MagicaVoxel (X, Y, Z) back to our y-up axes: the inverse of (x, y, z) -> (x, -z, y)."""
    X, Y, Z = point
    return (X, Z, -Y)


def test_vox_round_trip_upright_and_unmirrored(tmp_path):
    blocks = blocks_of(L_CELLS, L_COLORS)
    save(blocks, tmp_path / "l.vox")
    world, models, used, palette = read_vox(tmp_path / "l.vox")
    assert models == 1 and 0 not in used
    got = {ours_from_vox(p): c for p, c in world.items()}
    shift = np.array(min(got)) - blocks.cells.min(axis=0)  # the scene is recentred; shapes and colours stay
    expected = {tuple((c + shift).tolist()): tuple(col.tolist()) for c, col in zip(blocks.cells, blocks.colors)}
    assert got == expected
    # upright: the green arm (our +y, up) is MagicaVoxel's +Z; unmirrored: x-arm x up-arm = the blue arm
    corner = np.array(min(p for p, c in world.items() if c == RED))  # the x-arm starts at the L's corner
    arm = {name: np.array([p for p, c in world.items() if c == col]).mean(axis=0) - corner
           for name, col in (("x", RED), ("up", GREEN), ("z", BLUE))}
    assert arm["up"][2] > 1 and abs(arm["up"][0]) < 1e-9
    assert np.dot(np.cross(arm["x"], arm["up"]), arm["z"]) > 0


def test_vox_splits_a_long_model_and_keeps_the_first_colour(tmp_path):
    cells = [(x, 0, 0) for x in range(300)]
    colors = [RED if x < 150 else BLUE for x in range(300)]
    save(blocks_of(cells, colors), tmp_path / "long.vox")
    world, models, used, palette = read_vox(tmp_path / "long.vox")
    assert models == 2 and len(world) == 300 and used == {1, 2}
    xs = sorted(p[0] for p in world)
    assert xs == list(range(xs[0], xs[0] + 300))  # two models, placed end to end with no gap or overlap
    assert {tuple(palette[0]), tuple(palette[1])} == {RED, BLUE}  # file entry 0 is index 1: not lost


def test_vox_with_many_colours_gets_255_with_a_warning(tmp_path):
    from voxelize_cli.errors import FormatLimitError
    from voxelize_cli.palette import fit_colors

    rng = np.random.default_rng(1)
    cells = [(x, y, 0) for x in range(30) for y in range(30)]
    colors = [tuple(rng.integers(0, 256, 3).tolist()) + (255,) for _ in cells]
    blocks = blocks_of(cells, colors)
    # the writer takes no more than the format holds; the pipeline's palette stage reduces them first
    with pytest.raises(FormatLimitError, match=".vox holds 255 colours, not the blocks' 900"):
        save(blocks, tmp_path / "many.vox")
    assert not (tmp_path / "many.vox").exists()
    with pytest.warns(UserWarning, match=".vox holds 255 colours; the blocks' 900 colours were reduced"):
        fewer = fit_colors(blocks.colors, 255, ".vox")
    assert fit_colors(fewer, 255, ".vox") is fewer  # 255 or fewer: as they are, no warning
    save(dataclasses.replace(blocks, colors=fewer), tmp_path / "many.vox")
    world, _, used, _ = read_vox(tmp_path / "many.vox")
    assert len(world) == 900 and len(used) <= 255 and 0 not in used


def test_a_vox_conversion_of_many_colours_reduces_them_with_a_warning(tmp_path):
    from voxelize_cli import convert, load, voxelize

    globe = load(ROOT / "samples" / "globe.glb")
    blocks = voxelize(globe, ConvertOptions(resolution=48).voxelize_options(globe))
    count = len(np.unique(blocks.colors[:, :3], axis=0))
    assert count > 255  # the globe's texture gives more colours than a .vox holds
    with pytest.warns(UserWarning):
        report = convert(ROOT / "samples" / "globe.glb", tmp_path / "g.vox", resolution=48)
    assert report.colors == count  # the blocks' own colours, as the report counts them
    assert any(f".vox holds 255 colours; the blocks' {count} colours were reduced" in w for w in report.warnings)
    _, _, used, _ = read_vox(tmp_path / "g.vox")
    assert 0 < len(used) <= 255


def read_binvox_by_the_spec(path: Path):
    """Header and run-length data decoded as the .binvox page says (y fastest, then z, then x)."""
    data = path.read_bytes()
    header, body = data.split(b"data\n", 1)
    lines = header.decode().splitlines()
    assert lines[0] == "#binvox 1"
    fields = {line.split()[0]: line.split()[1:] for line in lines[1:]}
    d = int(fields["dim"][0])
    pairs = np.frombuffer(body, np.uint8).reshape(-1, 2)
    assert (pairs[:, 1] >= 1).all() and set(np.unique(pairs[:, 0])) <= {0, 1}
    flat = np.repeat(pairs[:, 0], pairs[:, 1])
    assert len(flat) == d**3
    index = np.flatnonzero(flat)
    x, rest = np.divmod(index, d * d)
    z, y = np.divmod(rest, d)
    scale = float(fields["scale"][0])
    translate = np.array([float(v) for v in fields["translate"]])
    return np.column_stack([x, y, z]), (np.column_stack([x, y, z]) + 0.5) / d * scale + translate


def test_binvox_lands_where_the_model_was(tmp_path):
    blocks = blocks_of(L_CELLS, L_COLORS)
    save(blocks, tmp_path / "l.binvox")
    ijk, centres = read_binvox_by_the_spec(tmp_path / "l.binvox")
    got = {tuple(np.round(c / blocks.block_size).astype(int).tolist()) for c in centres}
    assert got == {tuple(c) for c in blocks.cells.tolist()}
    np.testing.assert_allclose(np.sort(centres, axis=0), np.sort(blocks.center_points(), axis=0), atol=1e-9)
    grid = trimesh.load(tmp_path / "l.binvox")  # and trimesh agrees on which voxels are full
    local = blocks.cells - blocks.cells.min(axis=0)
    assert {tuple(p) for p in np.argwhere(grid.matrix).tolist()} == {tuple(p) for p in local.tolist()}


def test_binvox_refuses_a_huge_cube(tmp_path):
    blocks = blocks_of([(0, 0, 0), (3000, 0, 0)], [RED, RED])
    with pytest.raises(FormatLimitError, match="larger --block-size"):
        save(blocks, tmp_path / "big.binvox")


def test_npz_arrays_and_determinism(tmp_path):
    blocks = blocks_of(L_CELLS, L_COLORS)
    save(blocks, tmp_path / "a.npz")
    save(blocks, tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as data:
        centres = data["origin"] + data["coords"] * data["block_size"]
        np.testing.assert_allclose(centres, blocks.center_points())
        np.testing.assert_array_equal(data["colors"], blocks.colors)
        assert data["coords"].min() == 0


def test_obj_palette_texture_carries_the_colours(tmp_path):
    blocks = blocks_of(L_CELLS, L_COLORS)
    mesh = MESHERS["culled"](blocks)
    paths = save(mesh, tmp_path / "l.obj")
    assert sorted(p.name for p in paths) == ["l.mtl", "l.obj", "l_palette.png"]
    loaded = trimesh.load(tmp_path / "l.obj", process=False)
    assert loaded.visual.kind == "texture"
    np.testing.assert_allclose(loaded.vertices, mesh.positions, atol=1e-6)  # same axes, nothing mirrored
    # each face's colour, looked up through its UVs in the palette image, is its block's colour
    image = np.asarray(Image.open(tmp_path / "l_palette.png").convert("RGB"))
    uv = loaded.visual.uv[loaded.faces[:, 0]]
    h, w = image.shape[:2]
    texel = image[np.floor((1 - uv[:, 1]) * h).astype(int), np.floor(uv[:, 0] * w).astype(int)]
    np.testing.assert_array_equal(texel, mesh.colors[mesh.indices[:, 0], :3])


def test_reduce_to_a_palette(tmp_path):
    rng = np.random.default_rng(3)
    colors = np.column_stack([rng.integers(0, 256, (2000, 3)), np.full(2000, 255)]).astype(np.uint8)
    out, palette, error = reduce_colors(colors, 8)
    assert len(np.unique(out[:, :3], axis=0)) == len(palette) <= 8
    assert 0 < error < 20
    again = reduce_colors(colors, 8)
    np.testing.assert_array_equal(again[0], out)  # deterministic
    fewer = np.array([RED, BLUE, RED], np.uint8)
    same, _, zero = reduce_colors(fewer, 8)  # already within the palette: unchanged
    np.testing.assert_array_equal(same, fewer)
    assert zero == 0


def test_map_to_a_house_palette(tmp_path):
    colors = np.array([[250, 10, 10, 255], [10, 10, 240, 128], [20, 180, 30, 255]], np.uint8)
    house = np.array([[255, 0, 0], [0, 200, 0], [0, 0, 255]], np.uint8)
    out, used, error = map_to_palette(colors, house)
    np.testing.assert_array_equal(out, [[255, 0, 0, 255], [0, 0, 255, 128], [0, 200, 0, 255]])  # alpha kept
    assert error > 0


def test_palette_options_through_convert(tmp_path):
    samples = Path(__file__).resolve().parent.parent / "samples"
    Image.fromarray(np.array([[[255, 0, 0], [0, 0, 255], [255, 255, 255]]], np.uint8)).save(tmp_path / "house.png")
    report = convert(samples / "crate.obj", tmp_path / "c.npz", resolution=12, palette_file=str(tmp_path / "house.png"))
    assert report.colors <= 3 and report.color_error > 0
    with np.load(tmp_path / "c.npz") as data:
        assert {tuple(c) for c in data["colors"][:, :3].tolist()} <= {(255, 0, 0), (0, 0, 255), (255, 255, 255)}
    report = convert(samples / "globe.glb", tmp_path / "g.vox", resolution=12, palette=4)
    assert report.colors <= 4
    blocks, error = apply_palette(blocks_of(L_CELLS, L_COLORS), ConvertOptions(palette=2).palette_options())
    assert len(np.unique(blocks.colors[:, :3], axis=0)) == 2 and error > 0


def test_voxel_formats_refuse_shader_mode(tmp_path):
    samples = Path(__file__).resolve().parent.parent / "samples"
    from voxelize_cli.errors import VoxelizeError
    with pytest.raises(VoxelizeError, match="one block per cell"):
        convert(samples / "globe.glb", tmp_path / "g.vox", resolution=12, mode="shader")
    assert not (tmp_path / "g.vox").exists()


@pytest.mark.parametrize("cells, body", [
    # side 2, y fastest then z then x: (0,0,0) is voxel 0, (1,0,0) voxel 4; runs 1x1 0x3 1x1 0x3
    ([(0, 0, 0), (1, 0, 0)], bytes([1, 1, 0, 3, 1, 1, 0, 3])),
    # side 17: voxel 0 and the last (4912); the 4911 empty ones between as 19 runs of 255 and one of 66
    ([(0, 0, 0), (16, 16, 16)], bytes([1, 1] + [0, 255] * 19 + [0, 66, 1, 1])),
    # side 3, the whole first x slab (voxels 0-8) and nothing else: 1x9 0x18
    ([(0, y, z) for y in range(3) for z in range(3)] + [(2, 2, 2)], bytes([1, 9, 0, 17, 1, 1])),
])
def test_binvox_run_lengths_by_hand(tmp_path, cells, body):
    save(blocks_of(cells, [RED] * len(cells)), tmp_path / "h.binvox")
    assert (tmp_path / "h.binvox").read_bytes().split(b"data\n", 1)[1] == body


def test_the_palette_error_reports_the_worst_block_too(tmp_path):
    # 999 grey blocks and one red: two colours of palette give the red block its own colour; one colour
    # (the weighted mean, near grey) leaves the red block far off while the mean error stays small.
    from voxelize_cli.palette import worst_channel_error

    colors = np.array([[128, 128, 128, 255]] * 999 + [[255, 0, 0, 255]], np.uint8)
    one, _, mean = reduce_colors(colors, 1)
    worst = worst_channel_error(colors, one)
    assert mean < 1.0 and worst == int(np.abs(one[-1, :3].astype(int) - [255, 0, 0]).max()) and worst > 100
    two, _, _ = reduce_colors(colors, 2)
    assert worst_channel_error(colors, two) == 0
    samples = Path(__file__).resolve().parent.parent / "samples"
    report = convert(samples / "crate.obj", tmp_path / "c.glb", resolution=12, palette=1)
    assert report.color_error_max is not None and report.color_error_max > 0
    assert "color_error_max" in report.to_dict()
