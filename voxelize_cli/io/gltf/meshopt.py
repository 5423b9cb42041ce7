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

from ...errors import OptionError

#: what to install for --compress
INSTALL_HINT = "pip install 'voxelize-cli[compress]' (meshoptimizer's Python bindings)"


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
