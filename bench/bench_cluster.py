"""A Dask cluster against local workers on the same machine: 200 small models, whole process.

Run:  python bench/bench_cluster.py [--models 200] [--resolution 64 24] [--repeat 3] [--worker-profile on|off]

Starts `dask scheduler` and two `dask worker` processes (one thread each) on 127.0.0.1, then, for each
resolution, times in alternation ``voxelize models/ --out-dir A --jobs 2`` and ``voxelize models/ --out-dir
B --scheduler ...`` (fresh output folders, so nothing is skipped), and prints the medians, files per second,
the cluster's overhead, the CPU time of each process (the command; the scheduler; the workers), and the
scheduler's own cost per task (1,000 empty tasks through the same client).
The models are copies of the crate sample (textured OBJ + MTL + PNG), each named apart. The resolutions:
64 is the command's default (about 85 ms of a worker's CPU a file here); 24 makes it about 20 ms, so
the cluster's fixed costs (the client importing Dask, about 0.4 s, and the client and the scheduler sharing
the two cores with the workers) weigh the most.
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
BIN = Path(sys.executable).parent


def make_models(folder: Path, n: int) -> None:
    for i in range(n):
        for suffix in ("obj", "mtl", "png"):
            data = (ROOT / "samples" / f"crate.{suffix}").read_bytes()
            data = data.replace(b"crate.mtl", f"m{i:04d}.mtl".encode()).replace(b"crate.png", f"m{i:04d}.png".encode())
            (folder / f"m{i:04d}.{suffix}").write_bytes(data)


def start_cluster(folder: Path, profile: bool = True) -> tuple[str, list[subprocess.Popen]]:
    scheduler_file = folder / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(scheduler_file)], **quiet)]
    while not scheduler_file.exists():
        time.sleep(0.1)
    time.sleep(0.2)
    address = json.loads(scheduler_file.read_text())["address"]
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": str(profile)}
    procs += [subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                                "--no-dashboard", "--host", "127.0.0.1"], env=env, **quiet) for _ in range(2)]
    from distributed import Client

    with Client(address) as client:
        client.wait_for_workers(2, timeout=60)
    return address, procs


def timed(command: list[str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the process and the children it waited for)."""
    started = time.perf_counter()
    process = subprocess.Popen(command, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise subprocess.CalledProcessError(process.returncode, command)
    return time.perf_counter() - started, usage.ru_utime + usage.ru_stime


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def per_task_overhead(address: str, n: int = 1000) -> float:
    """Seconds per empty task, submitted and gathered through one client (scheduler + network + worker)."""
    from distributed import Client, wait

    with Client(address) as client:
        wait(client.map(abs, range(100), pure=False))  # warm up
        started = time.perf_counter()
        wait(client.map(abs, range(n), pure=False))
        return (time.perf_counter() - started) / n


def compare(tmp: Path, address: str, procs: list[subprocess.Popen], resolution: int, repeat: int):
    """(local walls, cluster walls, CPU seconds by process kind): `repeat` alternating runs of each."""
    local, cluster, cpu = [], [], {"local": [], "client": [], "scheduler": [], "workers": []}
    for r in range(repeat):
        for kind, sink in (("local", local), ("cluster", cluster)):
            out = tmp / f"{kind}{resolution}-{r}"
            extra = ["--jobs", "2"] if kind == "local" else ["--scheduler", address]
            before = [cpu_seconds(p.pid) for p in procs]
            wall, used = timed([str(BIN / "voxelize"), str(tmp / "models"), "--out-dir", str(out),
                                "--resolution", str(resolution), "-q", *extra])
            after = [cpu_seconds(p.pid) for p in procs]
            sink.append(wall)
            cpu["local" if kind == "local" else "client"].append(used)
            if kind == "cluster":
                cpu["scheduler"].append(after[0] - before[0])
                cpu["workers"].append(sum(after[1:]) - sum(before[1:]))
            shutil.rmtree(out)
    return local, cluster, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", type=int, default=200)
    parser.add_argument("--resolution", type=int, nargs="+", default=[64, 24])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--worker-profile", choices=["on", "off"], default="on",
                        help="Dask's statistical profiler in the workers (on: Dask's default)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "models").mkdir()
        make_models(tmp / "models", args.models)
        address, procs = start_cluster(tmp, profile=args.worker_profile == "on")
        try:
            runs = {res: compare(tmp, address, procs, res, args.repeat) for res in args.resolution}
            overhead = per_task_overhead(address)
        finally:
            for p in procs:
                p.kill()
    print(f"{args.models} crate models, medians of {args.repeat} (whole process); the cluster: 2 workers, 1 thread "
          f"each, profiler {args.worker_profile}; scheduler per empty task: {1000 * overhead:.2f} ms")
    print("| resolution | --jobs 2 s | files/s | --scheduler s | files/s | overhead |\n| ---: | ---: | ---: | ---: | ---: | ---: |")
    for res, (local, cluster, _) in runs.items():
        lo, cl = statistics.median(local), statistics.median(cluster)
        print(f"| {res} | {lo:.2f} | {args.models / lo:.1f} | {cl:.2f} | {args.models / cl:.1f} | {100 * (cl / lo - 1):+.1f}% |")
    for res, (local, cluster, cpu) in runs.items():
        median = {k: statistics.median(v) for k, v in cpu.items()}
        print(f"resolution {res}: all runs: local {[round(x, 2) for x in local]}, cluster {[round(x, 2) for x in cluster]}")
        print(f"  CPU seconds (medians): --jobs 2 {median['local']:.2f} (the command and its worker processes); "
              f"cluster {median['client'] + median['scheduler'] + median['workers']:.2f} = client "
              f"{median['client']:.2f} + scheduler {median['scheduler']:.2f} + workers {median['workers']:.2f}")


if __name__ == "__main__":
    main()
