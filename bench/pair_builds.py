"""Two builds of voxelize, paired: each model run by both (and by the second with ``--no-texture``) in turns.

Run:  python bench/pair_builds.py BASE NEW MODEL:RESOLUTION [MODEL:RESOLUTION ...] [--repeat 7]
      python bench/pair_builds.py /tmp/vbase/bin/voxelize /tmp/vnew/bin/voxelize spot/spot.obj:512

BASE and NEW are ``voxelize`` executables, each from its own venv (``pip install .`` of the two commits); a
MODEL is a path, or one relative to ../shared/models. The three commands take turns in every repeat (A B C A B
C ...), each a fresh process timed from start to exit with its peak memory and CPU seconds (wait4), so that a
machine whose speed drifts over minutes moves them alike; medians are shown. Last column: whether the two
builds wrote the same bytes (a change meant to keep outputs must say "same").
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_obj import MODELS, cell, median, run_timed  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base")
    parser.add_argument("new")
    parser.add_argument("models", nargs="+", metavar="MODEL:RESOLUTION")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--timeout", type=float, default=600)
    args = parser.parse_args()
    print("| model | resolution | base | new | new / base | new --no-texture | new / untextured | outputs |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for spec in args.models:
            name, _, res = spec.rpartition(":")
            path = Path(name) if Path(name).exists() else MODELS / name
            if not res.isdigit() or not path.exists():
                sys.exit(f"pair_builds: {spec}: give MODEL:RESOLUTION with a model that exists")
            common = [str(path), "--resolution", res, "-q", "--force"]
            commands = {"base": [args.base, *common, "-o", str(tmp / "base.glb")],
                        "new": [args.new, *common, "-o", str(tmp / "new.glb")],
                        "untextured": [args.new, *common, "-o", str(tmp / "untextured.glb"), "--no-texture"]}
            runs: dict[str, list[dict]] = {key: [] for key in commands}
            for _ in range(args.repeat):
                for key, argv in commands.items():
                    runs[key].append(run_timed(argv, args.timeout))
            errors = [r["error"] for rs in runs.values() for r in rs if "error" in r]
            if errors:
                print(f"| {name} | {res} | failed: {errors[0]} | | | | | |")
                continue
            base, new, flat = (median(runs[k], "seconds") for k in ("base", "new", "untextured"))
            same = "same" if filecmp.cmp(tmp / "base.glb", tmp / "new.glb", shallow=False) else "differ"
            print(f"| {name} | {res} | {cell(runs['base'])} | {cell(runs['new'])} | {new / base:.2f}x | "
                  f"{cell(runs['untextured'])} | {new / flat:.2f}x | {same} |")


if __name__ == "__main__":
    main()
