"""Surface-mode benchmark: voxelize against trimesh's voxelizer, end to end, in the same run.

Run:  python bench/bench_surface.py [--resolutions 64 128 256] [--repeat 3] [--timeout 900]

For each input and resolution it times, each in a fresh process (so peak memory is that run's own),
the median of --repeat runs:
- voxelize: ``convert(input, out.glb, mode="surface", resolution=N)`` (load -> voxels -> GLB);
- trimesh:  ``trimesh.load`` -> ``voxel.creation.voxelize(mesh, pitch)`` -> ``as_boxes()`` -> GLB export,
  with the same pitch (longest side / N);
and prints a Markdown table with the ratio. Inputs: a generated UV sphere of about one million
triangles, and the largest models in ../shared/models when that folder is there. Last, voxelize
alone at --large (1024) on the sphere: the cost must follow triangles + blocks, not the volume.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT.parent / "shared" / "models"

CHILD = r"""
import json, resource, sys, time
tool, path, res, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
start = time.perf_counter()
if tool == "voxelize":
    from voxelize_cli import convert
    report = convert(path, out, mode="surface", resolution=res)
    blocks = report.blocks
else:
    import numpy as np, trimesh
    mesh = trimesh.load(path, process=False, force="mesh")
    pitch = float(np.ptp(mesh.vertices, axis=0).max()) / res
    grid = trimesh.voxel.creation.voxelize(mesh, pitch)
    boxes = grid.as_boxes()
    boxes.export(out)
    blocks = int(grid.filled_count)
seconds = time.perf_counter() - start
try:  # VmHWM: a child's ru_maxrss may start at its parent's peak
    peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")) / 1024
except OSError:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"seconds": seconds, "peak_mib": peak, "blocks": blocks}))
"""


SPHERE = r"""
import sys
import numpy as np
import trimesh
mesh = trimesh.creation.uv_sphere(radius=1.0, count=[500, 500])
if sys.argv[2] == "colored":  # a colour per vertex from its position: every block's colour is a mix
    rgb = ((mesh.vertices + 1) * 127.5).clip(0, 255).astype(np.uint8)
    mesh.visual.vertex_colors = np.column_stack([rgb, np.full(len(rgb), 255, np.uint8)])
mesh.export(sys.argv[1])
"""


def sphere(path: Path, colored: bool = False) -> Path:
    """A UV sphere of 996,000 triangles as binary PLY; `colored` gives it smoothly varying vertex colours.

    Made in a child process: Linux carries a parent's peak memory into the children it starts, so
    this process stays small to keep the children's peaks their own.
    """
    subprocess.run([sys.executable, "-c", SPHERE, str(path), "colored" if colored else "plain"], check=True)
    return path


def run(tool: str, path: Path, res: int, out: Path, timeout: float, repeat: int = 1) -> dict:
    """The run with the median time of `repeat` (stopping at the first failure)."""
    results = []
    for _ in range(repeat):
        results.append(run_once(tool, path, res, out, timeout))
        if "seconds" not in results[-1]:
            return results[-1]
    return sorted(results, key=lambda r: r["seconds"])[len(results) // 2]


def run_once(tool: str, path: Path, res: int, out: Path, timeout: float) -> dict:
    try:
        done = subprocess.run([sys.executable, "-c", CHILD, tool, str(path), str(res), str(out)],
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"timeout": timeout}
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def cell(r: dict) -> str:
    if "timeout" in r:
        return f"> {r['timeout']:.0f} s (timeout)"
    if "error" in r:
        return "error: " + r["error"][:60]
    return f"{r['seconds']:.2f} s, {r['peak_mib']:.0f} MiB, {r['blocks']:,} blocks"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--timeout", type=float, default=900)
    parser.add_argument("--repeat", type=int, default=3, help="runs per cell; the median is shown")
    parser.add_argument("--large", type=int, default=1024, help="voxelize-only resolution on the sphere (0: none)")
    parser.add_argument("--skip-peer", action="store_true", help="time voxelize only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inputs = [("uv sphere, 996,000 triangles (generated)", sphere(tmp / "sphere.ply")),
                  ("the same sphere with vertex colours", sphere(tmp / "colored.ply", colored=True))]
        for name, rel in (("Stanford dragon, 871,414 triangles", "stanford_dragon/dragon_vrip_binary.ply"),
                          ("Stanford bunny, 69,451 triangles", "stanford_bunny/stanford-bunny.obj")):
            if (MODELS / rel).is_file():
                inputs.append((name, MODELS / rel))
        print("| input | resolution | voxelize (time, peak memory, blocks) | trimesh (time, peak memory, voxels) | speed-up |")
        print("| --- | --- | --- | --- | --- |")
        for name, path in inputs:
            for res in args.resolutions:
                ours = run("voxelize", path, res, tmp / "ours.glb", args.timeout, args.repeat)
                peer = {"error": "skipped"} if args.skip_peer else \
                    run("trimesh", path, res, tmp / "peer.glb", args.timeout, args.repeat)
                ratio = ""
                if "seconds" in ours and "seconds" in peer:
                    ratio = f"{peer['seconds'] / ours['seconds']:.1f}x"
                elif "seconds" in ours and "timeout" in peer:
                    ratio = f"> {peer['timeout'] / ours['seconds']:.0f}x"
                print(f"| {name} | {res} | {cell(ours)} | {cell(peer)} | {ratio} |", flush=True)
        if args.large:
            name, path = inputs[0]
            ours = run("voxelize", path, args.large, tmp / "ours.glb", args.timeout)
            print(f"| {name} | {args.large} | {cell(ours)} | not run (too slow) | |", flush=True)


if __name__ == "__main__":
    main()
