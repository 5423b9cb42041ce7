"""Batches on a real Dask cluster (issue 17): a scheduler and two worker processes on 127.0.0.1, started with
Dask's own commands, stopped (and killed if need be) after each test."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, need_models

pytest.importorskip("distributed")

VOXELIZE = str(Path(sys.executable).parent / "voxelize")
DASK = str(Path(sys.executable).parent / "dask")
MODELS = ["spot", "box_textured", "cesium_milk_truck", "obj_vertex_colors", "broken_obj_missing_texture",
          "broken_gltf_missing_bin", "texture_transform_test"]


class Cluster:
    """`dask scheduler` and `dask worker` processes (no nanny: a killed worker stays dead)."""

    def __init__(self, folder: Path, workers: int = 2, worker_args: tuple[str, ...] = ("--no-nanny",),
                 env: dict | None = None):
        self.folder = folder
        self.env = {**os.environ, **(env or {})}
        scheduler_file = folder / "scheduler.json"
        self.processes = [self._start(DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(scheduler_file))]
        deadline = time.monotonic() + 60
        while not scheduler_file.exists():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        self.address = json.loads(scheduler_file.read_text())["address"]
        self.workers = [self._start(DASK, "worker", self.address, "--nthreads", "1", *worker_args, "--no-dashboard",
                                    "--host", "127.0.0.1") for _ in range(workers)]
        self.processes += self.workers
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)

    def _start(self, *command: str) -> subprocess.Popen:
        log = open(self.folder / f"log{len(getattr(self, 'processes', []))}.txt", "wb")
        return subprocess.Popen(command, stdout=log, stderr=log, cwd=self.folder, start_new_session=True,
                                env=self.env)

    @property
    def scheduler(self) -> subprocess.Popen:
        return self.processes[0]

    def stop(self) -> None:
        for process in self.processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)  # with a nanny: its worker process too
        for process in self.processes:
            process.wait(timeout=30)


@pytest.fixture
def cluster(tmp_path):
    folder = tmp_path / "cluster"
    folder.mkdir()
    running = Cluster(folder)
    yield running
    running.stop()


def tree(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def voxelize(*args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([VOXELIZE, *args], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


def shared_batch(tmp_path: Path) -> Path:
    source = tmp_path / "assets"
    for name in MODELS:
        shutil.copytree(need_models() / name, source / name)
    return source


def test_a_cluster_batch_is_byte_identical_to_a_local_one(tmp_path, cluster):
    source = shared_batch(tmp_path)
    local = voxelize(str(source), "--out-dir", str(tmp_path / "local"), "--jobs", "1", "--resolution", "24",
                     "--report", str(tmp_path / "local.json"))
    remote = voxelize(str(source), "--out-dir", str(tmp_path / "remote"), "--resolution", "24", "-v",
                      "--scheduler", cluster.address, "--report", str(tmp_path / "remote.json"))
    assert local.returncode == remote.returncode == 1  # the model without its .bin fails in both
    assert "Traceback" not in remote.stderr
    assert tree(tmp_path / "local") == tree(tmp_path / "remote") and len(tree(tmp_path / "local")) >= 8
    mine = json.loads((tmp_path / "local.json").read_text())["files"]
    theirs = json.loads((tmp_path / "remote.json").read_text())["files"]
    assert [(f["status"], f.get("error"), f["warnings"], f.get("blocks")) for f in mine] == \
        [(f["status"], f.get("error"), f["warnings"], f.get("blocks")) for f in theirs]
    workers = {f.get("worker") for f in theirs if f["status"] == "converted"}
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)  # both did work
    assert "on the Dask worker tcp://127.0.0.1:" in remote.stderr  # -v says which
    # the same batch again: everything up to date, skipped in the client, nothing sent
    again = voxelize(str(source), "--out-dir", str(tmp_path / "remote"), "--resolution", "24",
                     env={"DASK_SCHEDULER_ADDRESS": cluster.address})
    assert "0 converted" in again.stderr and "skipped" in again.stderr


def many_crates(tmp_path: Path, n: int) -> Path:
    source = tmp_path / "crates"
    source.mkdir()
    for i in range(n):
        for suffix in ("obj", "mtl", "png"):
            data = (ROOT / "samples" / f"crate.{suffix}").read_bytes()
            (source / f"crate{i:02d}.{suffix}").write_bytes(data.replace(b"crate.mtl", f"crate{i:02d}.mtl".encode())
                                                            .replace(b"crate.png", f"crate{i:02d}.png".encode()))
    return source


def started(process: subprocess.Popen, lines: int, out: list[str]) -> None:
    """Read the batch's stderr until `lines` files are reported."""
    while sum(" -> " in line for line in out) < lines:
        line = process.stderr.readline()
        assert line, "".join(out)
        out.append(line)


