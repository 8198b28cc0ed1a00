"""Training samples for fixed seeds are the ones recorded in
tests/data/loader_checksums.json (see tools/checksums/loader.py)."""

from __future__ import annotations

import json

import pytest

from tools.checksums.loader import DATA_FILE, KEYS, cases, run_case

RECORDED = json.loads(DATA_FILE.read_text())


def test_every_case_is_recorded_and_the_record_is_not_trivial():
    assert sorted(RECORDED) == sorted(cases())
    digests = [d for v in RECORDED.values() for d in v]
    assert all(len(v) == len(KEYS) for v in RECORDED.values())
    assert len(set(digests)) == len(digests)


@pytest.mark.parametrize("name", sorted(cases()))
def test_samples_match_the_recorded_checksums(loader_dir, name):
    assert run_case(str(loader_dir), cases()[name]) == RECORDED[name], name
