"""A glTF document as the reader reads it: the JSON (from a .gltf, or a GLB's chunks), its values checked
where they are read (a value of the wrong type is a corrupt file: one line), and its buffers, views and
accessors decoded into numpy (sparse ones too), with every index and extent checked (Khronos glTF 2.0).
"""

from __future__ import annotations

import base64
import json
import struct
import urllib.parse
import warnings

import numpy as np

from ...errors import InputError, MissingResourceError, ParseError, VoxelizeWarning
from ..companions import ModelFiles

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def _is_index(value) -> bool:
    return type(value) is int and value >= 0  # not bool, which is an int to Python


def checked_index(value, what: str) -> int:
    """A non-negative integer (an index, a count, an offset)."""
    if not _is_index(value):
        raise ParseError(f"{what} is {json.dumps(value)[:40]}, not a non-negative integer; the file is corrupt")
    return value


def checked_object(value, what: str) -> dict:
    """A JSON object."""
    if not isinstance(value, dict):
        raise ParseError(f"{what} is {json.dumps(value)[:40]}, not a JSON object; the file is corrupt")
    return value


def checked_numbers(value, count: int, what: str) -> np.ndarray:
    """(count,) float64 from a JSON array of `count` numbers."""
    if not isinstance(value, list) or len(value) != count or not all(type(x) in (int, float) for x in value):
        raise ParseError(f"{what} is {json.dumps(value)[:40]}, not an array of {count} numbers; the file is corrupt")
    return np.asarray(value, dtype=np.float64)


def checked_number(value, what: str) -> float:
    """A JSON number."""
    if type(value) not in (int, float):
        raise ParseError(f"{what} is {json.dumps(value)[:40]}, not a number; the file is corrupt")
    return float(value)


