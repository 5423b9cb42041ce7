"""A batch's plan for many files: the folder walk, the outputs' places and the up-to-date check, in process.

Run:  python bench/bench_plan.py [--files 100000] [--folders 100] [--repeat 3]

Makes --files empty OBJ files in --folders folders (in a temporary folder), then times `plan.plan` of the top
folder with an --out-dir, the up-to-date check of every job (no output exists yet: each check fails at its
first look), and both again once every output exists but is not one of ours (each check opens it). Best of
--repeat; the machine's file cache is warm after the first.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=100_000)
    parser.add_argument("--folders", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from voxelize_cli.api import ConvertOptions
    from voxelize_cli.identity import options_fingerprint
    from voxelize_cli.plan import plan, up_to_date

    fingerprint = options_fingerprint(ConvertOptions())
    with tempfile.TemporaryDirectory() as tmp:
        source, out = Path(tmp) / "in", Path(tmp) / "out"
        for i in range(args.files):
            folder = source / f"f{i % args.folders:04d}"
            if i < args.folders:
                folder.mkdir(parents=True)
            (folder / f"m{i:06d}.obj").touch()

        def timed(label: str, work) -> list:
            best, result = float("inf"), None
            for _ in range(args.repeat):
                start = time.perf_counter()
                result = work()
                best = min(best, time.perf_counter() - start)
            print(f"| {label} | {args.files:,} | {best:.2f} s |")
            return result

        print(f"| step | files | seconds (best of {args.repeat}) |")
        print("| --- | --- | --- |")
        jobs = timed("plan (walk, outputs' places)", lambda: plan([str(source)], out_dir=str(out)))
        assert len(jobs) == args.files
        timed("up-to-date check, no outputs", lambda: [up_to_date(job, fingerprint) for job in jobs])
        for job in jobs:
            job.output.parent.mkdir(parents=True, exist_ok=True)
            job.output.write_bytes(b"not an output of ours")
        timed("up-to-date check, foreign outputs", lambda: [up_to_date(job, fingerprint) for job in jobs])


if __name__ == "__main__":
    main()
