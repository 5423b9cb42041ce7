"""EXT_meshopt_compression: buffer views encoded with meshoptimizer's codecs, through meshoptimizer's own Python
bindings (the optional extra ``compress``: ``pip install 'voxelize-cli[compress]'``), imported only when used.

The bitstreams are the extension's: attributes in version 0 (the only one EXT_meshopt_compression allows),
triangles in index codec version 1. Before encoding, a piece's triangles are put in the order meshoptimizer's
vertex cache optimizer gives and its vertices in the order of first use, as the extension advises: the codecs
code what a triangle shares with the ones just before it.
"""

from __future__ import annotations

import functools
from types import ModuleType

import numpy as np

from ...errors import OptionError, install_hint

#: what to install for --compress
INSTALL_HINT = install_hint("compress") + ", which brings meshoptimizer's Python bindings"


@functools.cache
def codec() -> ModuleType:
    """The meshoptimizer module, set to encode the extension's bitstream versions (process-wide settings, made
    once: the encoders run on several threads), or `OptionError` saying how to install it."""
    try:
        import meshoptimizer
    except ImportError:
        raise OptionError(f"{{compress}} needs the meshoptimizer package: {INSTALL_HINT}",
                          fields=("compress",)) from None
    meshoptimizer.encode_vertex_version(0)
    meshoptimizer.encode_index_version(1)
    return meshoptimizer


def compression_order(triangles: np.ndarray, vertex_count: int) -> tuple[np.ndarray, np.ndarray]:
    """The order that compresses a piece best.

    Parameters
    ----------
    triangles : (t, 3) unsigned integers
        Into the piece's `vertex_count` vertices, each of which is used.

    Returns
    -------
    triangles : (t, 3) uint32
        The same triangles (each with its corners in the same cyclic order), in vertex cache order, into
        the reordered vertices.
    vertices : (vertex_count,) int64
        The old index of each new vertex.
    """
    meshopt = codec()
    flat = np.ascontiguousarray(triangles, np.uint32).reshape(-1)
    ordered = np.empty_like(flat)
    meshopt.optimize_vertex_cache(ordered, flat, len(flat), vertex_count)
    remap = np.empty(vertex_count, np.uint32)
    used = meshopt.optimize_vertex_fetch_remap(remap, ordered, len(ordered), vertex_count)
    if used != vertex_count:
        raise ValueError(f"{vertex_count - used} of the piece's vertices are not used by its triangles")
    vertices = np.empty(vertex_count, np.int64)
    vertices[remap] = np.arange(vertex_count)
    return remap[ordered].reshape(-1, 3), vertices


def encode_attributes(rows: np.ndarray) -> bytes:
    """(n, k) rows of a vertex attribute (k x itemsize a multiple of 4, at most 256 bytes) as mode ATTRIBUTES,
    filter NONE."""
    meshopt = codec()
    rows = np.ascontiguousarray(rows)
    return meshopt.encode_vertex_buffer(rows, len(rows), rows.itemsize * rows.shape[1])


def encode_triangles(triangles: np.ndarray, vertex_count: int) -> bytes:
    """(t, 3) triangles as mode TRIANGLES (decoded to any index size; a triangle may come back rotated, its
    corners in the same cyclic order)."""
    meshopt = codec()
    return meshopt.encode_index_buffer(np.ascontiguousarray(triangles, np.uint32).reshape(-1),
                                       3 * len(triangles), vertex_count)


#: a view's decoded bytes may be at most this many times its code (and a little): the vertex codec spends at
#: least 2 bits on 16 bytes (a group of zeros), the index codecs at least 4 bits on a triangle, a byte an index
MAX_EXPANSION = 64

#: the extension's filters, each undone by the binding's function of that name
_FILTERS = {"OCTAHEDRAL": "decode_filter_oct", "QUATERNION": "decode_filter_quat", "EXPONENTIAL": "decode_filter_exp"}


def decode_view(code: bytes, ext: dict, length: int, where: str) -> bytes:
    """The `length` bytes of a buffer view coded by EXT_meshopt_compression (or KHR_meshopt_compression),
    `ext` being its extension object and `code` the bytes it points to.

    Raises
    ------
    ParseError
        For an extension object that is not the spec's, or code that does not decode.
    MissingDependencyError
        When meshoptimizer's Python bindings are not installed.
    """
    from ...errors import MissingDependencyError, ParseError

    count, stride, mode, name = ext.get("count"), ext.get("byteStride"), ext.get("mode"), ext.get("filter", "NONE")
    if not (type(count) is int and type(stride) is int and count >= 0 and 0 < stride <= 256):
        raise ParseError(f"{where}: its count or byteStride is not the extension's; the file is corrupt")
    if mode not in ("ATTRIBUTES", "TRIANGLES", "INDICES") or name not in ("NONE", *_FILTERS):
        raise ParseError(f"{where}: mode {str(mode)[:20]!r} or filter {str(name)[:20]!r} is not one voxelize decodes")
    if mode == "ATTRIBUTES" and stride % 4 or mode != "ATTRIBUTES" and (stride not in (2, 4) or name != "NONE"):
        raise ParseError(f"{where}: byteStride {stride} does not suit mode {mode}; the file is corrupt")
    if count * stride != length:
        raise ParseError(f"{where}: {count} x {stride} bytes decoded, but the view is {length} bytes; the file is corrupt")
    if length > MAX_EXPANSION * len(code) + 4096:
        raise ParseError(f"{where}: {len(code)} bytes of code cannot hold the {length} bytes it claims; the file is corrupt")
    try:
        import meshoptimizer
    except ImportError:
        raise MissingDependencyError(f"its geometry is compressed (EXT_meshopt_compression): reading it needs "
                                     f"the meshoptimizer package, {INSTALL_HINT}") from None
    if count == 0:
        return b""
    try:
        if mode == "ATTRIBUTES":
            # (no dtype: the binding's typed path allocates `count` items, not `count` x `stride` bytes)
            rows = np.ascontiguousarray(meshoptimizer.decode_vertex_buffer(count, stride, code)).view(np.uint8)
            if name != "NONE":
                rows = getattr(meshoptimizer, _FILTERS[name])(rows.reshape(-1), count, stride)
        elif mode == "TRIANGLES":
            rows = meshoptimizer.decode_index_buffer(count, stride, code)
        else:  # (the binding decodes either index size into uint32 items: the first count x stride bytes)
            rows = meshoptimizer.decode_index_sequence(count, stride, code)
    except (ValueError, RuntimeError) as err:
        raise ParseError(f"{where}: its meshopt code does not decode ({err}); the file is corrupt") from None
    data = np.ascontiguousarray(rows).view(np.uint8).reshape(-1)
    if len(data) < length:
        raise ParseError(f"{where}: its meshopt code decoded to {len(data)} bytes, not {length}; the file is corrupt")
    return data[:length].tobytes()
