"""Outputs that are streams: ``-o -``, ``/dev/stdout`` and every path that leads to a descriptor of the process
(``/dev/fd/N``, ``/proc/self/fd/N``, a symlink to one) are written into that descriptor, never replaced by a
renamed temp file (which made ``/dev/stdout`` a regular file when run as root, and left stdout empty)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

CRATE = ROOT / "samples" / "crate.obj"
COMMAND = [sys.executable, "-m", "voxelize_cli", str(CRATE), "--resolution", "8", "-q"]


def plain_output(tmp_path: Path, *flags: str, extension: str = ".glb") -> bytes:
    """The bytes of the same conversion into a regular file (the same `flags`: the options are recorded)."""
    out = tmp_path / f"plain{extension}"
    subprocess.run([*COMMAND, "-o", str(out), *flags], check=True, capture_output=True, timeout=120)
    return out.read_bytes()


def into_file(tmp_path: Path, *args: str, fd: int = 1) -> tuple[subprocess.CompletedProcess, bytes]:
    """Run the command with descriptor `fd` (1: stdout) open on a regular file; what the file got."""
    target = tmp_path / "got.bin"
    with open(target, "wb") as sink:
        if fd == 1:
            done = subprocess.run([*COMMAND, *args], stdout=sink, stderr=subprocess.PIPE, text=True, timeout=120,
                                  cwd=tmp_path)
        else:
            done = subprocess.run([*COMMAND, *args], stderr=subprocess.PIPE, text=True, timeout=120,
                                  pass_fds=(sink.fileno(),), cwd=tmp_path)
    return done, target.read_bytes()


def test_dash_writes_the_glb_to_standard_output(tmp_path):
    done, got = into_file(tmp_path, "-o", "-")
    assert done.returncode == 0, done.stderr
    assert got == plain_output(tmp_path) and not (tmp_path / "-").exists()


@pytest.mark.parametrize("spelling", ["/proc/self/fd/{fd}", "/dev/fd/{fd}", "link"])
def test_a_path_to_a_descriptor_streams_into_it(tmp_path, spelling):
    with open(tmp_path / "sink", "wb") as sink:
        fd = sink.fileno()
        target = spelling.format(fd=fd)
        if spelling == "link":  # a symlink of the user's own that leads to the descriptor
            (tmp_path / "out").symlink_to(f"/proc/self/fd/{fd}")
            target = str(tmp_path / "out")
        done = subprocess.run([*COMMAND, "-o", target, "--format", "ply"], stderr=subprocess.PIPE, text=True,
                              timeout=120, pass_fds=(fd,))
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "sink").read_bytes() == plain_output(tmp_path, "--format", "ply", extension=".ply")
    if spelling == "link":
        assert (tmp_path / "out").is_symlink()  # not replaced by a regular file


def test_a_stream_takes_one_file_and_the_report_cannot_share_stdout(tmp_path):
    done = subprocess.run([*COMMAND, "-o", "-", "--format", "gltf"], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == "" and "takes one file, but gltf writes 2" in done.stderr
    assert list(tmp_path.iterdir()) == []  # refused before anything was written
    done = subprocess.run([*COMMAND, "-o", "-", "--report", "-"], capture_output=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2 and done.stdout == b"" and b"both write to the standard output" in done.stderr


def test_a_stream_output_is_never_skipped_as_up_to_date(tmp_path):
    first, again = into_file(tmp_path, "-o", "-")[1], into_file(tmp_path, "-o", "-")[1]
    assert first == again and len(first) > 1000


def in_private_dev(script: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run `script` (sh) in a private mount namespace whose /dev is an empty tmpfs with stdout, stderr and fd
    linked as Linux links them: the real /dev is never touched."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare for a private mount namespace")
    fake = tmp_path / "dev"
    fake.mkdir()
    setup = (f"mount -t tmpfs none {fake} && ln -s /proc/self/fd/1 {fake}/stdout && "
             f"ln -s /proc/self/fd/2 {fake}/stderr && ln -s /proc/self/fd {fake}/fd && "
             f"mknod -m 666 {fake}/null c 1 3 && mount --bind {fake} /dev && ")
    done = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", setup + script],
                          capture_output=True, text=True, timeout=300)
    if "unshare failed" in done.stderr or "Operation not permitted" in done.stderr:
        pytest.skip(f"no private mount namespace here: {done.stderr.strip()}")
    return done


def test_dev_stdout_as_root_streams_and_stays_a_symlink(tmp_path):
    got = tmp_path / "got.glb"
    command = " ".join(f"'{part}'" for part in COMMAND)
    done = in_private_dev(f"{command} -o /dev/stdout --format glb > {got} && "
                          "test -L /dev/stdout && echo STILL-A-LINK", tmp_path)
    assert done.returncode == 0 and "STILL-A-LINK" in done.stderr + done.stdout, done.stderr
    assert got.read_bytes() == plain_output(tmp_path, "--format", "glb")