class Document:
    """A parsed glTF JSON document with lazy access to its buffers."""

    def __init__(self, files: ModelFiles, doc: dict, glb_bin: bytes | None):
        if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
            raise ParseError("not a glTF 2.0 file (no 'asset' object)")
        version = str(doc["asset"].get("version", ""))
        if not version.startswith("2"):
            raise ParseError(f"glTF version {version!r} is not supported; convert it to glTF 2.0")
        self.files = files
        self.doc = doc
        self.glb_bin = glb_bin
        self._buffers: dict[int, bytes] = {}
        self._decoded: dict[int, bytes] = {}  # meshopt-coded views, by index

    def get(self, kind: str, index) -> dict:
        items = self.doc.get(kind, [])
        if not isinstance(items, list) or not _is_index(index) or index >= len(items) or not isinstance(items[index], dict):
            raise ParseError(f"refers to {kind}[{index}], which does not exist; the file is corrupt")
        return items[index]

    def resource(self, uri: str, what: str) -> bytes:
        """The bytes behind a URI: a data URI or a file relative to the .gltf."""
        if uri.startswith("data:"):
            header, _, payload = uri.partition(",")
            try:
                if header.endswith(";base64"):
                    return base64.b64decode(payload, validate=False)
                return urllib.parse.unquote_to_bytes(payload)
            except ValueError as err:
                raise ParseError(f"{what} has a malformed data URI ({err})") from None
        reference = urllib.parse.unquote(uri)
        if what.startswith("buffer"):
            found, refused = self.files.locate(reference)
        else:  # an image: a file of its name beside the model may stand in (with a warning)
            found, refused, note = self.files.locate_texture(reference, what=f"{what} {uri!r}")
            if note is not None:
                warnings.warn(note, VoxelizeWarning, stacklevel=2)
                refused = None
        if refused is not None:  # a buffer cannot fall back (an error); an image can (a warning)
            error = InputError if what.startswith("buffer") else MissingResourceError
            raise error(f"{what}: {refused}")
        if found is None:
            raise MissingResourceError(f"{what} {uri!r} not found beside the file; copy it there or re-export as .glb")
        return self.files.read_bytes(found)

    def buffer(self, index: int) -> bytes:
        if not _is_index(index) or index not in self._buffers:
            buf = self.get("buffers", index)
            if "uri" in buf:
                data = self.resource(str(buf["uri"]), f"buffer {index}")
            elif self.glb_bin is not None and index == 0:
                data = self.glb_bin
            else:
                raise ParseError(f"buffer {index} has no data (no uri, and no GLB binary chunk)")
            length = buf.get("byteLength", len(data))
            if not _is_index(length) or len(data) < length:
                raise ParseError(f"buffer {index} holds {len(data)} bytes but declares {length}; the file is truncated")
            self._buffers[index] = data
        return self._buffers[index]

    def view_bytes(self, index: int) -> tuple[bytes, int, int, int | None]:
        """(buffer, start, length, byteStride) of a buffer view, bounds-checked; a view that
        EXT_meshopt_compression codes is decoded (once) and given as its own buffer."""
        view = self.get("bufferViews", index)
        stride = view.get("byteStride")
        stride = None if stride is None else checked_index(stride, f"bufferView {index}'s byteStride")
        length = view.get("byteLength", -1)
        coded = _meshopt_extension(view, index)
        if coded is not None:
            if index not in self._decoded:
                code, start, code_length = self._span(coded, f"bufferView {index}'s {coded.get('name')}")
                from .meshopt import decode_view

                self._decoded[index] = decode_view(code[start:start + code_length], coded, checked_index(
                    length, f"bufferView {index}'s byteLength"), f"bufferView {index}")
            return self._decoded[index], 0, length, stride
        data, start, length = self._span(view, f"bufferView {index}")
        return data, start, length, stride

    def _span(self, ref: dict, what: str) -> tuple[bytes, int, int]:
        """(buffer, byteOffset, byteLength) of `ref` (a view, or a meshopt extension object), bounds-checked."""
        data = self.buffer(ref.get("buffer", -1))
        start = ref.get("byteOffset", 0)
        length = ref.get("byteLength", -1)
        if not _is_index(start) or not _is_index(length) or start + length > len(data):
            raise ParseError(f"{what} reaches past the end of its buffer; the file is corrupt or truncated")
        return data, start, length

    def count(self, index) -> int:
        """The element count of accessor `index`, checked."""
        count = self.get("accessors", index).get("count")
        if type(count) is not int or count < 0:
            raise ParseError(f"accessor {index} has an invalid count")
        return count

    def accessor(self, index: int) -> np.ndarray:
        """Read accessor `index` as (count, width); normalised integers become float64 in [0, 1]/[-1, 1]."""
        acc = self.get("accessors", index)
        component, kind = acc.get("componentType"), acc.get("type")
        dtype = _COMPONENT.get(component) if type(component) is int else None
        width = _WIDTH.get(kind) if isinstance(kind, str) else None
        count = acc.get("count")
        if dtype is None or width is None or type(count) is not int or count < 0:
            raise ParseError(f"accessor {index} has an invalid componentType, type or count")
        dtype = np.dtype(dtype).newbyteorder("<")
        elem = dtype.itemsize * width
        if "bufferView" in acc:
            data, start, length, stride = self.view_bytes(acc["bufferView"])
            offset = acc.get("byteOffset", 0)
            stride = stride or elem
            if not _is_index(offset) or stride < elem:
                raise ParseError(f"accessor {index} has an invalid byteOffset or byteStride")
            needed = offset + stride * (count - 1) + elem if count else 0
            if needed > length:
                raise ParseError(f"accessor {index} reads {needed} bytes from a {length}-byte bufferView; "
                                 "the file is corrupt (count or offset too large)")
            out = np.ndarray((count, width), dtype=dtype, buffer=data, offset=start + offset,
                             strides=(stride, dtype.itemsize)).copy()
        else:
            out = np.zeros((count, width), dtype=dtype)
        if "sparse" in acc:
            out = self._apply_sparse(index, acc, out, dtype, width)
        if acc.get("normalized") and dtype.kind in "iu":
            top = float(np.iinfo(dtype).max)
            return np.maximum(out / top, -1.0)
        return out

    def _apply_sparse(self, index: int, acc: dict, out: np.ndarray, dtype: np.dtype, width: int) -> np.ndarray:
        sparse = checked_object(acc["sparse"], f"accessor {index}'s sparse")
        n = sparse.get("count", 0)
        where = checked_object(sparse.get("indices", {}), f"accessor {index}'s sparse indices")
        component = where.get("componentType")
        idx_dtype = _COMPONENT.get(component) if type(component) is int else None
        if idx_dtype is None or not _is_index(n):
            raise ParseError(f"accessor {index} has invalid sparse data")
        indices = self._raw(where, np.dtype(idx_dtype).newbyteorder("<"), 1, n, index).ravel()
        values = self._raw(checked_object(sparse.get("values", {}), f"accessor {index}'s sparse values"), dtype, width, n, index)
        if len(indices) and indices.max() >= len(out):
            raise ParseError(f"accessor {index} has sparse indices past its count")
        out[indices.astype(np.int64)] = values
        return out

    def _raw(self, ref: dict, dtype: np.dtype, width: int, count: int, index: int) -> np.ndarray:
        data, start, length, _ = self.view_bytes(ref.get("bufferView", -1))
        offset = checked_index(ref.get("byteOffset", 0), f"accessor {index}'s sparse byteOffset")
        nbytes = dtype.itemsize * width * count
        if offset + nbytes > length:
            raise ParseError(f"accessor {index}'s sparse data reaches past its bufferView")
        return np.frombuffer(data, dtype=dtype, count=width * count, offset=start + offset).reshape(count, width)


