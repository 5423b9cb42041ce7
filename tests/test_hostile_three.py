"""Hostile input, round three (issue 30): around the files rather than inside them. Special files as outputs,
closed standard streams, names that are not plain text, names at the file system's limit, and usage errors that
are usage errors. Each class has its example cases here; the rules are the README's."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import ROOT

CRATE = ROOT / "samples" / "crate.obj"


def crate_in(folder: Path, stem: str = "crate") -> Path:
    """The crate sample (OBJ, MTL, PNG) in `folder`, its OBJ named `stem`.obj."""
    folder.mkdir(parents=True, exist_ok=True)
    for suffix in ("mtl", "png"):
        shutil.copy(ROOT / "samples" / f"crate.{suffix}", folder / f"crate.{suffix}")
    target = folder / (stem + ".obj")
    shutil.copy(CRATE, target)
    return target


def run(*args, cwd=None, shell_tail: str = "", timeout: float = 120) -> subprocess.CompletedProcess:
    """voxelize in a subprocess; `shell_tail` (such as ``2>&-``) runs it through the shell with that added."""
    argv = [sys.executable, "-m", "voxelize_cli", *map(str, args)]
    if shell_tail:
        import shlex

        return subprocess.run(" ".join(map(shlex.quote, argv)) + " " + shell_tail, shell=True, cwd=cwd,
                              capture_output=True, timeout=timeout)
    return subprocess.run(argv, cwd=cwd, capture_output=True, timeout=timeout)


def one_line(stderr: bytes) -> str:
    lines = [line for line in stderr.decode("utf-8", "replace").splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in lines[0], stderr
    return lines[0]


# --- special files: never replaced, never read by the up-to-date check ---------------------------------------

def test_a_fifo_output_gets_the_bytes_and_stays_a_fifo(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for extra in ([], ["--force"]):  # the up-to-date check must not open it (it would block)
        got: list[bytes] = []
        reader = threading.Thread(target=lambda into=got: into.append(fifo.read_bytes()))
        reader.start()
        done = run(CRATE, "--resolution", "4", "--format", "glb", "-o", fifo, *extra, timeout=60)
        reader.join(60)
        assert done.returncode == 0, done.stderr
        assert stat.S_ISFIFO(os.stat(fifo).st_mode)
        assert got and got[0][:4] == b"glTF" and int.from_bytes(got[0][8:12], "little") == len(got[0])


def test_a_several_file_format_into_a_fifo_is_refused_in_one_line(tmp_path):
    fifo = tmp_path / "pipe.gltf"
    os.mkfifo(fifo)
    done = run(CRATE, "--resolution", "4", "-o", fifo, timeout=60)
    assert done.returncode == 1 and "FIFO or a device" in one_line(done.stderr)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not (tmp_path / "pipe.bin").exists()


# --- closed standard streams: the work is done, what cannot be printed is dropped ------------------------------

@pytest.mark.parametrize("tail", ["2>&-", ">&-", ">&- 2>&-", "<&-", "--report - >&-"])
def test_closed_streams_do_not_stop_the_conversion(tmp_path, tail):
    src = crate_in(tmp_path)
    done = run(src, "--resolution", "4", shell_tail=tail)
    assert done.returncode == 0 and b"Traceback" not in done.stderr, done.stderr
    assert (tmp_path / "crate.voxel.glb").read_bytes()[:4] == b"glTF"


# --- names are data ------------------------------------------------------------------------------------------

def test_control_characters_in_names_are_escaped_wherever_printed(tmp_path):
    name = "evil\x1b[2Jname\nx\r"
    src = crate_in(tmp_path, name)
    done = run(src, "--resolution", "4")
    assert done.returncode == 0, done.stderr
    err = done.stderr.decode()
    assert "\x1b" not in err and "\r" not in err and err.count("\n") == 1, err  # one line, nothing raw
    assert "evil\\x1b[2Jname\\nx\\r" in err
    broken = tmp_path / (name + "b.obj")
    broken.write_text("v 0 0 0\nf 1 2 9\n")
    done = run(broken, "--resolution", "4")
    assert done.returncode == 1 and "\\x1b" in one_line(done.stderr) and "\x1b" not in done.stderr.decode()


def test_the_report_is_valid_utf8_for_names_that_are_not(tmp_path):
    # a Latin-1 name (bytes that are not UTF-8): its bytes as \xNN text, the report strict UTF-8 JSON
    name = os.fsdecode(b"caf\xe9")
    src = crate_in(tmp_path, name)
    done = run(src, "--resolution", "4", "--report", tmp_path / "r.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_bytes().decode("utf-8", "strict"))
    assert report["files"][0]["input"].endswith("caf\\xe9.obj")
    assert report["files"][0]["output"].endswith("caf\\xe9.voxel.glb")


# --- names at the file system's limit ------------------------------------------------------------------------

def test_a_legal_long_output_name_is_written_and_an_over_long_one_is_one_line(tmp_path):
    src = crate_in(tmp_path)
    long_name = "a" * 251 + ".glb"  # 255 bytes: legal; its temp file's name must fit too
    done = run(src, "--resolution", "4", "-o", tmp_path / long_name)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / long_name).read_bytes()[:4] == b"glTF"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["crate.obj", "crate.mtl", "crate.png", long_name])
    over = crate_in(tmp_path / "over", "b" * 251)  # a 255-byte input: its output would be 261 bytes
    done = run(over, "--resolution", "4")
    line = one_line(done.stderr)
    assert done.returncode == 1 and "261 bytes" in line and "255" in line and "internal error" not in line


# --- a usage error is a usage error --------------------------------------------------------------------------

@pytest.mark.parametrize("args", [["-o", "x.3mf", "--mode", "shader"], ["-o", "x.stl", "--mesh", "greedy"],
                                  ["--format", "3mf", "--mesh", "cubes"], ["-o", "x.3mf", "--watertight", "--mode", "shader"]])
def test_a_printing_format_with_what_it_cannot_hold_exits_2(tmp_path, args):
    done = run(CRATE, "--resolution", "4", *args, cwd=tmp_path)
    line = one_line(done.stderr)
    assert done.returncode == 2 and ("closed, printable" in line or "one block per cell" in line), line
    assert not any(tmp_path.iterdir())


# --- a scheduler address that is not a Dask scheduler ------------------------------------------------------------

@pytest.mark.parametrize("speaks", ["nothing", "http"])
def test_a_server_that_is_not_a_dask_scheduler_fails_within_a_bounded_time(monkeypatch, speaks):
    # a port that accepts TCP and never speaks Dask (or answers as a web server): ClusterError within the
    # bound (shortened here; 30 s by default), not minutes
    import socket
    import time

    pytest.importorskip("distributed")
    from voxelize_cli import cluster
    from voxelize_cli.cluster import ClusterError

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if speaks == "http":
                conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok")

    threading.Thread(target=serve, daemon=True).start()
    monkeypatch.setattr(cluster, "ANSWER_SECONDS", 3.0)
    started = time.monotonic()
    try:
        with pytest.raises(ClusterError) as caught:
            cluster.connect(f"tcp://127.0.0.1:{server.getsockname()[1]}", timeout=2.0, quiet=True)
    finally:
        server.close()
        for conn in held:
            conn.close()
    assert time.monotonic() - started < 3 * 3.0 + 5
    assert "127.0.0.1" in str(caught.value) and "\n" not in str(caught.value)
