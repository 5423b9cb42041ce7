"""Solid-mode benchmark: `voxelize --mode solid` whole process, a run that fits and one refused past --max-blocks.

Run:  python bench/bench_solid.py [--repeat 3] [--resolutions 600 1024]

Input: the Stanford dragon from ../shared/models (binary PLY, 871,414 triangles; an open scan, so no bound on
what its block shell encloses exists before the shell is made). Every run is a fresh process, timed from
start to exit, with its own peak memory (wait4), the median of --repeat. Issue 12's bar: a run that will
exceed --max-blocks is refused in under 1 s (the dragon at 1024 encloses 61 M blocks, past the default 20 M).
The yardstick, timed in the same run and in turn with voxelize: ``trimesh.load`` of the same file.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
from pathlib import Path

from bench_obj import MODELS, run_timed

LOAD = r"""
import sys, trimesh
trimesh.load(sys.argv[1], process=False, force="mesh")
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[600, 1024])
    parser.add_argument("--timeout", type=float, default=600)
    args = parser.parse_args()
    dragon = MODELS / "stanford_dragon" / "dragon_vrip_binary.ply"
    if not dragon.exists():
        sys.exit(f"{dragon} is not there: this benchmark needs ../shared/models")
    script = Path(sys.executable).parent / "voxelize"
    voxelize = [str(script) if script.exists() else "voxelize"]
    out = Path("/tmp") / "bench_solid.glb"
    print("| input | resolution | voxelize --mode solid | outcome | trimesh.load alone | voxelize / trimesh.load |")
    print("| --- | --- | --- | --- | --- | --- |")
    for res in args.resolutions:
        ours, loads = [], []
        for _ in range(args.repeat):
            ours.append(run_timed([*voxelize, str(dragon), "--mode", "solid", "--resolution", str(res), "-o", str(out),
                                   "-q", "--force"], args.timeout, allow_refusal=True))
            loads.append(run_timed([sys.executable, "-c", LOAD, str(dragon)], args.timeout))
        timed = [r for r in ours if "seconds" in r]
        load = statistics.median(r["seconds"] for r in loads if "seconds" in r)
        if not timed:
            print(f"| dragon (PLY) | {res} | {ours[0].get('error', 'failed')} | | {load:.2f} s | |")
            continue
        seconds = statistics.median(r["seconds"] for r in timed)
        peak = statistics.median(r["peak_mib"] for r in timed)
        refused = re.search(r"would have ([\d,]+) blocks", timed[0].get("refused", ""))
        outcome = f"refused ({refused.group(1)} blocks)" if refused else timed[0].get("refused", "written")
        print(f"| dragon (PLY) | {res} | {seconds:.2f} s, {peak:.0f} MiB | {outcome} | {load:.2f} s | "
              f"{seconds / load:.2f}x |", flush=True)
    out.unlink(missing_ok=True)


if __name__ == "__main__":
    sys.exit(main())
