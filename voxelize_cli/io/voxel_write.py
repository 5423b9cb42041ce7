"""Voxel-grid writers: MagicaVoxel .vox, .binvox, and .npz. They take the blocks, not a mesh.

- ``.vox`` (version 150): models of at most 256 per axis placed by an nTRN/nGRP/nSHP scene graph,
  the grid turned from y-up to MagicaVoxel's z-up by the rotation (x, y, z) -> (x, -z, y) (so the
  model stands upright and is not mirrored), a palette of at most 255 colours in an RGBA chunk
  (file entry i is palette index i + 1; index 0 means empty and is never used by a voxel).
- ``.binvox`` (version 1): the dense occupancy cube of side D, run-length coded, y fastest, then z,
  then x; ``translate`` is the minimum corner and ``scale`` = D x block size, so voxel (i, j, k) has
  its centre at ((i + 0.5) / D * scale + tx, ...), where the block was. Colours are not stored.
- ``.npz``: ``coords`` (k, 3) int32 from the smallest cell, ``colors`` (k, 4) uint8 sRGB RGBA,
  ``block_size`` and ``origin`` (the centre of coords (0, 0, 0)): a block's centre is
  ``origin + coords * block_size``. Written with fixed zip dates, so runs are byte-identical.
"""

from __future__ import annotations

import io
import json
import struct
import warnings
from pathlib import Path

import numpy as np

from .. import _kernels
from ..colors import rgb_keys
from ..data import Blocks, VoxelGrid
from ..errors import FormatLimitError, VoxelizeWarning
from ..threads import worker_threads
from ..voxelizers.grid import GRAIN_KEYS, bounds, distinct
from .registry import BLOCKS, register_writer

VOX_MAX_SIDE = 256
VOX_MAX_COLORS = 255
VOX_WORLD = (-1000, 999)  # MagicaVoxel clips models placed outside this range
BINVOX_MAX_SIDE = 2048


def _unique_cells(blocks: Blocks) -> None:
    """A voxel file holds one block per cell: a VoxelGrid does by its type; shader-mode blocks may not."""
    if isinstance(blocks, VoxelGrid):
        return
    keys = np.unique(blocks.cells, axis=0)
    if len(keys) != len(blocks.cells):
        raise FormatLimitError("a voxel file holds one block per cell, but shader mode overlaps blocks; "
                               "use --mode surface or solid")


# ---------------------------------------------------------------- .vox

def _chunk(tag: bytes, content: bytes, children: bytes = b"") -> bytes:
    return tag + struct.pack("<ii", len(content), len(children)) + content + children


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<i", len(data)) + data


def _dict(items: dict[str, str]) -> bytes:
    return struct.pack("<i", len(items)) + b"".join(_string(k) + _string(v) for k, v in items.items())


def vox_cells(blocks: Blocks) -> np.ndarray:
    """(k, 3) int64 cells in MagicaVoxel's z-up axes: (x, y, z) -> (x, -z, y)."""
    c = blocks.cells
    return np.column_stack([c[:, 0], -c[:, 2], c[:, 1]])


def write_vox(blocks: Blocks, name: str, metadata: dict | None = None) -> dict[str, bytes]:
    """Encode the blocks as a MagicaVoxel .vox file; they may have at most 255 colours (`api.convert` reduces
    more to those, `palette.fit_colors`)."""
    _unique_cells(blocks)
    colors = rgb_keys(blocks.colors)
    keys = distinct(colors)  # np.unique's, by the threaded radix sort
    if len(keys) > VOX_MAX_COLORS:
        raise FormatLimitError(f".vox holds {VOX_MAX_COLORS} colours, not the blocks' {len(keys):,}; reduce them "
                               "first (palette.fit_colors, or --palette N)")
    index = np.searchsorted(keys, colors) + 1  # palette index 0 means empty
    cells = vox_cells(blocks)
    lo, hi = bounds(cells)
    local = cells - lo
    extent = hi - lo + 1
    shift = extent // 2  # the scene centred on MagicaVoxel's origin
    if (-shift < VOX_WORLD[0]).any() or (extent - shift - 1 > VOX_WORLD[1]).any():
        warnings.warn(f"the scene spans {extent[0]} x {extent[1]} x {extent[2]} voxels, beyond MagicaVoxel's world "
                      f"({VOX_WORLD[0]} to {VOX_WORLD[1]}), which clips it; use a larger --block-size",
                      VoxelizeWarning, stacklevel=2)
    tiles = local // VOX_MAX_SIDE
    span = tiles.max(axis=0) + 1
    tile_of = (tiles[:, 0] * span[1] + tiles[:, 1]) * span[2] + tiles[:, 2]  # rising in (x, y, z) order
    order = np.empty(len(tile_of), np.int64)
    _kernels.order_keys(tile_of, order, worker_threads(), GRAIN_KEYS)  # stable: np.lexsort's order
    ordered = tile_of[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]])
    tile_keys = tiles[order[starts]]
    ends = np.r_[starts[1:], len(order)]
    models, nodes = [], []
    for t, (tile, start, end) in enumerate(zip(tile_keys, starts, ends)):
        members = order[start:end]
        corner = tile * VOX_MAX_SIDE
        size = np.minimum(extent - corner, VOX_MAX_SIDE)
        xyz = (local[members] - corner).astype(np.uint8)
        data = np.column_stack([xyz, index[members].astype(np.uint8)])
        models.append(_chunk(b"SIZE", struct.pack("<iii", *map(int, size)))
                      + _chunk(b"XYZI", struct.pack("<i", len(members)) + data.tobytes()))
        centre = corner + size // 2 - shift  # nTRN places a model by its centre
        trn_id, shp_id = 2 + 2 * t, 3 + 2 * t
        nodes.append(_chunk(b"nTRN", struct.pack("<i", trn_id) + _dict({}) + struct.pack("<iiii", shp_id, -1, 0, 1)
                            + _dict({"_t": " ".join(str(int(v)) for v in centre)})))
        nodes.append(_chunk(b"nSHP", struct.pack("<i", shp_id) + _dict({}) + struct.pack("<ii", 1, t) + _dict({})))
    root = _chunk(b"nTRN", struct.pack("<i", 0) + _dict({}) + struct.pack("<iiii", 1, -1, -1, 1) + _dict({}))
    group = _chunk(b"nGRP", struct.pack("<i", 1) + _dict({}) + struct.pack("<i", len(models))
                   + struct.pack(f"<{len(models)}i", *[2 + 2 * t for t in range(len(models))]))
    rgba = np.zeros((256, 4), np.uint8)
    rgba[: len(keys), 0], rgba[: len(keys), 1], rgba[: len(keys), 2] = keys >> 16, (keys >> 8) & 255, keys & 255
    rgba[: len(keys), 3] = 255
    children = b"".join(models) + root + group + b"".join(nodes) + _chunk(b"RGBA", rgba.tobytes())
    return {name: b"VOX " + struct.pack("<i", 150) + _chunk(b"MAIN", b"", children)}


