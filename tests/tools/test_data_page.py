"""tools/docs/data_page.py: per-episode figures, the tables, the static entry's scores
against a hand computation, and the page and plots it writes."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from tools.docs import data_page as dp


def _toy(category="rigid", subtype="box", moved=0.03):
    # two points of one instance: one moves `moved` along x, one stays; the camera 2 m
    # in front of their centroid
    tracks = np.zeros((3, 2, 3), np.float32)
    tracks[:, 1, 1] = 0.1
    tracks[-1, 0, 0] = moved
    cam = np.tile(np.eye(4, dtype=np.float32), (3, 1, 1))
    cam[:, :3, 3] = [0.0, 0.05, -2.0]
    visible = np.array([[1, 1], [1, 0], [0, 0]], bool)
    cond = np.zeros((3, 1, 3), np.float32)
    cond[-1, 0, 2] = 0.2
    meta = {"episode_id": f"{subtype}-1", "category": category, "subtype": subtype,
            "fps": 10.0}
    return SimpleNamespace(meta=meta, tracks=tracks, visible=visible, cond_tracks=cond,
                           point_instance=np.array([1, 1], np.uint16), cam_to_world=cam)


def test_episode_figures_of_a_hand_made_episode():
    f = dp.episode_figures(_toy())
    assert f["disp_mean_m"] == pytest.approx(0.015)
    assert f["moving_fraction"] == 0.5  # 3 cm > 1 cm, 0 cm not
    assert f["visible_fraction"] == pytest.approx(3 / 6)
    assert f["visible_last_fraction"] == 0.0
    assert f["cond_disp_m"] == pytest.approx(0.2)
    assert f["object_size_m"] == pytest.approx(0.1)  # the box side along y
    assert f["camera_distance_m"] == pytest.approx(2.0)
    assert f["disp_m"] == pytest.approx([0.03, 0.0])
    still = dp.episode_figures(_toy(moved=0.005))
    assert still["moving_fraction"] == 0.0


def test_distribution_rows_order_categories_and_pool_points():
    eps = [dp.episode_figures(_toy("rigid", "box", 0.03)),
           dp.episode_figures(_toy("deformable", "towel", 0.10)),
           dp.episode_figures(_toy("deformable", "shorts", 0.20))]
    rows = dp.distribution_rows(eps, "category")
    assert [r[0] for r in rows] == ["deformable", "rigid"]
    # deformable: episode means 5 and 10 cm -> 7.5; pooled points 0, 0, 10, 20 cm
    assert rows[0][1] == "2" and rows[0][3] == "7.5"
    assert rows[0][5].startswith("5.0 / ")
    sub = dp.distribution_rows(eps, "subtype")
    assert [r[0] for r in sub] == ["deformable / shorts", "deformable / towel", "rigid / box"]


def test_static_rows_compare_with_the_paper_and_the_band():
    # articulated MDE 11.15 cm exactly (ratio 1.00, within); rigid 50 cm (0.32, outside)
    scenes = [{"category": "articulated", "mde": 0.1115, "mse": 0.0646, "cd": 0.0738,
               "emd": 0.1111}] * 3 + [{"category": "rigid", "mde": 0.5, "mse": 1.0,
                                      "cd": 0.2, "emd": 0.5}] * 2
    rows = {r[0]: r for r in dp.static_rows(scenes)}
    assert "deformable" not in rows
    a = rows["articulated"]
    assert a[1] == "3" and a[2] == "11.2 [11.2, 11.2] (11.15)"
    assert a[-3:-1] == ["1.00", "yes"]
    r = rows["rigid"]
    assert r[3] == "100.0 [100.0, 100.0] (759.93)"  # 1 m^2 = 100 x 1e-2 m^2
    assert r[-3:-1] == [f"{50 / 155.72:.2f}", "no"]
    # MSE / MDE^2: 1 m^2 / (0.5 m)^2 = 4; the paper's rigid row 7.5993 / 1.5572^2
    assert r[-1] == f"4.00 ({7.5993 / 1.5572 ** 2:.2f})"
    # half the points moving 2 m, half still: MSE 2, MDE 1 -> 2 = 1 / f
    assert dp.spread([{"mse": 2.0, "mde": 1.0}]) == pytest.approx(2.0)
    lo, hi = dp.bootstrap_ci([1.0, 2.0, 3.0, 10.0])
    assert lo < 4.0 < hi and dp.bootstrap_ci([1.0, 2.0, 3.0, 10.0]) == (lo, hi)


def test_the_page_from_a_real_dataset(dataset_dir, tmp_path):
    from benchmarks.splits import DEFAULT_NUM_POINTS, benchmark_points
    from pz_dataset.io.reader import open_dataset

    out, img, js = tmp_path / "docs" / "data.md", tmp_path / "docs" / "img", tmp_path / "d.json"
    assert dp.main([str(dataset_dir), "--out", str(out), "--img", str(img),
                    "--json", str(js)]) == 0
    text = out.read_text()
    assert text.startswith("# The data, measured")
    assert "## By category" in text and "## By subtype" in text
    assert "![displacement](img/displacement.png)" in text
    for name in ("displacement.png", "camera_distance.png"):
        assert (img / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(js.read_text())
    ds = open_dataset(dataset_dir)
    assert len(data["episodes"]) == len(ds) == len(data["static_scenes"])
    # the static entry's MDE by hand: the benchmark points' mean final displacement
    by_hand = []
    for ep in ds:
        t = np.asarray(ep.tracks, np.float64)
        idx = benchmark_points(ep.meta["episode_id"], t.shape[1], DEFAULT_NUM_POINTS)
        by_hand.append(np.linalg.norm(t[-1, idx] - t[0, idx], axis=-1).mean())
    got = sorted(s["mde"] for s in data["static_scenes"])
    assert got == pytest.approx(sorted(by_hand), rel=1e-5)
    # --from-json writes the same page without the data
    again = tmp_path / "again.md"
    dp.main(["--from-json", str(js), "--out", str(again), "--no-plots"])
    assert again.read_text().split("## The `static`")[1] == text.split("## The `static`")[1]


def test_the_gap_splits_into_the_share_that_moves_and_how_far():
    # a share f of points moving d, the rest still: MDE = f d, MSE = f d^2
    f, d = dp.gap_factors(0.25 * 2.0, 0.25 * 2.0**2)
    assert math.isclose(f, 0.25) and math.isclose(d, 2.0)
    pf, pd = dp.gap_factors(1.5572, 7.5993)  # the paper's rigid row, in m and m^2
    assert math.isclose(pd, 4.880, rel_tol=1e-3) and math.isclose(pf, 0.3191, rel_tol=1e-3)
    # rigid scenes whose points all move as far as the paper's moving ones: the share is
    # the factor named, and the MDE ratio is f / paper's f
    scenes = [{"category": "rigid", "mde": pd, "mse": pd**2}] * 4
    rows, notes = dp.gap_rows(scenes)
    assert rows[0][0] == "rigid" and rows[0][3] == f"{1 / pf:.2f}" and rows[0][4] == "1.00"
    assert "the share of points that move" in notes[0]
    near = [{"category": "articulated", "mde": 0.1115, "mse": 0.0646}]
    assert "within the band" in dp.gap_rows(near)[1][0]
