"""Batches: which files to convert and where to, what is already up to date, and parallel workers.

The plan is deterministic (folders walked in sorted order), every job is independent (so the
output of a file does not depend on ``--jobs``), and the reports come back in plan order.
"""

from __future__ import annotations

import os
import signal
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .api import ConvertOptions, FileReport, convert, options_fingerprint, output_name
from .errors import OptionError, VoxelizeError, VoxelizeWarning
from .io import LoadedModel, reader_extensions, writer_for
from .io.companions import FileIdentity
from .io.registry import read_metadata
from .io.textures import SHARED_TEXTURE_BYTES, share_decoded_textures
from .signals import DeferredStops
from .threads import worker_threads

if TYPE_CHECKING:
    from .preview import PreviewOptions

_STOP_POLL_SECONDS = 0.1  # how soon a batch of several processes acts on Ctrl-C or SIGTERM


@dataclass(frozen=True)
class Job:
    """One input file and the output it goes to."""

    input: Path
    output: Path


def _walk(folder: str) -> Iterator[str]:
    """Supported model files under `folder`, recursively, in sorted order, a folder's files before its folders
    (symlinked folders not followed, hidden ones skipped), as `folder` joined with their names. One directory
    read a folder (`os.scandir`, whose entries know their type): no system call a file, but for symlinks."""
    extensions = set(reader_extensions())
    try:
        entries = sorted(os.scandir(folder), key=lambda entry: entry.name)
    except OSError:  # unreadable, or gone meanwhile: as os.walk, nothing from it
        return
    folders = []
    for entry in entries:
        try:
            is_folder = entry.is_dir()
        except OSError:  # a symlink loop: a file to judge below
            is_folder = False
        if is_folder:
            if not entry.name.startswith(".") and not entry.is_symlink():
                folders.append(entry.path)
            continue
        if os.path.splitext(entry.name)[1].lower() not in extensions or ".voxel." in entry.name:  # ours: no input
            continue
        if entry.is_symlink() and not os.path.exists(entry.path):
            warnings.warn(f"{entry.path}: a symlink loop or a symlink to nothing; skipped", VoxelizeWarning,
                          stacklevel=2)
            continue
        yield entry.path
    for path in folders:
        yield from _walk(path)


def _real(path: str, folders: dict[str, str]) -> str:
    """``os.path.realpath(path)``, each folder's own kept in `folders`: one lstat for the file instead of one
    for every component of its path (a batch plans thousands of files in a few folders)."""
    folder, name = os.path.split(path)
    if name in ("", ".", ".."):
        return os.path.realpath(path)
    real = folders.get(folder)
    if real is None:
        real = folders[folder] = os.path.realpath(folder or os.curdir)
    full = os.path.join(real, name)
    return os.path.realpath(full) if os.path.islink(full) else full


def _inside(path: str, folder: str) -> bool:
    """Whether real path `path` lies below real path `folder` (``folder in path.parents``, by their text)."""
    return path.startswith(folder.rstrip(os.sep) + os.sep)


