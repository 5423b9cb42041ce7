"""glTF 2.0 writers: binary .glb and .gltf with a .bin beside it (Khronos glTF 2.0 spec): the mesh laid out
by `layout` (shared vertices, no normals, primitives of uint16 indices), colours as normalized unsigned shorts.
By default core glTF only, positions as float32; `quantize` stores them as lattice integers
(KHR_mesh_quantization, `quantize`), `compress` also codes every buffer view (EXT_meshopt_compression,
`meshopt`). Both extensions are then required: a reader without them cannot open the file.

The JSON is built from plain dicts (importing pygltflib, and dataclasses_json and marshmallow with it, cost
70 ms of every conversion), keys in pygltflib's order with its defaults.
"""

from __future__ import annotations

import copy
import functools
import json
import struct
from collections.abc import Callable
from pathlib import Path, PurePath
from typing import TypeVar

import numpy as np

from ... import __version__
from ...colors import SRGB_BYTE_TO_LINEAR, linear_to_srgb
from ...data import CubeMesh, QuadMesh
from ...errors import FormatLimitError
from ...threads import worker_threads
from ..registry import beyond_float64, register_writer
from .layout import Piece, layout
from .quantize import GridFrame, grid_positions

T = TypeVar("T")
R = TypeVar("R")
_FLOAT, _USHORT = 5126, 5123
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: (256,) float32: the linear value of each sRGB byte, as a material's base colour holds it
_SRGB_TO_LINEAR_F4 = SRGB_BYTE_TO_LINEAR.astype("<f4")
#: (256,) uint16: the same as a normalized unsigned short (value / 65535). Every sRGB byte comes back from it
#: exactly (the nearest sRGB byte of value / 65535 is the byte, with 0.023 of a step to spare); a normalized
#: unsigned byte would merge 73 of the 256, the darkest, into their neighbours.
_SRGB_TO_LINEAR_U16 = np.round(SRGB_BYTE_TO_LINEAR * 65535).astype("<u2")
#: within this fraction of an sRGB step of its byte, a short decodes to that byte with room to spare
_COMPACT_MARGIN = 0.45


@functools.cache  # 30 ms, for --compress only
def _compact_shorts() -> np.ndarray:
    """(256,) uint16: for each sRGB byte, the normalized short with the most trailing zero bits among those
    whose sRGB value lies within `_COMPACT_MARGIN` of a step of the byte (the nearest to the exact value among
    them). A reader that encodes sRGB and rounds gets the byte back, as from `_SRGB_TO_LINEAR_U16`; 175 of the
    256 have a low byte of 0, which the meshopt codec codes in almost nothing (a quarter of the milk truck's
    colour bytes)."""
    shorts = np.arange(65536)
    srgb = linear_to_srgb(shorts / 65535.0) * 255.0
    nearest = np.round(srgb).astype(np.int64)
    trailing = np.zeros(65536, np.int64)
    for bit in range(16):  # trailing zero bits of each short (0 has the most)
        trailing += (shorts % (2 << bit) == 0)
    table = np.empty(256, np.uint16)
    for byte in range(256):
        ok = np.flatnonzero((nearest == byte) & (np.abs(srgb - byte) <= _COMPACT_MARGIN))
        best = ok[trailing[ok] == trailing[ok].max()]
        table[byte] = best[np.argmin(np.abs(best - int(_SRGB_TO_LINEAR_U16[byte])))]
    return table.astype("<u2")


