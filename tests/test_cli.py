"""The command line: exit codes, one-line errors, atomic outputs, the report, help and README."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from voxelize_cli import cli as cli_module
from voxelize_cli.cli import main

TRIANGLE_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def tri(tmp_path) -> Path:
    path = tmp_path / "tri.obj"
    path.write_text(TRIANGLE_OBJ)
    return path


def test_default_output_is_beside_the_input(tri, capsys):
    code, _, err = run([tri, "--block-size", "1"], capsys)
    assert code == 0, err
    assert (tri.parent / "tri.voxel.glb").is_file()
    # surface mode (the default): cells (0,0,0), (1,0,0), (0,1,0), and (1,1,0), whose corner
    # (0.5, 0.5, z) the hypotenuse x + y = 1 touches; greedy meshing (the default) makes that 2 x 2 x 1 slab
    # of one colour a single box of 12 triangles
    assert ": 4 blocks, 12 triangles" in err


def test_format_option_picks_the_extension(tri, capsys):
    code, _, _ = run([tri, "--block-size", "1", "--format", "ply"], capsys)
    assert code == 0 and (tri.parent / "tri.voxel.ply").read_bytes().startswith(b"ply\n")


def test_output_extension_picks_the_format(tri, tmp_path, capsys):
    for name, magic in (("o.glb", b"glTF"), ("o.ply", b"ply\n"), ("o.gltf", b"{")):
        assert run([tri, "--block-size", "1", "-o", tmp_path / name], capsys)[0] == 0
        assert (tmp_path / name).read_bytes().startswith(magic)
    assert (tmp_path / "o.bin").is_file()


def one_line_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("args, words", [
    (["--block-size", "0"], "--block-size must be a positive number"),
    (["--block-size", "-2"], "--block-size must be a positive number"),
    (["--block-size", "nan"], "--block-size must be a positive number"),
    (["--block-size", "1", "--resolution", "8"], "not both"),
    (["--resolution", "0"], "--resolution must be at least 1"),
    (["--diffuse-color", "orange"], "#rrggbb"),
    (["--mode", "magic"], "magic"),
    (["--max-blocks", "0"], "--max-blocks"),
    (["--no-such-option"], "no-such-option"),
])
def test_usage_errors_exit_2_with_one_line(tri, capsys, args, words):
    code, _, err = run([tri, *args], capsys)
    assert code == 2
    assert words in one_line_error(err)


def test_o_with_several_inputs_is_a_usage_error(tri, tmp_path, capsys):
    code, _, err = run([tri, tri, "-o", tmp_path / "x.glb"], capsys)
    assert code == 2 and "several inputs" in one_line_error(err)


@pytest.mark.parametrize("name, content, words", [
    ("missing.obj", None, "no such file"),
    ("model.xyz", "hello", "unknown input format '.xyz'"),
    ("bad.glb", b"glTF\x02\x00\x00\x00\xff\xff\x00\x00", "truncated GLB"),
    ("bad.obj", "v 0 0 0\nv 1 0 0\nf 1 2 7\n", "vertex 7"),
    ("empty.obj", "", "no triangles"),
    ("inf.obj", "v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite"),
])
def test_file_errors_exit_1_with_one_line_naming_the_file(tmp_path, capsys, name, content, words):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    code, _, err = run([path, "--block-size", "1"], capsys)
    assert code == 1
    line = one_line_error(err)
    assert str(path) in line and words in line
    assert not list(tmp_path.glob("*.voxel.*"))


def test_max_blocks_is_checked_before_building(tmp_path, capsys):
    path = tmp_path / "many.obj"
    path.write_text("".join(f"v {i} 0 0\nv {i + 1} 0 0\nv {i} 1 0\n" for i in range(10))
                    + "".join(f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}\n" for i in range(10)))
    code, _, err = run([path, "--block-size", "1", "--mode", "shader", "--max-blocks", "5"], capsys)
    assert code == 1 and "--max-blocks" in one_line_error(err) and "10 blocks" in err


def test_a_failed_run_keeps_the_existing_output(tmp_path, capsys):
    out = tmp_path / "keep.glb"
    out.write_bytes(b"good old output")
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")
    assert run([bad, "-o", out, "--block-size", "1"], capsys)[0] == 1
    assert out.read_bytes() == b"good old output"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.obj", "keep.glb"]


def test_a_failed_write_leaves_no_partial_file(tri, tmp_path, capsys, monkeypatch):
    out = tmp_path / "keep.gltf"
    out.write_text("good old output")

    def refuse(src, dst):
        raise OSError(28, "No space left on device")

    from voxelize_cli.io import atomic

    monkeypatch.setattr(atomic.os, "replace", refuse)
    code, _, err = run([tri, "-o", out, "--block-size", "1"], capsys)
    assert code == 1 and "No space left" in one_line_error(err)
    assert out.read_text() == "good old output"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.gltf", "tri.obj"]


def test_output_may_not_overwrite_the_input(tmp_path, capsys):
    path = tmp_path / "m.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                     b"element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    before = path.read_bytes()
    code, _, err = run([path, "-o", path, "--block-size", "1"], capsys)
    assert code == 2 and "overwrite the input" in one_line_error(err)  # planned before any work: a usage error
    assert path.read_bytes() == before


def test_report_json(tri, tmp_path, capsys):
    bad = tmp_path / "gone.obj"
    report = tmp_path / "report.json"
    code, _, _ = run([tri, bad, "--block-size", "0.5", "--mode", "shader", "--report", report], capsys)
    assert code == 1
    files = json.loads(report.read_text())["files"]
    assert [f["status"] for f in files] == ["converted", "failed"]
    good = files[0]
    assert {k: good[k] for k in ("mode", "block_size", "triangles", "blocks", "discarded", "output_triangles")} == {
        "mode": "shader", "block_size": 0.5, "triangles": 1, "blocks": 1, "discarded": 0, "output_triangles": 12}
    assert good["output"].endswith("tri.voxel.glb") and good["warnings"] == [] and good["seconds"] >= 0
    assert "no such file" in files[1]["error"] and str(bad) in files[1]["error"]


def test_report_to_stdout(tri, capsys):
    code, out, _ = run([tri, "--block-size", "1", "--report", "-", "-q"], capsys)
    assert code == 0 and json.loads(out)["files"][0]["blocks"] == 4


def test_warnings_reach_stderr_and_the_report(tmp_path, capsys):
    (tmp_path / "m.mtl").write_text("newmtl wood\nKd 1 0 0\nmap_Kd lost.png\n")
    path = tmp_path / "m.obj"
    path.write_text("mtllib m.mtl\nusemtl wood\n" + TRIANGLE_OBJ)
    code, out, err = run([path, "--block-size", "1", "-q", "--report", "-"], capsys)
    assert code == 0
    assert re.search(r"warning: .*m\.obj: texture not found for material 'wood'.*lost\.png", err)
    assert "lost.png" in json.loads(out)["files"][0]["warnings"][0]


def test_quiet_and_verbose(tri, capsys):
    assert run([tri, "--block-size", "0.5", "-q"], capsys)[2] == ""
    err = run([tri, "--block-size", "0.5", "-v", "--force"], capsys)[2]  # the first run's output is up to date
    assert "discarded" in err and "block size 0.5" in err


def test_version(capsys):
    code, out, _ = run(["--version"], capsys)
    from voxelize_cli import __version__
    assert code == 0 and __version__ in out


def help_text(capsys) -> str:
    code, out, _ = run(["--help"], capsys)
    assert code == 0
    return out


def cli_options() -> list[str]:
    return sorted({opt for p in cli_module.convert_cli.params for opt in p.opts if opt.startswith("--")})


def test_help_lists_every_option_and_examples(capsys):
    text = help_text(capsys)
    for opt in cli_options():
        assert opt in text, opt
    assert "Examples:" in text and "Exit codes" in text


def test_readme_documents_every_option():
    readme = (ROOT / "README.md").read_text()
    for opt in cli_options():
        assert f"`{opt}" in readme, f"README does not document {opt}"


def readme_commands() -> tuple[str, str]:
    """The README's install-and-convert command and its test command (the first two ```sh blocks)."""
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```sh\n(.*?)```", readme, flags=re.S)
    return blocks[0].strip(), blocks[1].strip()


