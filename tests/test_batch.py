"""Batches: folders mirrored under --out-dir, incremental skips, failures, determinism, Ctrl-C, Makefiles."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, need_models

from voxelize_cli.cli import main
from voxelize_cli.progress import Progress

SAMPLES = ROOT / "samples"
CUBE_OBJ = "".join(f"v {x} {y} {z}\n" for x in (0, 1) for y in (0, 1) for z in (0, 1)) + (
    "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n")


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def statuses(out: str) -> dict[str, str]:
    return {Path(f["input"]).name: f["status"] for f in json.loads(out)["files"]}


@pytest.fixture
def assets(tmp_path) -> Path:
    """assets/crate.obj (+ .mtl, .png), assets/sub/deeper/cube.obj, assets/sub/globe.glb, and an old output."""
    root = tmp_path / "assets"
    (root / "sub" / "deeper").mkdir(parents=True)
    for name in ("crate.obj", "crate.mtl", "crate.png"):
        shutil.copy(SAMPLES / name, root / name)
    shutil.copy(SAMPLES / "globe.glb", root / "sub" / "globe.glb")
    (root / "sub" / "deeper" / "cube.obj").write_text(CUBE_OBJ)
    (root / "crate.voxel.glb").write_bytes(b"an output of an earlier run, not an input")
    return root


def outputs(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def test_folders_are_walked_and_mirrored(assets, tmp_path, capsys):
    out = tmp_path / "out"
    code, report, err = run([assets, "--out-dir", out, "--resolution", "8", "--report", "-"], capsys)
    assert code == 0, err
    assert outputs(out) == ["crate.voxel.glb", "sub/deeper/cube.voxel.glb", "sub/globe.voxel.glb"]
    assert set(statuses(report).values()) == {"converted"}
    assert run([assets / "sub", "--out-dir", tmp_path / "ply", "--format", "ply", "-q", "--resolution", "8"],
               capsys)[0] == 0
    assert outputs(tmp_path / "ply") == ["deeper/cube.voxel.ply", "globe.voxel.ply"]


def test_up_to_date_outputs_are_skipped_and_changes_rebuilt(assets, tmp_path, capsys):
    out = tmp_path / "out"
    args = [assets, "--out-dir", out, "--resolution", "8", "--report", "-"]
    assert set(statuses(run(args, capsys)[1]).values()) == {"converted"}
    code, report, err = run(args, capsys)
    assert code == 0 and set(statuses(report).values()) == {"skipped"}
    assert "0 converted, 3 skipped" in err

    def edit(path: Path, data: bytes, mtime_from: Path | None = None) -> None:
        """Change the content of `path`; with `mtime_from`, give it that file's (older) times back, as
        ``cp -p``, ``tar`` and ``rsync -a`` do."""
        path.write_bytes(data)
        if mtime_from is not None:
            os.utime(path, ns=(mtime_from.stat().st_atime_ns, mtime_from.stat().st_mtime_ns))

    now = time.time()
    for path in [*assets.rglob("*"), *out.rglob("*")]:  # a touch alone is no change: still up to date
        os.utime(path, (now + 60, now + 60))
    assert set(statuses(run(args, capsys)[1]).values()) == {"skipped"}
    old = tmp_path / "old"
    old.write_bytes(b"")
    os.utime(old, (now - 86400, now - 86400))
    from PIL import Image

    Image.new("RGBA", (4, 4), (0, 255, 0, 255)).save(tmp_path / "green.png")
    edit(assets / "crate.png", (tmp_path / "green.png").read_bytes(), mtime_from=old)  # older, but changed
    assert statuses(run(args, capsys)[1]) == {"crate.obj": "converted", "cube.obj": "skipped", "globe.glb": "skipped"}
    cube = assets / "sub" / "deeper" / "cube.obj"
    edit(cube, cube.read_bytes().replace(b"v 1", b"v 2", 1), mtime_from=old)
    assert statuses(run(args, capsys)[1]) == {"crate.obj": "skipped", "cube.obj": "converted", "globe.glb": "skipped"}
    assert set(statuses(run([*args, "--force"], capsys)[1]).values()) == {"converted"}
    assert set(statuses(run([*args[:3], "--resolution", "9", "--report", "-"], capsys)[1]).values()) == {"converted"}


def test_a_texture_that_appears_triggers_a_rebuild(tmp_path, capsys):
    (tmp_path / "m.mtl").write_text("newmtl wood\nKd 1 0 0\nmap_Kd later.png\n")
    (tmp_path / "m.obj").write_text("mtllib m.mtl\nusemtl wood\n" + CUBE_OBJ)
    args = [tmp_path / "m.obj", "--resolution", "4", "--report", "-"]
    code, report, err = run(args, capsys)
    assert code == 0 and "later.png" in err  # the loud warning
    assert statuses(run(args, capsys)[1]) == {"m.obj": "skipped"}
    shutil.copy(SAMPLES / "crate.png", tmp_path / "later.png")
    assert statuses(run(args, capsys)[1]) == {"m.obj": "converted"}


def test_broken_files_do_not_stop_the_batch(tmp_path, capsys):
    models = need_models()
    broken = sorted(p for p in models.glob("broken_*/*") if p.suffix.lower() in {".obj", ".gltf", ".glb"})
    good = tmp_path / "cube.obj"
    good.write_text(CUBE_OBJ)
    code, report, err = run([good, *broken, "--out-dir", tmp_path / "out", "--resolution", "4", "--report", "-"],
                            capsys)
    assert code == 1
    files = {Path(f["input"]).name: f for f in json.loads(report)["files"]}
    assert files["cube.obj"]["status"] == "converted" and (tmp_path / "out" / "cube.voxel.glb").is_file()
    failed = [f for f in files.values() if f["status"] == "failed"]
    assert failed and all(f["error"] and "\n" not in f["error"] for f in failed)
    summary = err[err.index(" converted, "):]
    assert all(f["error"] in summary for f in failed)  # the summary repeats every reason
    assert "Traceback" not in err


def test_outputs_are_byte_identical_across_runs_and_jobs(assets, tmp_path, capsys):
    runs = {}
    for name, jobs in (("a", "1"), ("b", "2"), ("c", "2")):
        assert run([assets, "--out-dir", tmp_path / name, "--resolution", "12", "--jobs", jobs, "-q"], capsys)[0] == 0
        runs[name] = {p: (tmp_path / name / p).read_bytes() for p in outputs(tmp_path / name)}
    assert runs["a"] == runs["b"] == runs["c"] and len(runs["a"]) == 3


@pytest.mark.parametrize("delay", [0.8, 1.6, 2.4, 3.2])
def test_ctrl_c_leaves_no_partial_files(tmp_path, delay):
    folder = tmp_path / "many"
    folder.mkdir()
    files = 48  # about 9 s of work on two cores at 300 (16 took 3 s once they ran on all threads): still under
    for i in range(files):  # way at the last delay (3.2 s), with room for a faster machine
        (folder / f"f{i % 12}").mkdir(exist_ok=True)  # twelve output folders, made before the first conversion
        shutil.copy(SAMPLES / "globe.glb", folder / f"f{i % 12}" / f"g{i}.glb")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "voxelize_cli.cli", str(folder), "--out-dir", str(out),
                             "--resolution", "300", "--jobs", "2"], stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    time.sleep(delay)  # several moments: while starting, while converting, between files
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    leftovers = [p for p in out.rglob("*") if p.is_file()]
    assert len(leftovers) < files  # the batch was interrupted, not finished
    assert not [p for p in leftovers if p.name.startswith(".") or p.suffix == ".tmp"]
    for p in leftovers:  # whatever was finished is whole
        assert p.read_bytes()[:4] == b"glTF"
    assert not [d for d in out.rglob("*") if d.is_dir() and not any(d.iterdir())]  # no folder left empty


def test_a_failed_batch_leaves_no_empty_folder_it_made(tmp_path, capsys):
    for name, text in (("bad", "f 1 2 3\n"), ("good", CUBE_OBJ)):
        (tmp_path / "in" / name).mkdir(parents=True)
        (tmp_path / "in" / name / "m.obj").write_text(text)
    (tmp_path / "out" / "kept").mkdir(parents=True)  # the user's own, empty: not this run's to remove
    code, _, _ = run([tmp_path / "in", "--out-dir", tmp_path / "out" / "new" / "deep", "--resolution", "4", "-q"],
                     capsys)
    assert code == 1
    assert sorted(str(p.relative_to(tmp_path / "out")) for p in (tmp_path / "out").rglob("*")) == [
        "kept", "new", "new/deep", "new/deep/good", "new/deep/good/m.voxel.glb"]
    code, _, _ = run([tmp_path / "in" / "bad", "--out-dir", tmp_path / "out" / "other", "-q"], capsys)
    assert code == 1 and not (tmp_path / "out" / "other").exists()


def test_a_batch_whose_scheduler_cannot_be_reached_leaves_no_folder(tmp_path):
    (tmp_path / "in" / "a").mkdir(parents=True)
    (tmp_path / "in" / "a" / "m.obj").write_text(CUBE_OBJ)
    done = subprocess.run([sys.executable, "-m", "voxelize_cli", str(tmp_path / "in"), "--out-dir",
                           str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9", "-q"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


def test_progress_bar_on_a_terminal_and_lines_elsewhere():
    from voxelize_cli.api import FileReport
    done = FileReport(input="a.obj", output="a.voxel.glb", blocks=5, output_triangles=12, seconds=0.1)
    bar = io.StringIO()
    progress = Progress(["a.obj", "b.obj"], stream=bar, tty=True)
    progress.start()
    progress.file_done(0, done)
    assert re.search(r"\[#+-+\] 1/2 ETA \d+:\d\d b\.obj", bar.getvalue())
    assert "\r\x1b[2Ka.obj -> a.voxel.glb: 5 blocks, 12 triangles (0.10 s)\n" in bar.getvalue()  # a line stays
    lines = io.StringIO()
    progress = Progress(["a.obj", "b.obj"], stream=lines, tty=False)
    progress.file_done(0, done)
    assert lines.getvalue() == "a.obj -> a.voxel.glb: 5 blocks, 12 triangles (0.10 s)\n"
    quiet = io.StringIO()
    Progress(["a.obj"], stream=quiet, tty=True, quiet=True).file_done(0, done)
    assert quiet.getvalue() == ""


def test_the_readme_makefile_runs_with_make_j2(tmp_path):
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    readme = (ROOT / "README.md").read_text()
    makefile = re.search(r"```make\n(.*?)```", readme, re.S).group(1)
    (tmp_path / "Makefile").write_text(makefile)
    (tmp_path / "models").mkdir()
    for name in ("a", "b", "c"):
        (tmp_path / "models" / f"{name}.obj").write_text(CUBE_OBJ)
    env = dict(os.environ, PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
    done = subprocess.run(["make", "-j2"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in (tmp_path / "models").glob("*.voxel.glb")) == [
        "a.voxel.glb", "b.voxel.glb", "c.voxel.glb"]
    again = subprocess.run(["make", "-j2"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert "Nothing to be done" in again.stdout
    # touched, not changed: make runs voxelize once, which skips the file but marks its output as made now
    output = tmp_path / "models" / "a.voxel.glb"
    content = output.read_bytes()
    past = output.stat().st_mtime - 10  # the output was made a while ago, then `touch models/a.obj`
    os.utime(output, (past, past))
    os.utime(tmp_path / "models" / "a.obj")
    rerun = subprocess.run(["make", "-j2"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert rerun.returncode == 0 and "models/a.obj" in rerun.stdout and output.read_bytes() == content
    done = subprocess.run(["make", "-q"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, "make still thinks a target is out of date"


def test_no_touch_leaves_a_skipped_outputs_time(tmp_path, capsys):
    model = tmp_path / "cube.obj"
    model.write_text(CUBE_OBJ)
    output = tmp_path / "cube.voxel.glb"
    assert run([model, "--resolution", "4", "-q"], capsys)[0] == 0
    old = output.stat().st_mtime - 1000
    os.utime(output, (old, old))
    assert run([model, "--resolution", "4", "-q", "--no-touch"], capsys)[0] == 0
    assert output.stat().st_mtime == old
    assert run([model, "--resolution", "4", "-q"], capsys)[0] == 0
    assert output.stat().st_mtime > old + 500  # skipped again, and touched


def test_models_that_share_a_texture_have_it_decoded_once_with_their_own_colours(tmp_path, capsys, monkeypatch):
    """A batch decodes an image once for all its models that use the very same bytes (x and z here), and
    again for other bytes under the same name (y): each output is the one a run of that model alone writes.
    After the batch nothing is kept: a later conversion decodes again."""
    from PIL import Image

    from voxelize_cli.io import textures

    crate = Image.open(SAMPLES / "crate.png").convert("RGB")
    for name, image in (("x", crate), ("y", Image.eval(crate, lambda v: 255 - v)), ("z", crate)):
        folder = tmp_path / "in" / name
        folder.mkdir(parents=True)
        shutil.copy(SAMPLES / "crate.obj", folder / "crate.obj")
        shutil.copy(SAMPLES / "crate.mtl", folder / "crate.mtl")
        image.save(folder / "crate.png")
    decoded = []
    real = textures.decode_image
    monkeypatch.setattr(textures, "decode_image", lambda data, limit: decoded.append(len(data)) or real(data, limit))
    args = ["--resolution", "12", "-q"]
    assert run([tmp_path / "in", "--out-dir", tmp_path / "batch", "--jobs", "1", *args], capsys)[0] == 0
    assert len(decoded) == 2  # x's image (z's is the same bytes), then y's
    for name in ("x", "y", "z"):
        alone = tmp_path / f"{name}.voxel.glb"
        assert run([tmp_path / "in" / name / "crate.obj", "-o", alone, *args], capsys)[0] == 0
        assert (tmp_path / "batch" / name / "crate.voxel.glb").read_bytes() == alone.read_bytes()
    assert len(decoded) == 5  # the runs of one model each decode their own
    assert (tmp_path / "x.voxel.glb").read_bytes() != (tmp_path / "y.voxel.glb").read_bytes()


def test_the_shared_textures_keep_their_byte_limit_and_drop_the_least_recently_used():
    import numpy as np

    from voxelize_cli.io.textures import _SharedDecodes

    shared = _SharedDecodes()
    texels = {name: np.zeros((4, 4, 4), np.uint8) for name in "abcd"}  # 64 bytes each
    shared.put(("a", 1), texels["a"])
    assert shared.get(("a", 1)) is None  # off: nothing kept
    shared.keep(192)  # three of them
    for name in "abc":
        shared.put((name, 1), texels[name])
    assert shared.get(("a", 1)) is texels["a"] and not texels["a"].flags.writeable  # shared: read-only
    shared.put(("d", 1), texels["d"])  # b is the least recently used now
    assert shared.get(("b", 1)) is None and shared.get(("c", 1)) is texels["c"] and shared.get(("d", 1)) is not None
    assert shared.get(("a", 2)) is None  # another pixel limit is another key
    shared.put(("big", 1), np.zeros((8, 8, 4), np.uint8))  # 256 bytes: more than all it may keep
    assert shared.get(("big", 1)) is None and shared.get(("a", 1)) is texels["a"]
    shared.keep(0)
    assert shared.get(("a", 1)) is None


def test_the_palette_file_is_an_input_the_outputs_record_and_never_replace(tmp_path, capsys):
    """--palette-file names an input: an output made with it is up to date only while the image holds the same
    bytes (its path does not count: a copy elsewhere gives the same record), no output may replace it, and a
    missing one is a one-line usage error before any work."""
    from PIL import Image

    shutil.copy(SAMPLES / "crate.obj", tmp_path / "crate.obj")
    shutil.copy(SAMPLES / "crate.mtl", tmp_path / "crate.mtl")
    shutil.copy(SAMPLES / "crate.png", tmp_path / "crate.png")
    Image.new("RGB", (2, 1), (200, 40, 40)).save(tmp_path / "pal.png")
    out = tmp_path / "out.glb"
    args = [tmp_path / "crate.obj", "--resolution", "8", "-o", out, "--palette-file", tmp_path / "pal.png",
            "--report", "-", "-q"]
    assert statuses(run(args, capsys)[1]) == {"crate.obj": "converted"}
    first = out.read_bytes()
    assert statuses(run(args, capsys)[1]) == {"crate.obj": "skipped"}
    Image.new("RGB", (2, 1), (40, 40, 200)).save(tmp_path / "pal.png")  # the same size, another colour
    assert statuses(run(args, capsys)[1]) == {"crate.obj": "converted"}
    assert out.read_bytes() != first
    (tmp_path / "elsewhere").mkdir()
    shutil.copy(tmp_path / "pal.png", tmp_path / "elsewhere" / "pal.png")
    moved = [str(tmp_path / "elsewhere" / "pal.png") if a == tmp_path / "pal.png" else a for a in args]
    assert statuses(run(moved, capsys)[1]) == {"crate.obj": "skipped"}  # the same bytes under another path
    palette = (tmp_path / "pal.png").read_bytes()
    code, _, err = run([tmp_path / "crate.obj", "--resolution", "8", "--palette-file", tmp_path / "pal.png",
                        "--format", "glb", "-o", tmp_path / "pal.png"], capsys)
    assert code == 1 and "would replace a file that the input reads" in err
    assert (tmp_path / "pal.png").read_bytes() == palette
    code, _, err = run([tmp_path / "crate.obj", "--palette-file", tmp_path / "gone.png"], capsys)
    assert code == 2 and err.count("\n") == 1 and "gone.png: cannot read the palette image" in err
    assert "Traceback" not in err


def test_the_plan_of_a_tricky_tree_by_hand(tmp_path, monkeypatch):
    """Which files a folder gives and where their outputs go, written out by hand: files before folders, each in
    name order; hidden and symlinked folders not walked; a symlinked file taken, a dangling one skipped with a
    warning; our own outputs, other extensions and --out-dir itself (inside the folder) never inputs; upper-case
    extensions taken; a file named twice converted once; a folder given as ``./in/``; names whose only dots
    lead them (``.obj``, ``...obj``) have no extension, as os.path.splitext says; a symlink into --out-dir is
    no input; a symlink at an output's place that leads out of --out-dir is refused."""
    from voxelize_cli.errors import OptionError
    from voxelize_cli.plan import plan

    root = tmp_path / "in"
    for name in ("b.obj", "a.OBJ", "c.txt", "x.voxel.glb", "sub/d.ply", "sub/deep/e.stl", ".hidden/f.obj",
                 "out/g.obj", "z/h.glb", ".obj", "...obj", "y..obj"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("")
    (root / "linked").symlink_to(root / "sub", target_is_directory=True)
    (root / "alias.obj").symlink_to(root / "b.obj")
    (root / "gone.obj").symlink_to(root / "nothing.obj")
    (root / "into.obj").symlink_to(root / "out" / "g.obj")
    monkeypatch.chdir(tmp_path)  # back where it was after the test: a later one may resolve "."
    with pytest.warns(Warning, match="gone.obj: a symlink loop or a symlink to nothing"):
        jobs = plan(["./in/", "in/b.obj"], out_dir="in/out")
    out = Path("in/out")  # as the user named it (issue 39: lines print paths as given)
    assert [(str(j.input), j.output) for j in jobs] == [
        ("in/a.OBJ", out / "a.voxel.glb"), ("in/alias.obj", out / "alias.voxel.glb"), ("in/b.obj", out / "b.voxel.glb"),
        ("in/y..obj", out / "y..voxel.glb"), ("in/sub/d.ply", out / "sub" / "d.voxel.glb"),
        ("in/sub/deep/e.stl", out / "sub" / "deep" / "e.voxel.glb"), ("in/z/h.glb", out / "z" / "h.voxel.glb")]
    (tmp_path / out / "z").mkdir()
    (tmp_path / out / "z" / "h.voxel.glb").symlink_to(tmp_path / "elsewhere.glb")
    with pytest.raises(OptionError, match=r"in/z/h.glb would be written outside out_dir"), pytest.warns(Warning):
        plan(["./in/"], out_dir="in/out")
    beside = plan(["in/sub"], format_name="ply")
    assert [(str(j.input), str(j.output)) for j in beside] == [("in/sub/d.ply", "in/sub/d.voxel.ply"),
                                                              ("in/sub/deep/e.stl", "in/sub/deep/e.voxel.ply")]
