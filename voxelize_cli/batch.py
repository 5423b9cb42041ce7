"""Batches: the one engine that the command line and the library run (`convert_many`): what is up to date is
skipped, the rest converted here (worker processes) or on a Dask cluster, and every job reported in plan
order (`plan` makes the jobs); Ctrl-C and SIGTERM stop it cleanly.
"""

from __future__ import annotations

import os
import signal
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .api import ConvertOptions, FileReport, convert
from .errors import OptionError, VoxelizeError, VoxelizeWarning, wants_traceback
from .identity import options_fingerprint
from .io import writer_for
from .io.atomic import is_stream, same_file
from .io.registry import WriterFormat
from .io.textures import SHARED_TEXTURE_BYTES, share_decoded_textures
from .plan import CASE_FOLDS, Job, plan, up_to_date
from .prefetch import ReadAhead
from .signals import DeferredStops
from .threads import run_threads, worker_threads

if TYPE_CHECKING:
    from .preview import PreviewOptions

_STOP_POLL_SECONDS = 0.1  # how soon a batch of several processes acts on Ctrl-C or SIGTERM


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
                 on_stage: Callable[[str], None] | None = None, read_ahead: ReadAhead | None = None) -> FileReport:
    """Convert one job in a worker (or this process), which a stop signal unwinds cleanly (`convert_job`)."""
    global _busy, _stopping
    _busy, _stopping = True, False
    try:
        return convert_job(job, options, preview, on_stage=on_stage, read_ahead=read_ahead)
    except _WorkerTerminated:  # the atomic writer has removed its temp files on the way out
        os._exit(143)
    finally:
        _busy = False
        if _terminated:  # SIGTERM came while Ctrl-C was unwinding this job: end now that it has cleaned up
            os._exit(143)


