"""A short run of every fuzz target, and every crash they ever found, replayed."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fuzz"))
from fuzz_loaders import CRASHES, fuzz, load_bytes, seeds  # noqa: E402


@pytest.mark.parametrize("loader", sorted(seeds()))
def test_fuzz_target_finds_nothing_in_a_short_run(loader):
    assert fuzz(loader, 60, derandomize=True) == []


@pytest.mark.parametrize("case", sorted(CRASHES.glob("*")) if CRASHES.is_dir() else [], ids=lambda p: p.name)
def test_every_crash_found_stays_fixed(case):
    loader = case.suffix[1:]
    assert load_bytes(loader, case.read_bytes()) is None


def test_the_kernel_fuzz_finds_nothing_in_a_short_run(tmp_path):
    # every compiled kernel with broken arguments (tests/fuzz/fuzz_kernels.py), in a process of its own: a
    # crash ends that process, not the tests; under the sanitizers (.ci/sanitized) a report does too
    import os
    import subprocess
    import sys

    env = dict(os.environ)
    if "asan" in env.get("LD_PRELOAD", ""):
        env["ASAN_OPTIONS"] = env.get("ASAN_OPTIONS", "") + ":allocator_may_return_null=1:max_allocation_size_mb=4096"
    log = tmp_path / "cases.log"
    done = subprocess.run([sys.executable, str(Path(__file__).parent / "fuzz" / "fuzz_kernels.py"), "--seconds", "15",
                           "--seed", "1", "--log", str(log)], capture_output=True, text=True, env=env, timeout=600)
    last = log.read_text().splitlines()[-1:] if log.exists() else []
    assert done.returncode == 0 and "no crash" in done.stdout, (last, done.stderr[-3000:])
    assert int(done.stdout.split()[0]) > 100  # it ran
