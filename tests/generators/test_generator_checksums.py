"""Every generator makes, for fixed seeds, the episodes recorded in
tests/data/generator_checksums.json (see tools/checksums/generators.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.factories import write_partnet_fixture
from tools.checksums.generators import CASES, DATA_FILE, Case, rounded, run_case

RECORDED = json.loads(DATA_FILE.read_text())


@pytest.fixture(scope="module")
def partnet_root(tmp_path_factory):
    return write_partnet_fixture(tmp_path_factory.mktemp("partnet"))


def test_every_case_is_recorded_and_the_record_is_not_trivial():
    assert sorted(RECORDED) == sorted(c.name for c in CASES)
    made = [v for case in RECORDED.values() for v in case.values() if isinstance(v, dict)]
    assert len(made) >= 12 and len({v["sha256"] for v in made}) == len(made)
    for c in CASES:
        assert sorted(RECORDED[c.name], key=int) == [str(s) for s in c.seeds]
        assert any(isinstance(v, dict) for v in RECORDED[c.name].values()), c.name


def test_meta_floats_are_digested_at_ten_significant_digits():
    x = 0.11467639998989365
    ulp = float(np.nextafter(x, 1.0))
    want = {"a": [0.1146764, 3, "s"]}
    assert rounded({"a": [x, 3, "s"]}) == rounded({"a": [ulp, 3, "s"]}) == want
    assert rounded(x) != rounded(x * (1 + 1e-8))  # a real change is still seen
    assert rounded(1.2329129860465443e-08) == 1.232912986e-08
    assert np.isnan(rounded(float("nan"))) and rounded(True) is True


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_episodes_match_the_recorded_checksums(case: Case, partnet_root):
    if case.generator == "cloth":
        pytest.importorskip("newton")
    got = run_case(case, partnet_root=partnet_root)
    want = RECORDED[case.name]
    for seed, expected in want.items():
        actual = got[seed]
        if isinstance(expected, str) or isinstance(actual, str):
            assert actual == expected, f"{case.name} seed {seed}"
            continue
        changed = sorted(k for k, v in expected["parts"].items()
                         if actual["parts"].get(k) != v)
        assert actual["sha256"] == expected["sha256"], \
            f"{case.name} seed {seed}: changed {changed or 'the array set'}"