#: the names a meshopt-coded buffer view's extension goes by (the ratified KHR one takes EXT's bitstreams too)
MESHOPT_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression")


def _meshopt_extension(view: dict, index: int) -> dict | None:
    """A buffer view's EXT_meshopt_compression (or KHR_meshopt_compression) object, its name added as
    ``name``; None for a view of plain bytes."""
    extensions = checked_object(view.get("extensions", {}), f"bufferView {index}'s extensions")
    for name in MESHOPT_EXTENSIONS:
        if name in extensions:
            return {**checked_object(extensions[name], f"bufferView {index}'s {name}"), "name": name}
    return None


def parse_glb(data: bytes) -> tuple[dict, bytes | None]:
    if len(data) < 20:
        raise ParseError("truncated GLB: shorter than its 20-byte header; re-export the file")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise ParseError(f"GLB version {version} is not supported; convert it to glTF 2.0")
    if length > len(data):
        raise ParseError(f"truncated GLB: the header says {length} bytes but the file has {len(data)}; re-export or re-download it")
    pos = 12
    doc = None
    bin_chunk = None
    while pos + 8 <= length:
        chunk_len, chunk_type = struct.unpack_from("<I4s", data, pos)
        body = data[pos + 8: pos + 8 + chunk_len]
        if len(body) < chunk_len:
            raise ParseError("truncated GLB: a chunk ends past the end of the file; re-export or re-download it")
        if chunk_type == b"JSON" and doc is None:
            doc = parse_json(body)
        elif chunk_type == b"BIN\x00" and bin_chunk is None:
            bin_chunk = body
        pos += 8 + chunk_len + (-chunk_len % 4 if chunk_type != b"JSON" else 0)
    if doc is None:
        raise ParseError("GLB has no JSON chunk; the file is corrupt")
    return doc, bin_chunk


def parse_json(raw: bytes) -> dict:
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ParseError(f"the glTF JSON is malformed ({err.__class__.__name__}: {str(err)[:80]}); the file is corrupt or truncated") from None
