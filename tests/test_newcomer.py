"""What a newcomer met in the first hour (issue 39): every message names the user's own path, ..."""

from __future__ import annotations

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