def convert_job(job: Job, options: ConvertOptions, preview: PreviewRequest | None = None, *,
                on_stage: Callable[[str], None] | None = None, read_ahead: ReadAhead | None = None) -> FileReport:
    """Convert one job; a user error (or a bug) becomes a failed report, so one bad file does not stop a
    batch. `on_stage` and `read_ahead` are `api.convert`'s."""
    preview = preview or PreviewRequest()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VoxelizeWarning)  # the report lists them
        try:
            return convert(job.input, job.output, options, preview=preview.path, preview_options=preview.options,
                           preview_compare=preview.compare, on_stage=on_stage, read_ahead=read_ahead)
        except VoxelizeError as err:
            if isinstance(err, OptionError):
                err.with_path(str(job.input))
            return failed_report(job, options, err.one_line())
        except MemoryError:
            return failed_report(job, options, f"{job.input}: not enough memory; use a larger --block-size")
        except Exception as err:  # a bug in voxelize: this file failed, the batch goes on
            if wants_traceback():  # -v: what to report, from the worker that met it
                traceback.print_exc()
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
             on_stage: Callable[[str], None] | None = None, read_ahead: ReadAhead | None = None,
             threads: int | None = None) -> list[FileReport]:
    """Convert `jobs` with up to `workers` processes, each conversion on `threads` threads (None: the CPUs
    shared among the processes, so that they and their threads do not multiply); reports in job order.

    `on_done(i, report)` is called in this process as each job finishes; `on_stage(name)` (one
    process only) as a conversion moves from stage to stage; `read_ahead` (one process only) is offered
    to each job's reader. Ctrl-C (KeyboardInterrupt) cancels
    what has not started and propagates; the workers get it too, and the atomic writer leaves no
    partial file.
    """
    reports: list[FileReport | None] = [None] * len(jobs)
    if workers > 1 and len(jobs) > 1:
        workers = workers_descriptors_allow(workers)
    if workers <= 1 or len(jobs) <= 1:
        share_decoded_textures(SHARED_TEXTURE_BYTES if len(jobs) > 1 else 0)
        try:
            for i, job in enumerate(jobs):
                with run_threads(threads):
                    report = reports[i] = _convert_job(job, options, preview, on_stage, read_ahead)
                if on_done:
                    on_done(i, report)
        finally:
            share_decoded_textures(0)  # this process may go on (the library's caller): let them go
        return reports  # type: ignore[return-value]
    import multiprocessing  # only batches of several files pay for the pool's imports
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    threads = threads or max(1, worker_threads() // workers)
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


#: open files a batch needs in this process, and more for each worker process (its pipes, its result queue)
_BASE_DESCRIPTORS, _DESCRIPTORS_A_WORKER = 16, 8


def workers_descriptors_allow(workers: int) -> int:
    """`workers`, or fewer when the open-file limit (RLIMIT_NOFILE) would not hold their pipes: the soft limit
    is raised to the hard one first where that helps; fewer workers than asked say so in a warning."""
    if workers <= 1:
        return workers
    try:
        import resource
    except ImportError:  # not POSIX
        return workers
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = _BASE_DESCRIPTORS + _DESCRIPTORS_A_WORKER * workers
    if soft != resource.RLIM_INFINITY and soft < need:
        raised = need if hard == resource.RLIM_INFINITY else min(need, hard)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (raised, hard))
            soft = raised
        except (OSError, ValueError):
            pass
    if soft == resource.RLIM_INFINITY or soft >= need:
        return workers
    fit = max(1, (soft - _BASE_DESCRIPTORS) // _DESCRIPTORS_A_WORKER)
    warnings.warn(f"the open-file limit ({soft}, ulimit -n) holds {fit} worker process{'es' if fit > 1 else ''}, "
                  f"not {workers}: converting with {fit}", VoxelizeWarning, stacklevel=2)
    return fit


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


@dataclass
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    reports : list of FileReport
        One per job, in plan order: converted, failed, skipped (up to date), or "not run" (stopped first).
    stopped : KeyboardInterrupt or None
        The Ctrl-C (KeyboardInterrupt) or SIGTERM (`errors.Terminated`) that ended the batch early; None: it ran
        to the end.
    """

    reports: list[FileReport]
    stopped: KeyboardInterrupt | None = None


def prepare(inputs: list[str | os.PathLike], options: ConvertOptions, *, output: str | os.PathLike | None = None,
            out_dir: str | os.PathLike | None = None, preview: PreviewRequest | None = None,
            workers: int | None = None, report: str | os.PathLike | None = None) -> list[Job]:
    """A batch's jobs (`plan.plan`), once its options and their combination are checked: what
    `convert_many` runs, for the command line and `cluster.convert_many` alike.

    Parameters
    ----------
    inputs : list of path
        Model files, and folders walked for them.
    options : ConvertOptions
    output, out_dir : path or None
        One output file (one input only), or a folder that the outputs mirror the inputs' layout in.
    preview : PreviewRequest or None
        A picture besides the output (one input only).
    workers : int or None
        Processes for `convert_many` (at least 1).
    report : path or None
        Where a report of the batch goes (not ``-``, stdout): it may not be any file the batch reads or
        writes (`check_report_path`).

    Raises
    ------
    OptionError
        Naming the fields (``block_size``, ``workers``, ``output``, ``out_dir``, ``preview``, ...).
    """
    options.check()
    if workers is not None and workers < 1:
        raise OptionError(f"{{workers}} must be at least 1, not {workers}", fields=("workers",))
    if output is not None and out_dir is not None:
        raise OptionError("give {output} or {out_dir}, not both", fields=("output", "out_dir"))
    work = plan([os.fspath(p) for p in inputs], None if output is None else os.fspath(output),
                None if out_dir is None else os.fspath(out_dir), options.format)
    if preview is not None and preview.path is not None and len(work) > 1:
        raise OptionError("{preview} names one picture, but several inputs were given", fields=("preview",))
    if preview is not None and preview.compare and preview.path is None:
        raise OptionError("{preview_compare} needs {preview} FILE.png", fields=("preview_compare", "preview"))
    for output in _one_output_an_extension(work):
        fmt = writer_for(Path(output), options.format)
        options.check_writer(fmt)  # each output's writer can
        files = len(fmt.file_names("x"))
        if files > 1 and is_stream(output):
            raise OptionError(f"{{output}} {output} is a stream (a pipe, a device, the standard output), which takes "
                              f"one file, but {fmt.name} writes {files}; use a single-file format (--format glb)",
                              fields=("output",))
    planned = planned_files(work, options)
    check_side_files_spare_companions(work, options, planned)
    if preview is not None and preview.path is not None and work:
        picture = os.fspath(preview.path)
        where = _place(picture)
        if where in planned or same_file(picture, work[0].input_text):
            raise OptionError(f"{{preview}} {picture} is also a file this conversion reads or writes; choose another "
                              "picture", fields=("preview",))
        planned[where] = f"the {picture} preview"
    if report is not None:
        check_report_path(report, work, planned)
    return work


def _one_output_an_extension(work: list[Job]) -> list[str]:
    """The first output path of each extension among the jobs' (as the user gave it: what messages name)."""
    first: dict[str, str] = {}
    for job in work:
        first.setdefault(os.path.splitext(job.output_text)[1].lower(), job.output_text)
    return list(first.values())


def _place(path: str | os.PathLike, folders: dict[str, str] | None = None) -> str:
    """A file's place, to compare: its folder made absolute (once a folder, with a `folders` cache: a batch has
    many files in few folders) and its name as the file system compares names."""
    folder, name = os.path.split(os.fspath(path))
    absolute = folders.get(folder) if folders is not None else None
    if absolute is None:
        absolute = os.path.join(os.path.normcase(os.path.abspath(folder or os.curdir)), "")
        if folders is not None:
            folders[folder] = absolute
    return absolute + (os.path.normcase(name) if CASE_FOLDS else name)


def planned_files(work: list[Job], options: ConvertOptions) -> dict[str, str]:
    """Every file the batch writes (each output and its side files, `WriterFormat.file_names`), by its absolute
    path, to the input it comes from. Planned before anything is written: `OptionError` when one would be
    another job's output or side file, or one of the batch's inputs (a `--format obj` batch whose ``a.obj``
    writes the ``a.voxel.mtl`` that ``b.obj`` is, say)."""
    folders: dict[str, str] = {}
    inputs = {_place(job.input_text, folders): job.input_text for job in work}
    planned: dict[str, str] = {}
    formats: dict[str, WriterFormat] = {}  # by extension
    for job in work:
        folder, name = os.path.split(job.output_text)
        extension = os.path.splitext(name)[1].lower()
        fmt = formats.get(extension)
        if fmt is None:
            fmt = formats[extension] = writer_for(Path(job.output_text), options.format)
        mine = _place(job.input_text, folders)
        for written in fmt.file_names(name):
            where = _place(os.path.join(folder, written), folders)
            if where == mine:
                raise OptionError(f"the output {os.path.join(folder, written)} would overwrite the input; choose "
                                  "another {output}", fields=("output",))
            if where in inputs:
                raise OptionError(f"{job.input_text} would write {os.path.join(folder, written)}, which is an input "
                                  "of this batch; convert them apart, or use {out_dir}", fields=("out_dir",))
            if planned.setdefault(where, job.input_text) != job.input_text:
                raise OptionError(f"{planned[where]} and {job.input_text} would both write "
                                  f"{os.path.join(folder, written)}; rename one or convert them apart")
    return planned


def check_side_files_spare_companions(work: list[Job], options: ConvertOptions, planned: dict[str, str]) -> None:
    """`OptionError` when a side file one job writes (an OBJ output's .mtl or palette PNG, a glTF's .bin) is a
    file another job's model reads: ``b.obj``'s own library named ``a.voxel.mtl`` was replaced by ``a.obj``'s
    (and b came out white). The models' companions are looked up (`io.companion_files`) only in a batch of
    several files with a format that writes side files."""
    if len(work) < 2:
        return
    if not any(writer_for(Path(output), options.format).side_files for output in _one_output_an_extension(work)):
        return
    from .io import companion_files

    load = options.load_options()
    for job in work:
        try:
            read = companion_files(job.input, load)
        except (OSError, VoxelizeError):
            continue  # the conversion says what is wrong with the file
        for path in read:
            writer = planned.get(_place(path))
            if writer is not None and writer != job.input_text:
                raise OptionError(f"{writer} would write {path}, which {job.input_text} reads; convert them apart, "
                                  "or use {out_dir}", fields=("out_dir",))


def check_report_path(report: str | os.PathLike, work: list[Job], planned: dict[str, str]) -> None:
    """`OptionError` when the report would replace an input, a file an input reads (its MTL, textures,
    buffers: looked up only when the report's path is there already and is not a report), or a file the batch
    writes."""
    path = os.fspath(report)
    name = os.path.basename(path)
    key = _place(path)
    if key in planned:
        raise OptionError(f"{{report}} {path} is also what {planned[key]} writes; choose another report path",
                          fields=("report",))
    folders: dict[str, str] = {}
    # the same place, or the same file by another spelling of its folder (a link): names are compared first
    if any(_place(job.input_text, folders) == key or os.path.basename(job.input_text) == name and same_file(job.input_text, path)
           for job in work):
        raise OptionError(f"{{report}} {path} is an input of this batch; choose another report path",
                          fields=("report",))
    if os.path.isfile(path) and not _is_report(path):
        from .io import companion_files

        for job in work:
            try:
                read = companion_files(job.input)
            except (OSError, VoxelizeError):
                continue  # the conversion says what is wrong with the file
            if any(_place(p) == key or same_file(p, path) for p in read):
                raise OptionError(f"{{report}} {path} is a file that {job.input_text} reads; choose another report "
                                  "path", fields=("report",))


def _is_report(path: str) -> bool:
    """Whether `path` holds a voxelize report (a JSON object with "files"), which a new one may replace."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError:
        return False
    return head.lstrip().startswith(b"{") and b'"files"' in head



def make_output_folders(work: list[Job], out_dir: str | os.PathLike | None) -> list[str]:
    """Create `out_dir` and, below it, each job's output folder (each folder once); nothing without `out_dir`
    (outputs beside their inputs, or the one the caller named, go where folders are). Returns the folders it
    made, parents first (for `remove_empty_folders`)."""
    if out_dir is None:
        return []
    made: list[str] = []
    for folder in dict.fromkeys([os.fspath(out_dir), *(os.path.dirname(job.output_text) for job in work)]):
        missing = []
        while folder and not os.path.isdir(folder):
            missing.append(folder)
            folder = os.path.dirname(folder)
        for path in reversed(missing):
            os.makedirs(path, exist_ok=True)
            made.append(path)
    return made


def remove_empty_folders(made: list[str]) -> None:
    """Remove the folders of `made` (`make_output_folders`) that are still empty, children first: what an
    interrupted or failed batch would leave behind. A folder that holds anything stays."""
    for folder in reversed(made):
        try:
            os.rmdir(folder)
        except OSError:  # not empty (or gone)
            pass


def touch_outputs(job: Job, options: ConvertOptions, extra: tuple[Path, ...] = ()) -> None:
    """Give an up-to-date output (its side files, and `extra`: a preview) the time of now: its content is
    what this run would write, and make compares times (after ``touch model.obj`` it would run again every
    time). A file that cannot be touched (read-only) keeps its time."""
    fmt = writer_for(job.output, options.format)
    for path in (*(job.output.parent / name for name in fmt.file_names(job.output.name)), *extra):
        try:
            os.utime(path)
        except OSError:
            pass


def convert_many(work: list[Job], options: ConvertOptions, *, force: bool = False, touch: bool = True,
                 preview: PreviewRequest | None = None, workers: int | None = None, client: object | None = None,
                 connect: Callable[[], object] | None = None,
                 on_done: Callable[[int, FileReport], None] | None = None,
                 on_start: Callable[[], None] | None = None,
                 on_stage: Callable[[str], None] | None = None, read_ahead: ReadAhead | None = None,
                 threads: int | None = None) -> BatchResult:
    """Convert the jobs of a plan (`plan.plan`) that are not up to date: here, in up to `workers` processes, or
    on a Dask cluster (`client`, or `connect`). The command line and `cluster.convert_many` both run this.

    Parameters
    ----------
    work : list of Job
    options : ConvertOptions
        Checked already (`ConvertOptions.check`).
    force : bool
        Convert the jobs whose output is up to date too.
    touch : bool
        Give each up-to-date output the time of now (`touch_outputs`), as make expects of a target it ran for.
    preview : PreviewRequest or None
        A picture besides the output (a batch of one job): it too must exist for the job to be up to date.
    workers : int or None
        Processes here (None: one a core), never more than the jobs to convert.
    client : distributed.Client or None
        The caller's client to convert on (left open).
    connect : callable or None
        Gives a `distributed.Client` to convert on; called only when there is something to convert (so an
        unreachable scheduler is an error before any progress), and that client is closed at the end.
    on_done : callable or None
        ``on_done(i, report)`` for each job: the skipped ones first, then each as it finishes.
    on_start : callable or None
        Called once the skipped jobs are reported, before the first conversion.
    on_stage : callable or None
        ``on_stage(name)`` as a conversion moves from stage to stage (one process here only).
    read_ahead : prefetch.ReadAhead or None
        A model file read (and parsed) ahead: the reader takes it if a job converted in this process reads
        that very file, unchanged.
    threads : int or None
        Threads for each conversion here (None: the CPUs shared among the processes); the outputs are the same
        for any number. A cluster's workers keep their own (one a conversion, or their ``VOXELIZE_THREADS``).

    Raises
    ------
    VoxelizeError
        A file that an option names cannot be read (`identity.options_fingerprint`), or `connect`'s error.
    """
    fingerprint = options_fingerprint(options)  # reads the files that options name
    extra = (Path(preview.path),) if preview is not None and preview.path else ()
    todo = [i for i, job in enumerate(work) if force or not up_to_date(job, fingerprint, extra)]
    reports = [skipped_report(job, options) for job in work]
    for i in todo:  # until its conversion reports: never counted as up to date, even after Ctrl-C
        reports[i] = not_run_report(work[i], options)
    converting = set(todo)
    if touch:
        for i, job in enumerate(work):
            if i not in converting:
                touch_outputs(job, options, extra)
    made = connect() if connect is not None and client is None and todo else None
    client = client if client is not None else made
    for i in range(len(work)):
        if i not in converting and on_done:
            on_done(i, reports[i])
    if on_start:
        on_start()

    def done(k: int, report: FileReport) -> None:
        reports[todo[k]] = report
        if on_done:
            on_done(todo[k], report)

    chosen = [work[i] for i in todo]
    try:
        if client is not None:
            from .cluster import run_jobs_on_cluster

            run_jobs_on_cluster(chosen, options, client, on_done=done)
        else:
            run_jobs(chosen, options, preview, min(workers or worker_threads(), max(1, len(todo))), on_done=done,
                     on_stage=on_stage, read_ahead=read_ahead, threads=threads)
    except KeyboardInterrupt as stop:  # Ctrl-C or SIGTERM: the reports still say what was done
        return BatchResult(reports, stop)
    finally:
        if made is not None:
            from .cluster import close_client

            close_client(made)
    return BatchResult(reports)


__all__ = ["BatchResult", "Job", "PreviewRequest", "convert_many", "convert_job", "make_output_folders", "plan",
           "prepare", "up_to_date", "run_jobs", "skipped_report", "not_run_report"]
