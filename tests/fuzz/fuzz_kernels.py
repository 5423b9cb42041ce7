"""Random-argument fuzz of every compiled kernel (`voxelize_cli._kernels`, `voxelize_cli._meshing`,
`voxelize_cli._parsers`).

The calls are recorded from real conversions of the samples (every mode, mesher and colour source), then
replayed with arguments broken at random: values set to NaN, infinities, int64's extremes, -1 and huge
numbers, arrays cut short, grown, flattened, made non-contiguous or of another dtype, tuples of a frame
pushed to their limits. A kernel may return or raise an Exception; anything else (a crash, a sanitizer's
report) is a finding. The case about to run is written to --log first, so a crash names its kernel and seed.

    python tests/fuzz/fuzz_kernels.py --seconds 60 [--seed N] [--log FILE]

Memory: the process caps its address space (--memory-gib, not under AddressSanitizer, which needs the room),
so that a size a kernel should have refused fails as a MemoryError rather than the machine's memory.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
#: conversions whose kernel calls are the corpus
RUNS = [("crate.obj", {"resolution": 8}), ("crate.obj", {"resolution": 8, "mode": "solid"}),
        ("crate.obj", {"resolution": 8, "mode": "shader"}), ("crate.obj", {"resolution": 8, "watertight": True}),
        ("crate.obj", {"resolution": 8, "mesh": "culled", "color_source": "all"}),
        ("crate.obj", {"resolution": 8, "mesh": "cubes", "color_mode": "dominant"}),
        ("globe.glb", {"resolution": 10}), ("globe.glb", {"resolution": 10, "mode": "solid", "quantize": True})]
CALLS_PER_KERNEL = 4


def record() -> list[tuple[str, str, tuple]]:
    """(module, kernel, args) of the first calls of each kernel in `RUNS`, the arrays copied."""
    from voxelize_cli import _kernels, _meshing, _parsers, convert

    calls: list[tuple[str, str, tuple]] = []
    counts: dict[str, int] = {}
    originals = {}
    for module in (_kernels, _meshing, _parsers):
        for name in dir(module):
            func = getattr(module, name)
            if name.startswith("_") or not callable(func):
                continue
            originals[(module, name)] = func

            def wrapper(*args, _func=func, _name=f"{module.__name__.rsplit('.', 1)[1]}.{name}"):
                if counts.get(_name, 0) < CALLS_PER_KERNEL:
                    counts[_name] = counts.get(_name, 0) + 1
                    calls.append((*_name.split("."), tuple(_copy(a) for a in args)))
                return _func(*args)

            setattr(module, name, wrapper)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for sample, options in RUNS:
                convert(ROOT / "samples" / sample, Path(tmp) / "out.glb", **options)
            plain = Path(tmp) / "plain.obj"  # no texture: the plain accumulation
            plain.write_text("v 0 0 0\nv 3 0 0\nv 0 3 0\nv 0 0 3\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
            convert(plain, Path(tmp) / "out.glb", resolution=6, mode="solid")
            for module, name, args in _direct_calls():  # kernels these conversions do not reach
                getattr(module, name)(*args)
    finally:
        for (module, name), func in originals.items():
            setattr(module, name, func)
    return calls


def _direct_calls() -> list[tuple[object, str, tuple]]:
    """Valid calls of the kernels that the small conversions do not make (sizes they take only when large)."""
    from voxelize_cli import _kernels, _meshing, _parsers

    keys = np.array([9, 3, 3, 7, 0, 9, 2], np.int64)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]], np.int64)
    grid = np.zeros(4 * 4 * 4, np.uint8)
    grid[21] = 1
    tri = np.arange(3 * 30, dtype=np.uint32).reshape(-1, 3) % 40
    # the meshers' and the weld's threaded paths, which real runs take only for large models: a grain of 1
    cells = np.array([(x, y, z) for x in range(4) for y in range(3) for z in range(3) if (x + y + z) % 5], np.int64)
    colors = (np.arange(len(cells)) % 3).astype(np.uint32)
    corners = (np.arange(4 * 24 * 3, dtype=np.uint32) % 7).reshape(-1, 3)
    return [(_kernels, "sort_keys", (keys, np.empty_like(keys))), (_kernels, "drop_repeats", (np.sort(keys),)),
            (_kernels, "sort_keys", (keys, np.empty_like(keys), 3, 2)),
            (_kernels, "order_keys", (keys, np.empty_like(keys))), (_kernels, "order_keys", (keys, np.empty_like(keys), 3, 1)),
            (_kernels, "rank_keys", (keys, *(np.empty_like(keys) for _ in range(3)), 4, 1)),
            (_kernels, "unpack_keys", (np.sort(keys), (0, 0, 0), (2, 2, 3), np.empty((7, 3), np.int64), 3, 1)),
            (_kernels, "edge_sums", (faces,)), (_kernels, "flood_outside", (grid, (4, 4, 4))),
            (_meshing, "cut_pieces", (tri, 40, 12)), (_meshing, "block_faces", (cells, colors, True, 0.5, 3, 1)),
            (_meshing, "watertight_faces", (cells, 3, 1)),
            (_meshing, "number_rows", (corners, np.empty(len(corners), np.uint32), 3, 1)),
            (_meshing, "weld_quads", (corners, np.arange(24, dtype=np.uint32) % 2, np.zeros(0, np.int64), 3, 1)),
            (_meshing, "weld_quads", (corners, np.zeros(24, np.uint32), np.arange(23, -1, -1), 5, 2)),
            (_parsers, "format_rows", (np.linspace(-1e300, 1e300, 60).reshape(-1, 3), "v %.17g %.9f %.0g", 3)),
            (_parsers, "format_rows", (np.arange(60).reshape(-1, 2), "f %d/%d", 2)),
            (_kernels, "fixed_mmap_threshold", (1 << 20,))]  # what the command sets


def _copy(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    return value


def _extremes(dtype: np.dtype, rng: random.Random):
    if dtype.kind == "f":
        return rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e30, -1e-310, 0.0, 2.0**63])
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        return rng.choice([info.min, info.max, 0, 1, info.max // 2, info.min // 2 if info.min else 0,
                           -1 if info.min else info.max, 2**31 if info.max > 2**31 else info.max])
    if dtype.kind == "b":
        return rng.choice([True, False])
    return 0


def mutate_array(a: np.ndarray, rng: random.Random) -> np.ndarray:
    kind = rng.randrange(8)
    if kind <= 2 and a.size:  # some values to extremes
        out = a.copy()
        flat = out.reshape(-1)
        for _ in range(rng.randint(1, 4)):
            flat[rng.randrange(flat.size)] = _extremes(a.dtype, rng)
        return out
    if kind == 3:  # cut short or grown
        rows = rng.choice([0, 1, max(0, len(a) - 1), len(a) + 1, 2 * len(a) + 3])
        shape = (rows, *a.shape[1:])
        return np.resize(a, shape) if a.size else np.zeros(shape, a.dtype)
    if kind == 4:  # another shape
        return a.reshape(-1).copy() if a.ndim > 1 else a.reshape(-1, 1).copy()
    if kind == 5 and a.ndim >= 1 and len(a) > 1:  # not contiguous
        return a[::2]
    if kind == 6:  # another dtype
        return a.astype(rng.choice([np.float32, np.float64, np.int32, np.int64, np.uint8, np.uint32]))
    return np.zeros((0, *a.shape[1:]), a.dtype)


def mutate_value(value, rng: random.Random):
    if isinstance(value, np.ndarray):
        return mutate_array(value, rng)
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return rng.choice([-1, 0, 2**31, 2**62, 2**63 - 1, -2**63, value + 1, value * 1000003])
    if isinstance(value, float):
        return rng.choice([float("nan"), float("inf"), -float("inf"), 0.0, -1.0, 1e308, 5e-324])
    if isinstance(value, tuple) and value:
        items = list(value)
        i = rng.randrange(len(items))
        items[i] = mutate_value(items[i], rng)
        return tuple(items)
    if isinstance(value, bytes):
        return value[:rng.randrange(len(value) + 1)]
    return value


def case(calls, rng: random.Random):
    module, name, args = rng.choice(calls)
    args = list(_copy(args))
    for _ in range(rng.randint(1, 3)):
        if args:
            i = rng.randrange(len(args))
            args[i] = mutate_value(args[i], rng)
    return module, name, args


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--log", type=Path, default=None, help="each case is written here before it runs")
    parser.add_argument("--memory-gib", type=float, default=8.0)
    parser.add_argument("--show", type=int, default=None, help="print the arguments of the case of this seed")
    parser.add_argument("--run", type=int, default=None, help="run the case of this seed alone (under gdb, say)")
    args = parser.parse_args()
    if "asan" not in os.environ.get("LD_PRELOAD", ""):
        import resource

        cap = int(args.memory_gib * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    sys.path.insert(0, str(ROOT))
    from voxelize_cli import _kernels, _meshing, _parsers

    modules = {"_kernels": _kernels, "_meshing": _meshing, "_parsers": _parsers}
    calls = record()
    if args.show is not None:
        module, name, call_args = case(calls, random.Random(args.show))
        print(f"{module}.{name}(")
        for a in call_args:
            print("   ", f"array {a.dtype} {a.shape} contiguous={a.flags.c_contiguous}: {np.array2string(a.reshape(-1)[:12])}"
                  if isinstance(a, np.ndarray) else repr(a)[:300])
        print(")")
        return 0
    if args.run is not None:
        module, name, call_args = case(calls, random.Random(args.run))
        getattr(modules[module], name)(*call_args)
        return 0
    kernels = sorted({f"{m}.{n}" for m, n, _ in calls})
    rng = random.Random(args.seed)
    deadline, count, raised = time.monotonic() + args.seconds, 0, 0
    log = open(args.log, "w") if args.log else None
    while time.monotonic() < deadline:
        seed = rng.randrange(2**32)
        module, name, call_args = case(calls, random.Random(seed))
        if log:
            log.write(f"{module}.{name} seed {seed}\n")
            log.flush()
        try:
            getattr(modules[module], name)(*call_args)
        except Exception:  # noqa: BLE001 - refusing is what a kernel should do
            raised += 1
        count += 1
    print(f"{count} calls of {len(kernels)} kernels ({', '.join(kernels)}), {raised} refused, no crash")
    return 0


if __name__ == "__main__":
    sys.exit(main())