def plan(inputs: list[str], output: str | None = None, out_dir: str | None = None,
         format_name: str | None = None) -> list[Job]:
    """The jobs for the command line's inputs: files as given, folders walked for model files.

    Outputs: `output` (one input only), else under `out_dir` mirroring each file's place below
    the folder it was found in (a file given directly goes to the top of `out_dir`), else beside
    the input as ``<stem>.voxel.<ext>``. Files inside `out_dir` are never inputs.

    Paths are handled as text with each folder read and resolved once (`_walk`, `_real`): 100,000 files in
    100 folders plan in about 4 s (`bench/bench_plan.py`), most of it building the jobs' Paths.

    Raises
    ------
    OptionError
        ``-o`` with several inputs, or two inputs that would write the same output.
    """
    extension = writer_for(Path("x.glb"), format_name).extension
    target_dir = os.path.realpath(out_dir) if out_dir is not None else None
    found: list[tuple[str, str | None]] = []  # (file, the folder it was found in), as pathlib would spell them
    for raw in inputs:
        if os.path.isdir(raw):
            top = str(Path(raw))
            found += [(p, top) for p in _walk(top)]
        else:
            found.append((str(Path(raw)), None))
    folders: dict[str, str] = {}
    if target_dir is not None:
        found = [(p, root) for p, root in found if not _inside(_real(p, folders), target_dir)]
    unique: list[tuple[str, str | None]] = []
    seen_inputs = set()
    for path, root in found:  # a file named twice (or found twice) is converted once
        key = os.path.normcase(os.path.abspath(path))
        if key not in seen_inputs:
            seen_inputs.add(key)
            unique.append((path, root))
    found = unique
    if output is not None:
        if len(inputs) > 1 or len(found) != 1:
            raise OptionError(f"-o names one output, but several inputs were given ({len(found)} model files); "
                              "use --out-dir")
        return [Job(Path(found[0][0]), Path(output))]
    jobs: list[Job] = []
    seen: dict[str, str] = {}
    places: dict[tuple[str, str | None], str] = {}
    folder_paths: dict[str, Path] = {}

    def path_in(folder: str, name: str) -> Path:  # a Path made from its folder's: pathlib parses just the name
        parent = folder_paths.get(folder)
        if parent is None:
            parent = folder_paths[folder] = Path(folder)
        return parent / name

    for path, root in found:
        folder, name = os.path.split(path)
        stem = name if name.endswith(".") else os.path.splitext(name)[0]  # as pathlib's stem
        if target_dir is None:
            target = os.path.join(folder, output_name(stem, extension))
        else:
            place = places.get((folder, root))
            if place is None:  # the folder's place below --out-dir, as found below its root
                relative = os.path.relpath(folder or os.curdir, root) if root is not None else os.curdir
                place = places[folder, root] = target_dir if relative == os.curdir else os.path.join(target_dir,
                                                                                                       relative)
            target = os.path.join(place, output_name(stem, extension))
            if not _inside(_real(target, folders), target_dir):
                raise OptionError(f"{path} would be written outside --out-dir ({target}); refusing")
        key = os.path.normcase(os.path.abspath(target))
        if key in seen:
            raise OptionError(f"{seen[key]} and {path} would both write {target}; rename one or convert them apart")
        seen[key] = path
        jobs.append(Job(path_in(folder, name), path_in(*os.path.split(target))))
    return jobs


def up_to_date(job: Job, fingerprint: str, extra_outputs: tuple[Path, ...] = ()) -> bool:
    """Whether `job.output` was made by these options from the input and companions as they are now.

    The output must record the same options fingerprint, the input's present size and SHA-256, the
    same of every companion file it records (MTL, textures, buffers), and none of the files it recorded
    as missing may have appeared since; file times are not trusted (``cp -p``, ``tar``, ``rsync -a`` and
    artifact caches restore old ones). `extra_outputs` (a preview picture) must exist too.
    """
    try:
        if any(not p.is_file() for p in extra_outputs):
            return False
        meta = read_metadata(job.output)
        if meta is None or meta.get("options") != fingerprint:
            return False
        folder = job.input.parent
        if not _same_content(job.input, meta["input"]):
            return False
        # (glTF drops empty lists from its extras, as pygltflib did)
        if not all(_same_content(folder / c["path"], c) for c in meta.get("companions", [])):
            return False
        return not any((folder / name).exists() for name in meta.get("missing", []))
    except (OSError, TypeError, KeyError, AttributeError, ValueError):  # an older or foreign record: convert
        return False


def _same_content(path: Path, recorded: dict) -> bool:
    """Whether the file at `path` has the recorded size and SHA-256 (the size first: no hashing when it
    differs)."""
    if not isinstance(recorded, dict) or path.stat().st_size != recorded["size"]:
        return False
    return FileIdentity.of_file(path).sha256 == recorded["sha256"]


_busy = False  # in a worker: whether a conversion is running (see _on_interrupt)


class _WorkerTerminated(BaseException):
    """A worker told to stop (SIGTERM: its parent was interrupted or died) while converting."""


@dataclass(frozen=True)
class PreviewRequest:
    """The preview picture a batch (of one model) makes besides its output.

    Attributes
    ----------
    path : str or None
        The PNG to write; None: no picture.
    options : PreviewOptions or None
        Its look; None: the defaults.
    compare : bool
        The source model beside the voxels.
    """

    path: str | None = None
    options: PreviewOptions | None = None
    compare: bool = False


