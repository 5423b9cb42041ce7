"""Reading ahead (`voxelize_cli.prefetch`): a one-OBJ command parses its input while it imports the pipeline
and passes the `ReadAhead` down to the reader, and what it writes or says is exactly what it would without."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
from conftest import ROOT

from voxelize_cli.cli import _worth_reading_ahead
from voxelize_cli.io import read_model
from voxelize_cli.prefetch import ReadAhead

PROBE = r"""
import sys, threading
from voxelize_cli import _parsers
import voxelize_cli.cli as cli
calls = []
real = _parsers.parse_obj
def counted(*args):
    calls.append(threading.current_thread().name)
    return real(*args)
_parsers.parse_obj = counted
if sys.argv.pop(1) == "off":
    cli._worth_reading_ahead = lambda *args: False
code = cli.main(sys.argv[1:])
sys.stderr.write("\nPARSES " + ",".join(calls) + "\n")
sys.exit(code)
"""


def run(mode: str, *args: str, cwd=None) -> tuple[int, str, list[str]]:
    """(exit code, stderr without the probe's line, the threads that parsed) of a `voxelize ...` run in a
    fresh interpreter, reading ahead ("on") or not ("off")."""
    done = subprocess.run([sys.executable, "-c", PROBE, mode, *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd)
    lines = done.stderr.splitlines()
    parses = [ln for ln in lines if ln.startswith("PARSES ")][-1][len("PARSES "):]
    rest = "\n".join(ln for ln in lines if not ln.startswith("PARSES ")).strip()
    rest = re.sub(r"\(\d+\.\d+ s\)", "(time)", rest)  # the summary's seconds
    return done.returncode, rest, [name for name in parses.split(",") if name]


def test_the_read_ahead_parse_is_the_only_one_and_the_output_is_the_same(tmp_path):
    crate = ROOT / "samples" / "crate.obj"  # an MTL library and a texture
    code_on, err_on, parses_on = run("on", str(crate), "-o", str(tmp_path / "on.glb"), "--resolution", "12")
    code_off, err_off, parses_off = run("off", str(crate), "-o", str(tmp_path / "off.glb"), "--resolution", "12")
    assert (code_on, code_off) == (0, 0)
    assert parses_on == ["voxelize-prefetch"] and parses_off == ["MainThread"]
    assert (tmp_path / "on.glb").read_bytes() == (tmp_path / "off.glb").read_bytes()


def test_errors_and_warnings_are_the_same(tmp_path):
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nf 1 2 3\nf 1 2 99\n")
    (tmp_path / "warn.obj").write_text("mtllib none.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\nf 1 2 3\n")
    said = {}
    for name in ("bad.obj", "warn.obj"):
        on = run("on", name, "-o", "out.glb", "--force", cwd=tmp_path)
        off = run("off", name, "-o", "out.glb", "--force", cwd=tmp_path)
        assert on[2] == ["voxelize-prefetch"] and off[2] == ["MainThread"]
        assert on[:2] == off[:2], name
        said[name] = on[:2]
    assert said["bad.obj"][0] == 1 and "bad.obj:6: a face refers to vertex 99" in said["bad.obj"][1]
    assert said["warn.obj"][0] == 0 and "line 5: a face with 2 corner(s) was skipped" in said["warn.obj"][1]


def test_a_missing_input_is_reported_as_without_reading_ahead(tmp_path):
    on, off = run("on", "gone.obj", "--force", cwd=tmp_path), run("off", "gone.obj", "--force", cwd=tmp_path)
    assert on[:2] == off[:2] and on[0] != 0 and "gone.obj" in on[1]


TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
TWO = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n"


def wait_for_read_ahead(path) -> ReadAhead:
    ahead = ReadAhead(str(path))
    ahead.thread.join()
    assert ahead.parsed is not None
    return ahead


def load(path, ahead: ReadAhead):
    return read_model(path, read_ahead=ahead).mesh


def test_a_file_rewritten_after_the_read_ahead_is_read_again(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text(TRIANGLE)
    ahead = wait_for_read_ahead(path)
    path.write_text(TWO)  # another size
    assert len(load(path, ahead).faces) == 2
    assert ahead.data is ahead.taken is ahead.parsed is None  # dropped, not held


def test_a_same_size_rewrite_is_read_again(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text(TRIANGLE)
    before = os.stat(path)
    ahead = wait_for_read_ahead(path)
    path.write_text(TRIANGLE.replace("v 1 0 0", "v 2 0 0"))
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))  # even with the old modification time
    assert load(path, ahead).vertices[1, 0] == 2.0


def test_a_file_replaced_by_another_is_read_again(tmp_path):
    path, other = tmp_path / "m.obj", tmp_path / "other.obj"
    path.write_text(TRIANGLE)
    other.write_text(TRIANGLE.replace("v 0 1 0", "v 0 3 0"))
    ahead = wait_for_read_ahead(path)
    os.replace(other, path)
    assert load(path, ahead).vertices[2, 1] == 3.0


def test_an_unchanged_file_uses_the_read_ahead(tmp_path, monkeypatch):
    path = tmp_path / "m.obj"
    path.write_text(TWO)
    ahead = wait_for_read_ahead(path)
    from voxelize_cli import _parsers

    def refuse(*args):
        raise AssertionError("parsed again")

    monkeypatch.setattr(_parsers, "parse_obj", refuse)
    assert len(load(path, ahead).faces) == 2
    assert ahead.data is ahead.taken is ahead.parsed is None  # taken once: its memory is not held
    with pytest.raises(AssertionError, match="parsed again"):  # and once only
        load(path, ahead)


def test_a_read_ahead_of_another_file_is_not_taken(tmp_path, monkeypatch):
    path, other = tmp_path / "m.obj", tmp_path / "other.obj"
    path.write_text(TRIANGLE)
    other.write_text(TWO)
    ahead = wait_for_read_ahead(other)
    assert len(load(path, ahead).faces) == 1


def test_when_to_read_ahead(tmp_path, monkeypatch):
    monkeypatch.delenv("VOXELIZE_SCHEDULER", raising=False)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    model, upper = tmp_path / "m.obj", tmp_path / "M.OBJ"
    model.write_text(TRIANGLE)
    upper.write_text(TRIANGLE)
    out = tmp_path / "out.glb"
    assert _worth_reading_ahead((str(model),), str(out), None, None, False, None)  # no output yet
    assert _worth_reading_ahead((str(upper),), None, None, None, False, None)
    out.write_bytes(b"x")
    os.utime(out, ns=(0, os.stat(model).st_mtime_ns + 10**9))  # newer than its input: probably up to date
    assert not _worth_reading_ahead((str(model),), str(out), None, None, False, None)
    assert _worth_reading_ahead((str(model),), str(out), None, None, True, None)  # --force
    os.utime(out, ns=(0, os.stat(model).st_mtime_ns - 10**9))  # older: make would run it
    assert _worth_reading_ahead((str(model),), str(out), None, None, False, None)
    default = tmp_path / "m.voxel.glb"
    default.write_bytes(b"x")
    os.utime(default, ns=(0, os.stat(model).st_mtime_ns + 10**9))
    assert not _worth_reading_ahead((str(model),), None, None, None, False, None)
    assert not _worth_reading_ahead((str(model), str(upper)), None, None, None, True, None)  # a batch
    assert not _worth_reading_ahead((str(tmp_path),), None, None, None, True, None)  # a folder
    assert not _worth_reading_ahead((str(tmp_path / "none.obj"),), None, None, None, True, None)
    os.mkfifo(tmp_path / "pipe.obj")
    assert not _worth_reading_ahead((str(tmp_path / "pipe.obj"),), None, None, None, True, None)  # not opened
    assert not _worth_reading_ahead((str(model),), None, None, None, True, "tcp://127.0.0.1:1")  # a cluster
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:1")
    assert not _worth_reading_ahead((str(model),), None, None, None, True, None)