def _material(name: str, rgb: list[float]) -> dict:
    return {"pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "emissiveFactor": [0.0, 0.0, 0.0], "alphaMode": "OPAQUE", "doubleSided": False, "name": name}


def _color_rows(colors: np.ndarray, table: np.ndarray = _SRGB_TO_LINEAR_U16) -> np.ndarray:
    """COLOR_0 as normalized unsigned shorts (`table`, of each sRGB byte): (v, 4) rows of 8 bytes (an
    attribute's rows are 4-byte aligned), the fourth short unused."""
    rows = np.zeros((len(colors), 4), "<u2")
    rows[:, :3] = table[colors[:, :3]]
    return rows


def _document(mesh: CubeMesh | QuadMesh, bin_uri: str | None, metadata: dict | None, *, quantize: bool = False,
              compress: bool = False) -> tuple[dict, list[memoryview], int]:
    """The glTF document for `mesh`, its binary buffer as chunks (joining would copy it), and the buffer's size.

    One mesh whose primitives are the pieces of `layout.layout`: POSITION (float32, or with `quantize` lattice
    integers, `quantize.grid_positions`), COLOR_0 when the vertices have more than one colour (else that colour
    is the material's, as COLOR_0 would have given it), and uint16 indices; one material, white unless it holds
    the one colour. With `compress` (which quantizes), every buffer view is EXT_meshopt_compression's, in the
    order that codes best (`meshopt.compression_order`), the colours the shorts that code best
    (`_compact_shorts`); the views' uncompressed layout is a fallback buffer that holds no bytes.
    """
    shape = layout(mesh)
    pieces = shape.pieces
    if compress:
        from . import meshopt

        pieces = _in_parallel(lambda piece: _reordered(piece, *meshopt.compression_order(
            piece.triangles, len(piece.positions))), pieces)
    grid = grid_positions(mesh, [piece.positions for piece in pieces]) if quantize or compress else None
    rgb = [1.0, 1.0, 1.0] if shape.color is None else [float(c) for c in _SRGB_TO_LINEAR_F4[shape.color[:3]]]
    views: list[dict] = []
    payloads: list[np.ndarray] = []  # each view's rows
    accessors: list[dict] = []

    def add(data: np.ndarray, component: int, kind: str, target: int, *, stride: int | None = None,
            normalized: bool = False, bounds: tuple[list, list] | None = None) -> int:
        """Append `data` ((n, k) rows, or (n,) indices) as a buffer view (coded later with `compress`) and an
        accessor of its rows; the accessor's index. `bounds`: the accessor's max and min (POSITION's)."""
        data = np.ascontiguousarray(data)
        view: dict = {"buffer": 0, "byteOffset": 0, "byteLength": data.nbytes, "target": target}  # placed later
        if stride is not None:
            view["byteStride"] = stride
        views.append(view)
        payloads.append(data)
        accessor = {"bufferView": len(views) - 1, "byteOffset": 0, "componentType": component,
                    "normalized": normalized, "count": len(data), "type": kind}
        if bounds is not None:
            accessor["max"], accessor["min"] = bounds
        accessors.append(accessor)
        return len(accessors) - 1

    table = _compact_shorts() if compress else _SRGB_TO_LINEAR_U16

    def piece_rows(i: int) -> tuple[np.ndarray, tuple[list, list], np.ndarray | None]:
        """Piece i's POSITION rows, their bounds (per column: an axis-0 reduction is slower) and COLOR_0 rows."""
        rows = pieces[i].positions.astype("<f4", copy=False) if grid is None else grid[0][i].rows
        bounds = [_number(rows[:, a].max()) for a in range(3)], [_number(rows[:, a].min()) for a in range(3)]
        colors = pieces[i].colors
        return rows, bounds, None if colors is None else _color_rows(colors, table)

    primitives = []
    for i, (rows, bounds, colors) in enumerate(_in_parallel(piece_rows, list(range(len(pieces))))):
        if grid is None:
            position = add(rows, _FLOAT, "VEC3", _ARRAY_BUFFER, bounds=bounds)
        else:
            position = add(rows, grid[0][i].component, "VEC3", _ARRAY_BUFFER, stride=rows.strides[0], bounds=bounds)
        attributes = {"POSITION": position}
        if colors is not None:
            attributes["COLOR_0"] = add(colors, _USHORT, "VEC3", _ARRAY_BUFFER, stride=8, normalized=True)
        indices = add(pieces[i].triangles.astype("<u2", copy=False).reshape(-1), _USHORT, "SCALAR",
                      _ELEMENT_ARRAY_BUFFER)
        primitives.append({"attributes": attributes, "indices": indices, "mode": 4, "material": 0})
    chunks, size, fallback_size = _place_views(views, payloads, compress)
    extensions = (["KHR_mesh_quantization"] if grid is not None else []) + (["EXT_meshopt_compression"] if compress else [])
    buffers: list[dict] = [{"uri": bin_uri, "byteLength": size}]
    if compress:
        buffers.append({"byteLength": fallback_size, "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    doc = {
        "extensionsUsed": extensions,
        "extensionsRequired": extensions,
        "accessors": accessors,
        "asset": {"extras": copy.deepcopy(metadata) if metadata else None, "generator": f"voxelize {__version__}",
                  "version": "2.0"},
        "bufferViews": views,
        "buffers": buffers,
        "materials": [_material("voxels", rgb)],
        "meshes": [{"primitives": primitives, "name": "voxels"}],
        "nodes": [{"mesh": 0, "name": "voxels", **_node_frame(mesh, None if grid is None else grid[1])}],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
    }
    return doc, chunks, size


def _place_views(views: list[dict], payloads: list[np.ndarray], compress: bool,
                 ) -> tuple[list[memoryview], int, int]:
    """Place each view's rows in the binary buffer (4-byte aligned), or with `compress` their meshopt code there
    and their layout in the fallback buffer (1), filling in `views`: the buffer's chunks, its size, and the
    fallback buffer's size."""
    chunks: list[memoryview] = []
    size = fallback_size = 0
    coded: list[bytes] = []
    if compress:
        from . import meshopt

        coded = _in_parallel(lambda data: meshopt.encode_attributes(data) if data.ndim == 2
                             else meshopt.encode_triangles(data.reshape(-1, 3), int(data.max()) + 1), payloads)
    for i, (view, data) in enumerate(zip(views, payloads)):
        chunks.append(memoryview(b"\0" * (-size % 4)))
        size += len(chunks[-1])
        if compress:
            view.update(buffer=1, byteOffset=fallback_size)
            fallback_size += data.nbytes + (-data.nbytes % 4)
            view["extensions"] = {"EXT_meshopt_compression": {
                "buffer": 0, "byteOffset": size, "byteLength": len(coded[i]), "byteStride": data.strides[0],
                "mode": "ATTRIBUTES" if data.ndim == 2 else "TRIANGLES", "count": len(data)}}
            chunks.append(memoryview(coded[i]))
        else:
            view.update(buffer=0, byteOffset=size)
            chunks.append(data.data.cast("B"))
        size += len(chunks[-1])
    chunks.append(memoryview(b"\0" * (-size % 4)))
    return chunks, size + len(chunks[-1]), fallback_size


def _in_parallel(work: Callable[[T], R], items: list[T]) -> list[R]:
    """`work` of each item, in order, on all cores (meshoptimizer lets go of the GIL)."""
    if len(items) < 2:
        return [work(item) for item in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(min(worker_threads(), len(items))) as pool:
        return list(pool.map(work, items))


def _reordered(piece: Piece, triangles: np.ndarray, vertices: np.ndarray) -> Piece:
    """`piece` with `triangles` on its `vertices` (old index of each new vertex)."""
    return Piece(piece.positions[vertices], None if piece.colors is None else piece.colors[vertices],
                 triangles.astype(np.uint16))


def _number(value: np.generic) -> int | float:
    """A JSON number for an accessor bound: an int for an integer component, else a float."""
    return int(value) if np.issubdtype(value.dtype, np.integer) else float(value)


def _node_frame(mesh: CubeMesh | QuadMesh, grid: GridFrame | None) -> dict:
    """The node's translation and scale: the lattice's for quantized positions (`grid`), else a local frame's
    (`CubeMesh.offset`), none for float positions in model space. glTF keeps them in float64 JSON, so far-away
    and extreme-sized models stay exact."""
    if grid is not None:
        offset, scale = grid.translation, grid.scale
    elif mesh.framed:
        offset, scale = mesh.offset, mesh.scale
    else:
        return {}
    if not all(np.isfinite([*offset, scale])) or not 0 < scale < np.inf:
        raise beyond_float64()
    if grid is not None and not mesh.framed and not any(offset):
        return {"scale": [scale] * 3}
    return {"scale": [scale] * 3, "translation": list(offset)}


def _drop_empty(values: dict) -> dict:
    """Remove keys whose value is None or empty, in nested dicts and in dicts inside lists (a dict emptied
    this way stays): what pygltflib did before writing, so metadata such as ``"missing": []`` is left out."""
    for key, value in list(values.items()):
        if value is None or (hasattr(value, "__iter__") and len(value) == 0):
            del values[key]
        elif isinstance(value, dict):
            _drop_empty(value)
        elif isinstance(value, list):
            for item in value:
                if isinstance(item, dict):
                    _drop_empty(item)
    return values


def _json_bytes(doc: dict) -> bytes:
    return json.dumps(_drop_empty(doc), separators=(",", ":"), allow_nan=False).encode("utf-8")


def check_glb_length(length: int) -> None:
    """GLB stores its length in 32 bits: refuse (with what to do) a file of 4 GiB or more."""
    if length >= 2**32:
        raise FormatLimitError(f"the GLB would be {length / 2**30:.1f} GiB, over the format's 4 GiB limit; "
                               "use a larger --block-size, or --format ply")


def write_glb(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None, *, quantize: bool = False,
              compress: bool = False) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as one .glb file: 12-byte header, JSON chunk, BIN chunk, each 4-byte aligned (`quantize`,
    `compress`: see `_document`)."""
    doc, blob, blob_size = _document(mesh, None, metadata, quantize=quantize, compress=compress)
    body = _json_bytes(doc)
    body += b" " * (-len(body) % 4)
    length = 12 + 8 + len(body) + 8 + blob_size
    check_glb_length(length)
    head = [struct.pack("<4sII", b"glTF", 2, length), struct.pack("<I4s", len(body), b"JSON"), body,
            struct.pack("<I4s", blob_size, b"BIN\x00")]
    return {name: [*head, *blob]}


def gltf_side_files(name: str) -> tuple[str]:
    """The buffer that `write_gltf` writes beside `name`."""
    return (PurePath(name).with_suffix(".bin").name,)


def write_gltf(mesh: CubeMesh | QuadMesh, name: str, metadata: dict | None = None, *, quantize: bool = False,
               compress: bool = False) -> dict[str, list[bytes | memoryview]]:
    """Encode `mesh` as a .gltf JSON file plus a .bin buffer named after it (`quantize`, `compress`: see
    `_document`)."""
    (bin_name,) = gltf_side_files(name)
    doc, blob, _ = _document(mesh, bin_name, metadata, quantize=quantize, compress=compress)
    return {name: [_json_bytes(doc)], bin_name: list(blob)}


def _extras(doc) -> dict | None:
    extras = doc.get("asset", {}).get("extras") if isinstance(doc, dict) else None
    return extras if isinstance(extras, dict) else None


def read_glb_metadata(path: Path) -> dict | None:
    """The ``asset.extras`` that `write_glb` recorded, from the JSON chunk alone (the mesh is not decoded)."""
    with open(path, "rb") as fh:
        head = fh.read(20)
        if len(head) < 20 or head[:4] != b"glTF":
            return None
        length, kind = struct.unpack("<I4s", head[12:20])
        if kind != b"JSON" or length > 1 << 26:
            return None
        return _extras(json.loads(fh.read(length)))


def read_gltf_metadata(path: Path) -> dict | None:
    """The ``asset.extras`` that `write_gltf` recorded."""
    with open(path, "rb") as fh:
        return _extras(json.loads(fh.read(1 << 26)))


#: the writers' options (`ConvertOptions` fields of these names): only glTF takes them
GLTF_OPTIONS = ("quantize", "compress")
register_writer("glb", ".glb", write_glb, read_metadata=read_glb_metadata, options=GLTF_OPTIONS)
register_writer("gltf", ".gltf", write_gltf, read_metadata=read_gltf_metadata, options=GLTF_OPTIONS,
                side_files=gltf_side_files)