# ---------------------------------------------------------------- .binvox

def write_binvox(blocks: Blocks, name: str, metadata: dict | None = None) -> dict[str, bytes]:
    """Encode the blocks' occupancy as .binvox (version 1), in place in model space."""
    _unique_cells(blocks)
    s = blocks.block_size
    lo = bounds(blocks.cells)[0]
    local = blocks.cells - lo
    side = int(local.max()) + 1
    if side > BINVOX_MAX_SIDE:
        raise FormatLimitError(f".binvox stores a dense cube, here {side}^3 voxels; readers allocate it whole, so "
                               f"voxelize stops at {BINVOX_MAX_SIDE}; use a larger --block-size")
    # y fastest, then z, then x
    linear = np.sort((local[:, 0] * side + local[:, 2]) * side + local[:, 1])
    total = side**3
    # runs: alternate empty/full spans between the sorted filled indices
    breaks = np.flatnonzero(np.diff(linear) != 1) + 1
    run_starts = linear[np.r_[0, breaks]]
    run_ends = linear[np.r_[breaks - 1, len(linear) - 1]] + 1
    # each full run follows the empty gap before it (dropped where it is empty), then the gap after the last
    gaps = run_starts - np.r_[0, run_ends[:-1]]
    values = np.tile(np.array([0, 1], np.int64), len(run_starts))
    counts = np.column_stack([gaps, run_ends - run_starts]).reshape(-1)
    values, counts = np.r_[values, 0], np.r_[counts, total - run_ends[-1]]
    values, counts = values[counts > 0], counts[counts > 0]
    pieces = (counts + 254) // 255  # runs longer than 255 split into pieces of 255
    value = np.repeat(values, pieces)
    count = np.full(int(pieces.sum()), 255, np.int64)
    last = np.cumsum(pieces) - 1
    count[last] = counts - 255 * (pieces - 1)
    body = np.column_stack([value, count]).astype(np.uint8).tobytes()
    tx, ty, tz = (float(v) for v in (lo - 0.5) * s)  # the minimum corner; repr keeps every digit
    header = f"#binvox 1\ndim {side} {side} {side}\ntranslate {tx!r} {ty!r} {tz!r}\nscale {float(side * s)!r}\ndata\n"
    return {name: header.encode("ascii") + body}


# ---------------------------------------------------------------- .npz

def _npy(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.lib.format.write_array(out, np.asarray(array), allow_pickle=False)
    return out.getvalue()


def write_npz(blocks: Blocks, name: str, metadata: dict | None = None) -> dict[str, bytes]:
    """Encode the blocks as .npz arrays (coords, colors, block_size, origin), deterministically."""
    import zipfile  # here, not at the top: only .npz needs it, and it is 2.5 ms of every start-up

    _unique_cells(blocks)
    lo = bounds(blocks.cells)[0]
    arrays = {
        "coords": (blocks.cells - lo).astype(np.int32),
        "colors": np.asarray(blocks.colors, np.uint8),
        "block_size": np.float64(blocks.block_size),
        "origin": (lo * blocks.block_size).astype(np.float64),
    }
    if metadata:
        arrays["metadata"] = np.array(json.dumps(dict(metadata), sort_keys=True))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key, array in arrays.items():
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, _npy(np.asarray(array)))
    return {name: out.getvalue()}


register_writer("vox", ".vox", write_vox, takes=BLOCKS, max_colors=VOX_MAX_COLORS)
register_writer("binvox", ".binvox", write_binvox, takes=BLOCKS)
def read_npz_metadata(path: Path) -> dict | None:
    """The ``metadata`` array that `write_npz` stored."""
    with np.load(path, allow_pickle=False) as data:
        return json.loads(str(data["metadata"])) if "metadata" in data.files else None


register_writer("npz", ".npz", write_npz, takes=BLOCKS, read_metadata=read_npz_metadata)
