"""Meshing benchmark: time and memory of each mesher on ~1M surface blocks; greedy vs culled on real models.

Run:  python bench/bench_meshing.py [--resolution 512] [--models-resolution 128] [--repeat 3]

Part 1 voxelizes a generated icosphere at --resolution (surface mode, colours in bands so that
greedy merging has colour borders to respect), saves the blocks, then meshes them with every
mesher, each in a fresh process: the median time of --repeat runs of the mesher alone, and its
peak memory above what the process held before meshing, next to the size of its output
(positions, normals, colours, indices). Part 2 voxelizes every loadable model in
../shared/models at --models-resolution and prints the triangles of culled and greedy meshes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT.parent / "shared" / "models"
MESHERS = ("cubes", "culled", "greedy", "watertight")

CHILD = r"""
import json, sys, time
import numpy as np


def status(field):  # kB from /proc/self/status (a child's ru_maxrss may start at its parent's peak)
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1])


from voxelize_cli.meshing import MESHERS, WATERTIGHT
from voxelize_cli.data import VoxelGrid
data = np.load(sys.argv[1])
blocks = VoxelGrid(cells=data["cells"], colors=data["colors"], block_size=float(data["s"]))
mesher = WATERTIGHT if sys.argv[2] == "watertight" else MESHERS[sys.argv[2]]
before = status("VmRSS")
start = time.perf_counter()
mesh = mesher(blocks)
seconds = time.perf_counter() - start
peak = status("VmHWM")
size = sum(a.nbytes for a in (mesh.positions, mesh.vertex_normals(), mesh.vertex_colors(), mesh.indices,
                              mesh.triangle_colors() if mesh.vertex_colors() is None else None) if a is not None)
print(json.dumps({"seconds": seconds, "extra_mib": (peak - before) / 1024, "output_mib": size / 2**20,
                  "triangles": len(mesh.indices)}))
"""


def sphere_blocks(path: Path, resolution: int) -> int:
    """Voxelize an icosphere (surface mode) with colour bands by height; save cells, colours, block size."""
    import trimesh

    from voxelize_cli.data import Material, SourceMesh
    from voxelize_cli.options import GridOptions
    from voxelize_cli.voxelizers.surface import voxelize_surface

    sphere = trimesh.creation.icosphere(subdivisions=7)  # 327,680 triangles
    bands = np.array([[1.0, 0.2, 0.1, 1], [0.1, 0.5, 1.0, 1], [0.9, 0.9, 0.2, 1], [0.2, 0.8, 0.3, 1]])
    band = np.floor((sphere.triangles_center[:, 2] + 1) * 4).clip(0, 7).astype(np.int32) % 4
    mesh = SourceMesh(vertices=sphere.vertices, faces=sphere.faces, uv=None, vertex_colors=None,
                      face_material=band, materials=tuple(Material(name=str(i), base_color=c) for i, c in enumerate(bands)))
    s = 2.0 / resolution
    blocks = voxelize_surface(mesh, GridOptions(block_size=s, color_mode="dominant"))
    np.savez(path, cells=blocks.cells, colors=blocks.colors, s=s)
    return len(blocks)


def mesh_once(path: Path, mesher: str) -> dict:
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), mesher], capture_output=True, text=True)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def model_paths() -> list[Path]:
    if not MODELS.is_dir():
        return []
    found = []
    for path in sorted(MODELS.rglob("*")):
        rel = path.relative_to(MODELS)
        if path.suffix.lower() in {".obj", ".gltf", ".glb", ".ply", ".stl"} and not rel.parts[0].startswith("broken"):
            found.append(path)
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--models-resolution", type=int, default=128)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "blocks.npz"
        k = sphere_blocks(data, args.resolution)
        print(f"Icosphere shell at resolution {args.resolution}: {k:,} surface blocks, 4 colour bands\n")
        print("| mesher | time (median) | triangles | output | peak memory while meshing, above the process before |")
        print("| --- | --- | --- | --- | --- |")
        for mesher in MESHERS:
            runs = [mesh_once(data, mesher) for _ in range(args.repeat)]
            if any("error" in r for r in runs):
                print(f"| {mesher} | error: {next(r for r in runs if 'error' in r)['error'][:80]} | | | |")
                continue
            r = sorted(runs, key=lambda r: r["seconds"])[len(runs) // 2]
            print(f"| {mesher} | {r['seconds']:.2f} s | {r['triangles']:,} | {r['output_mib']:.0f} MiB | "
                  f"{r['extra_mib']:.0f} MiB ({r['extra_mib'] / max(r['output_mib'], 1e-9):.1f}x the output) |",
                  flush=True)

    paths = model_paths()
    if not paths:
        print("\n../shared/models is not there: no model table")
        return
    import warnings

    from voxelize_cli import ConvertOptions, MeshOptions, VoxelizeWarning, build_mesh, load, voxelize

    print(f"\nReal models at resolution {args.models_resolution} (surface mode, average colours)\n")
    print("| model | blocks | culled triangles | greedy triangles | greedy / culled |")
    print("| --- | --- | --- | --- | --- |")
    for path in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VoxelizeWarning)
            mesh = load(path)
            options = ConvertOptions(resolution=args.models_resolution)
            blocks = voxelize(mesh, options.voxelize_options(mesh))
        culled = len(build_mesh(blocks, MeshOptions(mesh="culled")).indices)
        greedy = len(build_mesh(blocks, MeshOptions(mesh="greedy")).indices)
        print(f"| {path.relative_to(MODELS)} | {len(blocks):,} | {culled:,} | {greedy:,} | {greedy / culled:.0%} |",
              flush=True)


if __name__ == "__main__":
    main()
