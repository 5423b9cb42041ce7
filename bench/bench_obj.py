"""OBJ benchmark: `voxelize input.obj` whole process against trimesh and Open3D, in the same run.

Run:  python bench/bench_obj.py [--repeat 3] [--tools voxelize trimesh open3d] [--open3d-python VENV/bin/python]

Inputs, all OBJ (what users hand us): the Stanford dragon (871,414 triangles, exported by trimesh from
../shared/models/stanford_dragon without normals), a generated 1,310,720-triangle icosphere, Spot
(textured, 5,856 triangles) and the spider (5 textures, 1,368 triangles) from ../shared/models.

Every run is a fresh process, timed from start to exit, with its own peak memory (wait4); the tools
take turns in each repeat (so a load spike hits them alike) and the median of --repeat is shown:
- voxelize: the installed console script, ``voxelize IN -o OUT.glb --resolution N -q --force``
  (default options: surface mode, greedy mesh, colours);
- trimesh: ``trimesh.load`` -> ``voxel.creation.voxelize(mesh, pitch)`` -> ``as_boxes()`` -> GLB, with the same
  pitch (longest side / N); its ``trimesh.load`` alone is reported too: the yardstick of issue 12
  (cuda_voxelizer's CPU path took 0.34x and obj2voxel 0.47x of it on this machine type);
- Open3D: ``io.read_triangle_mesh`` -> ``geometry.VoxelGrid.create_from_triangle_mesh(mesh, pitch)`` ->
  ``io.write_voxel_grid`` (.ply), when open3d (or open3d-cpu) is installed.
Then one more voxelize run in-process prints where its time goes (import, reading, voxelizing,
meshing, writing).

Run it with the Python of an install like a user's (a venv with ``pip install .``): an editable install
(``pip install -e .``, what ``make test`` makes) pays its import finder on every start, 15 ms here, a
twentieth of Spot's run; the benchmark says so when it meets one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT.parent / "shared" / "models"

MAKE_INPUTS = r"""
import sys, trimesh
from pathlib import Path
out, dragon = Path(sys.argv[1]), Path(sys.argv[2])
def export(mesh, name):
    text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False, include_texture=False)
    (out / name).write_text(text)
if dragon.exists():
    export(trimesh.load(dragon, process=False), "dragon.obj")
export(trimesh.creation.icosphere(subdivisions=8), "icosphere.obj")
"""

TRIMESH = r"""
import json, sys, time
start = time.perf_counter()
import numpy as np, trimesh
path, res, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
mesh = trimesh.load(path, process=False, force="mesh")
loaded = time.perf_counter()
pitch = float(np.ptp(mesh.vertices, axis=0).max()) / res
grid = trimesh.voxel.creation.voxelize(mesh, pitch)
grid.as_boxes().export(out)
print(json.dumps({"load_seconds": loaded - start, "blocks": int(grid.filled_count)}))
"""

OPEN3D = r"""
import json, sys
import numpy as np, open3d as o3d
path, res, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
mesh = o3d.io.read_triangle_mesh(path)
pitch = float(np.ptp(np.asarray(mesh.vertices), axis=0).max()) / res
grid = o3d.geometry.VoxelGrid.create_from_triangle_mesh(mesh, voxel_size=pitch)
o3d.io.write_voxel_grid(out, grid)
print(json.dumps({"blocks": len(grid.get_voxels())}))
"""

STAGES = r"""
import json, os, sys, time
start = time.perf_counter()
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")  # as the command sets it (cli.main), before numpy loads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from voxelize_cli.api import convert
marks = [("import", start)]
report = convert(sys.argv[1], sys.argv[3], resolution=int(sys.argv[2]),
                 on_stage=lambda name: marks.append((name, time.perf_counter())))
marks.append(("end", time.perf_counter()))
print(json.dumps({a: round(t2 - t1, 3) for (a, t1), (_, t2) in zip(marks, marks[1:])}))
"""


def run_timed(argv: list[str], timeout: float, allow_refusal: bool = False, cwd: Path | None = None) -> dict:
    """Run argv; wall seconds, and from wait4 the child's peak RSS and CPU seconds (Linux adds the CPU of the
    descendants it waited for: ``voxelize --jobs``' workers, ``xargs``' commands); its last JSON line, if any.
    With `allow_refusal`, exit 1 with a --max-blocks refusal is timed too (its line under "refused")."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=err, cwd=cwd)
        deadline = start + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                os.wait4(proc.pid, 0)
                return {"error": f"over {timeout:.0f} s"}
            time.sleep(0.002)
        seconds = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0), err.seek(0)
        stdout, stderr = out.read().decode(errors="replace"), err.read().decode(errors="replace")
    last = (stderr.strip().splitlines() or ["failed"])[-1]
    refused = allow_refusal and proc.returncode == 1 and "--max-blocks" in last
    if proc.returncode != 0 and not refused:
        return {"error": last[:200]}
    result = {"seconds": seconds, "peak_mib": usage.ru_maxrss / 1024, "cpu_seconds": usage.ru_utime + usage.ru_stime}
    if refused:
        result["refused"] = last[:300]
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if lines:
        result.update(json.loads(lines[-1]))
    return result