def _convert_job(job: Job, options: ConvertOptions, preview: PreviewRequest | None,
                 on_stage: Callable[[str], None] | None = None) -> FileReport:
    """Convert one job in a worker (or this process), which a stop signal unwinds cleanly (`convert_job`)."""
    global _busy, _stopping
    _busy, _stopping = True, False
    try:
        return convert_job(job, options, preview, on_stage=on_stage)
    except _WorkerTerminated:  # the atomic writer has removed its temp files on the way out
        os._exit(143)
    finally:
        _busy = False
        if _terminated:  # SIGTERM came while Ctrl-C was unwinding this job: end now that it has cleaned up
            os._exit(143)


def convert_job(job: Job, options: ConvertOptions, preview: PreviewRequest | None = None, *,
                on_stage: Callable[[str], None] | None = None,
                on_read: Callable[[LoadedModel], None] | None = None) -> FileReport:
    """Convert one job; a user error (or a bug) becomes a failed report, so one bad file does not stop a
    batch. `on_stage` and `on_read` are `api.convert`'s."""
    preview = preview or PreviewRequest()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VoxelizeWarning)  # the report lists them
        try:
            return convert(job.input, job.output, options, preview=preview.path, preview_options=preview.options,
                           preview_compare=preview.compare, on_stage=on_stage, on_read=on_read)
        except VoxelizeError as err:
            if isinstance(err, OptionError):
                err.with_path(str(job.input))
            return failed_report(job, options, err.one_line())
        except MemoryError:
            return failed_report(job, options, f"{job.input}: not enough memory; use a larger --block-size")
        except Exception as err:  # a bug in voxelize: this file failed, the batch goes on
            return failed_report(job, options, internal_error_line(err, job.input))


def internal_error_line(err: BaseException, path) -> str:
    return (f"{path}: internal error: {err.__class__.__name__}: {str(err)[:200]} (please report it with the "
            "command and the file)")


def failed_report(job: Job, options: ConvertOptions, error: str) -> FileReport:
    return FileReport(input=str(job.input), output=str(job.output), status="failed", error=error, mode=options.mode)


def _on_interrupt(signum, frame) -> None:
    """Ctrl-C in a worker: stop the conversion at work (its atomic writes clean up after themselves);
    an idle worker just waits for the pool to send it home, without a traceback."""
    _stop(KeyboardInterrupt)


def _on_terminate(signum, frame) -> None:
    """SIGTERM in a worker (sent by its parent when the batch is interrupted, or by the kernel when the
    parent dies): stop now; a conversion at work unwinds first, so its temp files go. It ends the worker
    even when a Ctrl-C is unwinding the job already (which `_stop` does not interrupt): the worker would
    otherwise go on to the next job."""
    global _terminated
    if not _busy:
        os._exit(143)
    _terminated = True
    _stop(_WorkerTerminated)


_stopping = False  # in a worker: a stop signal is unwinding the conversion
_terminated = False  # in a worker: SIGTERM came during a job; the worker ends when the job has unwound


def _stop(error: type[BaseException]) -> None:
    """Unwind the conversion at work with `error`, once: a second signal (Ctrl-C reaches the workers and
    the parent, which then sends SIGTERM) must not cut the first one's clean-up of temp files short."""
    global _stopping
    if _busy and not _stopping:
        _stopping = True
        raise error


def _worker_init(threads: int) -> None:
    os.environ["VOXELIZE_THREADS"] = str(threads)  # the cores are shared among the workers
    share_decoded_textures()  # the models of a batch often share a texture: decode it once a worker
    signal.signal(signal.SIGINT, _on_interrupt)
    signal.signal(signal.SIGTERM, _on_terminate)
    _die_with_parent()


def _die_with_parent() -> None:
    """Ask Linux to send this worker SIGTERM when its parent dies (even by SIGKILL), so no orphan keeps
    converting and holding the caller's stderr open; elsewhere, nothing."""
    parent = os.getppid()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request took hold
        os._exit(143)


