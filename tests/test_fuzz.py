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
