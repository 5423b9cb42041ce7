"""Batch benchmark: 200 small models, --jobs 2 against --jobs 1, and a second run with nothing changed.

Run:  python bench/bench_batch.py [--models 200] [--resolution 48] [--repeat 3]

Generates OBJ models (icospheres and boxes of 1,280 to 5,120 triangles, stretched and coloured
differently, a few with an MTL colour) into a temporary folder, then times, each the median of
--repeat runs of the `voxelize` command: a full conversion into an empty --out-dir with --jobs 1
and with --jobs 2, and a second run over the converted folder (every file up to date, skipped).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GENERATE = r"""
import sys
from pathlib import Path
import numpy as np
import trimesh
folder, count = Path(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(7)
for i in range(count):
    if i % 3 == 2:
        mesh = trimesh.creation.box(extents=rng.uniform(0.5, 2.0, 3)).subdivide().subdivide().subdivide()
    else:
        mesh = trimesh.creation.icosphere(subdivisions=int(3 + i % 2))
    mesh.apply_scale(rng.uniform(0.5, 1.5, 3))
    lines = [f"mtllib m{i}.mtl", "usemtl paint"] + [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    (folder / f"m{i:03d}.obj").write_text("\n".join(lines) + "\n")
    r, g, b = rng.uniform(0, 1, 3)
    (folder / f"m{i}.mtl").write_text(f"newmtl paint\nKd {r:.3f} {g:.3f} {b:.3f}\n")
"""


def timed(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "voxelize_cli.cli", *args], check=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=48)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        models = Path(tmp) / "models"
        models.mkdir()
        subprocess.run([sys.executable, "-c", GENERATE, str(models), str(args.models)], check=True)
        common = [str(models), "--resolution", str(args.resolution), "-q"]
        times = {}
        for jobs in (1, 2):
            runs = []
            for r in range(args.repeat):
                runs.append(timed([*common, "--out-dir", str(Path(tmp) / f"out{jobs}_{r}"), "--jobs", str(jobs)]))
            times[jobs] = sorted(runs)[len(runs) // 2]
        again = sorted(timed([*common, "--out-dir", str(Path(tmp) / "out2_0"), "--jobs", "2"])
                       for _ in range(args.repeat))[args.repeat // 2]
    print(f"| {args.models} models at resolution {args.resolution} | time (median of {args.repeat}) |")
    print("| --- | --- |")
    print(f"| --jobs 1 | {times[1]:.2f} s |")
    print(f"| --jobs 2 | {times[2]:.2f} s ({times[1] / times[2]:.2f}x faster) |")
    print(f"| second run, nothing changed | {again:.2f} s |")


if __name__ == "__main__":
    main()
