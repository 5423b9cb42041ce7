"""A Dask cluster against local workers on the same machine: 200 small models, whole process.

Run:  python bench/bench_cluster.py [--models 200] [--resolution 24] [--repeat 3]

Starts `dask scheduler` and two `dask worker` processes (one thread each) on 127.0.0.1, then times, in
alternation, ``voxelize models/ --out-dir A --jobs 2`` and ``voxelize models/ --out-dir B --scheduler ...``
(fresh output folders, so nothing is skipped), and prints the medians, files per second, the cluster's
overhead, and the scheduler's own cost per task (1,000 empty tasks through the same client).
The models are copies of the crate sample (textured OBJ + MTL + PNG), each named apart.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def make_models(folder: Path, n: int) -> None:
    for i in range(n):
        for suffix in ("obj", "mtl", "png"):
            data = (ROOT / "samples" / f"crate.{suffix}").read_bytes()
            data = data.replace(b"crate.mtl", f"m{i:04d}.mtl".encode()).replace(b"crate.png", f"m{i:04d}.png".encode())
            (folder / f"m{i:04d}.{suffix}").write_bytes(data)


def start_cluster(folder: Path) -> tuple[str, list[subprocess.Popen]]:
    scheduler_file = folder / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(scheduler_file)], **quiet)]
    while not scheduler_file.exists():
        time.sleep(0.1)
    time.sleep(0.2)
    address = json.loads(scheduler_file.read_text())["address"]
    procs += [subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                                "--no-dashboard", "--host", "127.0.0.1"], **quiet) for _ in range(2)]
    from distributed import Client

    with Client(address) as client:
        client.wait_for_workers(2, timeout=60)
    return address, procs


def timed(command: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(command, check=True, stderr=subprocess.DEVNULL)
    return time.perf_counter() - started


def per_task_overhead(address: str, n: int = 1000) -> float:
    """Seconds per empty task, submitted and gathered through one client (scheduler + network + worker)."""
    from distributed import Client, wait

    with Client(address) as client:
        wait(client.map(abs, range(100), pure=False))  # warm up
        started = time.perf_counter()
        wait(client.map(abs, range(n), pure=False))
        return (time.perf_counter() - started) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=24)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "models").mkdir()
        make_models(tmp / "models", args.models)
        address, procs = start_cluster(tmp)
        try:
            local, cluster = [], []
            for r in range(args.repeat):
                for kind, sink in (("local", local), ("cluster", cluster)):
                    out = tmp / f"{kind}{r}"
                    extra = ["--jobs", "2"] if kind == "local" else ["--scheduler", address]
                    sink.append(timed([str(BIN / "voxelize"), str(tmp / "models"), "--out-dir", str(out),
                                       "--resolution", str(args.resolution), "-q", *extra]))
                    shutil.rmtree(out)
            overhead = per_task_overhead(address)
        finally:
            for p in procs:
                p.kill()
    lo, cl = statistics.median(local), statistics.median(cluster)
    print(f"{args.models} crate models at resolution {args.resolution}, medians of {args.repeat} (whole process)")
    print("| run | seconds | files/s |\n| --- | ---: | ---: |")
    print(f"| --jobs 2 | {lo:.2f} | {args.models / lo:.1f} |")
    print(f"| --scheduler (2 workers, 1 thread each) | {cl:.2f} | {args.models / cl:.1f} |")
    print(f"cluster overhead: {100 * (cl / lo - 1):+.1f}%; scheduler per empty task: {1000 * overhead:.2f} ms")
    print(f"all runs: local {[round(x, 2) for x in local]}, cluster {[round(x, 2) for x in cluster]}")


if __name__ == "__main__":
    main()