def test_a_worker_killed_mid_batch_loses_nothing(tmp_path, cluster):
    source = many_crates(tmp_path, 16)
    batch = subprocess.Popen([VOXELIZE, str(source), "--out-dir", str(tmp_path / "out"), "--resolution", "160",
                              "--mode", "solid", "--scheduler", cluster.address], stderr=subprocess.PIPE, text=True)
    out: list[str] = []
    started(batch, 1, out)
    os.kill(cluster.workers[0].pid, signal.SIGKILL)  # its task at work runs again on the other worker
    _, rest = batch.communicate(timeout=600)
    assert batch.returncode == 0, "".join(out) + rest
    assert "16 converted" in rest and "Traceback" not in rest
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == [f"crate{i:02d}.voxel.glb" for i in range(16)]  # each once, no temp files


def test_the_scheduler_lost_mid_batch_keeps_what_was_written(tmp_path, cluster):
    from voxelize_cli import ConvertOptions
    from voxelize_cli.cluster import close_client, connect, convert_many

    source = many_crates(tmp_path, 12)
    client = connect(cluster.address)
    done = []

    def on_done(i, report):
        done.append(report)
        if len(done) == 2:
            cluster.scheduler.kill()

    try:
        reports = convert_many([source], tmp_path / "out", ConvertOptions(resolution=160, mode="solid"), client,
                               on_done=on_done)
    finally:
        close_client(client)  # may give up on the lost scheduler after its timeout: no failure of the files'
    converted = [r for r in reports if r.status == "converted"]
    failed = [r for r in reports if r.status == "failed"]
    assert len(converted) >= 2 and len(converted) + len(failed) == 12 and failed, [(r.status, r.error) for r in reports]
    assert all("lost the Dask scheduler" in r.error for r in failed), [r.error for r in failed]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(Path(r.output).name for r in converted)


def test_closing_a_client_that_cannot_reach_its_scheduler_is_no_error():
    import asyncio

    from voxelize_cli.cluster import close_client

    class Stuck:  # what distributed's Client.close does when the scheduler is gone and the timeout passes
        def __init__(self, error):
            self.error, self.timeouts = error, []

        def close(self, timeout):
            self.timeouts.append(timeout)
            raise self.error

    for error in (asyncio.TimeoutError("timed out after 5 s."), TimeoutError(), ConnectionResetError()):
        client = Stuck(error)
        close_client(client)
        assert client.timeouts == [5.0]
    with pytest.raises(RuntimeError):  # anything else is a real failure
        close_client(Stuck(RuntimeError("IOLoop is closed")))


def test_a_task_cancelled_on_the_cluster_goes_out_again(tmp_path, cluster):
    """Cancelled by another hand (another client, the dashboard) with the scheduler still there: not the
    file's failure, so the batch sends it again and converts every file, the same bytes as a local run."""
    from distributed import Future

    from voxelize_cli import ConvertOptions
    from voxelize_cli.cluster import connect, convert_many

    source = many_crates(tmp_path, 12)
    options = ConvertOptions(resolution=64)
    client = connect(cluster.address)
    cancelled = []

    def on_done(i, report):
        if not cancelled:  # everything in flight, by key, as another client would see it
            cancelled.extend(Future(key, client) for key in list(client.futures))
            client.cancel(cancelled)

    try:
        reports = convert_many([source], tmp_path / "out", options, client, on_done=on_done)
    finally:
        client.close(timeout=5)
    assert cancelled and [r.status for r in reports] == ["converted"] * 12, [(r.status, r.error) for r in reports]
    convert_many([source], tmp_path / "here", options)  # no client: here, one file at a time
    assert tree(tmp_path / "out") == tree(tmp_path / "here")


