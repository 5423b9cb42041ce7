"""What a newcomer met in the first hour (issue 39): messages that name the user's own path, a terminal that says
what each conversion did and whose stage clock ticks, ..."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import ROOT

CRATE = ROOT / "samples" / "crate.obj"


def cli(*args, cwd=None, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "voxelize_cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=timeout)


def test_an_unknown_output_extension_names_the_users_path(tmp_path):
    for given in ("spot.fbx", str(tmp_path / "deep" / "model.dae")):
        done = cli(CRATE, "-o", given)
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2 and len(lines) == 1, done.stderr
        assert f"error: {given}: cannot tell the output format from the extension" in lines[0], lines[0]


def run_in_pty(*args, timeout: float = 120) -> str:
    """The command's terminal output (stdout and stderr on one pty, as in a terminal), escape codes and
    carriage-return redraws resolved to what stays on the screen."""
    import os
    import pty
    import re
    import select
    import time

    leader, follower = pty.openpty()
    process = subprocess.Popen([sys.executable, "-m", "voxelize_cli", *map(str, args)], stdin=follower,
                               stdout=follower, stderr=follower, close_fds=True)
    os.close(follower)
    chunks, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([leader], [], [], 0.5)
        if ready:
            try:
                data = os.read(leader, 65536)
            except OSError:  # the follower side closed: the process ended
                break
            if not data:
                break
            chunks.append(data)
        elif process.poll() is not None:
            break
    process.wait(timeout=30)
    os.close(leader)
    text = b"".join(chunks).decode("utf-8", "replace").replace("\r\n", "\n")
    screen = []
    for line in text.split("\n"):  # what a \r and an erase-line leave: the text after the last \r
        screen.append(re.sub(r"\x1b\[2K", "", line.split("\r")[-1]))
    return "\n".join(screen).strip()


def test_a_conversion_on_a_terminal_says_what_it_did(tmp_path):
    screen = run_in_pty(ROOT / "samples" / "globe.glb", "--resolution", "40", "-o", tmp_path / "g.glb")
    assert re.search(r"globe\.glb -> .*g\.glb: [\d,]+ blocks, [\d,]+ triangles \(\d+\.\d\d s\)$", screen), screen


def test_the_stage_clock_ticks_on_a_terminal_during_a_long_stage():
    import io
    import time

    from voxelize_cli.progress import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    screen = Terminal()
    progress = Progress(["big.obj"], stream=screen)
    progress.start()
    progress.stage("voxelizing")
    time.sleep(3.5)  # the stage runs on, without a call into the progress
    progress.finish([])
    seconds = [int(s) for s in re.findall(r"\(voxelizing, (\d+) s\)", screen.getvalue())]
    assert seconds[0] == 0 and max(seconds) >= 2 and seconds == sorted(seconds), seconds


def test_palette_past_256_colours(tmp_path):
    done = cli(ROOT / "samples" / "globe.glb", "--resolution", "64", "--palette", "300", "-o", tmp_path / "g.glb",
               "--report", "-", "-q")
    assert done.returncode == 0, done.stderr
    import json

    colours = json.loads(done.stdout)["files"][0]["colors"]
    unreduced = json.loads(cli(ROOT / "samples" / "globe.glb", "--resolution", "64", "-o", tmp_path / "u.glb",
                               "--report", "-", "-q").stdout)["files"][0]["colors"]
    assert unreduced > 300 and 256 < colours <= 300, (unreduced, colours)


def a_bug_in_the_meshing(tmp_path):
    """An environment whose voxelize has a bug: a sitecustomize (imported at start, in every worker too) makes
    `api.build_mesh` raise. Not a mock of what is tested: the failure path of a batch job."""
    import os

    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "sitecustomize.py").write_text(
        "import voxelize_cli.api as api\n"
        "def broken(*args, **kwargs):\n    raise RuntimeError('a planted bug')\n"
        "api.build_mesh = broken\n")
    env = {k: v for k, v in os.environ.items() if k != "VOXELIZE_TRACEBACK"}
    env["PYTHONPATH"] = os.pathsep.join([str(shim), str(ROOT)])
    return env


def test_verbose_prints_the_traceback_of_a_bug_inside_a_batch_job(tmp_path):
    import shutil

    for name in ("a.obj", "b.obj"):
        shutil.copy(CRATE, tmp_path / name)
    shutil.copy(ROOT / "samples" / "crate.mtl", tmp_path)
    shutil.copy(ROOT / "samples" / "crate.png", tmp_path)
    env = a_bug_in_the_meshing(tmp_path)
    for jobs in ("1", "2"):
        base = [tmp_path / "a.obj", tmp_path / "b.obj", "--resolution", "4", "--jobs", jobs, "--out-dir",
                tmp_path / f"out{jobs}"]
        quiet = cli(*base, env=env)
        assert quiet.returncode == 1 and "internal error: RuntimeError: a planted bug" in quiet.stderr
        assert "Traceback" not in quiet.stderr, quiet.stderr
        for asked in (cli(*base, "-v", "--force", env=env), cli(*base, "--force", env={**env, "VOXELIZE_TRACEBACK": "1"})):
            assert asked.returncode == 1 and asked.stderr.count("Traceback (most recent call last)") == 2, asked.stderr
            assert "in broken" in asked.stderr and "RuntimeError: a planted bug" in asked.stderr


CUBE = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
CUBE_FACES = ["f 1 4 3 2", "f 5 6 7 8", "f 1 2 6 5", "f 2 3 7 6", "f 3 4 8 7", "f 4 1 5 8"]


def warnings_of(done) -> list[str]:
    return [line for line in done.stderr.splitlines() if line.startswith("voxelize: warning:")]


def test_a_block_size_past_the_model_warns(tmp_path):
    model = tmp_path / "cube.obj"
    model.write_text(CUBE + "\n".join(CUBE_FACES) + "\n")
    done = cli(model, "--block-size", "5", "-o", tmp_path / "a.glb")
    said = warnings_of(done)
    assert done.returncode == 0 and len(said) == 1, done.stderr
    assert "--block-size 5 is at least the model's longest side (1): 1 block;" in said[0], said[0]
    assert "-> " in done.stderr and ": 1 block, 12 triangles" in done.stderr
    assert warnings_of(cli(model, "--block-size", "0.25", "-o", tmp_path / "b.glb")) == []


def test_solid_mode_on_an_open_model_warns(tmp_path):
    closed, open_box = tmp_path / "closed.obj", tmp_path / "open.obj"
    closed.write_text(CUBE + "\n".join(CUBE_FACES) + "\n")
    open_box.write_text(CUBE + "\n".join(CUBE_FACES[1:]) + "\n")  # no bottom: the outside floods in
    assert warnings_of(cli(closed, "--resolution", "8", "--mode", "solid", "-o", tmp_path / "c.glb")) == []
    said = warnings_of(cli(open_box, "--resolution", "8", "--mode", "solid", "-o", tmp_path / "o.glb"))
    assert len(said) == 1 and "--mode solid filled 0 cells inside" in said[0] and "open" in said[0], said


def test_an_output_named_for_another_format_warns(tmp_path):
    said = warnings_of(cli(CRATE, "--resolution", "4", "-o", tmp_path / "x.glb", "--format", "ply"))
    assert said == [f"voxelize: warning: {CRATE}: x.glb is written as ply (--format ply), not as its extension "
                    "says; name it x.ply"], said
    assert warnings_of(cli(CRATE, "--resolution", "4", "-o", tmp_path / "x.ply", "--format", "ply")) == []


def test_batch_lines_name_paths_as_given_and_the_summary_counts_warnings(tmp_path):
    import shutil

    (tmp_path / "in" / "a").mkdir(parents=True)
    for name in ("crate.obj", "crate.mtl", "crate.png"):
        shutil.copy(ROOT / "samples" / name, tmp_path / "in" / "a" / name)
    shutil.copy(CRATE, tmp_path / "in" / "lonely.obj")  # its crate.mtl is not beside it: two warnings
    done = cli("in", "--out-dir", "out", "--resolution", "4", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.strip().splitlines()
    assert re.search(r"^in/a/crate\.obj -> out/a/crate\.voxel\.glb: ", done.stderr, re.M), done.stderr
    assert re.search(r"^in/lonely\.obj -> out/lonely\.voxel\.glb: ", done.stderr, re.M), done.stderr
    warned = [line for line in lines if line.startswith("voxelize: warning:")]
    assert warned and re.fullmatch(rf"2 converted, 0 skipped \(up to date\), 0 failed, {len(warned)} warnings? "
                                   r"\(\d+:\d\d\)", lines[-1]), lines


def test_preview_help_offers_only_options_preview_takes():
    from voxelize_cli.cli import preview_cli

    helped = set(re.findall(r"(?<![\w-])(--[a-z][a-z-]+)", cli("preview", "--help").stdout))
    taken = {opt for param in preview_cli.params for opt in getattr(param, "opts", [])} | {"--help"}
    assert helped and helped <= taken, helped - taken


def test_everything_users_read_names_all_nine_output_formats():
    from voxelize_cli.io.registry import writer_names

    names = writer_names()
    assert len(names) == 9
    intro = (ROOT / "README.md").read_text().split("## Quick start")[0]
    help_text = cli("--help").stdout
    # (read as text: Python 3.10, which CI's oldest run uses, has no tomllib)
    description = re.search(r'^description = "(.*)"$', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    for text in (intro, help_text, description):
        missing = [n for n in names if not re.search(rf"(?<!\w){re.escape(n)}\b", text, re.I)]
        assert not missing, (missing, text[:300])
