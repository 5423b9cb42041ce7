"""The golden cases (tests/cases/*.json, written by tests/cases/make_cases.py before the renovation of issue 13):
every listed shared model and sample (a fixed list in make_cases.py), each mode, converted again; counts, colour histogram and output bytes must be
what they were. Cases of the shared models skip where ../shared/models is absent (a fresh clone)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

CASES = Path(__file__).resolve().parent / "cases"
sys.path.insert(0, str(CASES))
import make_cases  # noqa: E402

FILES = sorted(CASES.glob("*.json"))


def test_the_cases_cover_every_model_and_mode():
    written = {p.name for p in FILES}
    expected = {name for name, _ in make_cases.cases()}
    if make_cases.MODELS.is_dir():
        assert written == expected  # no case lost, none stale
    else:
        assert expected <= written  # the samples' cases, at least
    assert len(expected) >= 3 * len(make_cases.model_files())


def test_the_inputs_are_a_fixed_list_that_exists():
    """The cases' inputs are named in make_cases.py, not found by a glob, so a user's own file in samples/
    (the README's quick start writes samples/globe.voxel.glb) never makes or breaks a case."""
    names = [name for name, _ in make_cases.model_files()]
    assert names[-len(make_cases.SAMPLES):] == list(make_cases.SAMPLES)
    assert not [name for name in names if ".voxel." in name]
    for name, path in make_cases.model_files():
        assert path.is_file(), f"{name} is listed in make_cases.py but missing"


@pytest.mark.parametrize("case_file", FILES, ids=[p.stem for p in FILES])
def test_golden_case(case_file):
    case = json.loads(case_file.read_text())
    path = make_cases.resolve(case["model"])
    if not path.exists():
        pytest.skip(f"{case['model']} is not here (../shared/models is absent)")
    assert make_cases.outcome(path, case["suffix"], case["options"]) == case["expected"]
