"""Fuzz targets for every loader: mutated model files must load or fail with a VoxelizeError, nothing else.

Run:  python tests/fuzz/fuzz_loaders.py [--seconds 60] [--loader obj gltf glb ply stl]

Hypothesis draws mutations of small seed files (bit flips, byte values at the edges, cut, repeated
and deleted spans, numbers in text swapped for extreme ones) and loads them. An input that raises
anything but a VoxelizeError (or takes over 10 s) is a crash: it is saved under tests/fuzz/crashes/
(its name says which loader), where tests/test_fuzz.py replays it as a regression case.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

HERE = Path(__file__).resolve().parent
CRASHES = HERE / "crashes"
TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]


def _gltf_doc() -> dict:
    import base64
    pos = np.array(TRI, "<f4")
    idx = np.array([0, 1, 2, 0, 2, 3], "<u2")
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], "<f4")
    blob = pos.tobytes() + uv.tobytes() + idx.tobytes()
    return {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
            "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1, 0.5, 0.2, 1]}}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                           "min": [0, 0, 0], "max": [1, 1, 1]},
                          {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
                          {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
                            {"buffer": 0, "byteOffset": 80, "byteLength": 12}],
            "buffers": [{"byteLength": len(blob),
                         "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]}


def _glb() -> bytes:
    doc = _gltf_doc()
    blob = __import__("base64").b64decode(doc["buffers"][0].pop("uri").split(",", 1)[1])
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    blob += b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<I4s", len(body), b"JSON") + body + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def seeds() -> dict[str, list[bytes]]:
    obj = (b"mtllib m.mtl\nusemtl a\nv 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\n"
           b"f 1/1 2/2 3/3\nf -1 -2 -3 -4\nusemtl b\nf 1 2 3 4 1\n")
    ply = (b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
           b"property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\n"
           b"property list uchar int vertex_indices\nend_header\n"
           + b"".join(np.array(p, "<f4").tobytes() + b"\x80\x10\xff" for p in TRI)
           + b"\x03" + np.array([0, 1, 2], "<i4").tobytes() + b"\x03" + np.array([0, 2, 3], "<i4").tobytes())
    ascii_ply = (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                 b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    stl = (b"\0" * 80 + struct.pack("<I", 1) + np.array([0, 0, 1] + sum(TRI[:3], []), "<f4").tobytes() + b"\0\0")
    return {"obj": [obj], "gltf": [json.dumps(_gltf_doc()).encode()], "glb": [_glb()], "ply": [ply, ascii_ply],
            "stl": [stl, b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
                         b"endloop\nendfacet\nendsolid t\n"]}


EXTREMES = [b"0", b"-1", b"4294967295", b"99999999999999999999", b"nan", b"inf", b"-inf", b"1e308", b"", b"-0"]


def mutate(data: bytes, ops: list[tuple[str, int, int]]) -> bytes:
    out = bytearray(data)
    for op, at, value in ops:
        if not out:
            break
        i = at % len(out)
        if op == "flip":
            out[i] ^= 1 << (value % 8)
        elif op == "set":
            out[i] = (0, 1, 0x7F, 0x80, 0xFF)[value % 5]
        elif op == "cut":
            del out[i:]
        elif op == "delete":
            del out[i:i + 1 + value % 64]
        elif op == "repeat":
            out[i:i] = out[i:i + 1 + value % 64] * (1 + value % 7)
        elif op == "number":  # swap the digits run at i for an extreme value
            j = i
            while j < len(out) and chr(out[j]) in "0123456789.-e":
                j += 1
            out[i:j] = EXTREMES[value % len(EXTREMES)]
    return bytes(out)


def load_bytes(loader: str, data: bytes) -> str | None:
    """Load `data` as a `loader` file, after listing the files it names as the cluster does (which must not
    fail at all); the crash description, or None when it behaved."""
    from voxelize_cli import load
    from voxelize_cli.errors import VoxelizeError
    from voxelize_cli.io.companions import ModelFiles
    from voxelize_cli.io.registry import reader_for
    from voxelize_cli.options import LoadOptions

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "m.mtl").write_text("newmtl a\nKd 1 0 0\nmap_Kd t.png\nnewmtl b\nKd 0 1 0\n")
        path = folder / f"model.{loader}"
        path.write_bytes(data)
        started = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                companions = reader_for(path).companions
                if companions is not None:
                    companions(path, data, ModelFiles(path, LoadOptions()))
        except Exception as err:  # noqa: BLE001 - a bundle must always be made
            return f"companions: {err.__class__.__name__}: {err}"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                load(path)
        except VoxelizeError as err:
            if "\n" in err.one_line():
                return "a multi-line error"
        except Exception as err:  # noqa: BLE001 - anything else is what the fuzzer hunts
            return f"{err.__class__.__name__}: {err}"
        if time.perf_counter() - started > 10:
            return "took over 10 s"
    return None


operations = st.lists(st.tuples(st.sampled_from(["flip", "set", "cut", "delete", "repeat", "number"]),
                                st.integers(0, 2**16), st.integers(0, 255)), min_size=1, max_size=8)


def fuzz(loader: str, examples: int, derandomize: bool = False) -> list[Path]:
    """Run `examples` mutations against `loader`; returns the crash files written."""
    found: list[Path] = []
    pool = seeds()[loader]

    @settings(max_examples=examples, deadline=None, database=None, derandomize=derandomize,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(pool), operations)
    def target(seed: bytes, ops) -> None:
        data = mutate(seed, ops)
        problem = load_bytes(loader, data)
        if problem is not None:
            CRASHES.mkdir(exist_ok=True)
            path = CRASHES / f"{loader}-{hashlib.sha256(data).hexdigest()[:12]}.{loader}"
            path.write_bytes(data)
            found.append(path)
            print(f"crash in {loader}: {problem} -> {path}", file=sys.stderr)

    target()
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60, help="per loader")
    parser.add_argument("--loader", nargs="+", default=sorted(seeds()))
    args = parser.parse_args()
    total = 0
    for loader in args.loader:
        started, runs, crashes = time.perf_counter(), 0, []
        while time.perf_counter() - started < args.seconds:
            crashes += fuzz(loader, 200)
            runs += 200
        total += len(crashes)
        print(f"{loader}: {runs} inputs in {time.perf_counter() - started:.0f} s, {len(crashes)} crashes")
    sys.exit(1 if total else 0)


if __name__ == "__main__":
    main()
