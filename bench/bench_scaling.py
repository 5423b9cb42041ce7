"""Where a conversion's time goes at 1 and 2 threads, stage by stage, and how much of it runs on one thread.

Run:  python bench/bench_scaling.py [--repeat 3] [--threads 1 2] [--models dragon1024 spot512 ...]

Each run is a fresh process (``VOXELIZE_THREADS`` set before the import) that converts one model in-process
with every compiled kernel and every stage function below wrapped by a timer: for each call made on the main
thread it takes the wall time and the process's CPU time (all threads: ``time.process_time``), and keeps
each function's *exclusive* share (its callees' wrapped time taken off), so the rows add up to the run. A
kernel that a pool runs on worker threads is not timed there: its time falls to the function that waits for
the pool, which is what the main thread is doing then.

The serial time of a row is measured in the two-thread run: over W seconds of wall time and C seconds of CPU,
the time in which only one thread worked is S = 2W - C (when both work, CPU runs at twice the wall). The
**serial fraction** is the sum of S over the rows, divided by the one-thread run's wall time: by Amdahl's law
a run with serial fraction f is at most 1 / (f + (1 - f) / n) times faster on n threads. The table also shows
each row's one-thread time and its speed-up at two threads (W1 / W2), and the whole process (interpreter
start and imports included, timed from outside) apart from the conversion.

Inputs: the Stanford dragon as OBJ (exported by trimesh from ../shared/models, as bench_obj.py does), Spot
(textured) and the spider, at the resolutions named by --models (``dragon1024``, ``spot512``, ...).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_obj import MAKE_INPUTS, MODELS, run_timed  # noqa: E402

#: the Python functions timed, by module: the stages of a conversion and the places that wait for thread pools
STAGE_FUNCTIONS = {
    "voxelize_cli.io": ["read_model", "save"],
    "voxelize_cli.io.obj": ["read_obj", "_assemble"],
    "voxelize_cli.io.textures": ["load_textures"],
    "voxelize_cli.voxelizers.surface": ["surface_geometry", "surface_pieces", "surface_cells", "_in_parallel",
                                        "surface_colors", "estimated_blocks"],
    "voxelize_cli.voxelizers.block_colors": ["block_colors", "_average_colors", "shade_table", "uniform_color"],
    "voxelize_cli.voxelizers.visibility": ["exposed_faces", "visible_pieces"],
    "voxelize_cli.voxelizers.kernels": ["join_hits", "rank_keys", "in_block_ranges"],
    "voxelize_cli.voxelizers.grid": ["distinct", "unpack_keys", "used_points", "check_block_size"],
    "voxelize_cli.voxelizers.solid": ["voxelize_solid"],
    "voxelize_cli.api": ["voxelize", "build_mesh", "output_metadata"],
    "voxelize_cli.meshing.exposed": ["block_quads", "_mesh_quads", "mesh_watertight"],
    "voxelize_cli.meshing.cubes": ["mesh_cubes"],
    "voxelize_cli.io.gltf.layout": ["layout", "_welded_quads", "_cut", "_slab_order", "split_by_color"],
    "voxelize_cli.io.gltf.write": ["_document", "_in_parallel", "write_glb", "write_gltf"],
    "voxelize_cli.io.atomic": ["write_files_atomically"],
}
COMPILED = ("voxelize_cli._kernels", "voxelize_cli._meshing", "voxelize_cli._parsers")
#: rows shown as one: a kernel, and the function that waits for the pool that runs it on several threads
GROUPS = {"_kernels.surface_hits": "surface pass (_kernels.surface_hits in surface._in_parallel)",
          "voxelizers.surface._in_parallel": "surface pass (_kernels.surface_hits in surface._in_parallel)",
          "_kernels.piece_visibility": "visibility and texture sums (in kernels.in_block_ranges)",
          "_kernels.accumulate_textured": "visibility and texture sums (in kernels.in_block_ranges)",
          "voxelizers.kernels.in_block_ranges": "visibility and texture sums (in kernels.in_block_ranges)"}

CHILD = r"""
import importlib.abc, importlib.machinery, json, os, sys, threading, time
entered = time.perf_counter(), time.process_time()
stage_functions, compiled, record, argv = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3], sys.argv[4:]
totals, stack, main = {}, [[0.0, 0.0]], threading.main_thread()