@pytest.mark.parametrize("how, code, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_ctrl_c_or_sigterm_cancels_the_pending_work(tmp_path, cluster, how, code, word):
    source = many_crates(tmp_path, 16)
    batch = subprocess.Popen([VOXELIZE, str(source), "--out-dir", str(tmp_path / "out"), "--resolution", "160",
                              "--mode", "solid", "--scheduler", cluster.address, "--report",
                              str(tmp_path / "report.json")], stderr=subprocess.PIPE, text=True)
    out: list[str] = []
    started(batch, 1, out)
    batch.send_signal(getattr(signal, how))
    _, rest = batch.communicate(timeout=120)
    assert batch.returncode == code and "Traceback" not in rest, rest
    assert f"voxelize: {word}" in rest
    statuses = [f["status"] for f in json.loads((tmp_path / "report.json").read_text())["files"]]
    assert "not run" in statuses and statuses.count("converted") >= 1
    assert all(p.name.endswith(".voxel.glb") for p in (tmp_path / "out").iterdir())  # no temp files


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    result = voxelize(str(ROOT / "samples" / "crate.obj"), "-o", str(tmp_path / "c.glb"), "--scheduler",
                      "tcp://127.0.0.1:9", timeout=120)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in result.stderr
    assert not (tmp_path / "c.glb").exists()


def test_a_library_on_a_continuation_line_goes_out_with_the_first_bundle(tmp_path, cluster):
    # An MTL library named on a continuation line (mtllib \ crate.mtl) and a comment after a name: the
    # bundle holds the library and its texture from the start (no job goes out twice), and the output is
    # the local one.
    from voxelize_cli import ConvertOptions, convert
    from voxelize_cli.cluster import bundle, connect, convert_many
    from voxelize_cli.plan import Job

    source = tmp_path / "src"
    source.mkdir()
    for suffix in ("mtl", "png"):
        shutil.copy(ROOT / "samples" / f"crate.{suffix}", source)
    text = (ROOT / "samples" / "crate.obj").read_text().replace("mtllib crate.mtl", "mtllib \\\ncrate.mtl # wood")
    (source / "crate.obj").write_text(text)
    options = ConvertOptions(resolution=16)
    local = convert(source / "crate.obj", tmp_path / "local.glb", options)
    assert not local.warnings  # the continuation line reads the library
    sent = bundle(Job(source / "crate.obj", tmp_path / "out" / "crate.voxel.glb"), options)
    assert sorted(sent.files) == ["./crate.obj", "crate.mtl", "crate.png"]
    client = connect(cluster.address)
    try:
        (report,) = convert_many([source / "crate.obj"], tmp_path / "out", options, client)
    finally:
        client.close(timeout=5)
    assert report.status == "converted" and not report.warnings
    assert (tmp_path / "out" / "crate.voxel.glb").read_bytes() == (tmp_path / "local.glb").read_bytes()


def test_groups_taper_at_the_end_of_a_batch(tmp_path):
    from voxelize_cli.api import ConvertOptions
    from voxelize_cli.cluster import _group_size, _groups
    from voxelize_cli.plan import Job

    # 200 files on 2 threads: 200 // (8 x 2) = 12 a task, until fewer than 2 tasks' worth a thread remain:
    # then a quarter of what remains (rounded up): 44 left -> 11, 33 -> 9, 24 -> 6, 18 -> 5, 13 -> 4, 9 -> 3,
    # 6 -> 2, then one at a time
    assert [_group_size(200, 2, left) for left in (200, 48, 44, 33, 24, 18, 13, 9, 6, 4, 1)] == \
        [12, 12, 11, 9, 6, 5, 4, 3, 2, 1, 1]
    source = many_crates(tmp_path, 200)
    jobs = [Job(path, tmp_path / "out" / path.name) for path in sorted(source.glob("*.obj"))]
    bundles, failed = {}, []
    groups = list(_groups(jobs, ConvertOptions(resolution=12), 2, bundles, lambda i, r: failed.append(i)))
    assert [len(g) for g in groups] == [12] * 13 + [11, 9, 6, 5, 4, 3, 2, 1, 1, 1, 1] and not failed
    assert [i for g in groups for i in g] == list(range(200)) and sorted(bundles) == list(range(200))


def test_small_files_travel_in_groups_and_come_back_as_local_ones(tmp_path, cluster):
    from voxelize_cli.cluster import GROUP_FILES, TASKS_PER_THREAD, _group_size

    assert _group_size(40, 2) == 2 and _group_size(7, 2) == 1 and _group_size(100_000, 2) == GROUP_FILES
    assert _group_size(48, 2) == 48 // (TASKS_PER_THREAD * 2) == 3  # 48 files on 2 threads: 3 a task
    source = many_crates(tmp_path, 48)
    local = voxelize(str(source), "--out-dir", str(tmp_path / "local"), "--jobs", "1", "--resolution", "12",
                     "--report", str(tmp_path / "local.json"))
    remote = voxelize(str(source), "--out-dir", str(tmp_path / "remote"), "--resolution", "12",
                      "--scheduler", cluster.address, "--report", str(tmp_path / "remote.json"))
    assert local.returncode == remote.returncode == 0, remote.stderr
    assert tree(tmp_path / "local") == tree(tmp_path / "remote") and len(tree(tmp_path / "local")) == 48
    files = json.loads((tmp_path / "remote.json").read_text())["files"]
    assert [f["input"] for f in files] == [f["input"] for f in json.loads((tmp_path / "local.json").read_text())["files"]]
    assert {f["status"] for f in files} == {"converted"}


def test_compressed_glb_from_the_cluster_is_the_local_one(tmp_path, cluster):
    # --compress travels with the options and codes on the workers (their threads too): the same bytes
    source = many_crates(tmp_path, 4)
    local = voxelize(str(source), "--out-dir", str(tmp_path / "local"), "--jobs", "1", "--resolution", "12",
                     "--compress")
    remote = voxelize(str(source), "--out-dir", str(tmp_path / "remote"), "--resolution", "12", "--compress",
                      "--scheduler", cluster.address)
    assert local.returncode == remote.returncode == 0, remote.stderr
    assert tree(tmp_path / "local") == tree(tmp_path / "remote") and len(tree(tmp_path / "local")) == 4
    assert all(b"EXT_meshopt_compression" in path.read_bytes() for path in (tmp_path / "remote").iterdir())


def test_a_file_that_kills_its_workers_fails_alone(tmp_path):
    # Workers with a nanny (a dead worker is restarted) that die on a model named *poison*; the scheduler
    # gives up on a task after its first death (allowed-failures 0). The poison shares its task with two
    # other files: the task fails, each of its files goes out alone, and only the poison fails.
    folder = tmp_path / "cluster"
    folder.mkdir()
    running = Cluster(folder, worker_args=("--preload", str(ROOT / "tests" / "cluster_poison.py")),
                      env={"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
                           # one task on a worker at a time: Dask blames every task on a worker that died,
                           # and none but the poison's own is there to blame
                           "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"})
    try:
        source = many_crates(tmp_path, 48)
        for suffix in ("obj", "mtl", "png"):  # crate04 becomes crate04poison: in the second task, with crate03 and crate05
            os.rename(source / f"crate04.{suffix}", source / f"crate04poison.{suffix}")
        for suffix in ("obj", "mtl"):
            text = (source / f"crate04poison.{suffix}").read_text()
            (source / f"crate04poison.{suffix}").write_text(text.replace("crate04.", "crate04poison."))
        result = voxelize(str(source), "--out-dir", str(tmp_path / "out"), "--resolution", "12",
                          "--scheduler", running.address, "--report", str(tmp_path / "report.json"))
    finally:
        running.stop()
    assert result.returncode == 1 and "Traceback" not in result.stderr
    files = {Path(f["input"]).name: f for f in json.loads((tmp_path / "report.json").read_text())["files"]}
    assert files["crate04poison.obj"]["status"] == "failed"
    assert "every Dask worker that took it died while converting it" in files["crate04poison.obj"]["error"]
    assert [name for name, f in files.items() if f["status"] != "converted"] == ["crate04poison.obj"]
    assert len(list((tmp_path / "out").iterdir())) == 47


def test_companions_reached_through_symlinks_and_parent_folders_travel_under_the_names_read(tmp_path, cluster):
    # The MTL lies in a subfolder and names its texture through ".." (textures/), where the texture is a
    # symlink to a file in another subfolder: on the worker each must be where its reference leads, as here.
    from voxelize_cli import ConvertOptions, convert
    from voxelize_cli.cluster import connect, convert_many

    source = tmp_path / "src"
    for folder in ("materials", "textures/real"):
        (source / folder).mkdir(parents=True)
    shutil.copy(ROOT / "samples" / "crate.png", source / "textures" / "real" / "wood.png")
    (source / "textures" / "crate.png").symlink_to(source / "textures" / "real" / "wood.png")
    mtl = (ROOT / "samples" / "crate.mtl").read_text().replace("map_Kd crate.png", "map_Kd ../textures/crate.png")
    (source / "materials" / "crate.mtl").write_text(mtl)
    text = (ROOT / "samples" / "crate.obj").read_text().replace("mtllib crate.mtl", "mtllib materials/crate.mtl")
    (source / "crate.obj").write_text(text)
    options = ConvertOptions(resolution=16)
    local = convert(source / "crate.obj", tmp_path / "local.glb", options)
    assert local.status == "converted" and not local.warnings  # the library and its texture are read
    client = connect(cluster.address)
    try:
        (report,) = convert_many([source / "crate.obj"], tmp_path / "out", options, client)
    finally:
        client.close(timeout=5)
    assert report.status == "converted" and not report.warnings, report.warnings
    assert (tmp_path / "out" / "crate.voxel.glb").read_bytes() == (tmp_path / "local.glb").read_bytes()


def test_the_palette_file_travels_with_each_job_and_its_content_decides_the_rebuild(tmp_path, cluster):
    """--palette-file given relative to the client's folder: the workers (in another folder) convert with the
    bundled copy, as a local batch does, and the outputs record its content, so an edit rebuilds them."""
    from PIL import Image

    source = many_crates(tmp_path, 3)

    def batch(out: str, *extra: str) -> subprocess.CompletedProcess:
        return subprocess.run([VOXELIZE, str(source), "--out-dir", out, "--resolution", "8", "--palette-file",
                               "pal.png", *extra], capture_output=True, text=True, timeout=600, cwd=tmp_path)

    image = Image.new("RGB", (3, 1))
    image.putdata([(230, 30, 30), (30, 200, 30), (20, 20, 220)])
    image.save(tmp_path / "pal.png")
    local = batch("local", "--jobs", "1")
    remote = batch("remote", "--scheduler", cluster.address)
    assert local.returncode == remote.returncode == 0, remote.stderr
    assert tree(tmp_path / "local") == tree(tmp_path / "remote") and len(tree(tmp_path / "local")) == 3
    assert "0 converted" in batch("remote", "--scheduler", cluster.address).stderr  # up to date
    image.putdata([(250, 250, 250), (30, 200, 30), (20, 20, 220)])
    image.save(tmp_path / "pal.png")
    again = batch("remote", "--scheduler", cluster.address)
    assert again.returncode == 0 and "3 converted" in again.stderr, again.stderr
    assert tree(tmp_path / "remote") != tree(tmp_path / "local")


def test_each_format_names_the_companions_its_reader_opens(tmp_path):
    from voxelize_cli.io.companions import ModelFiles
    from voxelize_cli.io.registry import reader_for
    from voxelize_cli.options import LoadOptions

    for suffix in ("obj", "mtl", "png"):
        shutil.copy(ROOT / "samples" / f"crate.{suffix}", tmp_path)
    obj = tmp_path / "crate.obj"
    finder = reader_for(obj).companions
    assert finder(obj, obj.read_bytes(), ModelFiles(obj, LoadOptions())) == [tmp_path / "crate.mtl",
                                                                               tmp_path / "crate.png"]
    assert finder(obj, obj.read_bytes(), ModelFiles(obj, LoadOptions(texture=False))) == [tmp_path / "crate.mtl"]
    # a glTF: its external buffer and image (URI-escaped), not its data URIs; what is not there is not named
    (tmp_path / "b 1.bin").write_bytes(b"\0" * 4)
    doc = {"asset": {"version": "2.0"}, "buffers": [{"uri": "b%201.bin", "byteLength": 4},
                                                    {"uri": "data:application/octet-stream;base64,AAAA"}],
           "images": [{"uri": "crate.png"}, {"uri": "gone.png"}]}
    gltf = tmp_path / "m.gltf"
    gltf.write_text(json.dumps(doc))
    finder = reader_for(gltf).companions
    assert finder(gltf, gltf.read_bytes(), ModelFiles(gltf, LoadOptions())) == [tmp_path / "b 1.bin",
                                                                                tmp_path / "crate.png"]
    assert finder(gltf, b"{not json", ModelFiles(gltf, LoadOptions())) == []
    assert reader_for(tmp_path / "x.ply").companions is None and reader_for(tmp_path / "x.stl").companions is None
