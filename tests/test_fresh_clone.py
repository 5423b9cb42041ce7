"""What a newcomer gets: the README's two commands, run as written, in order, in a fresh copy of the checkout
with no ../shared beside it and a new venv (so the newest release of every dependency); and dependency floors
that are the releases CI tests (.ci/oldest-constraints.txt)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

#: set in the inner run, whose own copy of this test must not start a third
INNER = "VOXELIZE_README_INNER_RUN"
CONSTRAINTS = ROOT / ".ci" / "oldest-constraints.txt"


def readme_commands() -> list[str]:
    """The Quick start's shell blocks, in order: install-and-convert, then the tests."""
    quick_start = (ROOT / "README.md").read_text().split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in re.findall(r"```sh\n(.*?)```", quick_start, flags=re.S)]


def fresh_copy(dest: Path) -> None:
    """Every file git tracks (and every new file it does not ignore), as it is in the working tree: what a
    clone of this commit has, and nothing the user made here (outputs, venvs, build folders)."""
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        source = ROOT / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)


@pytest.mark.slow
def test_the_readme_commands_pass_in_a_fresh_clone(tmp_path):
    if os.environ.get(INNER):
        pytest.skip("this is the inner run of the README test")
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    commands = readme_commands()
    assert len(commands) == 2, commands
    clone = tmp_path / "workspace" / "voxelize"  # no ../shared beside it
    fresh_copy(clone)
    assert not (clone.parent / "shared").exists()
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    # a newcomer's shell: no CI flag, no venv, and not inside this run's make (CI starts pytest through make test)
    env = {k: v for k, v in os.environ.items()
           if k not in ("CI", "VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "MAKELEVEL", "MAKEFLAGS", "MFLAGS")
           and not k.startswith("PYTEST")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}", VIRTUAL_ENV=str(venv), **{INNER: "1"})
    install, tests = commands
    done = subprocess.run(["bash", "-c", install], cwd=clone, env=env, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert (clone / "samples" / "globe.voxel.glb").read_bytes()[:4] == b"glTF"
    # the quick start's output stays where the user put it, and the tests must pass beside it
    done = subprocess.run(["bash", "-c", tests], cwd=clone, env=env, capture_output=True, text=True, timeout=3600)
    assert done.returncode == 0, failures_of(done.stdout) + done.stdout[-3000:] + done.stderr[-2000:]
    summary = [line for line in done.stdout.splitlines() if re.fullmatch(r"=+ .* in [\d.]+s( \(.*\))? =+", line)]
    assert summary and re.search(r"\d+ passed", summary[-1]) and not re.search(r"failed|error", summary[-1]), summary


def failures_of(output: str, most: int = 12000) -> str:
    """The FAILURES section of a pytest run's output (what failed, and hypothesis's falsifying example), the
    first `most` characters: the end of the output is the skip summary and pip's warnings."""
    start = output.find("= FAILURES =")
    if start < 0:
        start = output.find("= ERRORS =")
    end = output.find("short test summary info", start)
    return output[start:end if end > 0 else None][:most] + "\n...\n" if start >= 0 else ""


def declared_floors() -> dict[str, str]:
    """name -> the oldest release pyproject.toml declares, for every dependency and extra."""
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = project["dependencies"] + [r for extra in project["optional-dependencies"].values() for r in extra]
    floors = {}
    for requirement in requirements:
        name, floor = re.fullmatch(r"([A-Za-z0-9_.-]+)>=([0-9A-Za-z.]+)", requirement.replace(" ", "")).groups()
        floors[name.lower()] = floor
    return floors


def test_every_dependency_declares_the_oldest_release_ci_tests():
    """Each floor in pyproject.toml is the release .ci/oldest-constraints.txt pins for CI's oldest run (the
    packaging tool `build` and the type checker `mypy` aside: they are not installed there)."""
    pinned = dict(line.split("==") for line in CONSTRAINTS.read_text().split("\n")
                  if line.strip() and not line.startswith("#"))
    pinned = {name.lower(): version for name, version in pinned.items()}
    floors = declared_floors()
    floors.pop("build"), floors.pop("mypy")
    assert floors == pinned


def test_ci_runs_the_tests_on_the_oldest_releases():
    run = (ROOT / ".ci" / "run").read_text()
    oldest = run.split("--constraint .ci/oldest-constraints.txt", 1)[1]
    assert '-m pytest -p no:cacheprovider -m "not slow"' in oldest


def test_the_blender_skip_names_what_is_missing(monkeypatch, tmp_path):
    import conftest

    monkeypatch.setattr(conftest.shutil, "which", lambda name: "/usr/bin/" + name)
    monkeypatch.setattr(conftest, "BLENDER_PROBE", tmp_path / "blender_probe.py")
    with pytest.raises(pytest.skip.Exception, match="Blender is installed but its probe script .* is absent"):
        conftest.blender_probe(tmp_path / "x.glb")
    monkeypatch.setattr(conftest.shutil, "which", lambda name: None)
    with pytest.raises(pytest.skip.Exception, match="^Blender is not installed$"):
        conftest.blender_probe(tmp_path / "x.glb")