def timed(name, function):
    def wrapper(*a, **k):
        if threading.current_thread() is not main:
            return function(*a, **k)
        stack.append([0.0, 0.0])  # the wrapped callees' wall and CPU
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            return function(*a, **k)
        finally:
            w, c = time.perf_counter() - w0, time.process_time() - c0
            inner_w, inner_c = stack.pop()
            row = totals.setdefault(name, [0.0, 0.0, 0])
            row[0] += w - inner_w; row[1] += c - inner_c; row[2] += 1
            stack[-1][0] += w; stack[-1][1] += c
    return wrapper

def wrap(module):
    short = module.__name__.replace("voxelize_cli.", "")
    if module.__name__ in compiled:
        names = [n for n in dir(module) if not n.startswith("_") and callable(getattr(module, n))]
    else:
        names = [n for n in stage_functions.get(module.__name__, ()) if hasattr(module, n)]
    for name in names:
        setattr(module, name, timed(short + "." + name, getattr(module, name)))

class Wrapping(importlib.abc.MetaPathFinder):
    # wraps a module's functions once it has run, before any other module takes them by name
    def find_spec(self, fullname, path, target=None):
        if fullname not in stage_functions and fullname not in compiled:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None:
            return None
        run = spec.loader.exec_module
        def exec_module(module):
            run(module)
            wrap(module)
        spec.loader.exec_module = exec_module
        return spec

sys.meta_path.insert(0, Wrapping())
from voxelize_cli.entry import main as voxelize
code = voxelize(argv)
inside = time.perf_counter() - entered[0]
timed_w, timed_c = stack[0]
totals["the rest (imports, click, Python between stages)"] = [inside - timed_w, time.process_time() - entered[1] - timed_c, 1]
with open(record, "w") as handle:
    json.dump({"rows": totals, "inside": inside, "code": code}, handle)
sys.stdout.flush(), sys.stderr.flush()
os._exit(code)  # as the console script ends (entry._exit_now): no teardown of every module
"""

#: name -> (model, resolution, more voxelize arguments)
RUNS = {
    "dragon256": ("dragon.obj", 256, []),
    "dragon1024": ("dragon.obj", 1024, []),
    "dragon1024-culled": ("dragon.obj", 1024, ["--mesh", "culled"]),
    "dragon1024-watertight": ("dragon.obj", 1024, ["--watertight"]),
    "dragon1024-ply": ("dragon.obj", 1024, ["--format", "ply"]),
    "dragon1024-obj": ("dragon.obj", 1024, ["--format", "obj"]),
    "dragon512-3mf": ("dragon.obj", 512, ["--format", "3mf"]),
    "spot512-stl": ("spot", 512, ["--format", "stl"]),
    "dragon1024-vox": ("dragon.obj", 1024, ["--format", "vox"]),
    "dragon1024-npz": ("dragon.obj", 1024, ["--format", "npz"]),
    "dragon1024-solid": ("dragon.obj", 1024, ["--mode", "solid"]),
    "spot128": ("spot", 128, []),
    "spot512": ("spot", 512, []),
    "spot512-no-texture": ("spot", 512, ["--no-texture"]),
    "spot512-solid": ("spot", 512, ["--mode", "solid"]),
    "spot512-shader": ("spot", 512, ["--mode", "shader"]),
    "spider128": ("spider", 128, []),
    "spider512": ("spider", 512, []),
}


def model_path(name: str, inputs: Path) -> Path:
    if name in ("spot", "spider"):
        return MODELS / name / f"{name}.obj"
    return inputs / name


def one_run(path: Path, resolution: int, extra: list[str], threads: int, out: Path, timeout: float) -> dict:
    """One fresh process converting `path` with the command's own entry, its stages timed (`CHILD`)."""
    if "--format" in extra:  # the output's extension is the format's
        out = out.with_suffix("." + extra[extra.index("--format") + 1])
    record = out.with_suffix(".json")
    argv = [sys.executable, "-c", CHILD, json.dumps(STAGE_FUNCTIONS), json.dumps(COMPILED), str(record),
            str(path), "-o", str(out), "--resolution", str(resolution), "--force", "-q", *extra]
    saved = os.environ.get("VOXELIZE_THREADS")
    os.environ["VOXELIZE_THREADS"] = str(threads)  # run_timed's child takes this process's environment
    try:
        result = run_timed(argv, timeout)
    finally:
        os.environ.pop("VOXELIZE_THREADS") if saved is None else os.environ.__setitem__("VOXELIZE_THREADS", saved)
    if "error" in result:
        raise SystemExit(f"{path} at {resolution}, {threads} threads: {result['error']}")
    inside = json.loads(record.read_text())
    rows: dict = {}
    for name, (wall, cpu, calls) in inside["rows"].items():
        row = rows.setdefault(GROUPS.get(name, name), [0.0, 0.0, 0])
        row[0] += wall
        row[1] += cpu
        row[2] += calls
    rows["interpreter start"] = [result["seconds"] - inside["inside"], None, 1]
    return {"rows": rows, "seconds": result["seconds"], "cpu": result["cpu_seconds"], "peak": result["peak_mib"]}


