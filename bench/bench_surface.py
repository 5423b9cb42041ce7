"""Surface-mode benchmark: voxelize against trimesh's voxelizer, end to end, in the same run.

Run:  python bench/bench_surface.py [--resolutions 64 128 256] [--timeout 900]

For each input and resolution it times, each in a fresh process (so peak memory is that run's own):
- voxelize: ``convert(input, out.glb, mode="surface", resolution=N)`` (load -> voxels -> GLB);
- trimesh:  ``trimesh.load`` -> ``voxel.creation.voxelize(mesh, pitch)`` -> ``as_boxes()`` -> GLB export,
  with the same pitch (longest side / N);
and prints a Markdown table with the ratio. Inputs: a generated UV sphere of about one million
triangles, and the largest models in ../shared/models when that folder is there.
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
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"seconds": seconds, "peak_mib": peak, "blocks": blocks}))
"""


def sphere(path: Path) -> Path:
    import trimesh

    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[500, 500])  # 996,000 triangles
    mesh.export(path)
    return path


def run(tool: str, path: Path, res: int, out: Path, timeout: float) -> dict | None:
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
    parser.add_argument("--skip-peer", action="store_true", help="time voxelize only")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inputs = [("uv sphere, 996,000 triangles (generated)", sphere(tmp / "sphere.ply"))]
        for name, rel in (("Stanford dragon, 871,414 triangles", "stanford_dragon/dragon_vrip_binary.ply"),
                          ("Stanford bunny, 69,451 triangles", "stanford_bunny/stanford-bunny.obj")):
            if (MODELS / rel).is_file():
                inputs.append((name, MODELS / rel))
        print("| input | resolution | voxelize (time, peak memory, blocks) | trimesh (time, peak memory, voxels) | speed-up |")
        print("| --- | --- | --- | --- | --- |")
        for name, path in inputs:
            for res in args.resolutions:
                ours = run("voxelize", path, res, tmp / "ours.glb", args.timeout)
                peer = {"error": "skipped"} if args.skip_peer else run("trimesh", path, res, tmp / "peer.glb", args.timeout)
                ratio = ""
                if "seconds" in ours and "seconds" in peer:
                    ratio = f"{peer['seconds'] / ours['seconds']:.1f}x"
                elif "seconds" in ours and "timeout" in peer:
                    ratio = f"> {peer['timeout'] / ours['seconds']:.0f}x"
                print(f"| {name} | {res} | {cell(ours)} | {cell(peer)} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
