"""The real-world protocol on imported recordings: ``pz import rgbd``, then ``pz bench run``
with best-of-10 by MDE (``oracle_mde``) and MSE in cm^2, as docs/real_world.md walks it."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pz_dataset
from benchmarks.splits import benchmark_points
from pz_dataset import cli


@pytest.fixture(scope="module")
def imported(dataset_dir, tmp_path_factory):
    """The fixture's generated episodes as recordings (uint16 millimetre depth), imported."""
    root = tmp_path_factory.mktemp("real")
    assert cli.main(["convert", str(dataset_dir), "--to", "rgbd", "--depth-mm", "--out",
                     str(root / "rec"), "--no-progress"]) == 0
    assert cli.main(["import", "rgbd", str(root / "rec"), "--out", str(root / "data"),
                     "--no-progress"]) == 0
    return root / "data"


def _run(data, model, out, capsys):
    assert cli.main(["bench", "run", str(data), "--model", model, "--split", "all",
                     "--samples", "10", "--mse-unit", "cm2", "--out", str(out),
                     "--no-progress"]) == 0
    capsys.readouterr()
    return json.loads(out.read_text())


def test_static_on_imported_data_is_the_measured_displacement(imported, tmp_path, capsys):
    res = _run(imported, "static", tmp_path / "static.json", capsys)
    assert res["display_units"]["mse"] == "cm^2" and res["samples"] == 10
    ds = pz_dataset.open(imported)
    assert res["num_scenes"] == len(ds) == 6
    mde, mse = [], []
    for eid in ds.episode_ids:
        ep = ds.read_whole(eid)
        idx = benchmark_points(eid, ep.dims["N"], res["num_points"])
        tracks = np.asarray(ep.tracks, np.float64)[:, idx]
        # every scored point is measured at the last frame (the importer's rule)
        assert ep.visible[-1, idx].all()
        d = tracks[-1] - tracks[0]  # static predicts frame 0's points at every frame
        mde.append(np.linalg.norm(d, axis=-1).mean())
        mse.append((d ** 2).sum(-1).mean())
    best = res["summary"]["oracle_mde"]
    assert best["mde"]["overall"] == pytest.approx(np.mean(mde), rel=1e-9)
    assert best["mse"]["overall"] == pytest.approx(np.mean(mse), rel=1e-9)  # stored in m^2
    assert cli.main(["bench", "table", str(tmp_path / "static.json"), "--statistic",
                     "oracle_mde", "--mse-unit", "cm2"]) == 0
    table = capsys.readouterr().out
    assert "overall MSE [cm^2]" in table and "oracle_mde" in table
    assert f"{np.mean(mse) * 1e4:.2f}" in table and f"{np.mean(mde) * 100:.2f}" in table


def test_nearest_track_best_of_10_takes_every_metric_of_the_lowest_mde_sample(
        imported, tmp_path, capsys):
    res = _run(imported, "nearest-track", tmp_path / "nt.json", capsys)
    per_scene = {m: [] for m in ("mse", "mde", "chamfer", "emd")}
    for scene in res["scenes"]:
        e = scene["errors"]
        k = int(np.argmin(e["mde"]))
        for m in per_scene:
            per_scene[m].append(e[m][k])
    for m, values in per_scene.items():
        assert res["summary"]["oracle_mde"][m]["overall"] == pytest.approx(np.mean(values))
    static = _run(imported, "static", tmp_path / "static.json", capsys)
    # the conditioning tracks carry the measured motion: following them beats standing still
    assert res["summary"]["oracle_mde"]["mde"]["overall"] < \
        static["summary"]["oracle_mde"]["mde"]["overall"]