def medians(runs: list[dict]) -> dict:
    names = {name for run in runs for name in run["rows"]}
    rows = {}
    for name in names:
        cells = [run["rows"].get(name, [0.0, 0.0, 0]) for run in runs]
        rows[name] = [statistics.median(c[0] for c in cells),
                      None if cells[0][1] is None else statistics.median(c[1] for c in cells), cells[0][2]]
    return {"rows": rows, **{k: statistics.median(r[k] for r in runs) for k in ("seconds", "cpu", "peak")}}


def table(label: str, one: dict, two: dict, show: float) -> str:
    """The markdown table of one model: rows taking at least `show` of the one-thread run, the rest summed."""
    total1 = one["seconds"]
    lines = [f"### {label}", "",
             f"Whole process: 1 thread {one['seconds']:.3f} s ({one['cpu']:.2f} CPU s, {one['peak']:.0f} MiB), "
             f"2 threads {two['seconds']:.3f} s ({two['cpu']:.2f} CPU s, {two['peak']:.0f} MiB): "
             f"{one['seconds'] / two['seconds']:.2f}x", "",
             "| stage | calls | 1 thread wall s | 2 threads wall s | 2 threads CPU s | speed-up | serial s | serial % |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    serial_total, rest = 0.0, [0.0, 0.0, 0.0, 0.0]
    order = sorted(one["rows"], key=lambda n: -one["rows"][n][0])
    for name in order:
        w1, _, calls = one["rows"][name]
        w2, c2, _ = two["rows"].get(name, [0.0, 0.0, 0])
        serial = w2 if c2 is None else min(max(2 * w2 - c2, 0.0), w2)
        serial_total += serial
        if max(w1, w2) < show * total1:
            rest = [rest[0] + w1, rest[1] + w2, rest[2] + (c2 or w2), rest[3] + serial]
            continue
        cpu = "" if c2 is None else f"{c2:.3f}"
        # a kernel that the pool runs at two threads is timed in the row of the function that waits for it
        speed = f"{w1 / w2:.2f}x" if w2 else "on a pool"
        lines.append(f"| {name} | {calls} | {w1:.3f} | {w2:.3f} | {cpu} | {speed} | {serial:.3f} | "
                     f"{100 * serial / total1:.1f} |")
    lines.append(f"| (rows under {100 * show:.0f}% each) | | {rest[0]:.3f} | {rest[1]:.3f} | {rest[2]:.3f} | | "
                 f"{rest[3]:.3f} | {100 * rest[3] / total1:.1f} |")
    lines += ["", f"**Serial fraction {100 * serial_total / total1:.1f}%** of the one-thread run "
              f"({serial_total:.3f} of {total1:.3f} s).", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--models", nargs="+", default=["dragon1024", "spot512"], choices=sorted(RUNS))
    parser.add_argument("--show", type=float, default=0.01, help="rows under this share of the run are summed")
    parser.add_argument("--timeout", type=float, default=600)
    parser.add_argument("--json", type=Path, help="also write the medians here")
    args = parser.parse_args()
    out_json = {}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        if any(RUNS[m][0] == "dragon.obj" for m in args.models):
            subprocess.run([sys.executable, "-c", MAKE_INPUTS, tmp, MODELS / "stanford_dragon" / "dragon_vrip_binary.ply"],
                           check=True)
        for name in args.models:
            model, resolution, extra = RUNS[name]
            path = model_path(model, tmp)
            if not path.exists():
                print(f"{path} is missing: {name} skipped", file=sys.stderr)
                continue
            runs: dict[int, list] = {1: [], 2: []}
            for _ in range(args.repeat):
                for threads in (1, 2):  # taking turns, so a load spike hits both alike
                    runs[threads].append(one_run(path, resolution, extra, threads, tmp / "out.glb", args.timeout))
            one, two = medians(runs[1]), medians(runs[2])
            out_json[name] = {"1": one, "2": two}
            print(table(f"{name}: {Path(model).name} at {resolution} {' '.join(extra)}".rstrip(), one, two, args.show),
                  flush=True)
    if args.json:
        args.json.write_text(json.dumps(out_json, indent=1))


if __name__ == "__main__":
    started = time.perf_counter()
    main()
    print(f"({time.perf_counter() - started:.0f} s)", file=sys.stderr)