def run_jobs(jobs: list[Job], options: ConvertOptions, preview: PreviewRequest | None, workers: int,
             on_done: Callable[[int, FileReport], None] | None = None,
             on_stage: Callable[[str], None] | None = None) -> list[FileReport]:
    """Convert `jobs` with up to `workers` processes; reports in job order.

    `on_done(i, report)` is called in this process as each job finishes; `on_stage(name)` (one
    process only) as a conversion moves from stage to stage. Ctrl-C (KeyboardInterrupt) cancels
    what has not started and propagates; the workers get it too, and the atomic writer leaves no
    partial file.
    """
    reports: list[FileReport | None] = [None] * len(jobs)
    if workers <= 1 or len(jobs) <= 1:
        share_decoded_textures(SHARED_TEXTURE_BYTES if len(jobs) > 1 else 0)
        try:
            for i, job in enumerate(jobs):
                report = reports[i] = _convert_job(job, options, preview, on_stage)
                if on_done:
                    on_done(i, report)
        finally:
            share_decoded_textures(0)  # this process may go on (the library's caller): let them go
        return reports  # type: ignore[return-value]
    import multiprocessing  # only batches of several files pay for the pool's imports
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    threads = max(1, worker_threads() // workers)
    with DeferredStops() as stops:  # a signal stops the batch between waits, never inside the pool's locks
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_init,
                                   initargs=(threads,))
        futures: dict = {}
        try:
            futures = {pool.submit(_convert_job, job, options, preview): i for i, job in enumerate(jobs)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=_STOP_POLL_SECONDS, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=lambda f: futures[f]):
                    i = futures[future]
                    reports[i] = _report_of(future, jobs[i], options)
                    if on_done:
                        on_done(i, reports[i])
                stops.check()
        except BaseException:  # Ctrl-C, SIGTERM: stop the workers too (they remove their temp files), then wait
            _stop_workers(list(getattr(pool, "_processes", {}).values()))
            pool.shutdown(wait=True, cancel_futures=True)
            for future, i in futures.items():  # what finished meanwhile is reported as done, not as not run
                if reports[i] is None and future.done() and not future.cancelled() and future.exception() is None:
                    reports[i] = future.result()
                    if on_done:
                        on_done(i, reports[i])
            raise
        pool.shutdown(wait=True)
    return reports  # type: ignore[return-value]


_WORKER_GRACE_SECONDS = 20  # a terminated worker's job unwinds and removes its temp files well within this


def _stop_workers(processes: list) -> None:
    """SIGTERM to each worker, then wait for them to end (`_WORKER_GRACE_SECONDS` at most) and SIGKILL any
    left: the pool's shutdown waits for its workers, and one that never ended would hold the batch for good."""
    import time
    from multiprocessing.connection import wait as wait_for

    for process in processes:
        try:
            process.terminate()
        except (OSError, ValueError):
            pass
    sentinels = {}
    for process in processes:
        try:
            sentinels[process.sentinel] = process
        except ValueError:  # closed already
            pass
    deadline = time.monotonic() + _WORKER_GRACE_SECONDS
    while sentinels and time.monotonic() < deadline:
        for ended in wait_for(list(sentinels), timeout=max(0.0, deadline - time.monotonic())):
            sentinels.pop(ended, None)
    for process in sentinels.values():
        try:
            process.kill()
        except (OSError, ValueError):
            pass


def _report_of(future, job: Job, options: ConvertOptions) -> FileReport:
    """The report a finished job's future holds; a worker that died, or a result that could not come back,
    is this file's failure, not the batch's."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return future.result()
    except BrokenProcessPool:  # a worker was killed (OOM killer, kill -9)
        return failed_report(job, options, f"{job.input}: the worker process converting it died (killed, or out "
                             "of memory); convert it alone to see why")
    except Exception as err:
        return failed_report(job, options, internal_error_line(err, job.input))


def skipped_report(job: Job, options: ConvertOptions) -> FileReport:
    return FileReport(input=str(job.input), output=str(job.output), status="skipped", mode=options.mode)


def not_run_report(job: Job, options: ConvertOptions) -> FileReport:
    """The report of a job that has not reported yet (what stays of it when the batch is interrupted)."""
    return FileReport(input=str(job.input), output=str(job.output), status="not run", mode=options.mode,
                      error="the batch was interrupted before this file was converted")


__all__ = ["Job", "plan", "up_to_date", "run_jobs", "skipped_report", "not_run_report", "options_fingerprint"]