def warn_if_editable() -> None:
    """Say so when this Python runs voxelize from a source tree (an editable install) rather than an install."""
    found = subprocess.run([sys.executable, "-c", "import voxelize_cli; print(voxelize_cli.__file__)"],
                           capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout.strip()
    installed = Path(sys.executable).parent.parent
    if found and installed not in Path(found).parents and "site-packages" not in found:
        print(f"note: voxelize_cli comes from {Path(found).parent} (an editable install?): each start pays its "
              "import finder; for the figures users get, run this with the Python of a venv made with "
              "`pip install .`\n", file=sys.stderr)


def has_module(python: str, name: str) -> bool:
    return subprocess.run([python, "-c", f"import {name}"], capture_output=True).returncode == 0


def cell(runs: list[dict], key: str = "seconds") -> str:
    ok = [r for r in runs if key in r]
    if not ok:
        return runs[0].get("error", "n/a") if runs else "not run"
    median = statistics.median(r[key] for r in ok)
    peak = statistics.median(r["peak_mib"] for r in ok)
    blocks = ok[0].get("blocks")
    return f"{median:.2f} s, {peak:.0f} MiB" + (f", {blocks:,} blocks" if blocks else "")


def median(runs: list[dict], key: str) -> float | None:
    values = [r[key] for r in runs if key in r]
    return statistics.median(values) if values else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--timeout", type=float, default=600)
    parser.add_argument("--tools", nargs="+", default=["voxelize", "trimesh", "open3d"])
    parser.add_argument("--open3d-python", default=sys.executable,
                        help="the Python that has open3d (it pulls in dash, pandas, ...: a venv of its own keeps them "
                             "out of voxelize's environment)")
    args = parser.parse_args()
    warn_if_editable()
    script = Path(sys.executable).parent / "voxelize"
    voxelize = [str(script)] if script.exists() else [shutil.which("voxelize") or "voxelize"]
    tools = [t for t in args.tools if t != "open3d" or has_module(args.open3d_python, "open3d")]
    if "open3d" in args.tools and "open3d" not in tools:
        print("open3d is not installed (pip install open3d-cpu): its column is left out\n", file=sys.stderr)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        subprocess.run([sys.executable, "-c", MAKE_INPUTS, tmp, MODELS / "stanford_dragon" / "dragon_vrip_binary.ply"],
                       check=True)
        rows = [("Stanford dragon, 871,414 triangles", tmp / "dragon.obj", 256),
                ("Stanford dragon, 871,414 triangles", tmp / "dragon.obj", 512),
                ("icosphere, 1,310,720 triangles (generated)", tmp / "icosphere.obj", 256),
                ("Spot, 5,856 triangles, textured", MODELS / "spot" / "spot.obj", 128),
                ("spider, 1,368 triangles, 5 textures", MODELS / "spider" / "spider.obj", 128)]
        rows = [r for r in rows if r[1].exists()]
        commands = {
            "voxelize": lambda path, res: [*voxelize, str(path), "-o", str(tmp / "out.glb"), "--resolution", str(res),
                                           "-q", "--force"],
            "trimesh": lambda path, res: [sys.executable, "-c", TRIMESH, str(path), str(res), str(tmp / "t.glb")],
            "open3d": lambda path, res: [args.open3d_python, "-c", OPEN3D, str(path), str(res), str(tmp / "o.ply")],
        }
        print("| input (OBJ) | resolution | " + " | ".join(tools) + " | trimesh.load alone | voxelize / trimesh.load "
              "| trimesh / voxelize | Open3D / voxelize |")
        print("| --- | --- | " + " | ".join("---" for _ in tools) + " | --- | --- | --- | --- |")
        stages = []
        for label, path, res in rows:
            runs: dict[str, list[dict]] = {t: [] for t in tools}
            for _ in range(args.repeat):
                for tool in tools:
                    runs[tool].append(run_timed(commands[tool](path, res), args.timeout))
            ours = median(runs.get("voxelize", []), "seconds")
            load = median(runs.get("trimesh", []), "load_seconds")
            theirs = median(runs.get("trimesh", []), "seconds")
            o3d = median(runs.get("open3d", []), "seconds")

            def ratio(a, b):
                return f"{a / b:.2f}x" if a and b else ""

            print(f"| {label} | {res} | " + " | ".join(cell(runs[t]) for t in tools) +
                  f" | {f'{load:.2f} s' if load else ''} | {ratio(ours, load)} | {ratio(theirs, ours)} | "
                  f"{ratio(o3d, ours)} |", flush=True)
            stage = run_timed([sys.executable, "-c", STAGES, str(path), str(res), str(tmp / "s.glb")], args.timeout)
            stages.append((label, res, stage))
        floor = [run_timed([sys.executable, "-c", "pass"], 60) for _ in range(5)]
        print(f"\nThe interpreter alone (`python -c pass`, median of 5): {median(floor, 'seconds'):.2f} s, part of "
              "every row above (voxelize's and the peers' alike).")
        print("\nWhere voxelize's time goes (one in-process run; seconds):\n")
        print("| input | resolution | import | reading | voxelizing | meshing | writing |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for label, res, stage in stages:
            print(f"| {label} | {res} | " + " | ".join(str(stage.get(k, "")) for k in
                                                     ("import", "reading", "voxelizing", "meshing", "writing")) + " |")


if __name__ == "__main__":
    sys.exit(main())