def test_ci_runs_the_readme_test_command():
    _, test_command = readme_commands()
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_readme_convert_command_works(tmp_path):
    """Run the README's first command (minus the install, which CI has just done) in a copy of samples/."""
    install_and_convert, _ = readme_commands()
    convert = [c.strip() for c in install_and_convert.split("&&") if c.strip().startswith("voxelize ")]
    assert convert, install_and_convert
    work = tmp_path / "repo"
    (work / "samples").mkdir(parents=True)
    for f in (ROOT / "samples").iterdir():
        if f.is_file():
            (work / "samples" / f.name).write_bytes(f.read_bytes())
    env = {**os.environ, "PATH": str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")}
    for command in convert:
        done = subprocess.run(command, shell=True, cwd=work, env=env, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
    assert list((work / "samples").glob("*.voxel.glb"))


def test_console_script_runs_without_traceback(tmp_path):
    """The installed `voxelize` entry point (not only main()) gives one-line errors."""
    exe = Path(sys.executable).parent / "voxelize"
    if not exe.exists():
        pytest.skip("voxelize is not installed as a console script")
    done = subprocess.run([str(exe), str(tmp_path / "nope.glb")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "no such file" in one_line_error(done.stderr)


def test_samples_are_what_the_script_makes(tmp_path):
    """The committed samples are exactly the script's output (it is deterministic)."""
    subprocess.run([sys.executable, str(ROOT / "samples" / "make_samples.py"), str(tmp_path)], check=True,
                   capture_output=True, timeout=120)
    for name in ("crate.obj", "crate.mtl", "crate.png", "globe.glb"):
        assert (tmp_path / name).read_bytes() == (ROOT / "samples" / name).read_bytes(), name


def test_samples_convert_to_valid_gltf(tmp_path):
    from conftest import assert_valid_gltf

    from voxelize_cli import convert
    assert_valid_gltf(ROOT / "samples" / "globe.glb")  # the generated input itself is valid glTF
    crate = convert(ROOT / "samples" / "crate.obj", tmp_path / "crate.glb", block_size=0.125)
    globe = convert(ROOT / "samples" / "globe.glb", tmp_path / "globe.glb", resolution=40)
    assert crate.triangles == 6 * 16 * 16 * 2 and crate.warnings == [] and globe.warnings == []
    assert_valid_gltf(tmp_path / "crate.glb", tmp_path / "globe.glb")


def test_help_lists_the_preview_command_and_convert_is_the_default(capsys, tmp_path):
    text = help_text(capsys)
    assert text.startswith("Usage: voxelize [OPTIONS] INPUTS...")
    assert "Commands:" in text and "preview" in text.split("Commands:")[1]
    model = tmp_path / "t.obj"
    model.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code, _, _ = run(["convert", str(model), "--resolution", "4", "-q"], capsys)  # named explicitly, too
    assert code == 0 and (tmp_path / "t.voxel.glb").exists()
    code, _, err = run(["preview"], capsys)
    assert code == 2 and "see voxelize preview --help" in err


@pytest.mark.parametrize("ask", [[], ["-v"], ["VOXELIZE_TRACEBACK"]])
def test_a_bug_is_one_line_and_its_traceback_on_request(capsys, monkeypatch, tmp_path, ask):
    import voxelize_cli.batch

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in voxelize")

    monkeypatch.setattr(voxelize_cli.batch, "run_jobs", broken)  # stands for any bug past the user's input
    monkeypatch.delenv("VOXELIZE_TRACEBACK", raising=False)
    if ask == ["VOXELIZE_TRACEBACK"]:
        monkeypatch.setenv("VOXELIZE_TRACEBACK", "1")
    model = tmp_path / "t.obj"
    model.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code, _, err = run([str(model), "-q", *[a for a in ask if a.startswith("-")]], capsys)
    assert code == 1
    assert err.strip().splitlines()[-1].startswith("voxelize: internal error: RuntimeError: a bug in voxelize")
    assert ("Traceback" in err) == bool(ask)


def test_users_read_of_the_voxel_shader_never_of_a_seed(capsys):
    """The original design is the Voxel Shader wherever users read: help, README, the public docstrings."""
    import inspect

    import voxelize_cli

    texts = {"README.md": (ROOT / "README.md").read_text()}
    for command in ([], ["preview"]):
        assert main([*command, "--help"]) == 0
        texts[f"voxelize {' '.join(command)} --help"] = capsys.readouterr().out
    for name in voxelize_cli.__all__:
        value = getattr(voxelize_cli, name)
        members = [value] + [m for _, m in inspect.getmembers(value) if inspect.isfunction(m)]
        texts[name] = "\n".join(inspect.getdoc(m) or "" for m in members if not isinstance(m, str))
    assert "Voxel Shader" in texts["voxelize  --help"]
    assert {where: re.findall(r"(?i)\bseed\w*", text) for where, text in texts.items()} == dict.fromkeys(texts, [])
