"""Batches on a Dask cluster (``--scheduler``, ``VOXELIZE_SCHEDULER``, ``DASK_SCHEDULER_ADDRESS``).

We do not schedule work ourselves: Dask's distributed scheduler does (its retries when a worker dies, its
load balancing). voxelize adds what makes a conversion travel: the client reads each job's model file and
the companion files it needs (MTL libraries, textures, glTF buffers) and sends them as bytes; a worker
writes them into a private temporary folder laid out as on the client, runs the same `api.convert` with the
same options and output name, and sends back the report and the bytes of every file written. The client
plans, skips what is up to date, and writes every output atomically, so no filesystem is shared and the
outputs are byte-identical to a local ``--jobs 1`` run (the metadata records paths relative to the model's
folder, and the bytes and hashes of the same files).

Which companions a model needs, its format says (`io.registry.ReaderFormat.companions`, registered beside
each reader: an OBJ's MTL libraries and their textures, a glTF's buffers and images), found by the same
lookups the reader makes (`ModelFiles`) in the references the reader itself sees (an OBJ's ``mtllib`` lines
by the parser's own walk, continuation lines and all): a job goes out once, with every file it may open.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from .api import ConvertOptions, FileReport
from .batch import convert_job, failed_report, internal_error_line
from .errors import MissingDependencyError, VoxelizeError, install_hint
from .identity import option_files
from .io import companion_files
from .io.atomic import refuse_replacing, write_files_atomically
from .plan import Job
from .signals import DeferredStops

#: environment variables naming the scheduler, in the order they are read (Dask's own is the second)
SCHEDULER_VARIABLES = ("VOXELIZE_SCHEDULER", "DASK_SCHEDULER_ADDRESS")
#: small files travel together: at most this many in one task, of at most this many bytes in all ...
GROUP_FILES, GROUP_BYTES = 16, 8 << 20
#: ... and no fewer tasks than this many for each worker thread; this many tasks a thread are sent ahead
TASKS_PER_THREAD, IN_FLIGHT_PER_THREAD = 8, 3
#: how many times a task whose result was lost on the way (not one that failed on a worker) is sent again
RESENDS = 2
_STOP_POLL_SECONDS = 0.02  # how long the client waits for results between looks for Ctrl-C or SIGTERM


class ClusterError(VoxelizeError):
    """The cluster cannot be used (the scheduler unreachable, or lost)."""


def scheduler_address(option: str | None) -> str | None:
    """The scheduler to use: the ``--scheduler`` option, else the first of `SCHEDULER_VARIABLES` set."""
    if option:
        return option
    for name in SCHEDULER_VARIABLES:
        if os.environ.get(name):
            return os.environ[name]
    return None


#: how long a scheduler has to answer, whatever it does with the connection
ANSWER_SECONDS = 30.0


def connect(address: str, timeout: float = 10.0, quiet: bool = False):
    """A `distributed.Client` of the scheduler at `address`; `ClusterError` (one line) when unreachable.
    `quiet`: Dask logs nothing short of a crash (the command line's reports say what failed and why)."""
    try:
        from distributed import Client
    except ImportError:
        raise MissingDependencyError(f"--scheduler needs Dask's distributed scheduler: {install_hint('cluster')}") from None
    if quiet:  # distributed's own logging setup gives some of its loggers their own levels: each of them
        import logging

        for name in ["distributed", *logging.root.manager.loggerDict]:
            if name == "distributed" or name.startswith("distributed."):
                logging.getLogger(name).setLevel(logging.CRITICAL)
    made: dict = {}

    def make() -> None:
        try:
            made["client"] = Client(address, timeout=timeout, set_as_default=False)
        except BaseException as err:  # noqa: BLE001 - handed to the caller's thread below
            made["error"] = err

    # distributed bounds the TCP connection, not a peer that accepts it and never speaks Dask (it waited
    # minutes): the client is made on a thread of its own, given `ANSWER_SECONDS`
    import threading

    maker = threading.Thread(target=make, name="voxelize-connect", daemon=True)
    maker.start()
    maker.join(ANSWER_SECONDS)
    if maker.is_alive():
        raise ClusterError(f"the server at {address} accepted the connection but did not answer as a Dask scheduler "
                           f"within {ANSWER_SECONDS:.0f} s; check the address (a Dask scheduler's port, 8786 by "
                           "default)")
    err = made.get("error")
    # a peer that is not a Dask scheduler gives anything (a web server's reply read as a frame length asked
    # for exabytes: MemoryError)
    if isinstance(err, Exception):
        raise ClusterError(f"cannot reach the Dask scheduler at {address} ({err.__class__.__name__}: "
                           f"{str(err)[:200]}); start one (dask scheduler) or check the address") from None
    if err is not None:
        raise err
    return made["client"]


def close_client(client, timeout: float = 5.0) -> None:
    """Close a client of `connect`, however its scheduler went. A client that lost its scheduler mid-batch can
    take longer than `timeout` to give up on it (distributed 2023.x on Python 3.10, seen in CI), which says
    nothing of the batch's files: their reports already say what was lost."""
    import asyncio

    try:
        client.close(timeout=timeout)
    except (TimeoutError, asyncio.TimeoutError, OSError):
        pass


# ---------------------------------------------------------------- what a job takes along

@dataclass
class Bundle:
    """A job as it travels: the files it reads, by path relative to `root`, and where its output goes."""

    model: str
    files: dict[str, bytes]
    output_name: str
    options: ConvertOptions
    #: the files that options name (`identity.option_files`), by field: where each is among `files`
    option_files: dict[str, str] = field(default_factory=dict)


_OPTION_FILES = ".voxelize-option-files"  # the bundle's folder for the files that options name


def _companions(job: Job, options: ConvertOptions) -> list[Path]:
    """The files `job`'s model will read (`io.companion_files`; refusals and misses are the worker's to report)."""
    return companion_files(job.input, options.load_options())


def bundle(job: Job, options: ConvertOptions) -> Bundle:
    """The model of `job` and its companions as bytes, each under the path its reference
    leads to from the model's folder (not where a symlink points: the worker's reader looks the reference
    up), relative to the folder that holds them all (the model's own, unless a reference climbs out of it).
    """
    companions = list(dict.fromkeys(_companions(job, options)))
    model_folder = os.path.abspath(job.input.parent)
    places = [os.path.abspath(p) for p in companions]  # as the references lead, ".." taken lexically
    root = os.path.commonpath([model_folder, *(os.path.dirname(place) for place in places)])
    model = os.path.join(os.path.relpath(model_folder, root), job.input.name)
    files = {model: job.input.read_bytes()}
    files.update((os.path.relpath(place, root), p.read_bytes()) for p, place in zip(companions, places))
    named = {name: f"{_OPTION_FILES}/{name}/{path.name}" for name, path in option_files(options).items()}
    files.update((named[name], path.read_bytes()) for name, path in option_files(options).items())
    return Bundle(model=model, files=files, output_name=job.output.name, options=options, option_files=named)


# ---------------------------------------------------------------- on a worker

def convert_bundle(b: Bundle) -> dict:
    """Run on a worker: convert the bundle's model in a private folder; the report, the output files' bytes
    and the worker's address."""
    try:
        from distributed import get_worker

        worker = get_worker().address
    except (ImportError, ValueError):
        worker = None
    # A cluster runs one conversion per worker thread, as --jobs runs one per core: each is single-threaded
    # unless the worker's environment sets VOXELIZE_THREADS (for a few large models on big machines).
    os.environ.setdefault("VOXELIZE_THREADS", "1")
    with tempfile.TemporaryDirectory(prefix="voxelize-") as tmp:
        root, out = Path(tmp) / "in", Path(tmp) / "out"
        out.mkdir()
        for name, data in b.files.items():
            target = root / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        job = Job(root / b.model, out / b.output_name)
        options = replace(b.options, **{name: str(root / place)  # type: ignore[arg-type]  # FILE_OPTIONS are str
                                        for name, place in b.option_files.items()})
        report = convert_job(job, options)
        outputs = {p.name: p.read_bytes() for p in sorted(out.iterdir())} if report.status == "converted" else {}
        return {"report": _relocated(report, str(root), str(out)), "outputs": outputs, "worker": worker}


def convert_bundles(bundles: list[Bundle]) -> list[dict]:
    """Run on a worker: `convert_bundle` for each of a group of small jobs (one task for several files
    spares the scheduler, the network and both ends a round trip each)."""
    return [convert_bundle(b) for b in bundles]


def _relocated(report: FileReport, root: str, out: str) -> FileReport:
    """The report with the worker's folders written as placeholders (the client puts its own paths back)."""
    def swap(text):
        return None if text is None else text.replace(out, "\0OUT").replace(root, "\0ROOT")
    return replace(report, error=swap(report.error), warnings=[swap(w) for w in report.warnings])


# ---------------------------------------------------------------- on the client

def run_jobs_on_cluster(jobs: list[Job], options: ConvertOptions, client,
                        on_done: Callable[[int, FileReport], None] | None = None) -> list[FileReport]:
    """Convert `jobs` on the cluster behind `client`; reports in job order, outputs written here (in a few
    threads: an atomic write waits for the disk, not for the processor).

    A file that fails on a worker is a failed report. A worker that dies mid-task: Dask runs the task
    again elsewhere (a task that kills several workers fails its file); a task whose result was lost on the
    way, with the client still connected, goes out again. The scheduler lost: the client cancels what is
    pending and gives up reconnecting after its timeout; the outputs written so far stay, and every file not
    back fails with that reason (worded after the loop, when the client surely knows it is disconnected).
    Ctrl-C or SIGTERM cancels what is pending and propagates (KeyboardInterrupt, or `Terminated`); they are
    acted on between waits (`DeferredStops`), so that no lock of Dask's or of the writing threads stays held.
    """
    with DeferredStops() as stops:
        return _run_jobs_on_cluster(jobs, options, client, on_done, stops)


def _run_jobs_on_cluster(jobs: list[Job], options: ConvertOptions, client,
                         on_done: Callable[[int, FileReport], None] | None, stops: DeferredStops) -> list[FileReport]:
    from collections import Counter
    from concurrent.futures import ThreadPoolExecutor

    from distributed import as_completed

    reports: list[FileReport | None] = [None] * len(jobs)
    bundles: dict[int, Bundle] = {}
    futures: dict = {}  # future -> the job indices of its group
    resent: Counter = Counter()  # first job index of a group -> times sent again after its result was lost
    undelivered: dict[int, Exception | None] = {}  # job index -> what its task raised, for reports worded at the end
    address = client.scheduler.address

    def submit(group: list[int]):
        key = f"voxelize-{group[0]}-{group[-1]}-{time.monotonic_ns()}"
        future = client.submit(convert_bundles, [bundles[i] for i in group], key=key, pure=False)
        futures[future] = group
        return future

    def send_again(group: list[int], err: Exception | None) -> None:
        """Submit `group` once more, unless the client has lost the scheduler (a closed client refuses)."""
        if client.status == "running":
            pending.add(submit(group))
        else:
            undelivered.update(dict.fromkeys(group, err))

    def finish(i: int, report: FileReport) -> None:
        reports[i] = report
        if on_done:
            on_done(i, report)

    writes: dict = {}  # write in progress -> job index

    def report_writes(block: bool) -> None:
        for write in [w for w in writes if block or w.done()]:
            finish(writes.pop(write), write.result())

    pending = as_completed(loop=client.loop)
    writer = ThreadPoolExecutor(4)
    try:
        threads = _worker_threads(client)
        groups = _groups(jobs, options, threads, bundles, finish)

        def top_up() -> None:  # a few tasks queued per worker thread: the client holds only their files
            while client.status == "running" and pending.count() < IN_FLIGHT_PER_THREAD * threads:
                group = next(groups, None)
                if group is None:
                    return
                pending.add(submit(group))

        top_up()
        while pending.count():
            for future in _next_batch(pending, stops):
                group = futures.pop(future)
                try:
                    results = future.result()
                except Exception as err:
                    erred = future.status == "error"  # it failed on a worker (or its workers died: KilledWorker)
                    if not erred and resent[group[0]] < RESENDS:  # cancelled, or its result lost on the way
                        resent[group[0]] += 1
                        send_again(group, err)
                    elif erred and len(group) > 1:  # one file may have killed them: each goes on its own
                        for i in group:
                            send_again([i], err)
                    elif erred and client.status == "running":
                        finish(group[0], failed_report(jobs[group[0]], options,
                                                       f"{jobs[group[0]].input}: {_task_failure(err, False, address)}"))
                    else:  # worded once the batch is over, when the client knows whether it lost the scheduler
                        undelivered.update(dict.fromkeys(group, err))
                    continue
                for i, result in zip(group, results):
                    writes[writer.submit(_write_result, jobs[i], options, bundles.pop(i), result)] = i
            report_writes(block=False)
            top_up()
        report_writes(block=True)
        lost = client.status != "running"
        for i, job in enumerate(jobs):  # not back, or never sent (the scheduler was lost first)
            if reports[i] is None:
                failure = undelivered.get(i)
                why = _task_failure(failure, lost or failure is None, address)
                finish(i, failed_report(job, options, f"{job.input}: {why}"))
    except BaseException:  # Ctrl-C: cancel what is pending; what came back is written and reported
        client.cancel(list(futures))
        writer.shutdown(wait=True)
        report_writes(block=True)
        raise
    finally:
        writer.shutdown(wait=True)
    return reports  # type: ignore[return-value]


def _next_batch(pending, stops: DeferredStops) -> list:
    """The futures of `pending` (a Dask ``as_completed``) that are back, waiting in short steps until one is;
    before each step a Ctrl-C or SIGTERM is raised (`stops`). Empty only when nothing is pending."""
    while True:
        stops.check()
        batch = pending.next_batch(block=False)
        if batch or not pending.count():
            return batch
        time.sleep(_STOP_POLL_SECONDS)


def _task_failure(err: Exception | None, lost: bool, address: str) -> str:
    """Why a task's files were not converted (`err`: what the task raised, None when it never went out), in
    the words of a report."""
    if lost:
        return f"not converted: lost the Dask scheduler at {address}"
    if err.__class__.__name__ == "KilledWorker":
        return ("every Dask worker that took it died while converting it (out of memory, or a crash); convert it "
                "here with --jobs 1 to see why")
    return f"on the cluster: {err.__class__.__name__}: {str(err)[:200]}"


def _worker_threads(client) -> int:
    """The cluster's worker threads now (at least 1)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - no answer: plan as for one thread
        return 1


def _group_size(jobs: int, threads: int, remaining: int | None = None) -> int:
    """How many files go in one task: enough tasks for every worker thread to take about `TASKS_PER_THREAD`
    (the load stays balanced), at most `GROUP_FILES`; and, with `remaining` files still to group, no more than
    a share of them for each of two tasks a thread, so that the sizes taper at the batch's end and no thread
    waits long for the last task of another (the tail is a file or two, not a whole group)."""
    size = max(1, min(GROUP_FILES, jobs // (TASKS_PER_THREAD * threads)))
    return size if remaining is None else max(1, min(size, -(-remaining // (2 * threads))))


def _groups(jobs: list[Job], options: ConvertOptions, threads: int, bundles: dict[int, Bundle],
            failed: Callable[[int, FileReport], None]) -> Iterator[list[int]]:
    """Consecutive job indices, `_group_size` files (tapering at the end) and at most about `GROUP_BYTES` a
    group, each job bundled (into `bundles`) as its group is asked for; a file that cannot be read is `failed`
    instead."""
    group: list[int] = []
    size = 0
    most = _group_size(len(jobs), threads, len(jobs))
    for i, job in enumerate(jobs):
        try:
            bundles[i] = bundle(job, options)
        except OSError as err:
            failed(i, failed_report(job, options, f"{job.input}: cannot read it ({err.strerror or err})"))
            continue
        group.append(i)
        size += sum(len(data) for data in bundles[i].files.values())
        if len(group) >= most or size >= GROUP_BYTES:
            yield group
            group, size = [], 0
            most = _group_size(len(jobs), threads, len(jobs) - i - 1)
    if group:
        yield group


def _client_root(job: Job, b: Bundle) -> Path:
    """The client's folder that the bundle's paths are relative to."""
    return Path(os.path.normpath(os.path.join(os.path.abspath(job.input.parent),
                                              os.path.relpath(".", os.path.dirname(b.model)))))


def _write_result(job: Job, options: ConvertOptions, b: Bundle, result: dict) -> FileReport:
    """Write the worker's output files beside `job.output`, atomically; the report with the client's paths."""
    report: FileReport = result["report"]
    folder = str(job.input.parent)

    named = option_files(options)

    def place(text):
        if text is None:
            return None
        for name, where in b.option_files.items():
            text = text.replace("\0ROOT/" + where, str(named[name]))
        return text.replace("\0ROOT/" + b.model, str(job.input)).replace(
            "\0OUT/", str(job.output.parent) + "/").replace("\0ROOT", folder)

    report = replace(report, input=str(job.input), output=str(job.output), error=place(report.error),
                     warnings=[place(w) for w in report.warnings], worker=result.get("worker"))
    if report.status != "converted":
        return report
    try:
        protected = [job.input, *(_client_root(job, b) / name for name in b.files), *named.values()]
        refuse_replacing(job.output.parent, list(result["outputs"]), protected)
        write_files_atomically(job.output.parent, result["outputs"])
    except VoxelizeError as err:
        return failed_report(job, options, err.with_path(str(job.output)).one_line())
    except Exception as err:
        return failed_report(job, options, internal_error_line(err, job.input))
    return report


def convert_many(inputs: list[str | os.PathLike], out_dir: str | os.PathLike | None = None,
                 options: ConvertOptions | None = None, client=None, *, force: bool = False,
                 on_done: Callable[[int, FileReport], None] | None = None) -> list[FileReport]:
    """Convert files and folders as the command line does, on a Dask cluster when `client` (a
    `distributed.Client`) is given, else here, one file at a time: the same plan, up-to-date skip and
    reports, the same bytes.

    Parameters
    ----------
    inputs : paths
        Model files and folders (walked for model files).
    out_dir : path or None
        Outputs mirror the inputs' layout below it; None: beside each input as ``<stem>.voxel.<ext>``.
    options : ConvertOptions or None
    client : distributed.Client or None
    force : bool
        Convert files whose output is up to date too.
    on_done : callable or None
        ``on_done(i, report)`` as each file of the plan is done (skipped ones first).
    """
    from .batch import convert_many as run_batch
    from .batch import make_output_folders, prepare

    options = options or ConvertOptions()
    work = prepare(inputs, options, out_dir=out_dir)
    make_output_folders(work, out_dir)
    result = run_batch(work, options, force=force, workers=1, client=client, on_done=on_done)
    if result.stopped is not None:
        raise result.stopped
    return result.reports


__all__ = ["ClusterError", "SCHEDULER_VARIABLES", "connect", "convert_many", "run_jobs_on_cluster",
           "scheduler_address"]
