"""tools/perf/writer.py: both paths write the same folder (no timings asserted)."""

from __future__ import annotations

import pz_dataset
from pz_dataset.io import fastwrite
from pz_dataset.io import writer as writer_mod


def test_measure_compares_both_paths(dataset_dir):
    from tools.perf.writer import PATHS, load, measure

    eps = load(dataset_dir, 3)
    assert len(eps) == 3 and all(ep.meta for ep in eps)
    res = measure(eps, repeats=2)
    assert res["same"] is True and res["writes"] == 2 * len(eps)
    assert set(res["ms"]) == set(res["cpu_ms"]) == set(PATHS)
    assert all(v > 0 for v in [*res["ms"].values(), *res["cpu_ms"].values()])
    # the reference path's patches are undone
    assert writer_mod.write_episode_group is not writer_mod.write_episode_group_serial
    assert fastwrite.submit.__module__ == "pz_dataset.io.fastwrite"


def test_write_all_writes_every_episode(dataset_dir, tmp_path):
    from tools.perf.writer import load, write_all

    eps = load(dataset_dir, 2)
    for path in ("zarr-python", "direct"):
        times, cpu = write_all(eps, str(tmp_path / path), path)
        assert len(times) == 2 and cpu >= 0
        assert pz_dataset.open(tmp_path / path).episode_ids == [e.episode_id for e in eps]
