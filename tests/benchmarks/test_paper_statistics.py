"""The paper's statistics beside ours: best-of-S by MDE (``oracle_mde``), the pooled
median per sub-dataset (``pooled_median_subdataset``) and MSE shown in cm^2.

Every expected number is worked out by hand in the comments."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import cli as bench_cli
from benchmarks.harness import assemble_results, write_results
from benchmarks.intervals import INTERVAL_STATISTICS, result_intervals, scene_table, scene_value
from benchmarks.metrics import display_units, shown_in
from benchmarks.results import ResultsFileError, check_results, load_results
from benchmarks.stats import (
    KIND,
    LABELS,
    PER_SCENE_STATISTICS,
    STATISTICS,
    per_scene,
    sub_dataset,
    summarize,
)
from benchmarks.tables import latex_table, markdown_table, table_data, table_units
from pz_dataset.cli import main as pz

# three samples (rows) of two scenes (columns)
MDE = np.array([[1.0, 5.0],
                [2.0, 3.0],
                [0.5, 4.0]])
MSE = np.array([[0.1, 0.9],
                [0.3, 0.2],
                [0.4, 0.8]])


def test_best_of_s_by_mde_reports_every_metric_of_one_sample():
    errors = {"mde": MDE, "mse": MSE}
    medoid = {"mde": np.zeros(2), "mse": np.zeros(2)}
    out = summarize(errors, medoid, ["rigid", "rigid"])
    # lowest MDE: scene 0 -> sample 2 (0.5), scene 1 -> sample 1 (3.0)
    assert out["oracle_mde"]["mde"]["overall"] == pytest.approx((0.5 + 3.0) / 2)
    # MSE of those samples: 0.4 and 0.2, mean 0.3 ...
    assert out["oracle_mde"]["mse"]["overall"] == pytest.approx((0.4 + 0.2) / 2)
    # ... while the per-metric oracle takes each metric's own best: 0.1 and 0.2
    assert out["oracle"]["mse"]["overall"] == pytest.approx((0.1 + 0.2) / 2)
    # for MDE itself the two oracles agree
    assert out["oracle"]["mde"] == out["oracle_mde"]["mde"]
    assert KIND["oracle_mde"] == KIND["oracle"] == "oracle"
    assert "ground truth" in LABELS["oracle_mde"] and "ground truth" in LABELS["oracle"]


def test_best_of_s_by_mde_ties_and_scores():
    # samples 0 and 2 tie at MDE 1.0: the lower sample index (0) is taken
    mde = np.array([1.0, 2.0, 1.0])
    mse = np.array([0.7, 0.1, 0.3])
    assert per_scene("mse", mse, 0.0, mde)["oracle_mde"] == pytest.approx(0.7)
    assert per_scene("mde", mde, 0.0)["oracle_mde"] == pytest.approx(1.0)
    # a score (higher is better) is still reported at the sample of lowest MDE, not
    # at its own best: MDE picks sample 1 (0.5), whose 3D-AJ is 0.2 (its best is 0.9)
    aj = per_scene("tapvid3d_aj", np.array([0.9, 0.2]), 0.0, np.array([1.0, 0.5]))
    assert aj["oracle_mde"] == pytest.approx(0.2) and aj["oracle"] == pytest.approx(0.9)
    # without the MDE errors another metric has no oracle_mde
    assert "oracle_mde" not in per_scene("mse", mse, 0.0)
    with pytest.raises(ValueError, match="differ in shape"):
        per_scene("mse", mse, 0.0, mde[:2])


def test_pooled_median_per_sub_dataset_against_per_category():
    # S = 2 samples of seven scenes
    cats = ["deformable"] * 3 + ["rigid"] + ["articulated"] * 3
    subs = ["towel", "towel", "shorts", "drop", "cabinet", "microwave", "microwave"]
    mde = np.array([[1.0, 3.0, 10.0, 5.0, 1.0, 3.0, 4.0],
                    [2.0, 4.0, 20.0, 7.0, 1.0, 3.0, 4.0]])
    out = summarize({"mde": mde}, {"mde": mde[0]}, cats, subs)
    per_cat, per_sub = out["pooled_median"]["mde"], out["pooled_median_subdataset"]["mde"]
    # per category, deformable: median of 1, 2, 3, 4, 10, 20 = (3 + 4) / 2 = 3.5
    assert per_cat["deformable"] == pytest.approx(3.5)
    # per sub-dataset: towel median(1, 2, 3, 4) = 2.5, shorts median(10, 20) = 15,
    # deformable = (2.5 + 15) / 2 = 8.75
    assert per_sub["deformable"] == pytest.approx(8.75)
    # rigid is one sub-dataset: median(5, 7) = 6 both ways
    assert per_cat["rigid"] == per_sub["rigid"] == pytest.approx(6.0)
    # articulated is one sub-dataset whatever its subtypes: median(1, 1, 3, 3, 4, 4) = 3
    # (split by subtype it would be (1 + 3.5) / 2 = 2.25)
    assert per_sub["articulated"] == per_cat["articulated"] == pytest.approx(3.0)
    # overall: per category the mean of the 3 category medians (3.5 + 6 + 3) / 3;
    # per sub-dataset the mean of the 4 sub-dataset medians (2.5 + 15 + 6 + 3) / 4
    assert per_cat["overall"] == pytest.approx((3.5 + 6.0 + 3.0) / 3)
    assert per_sub["overall"] == pytest.approx((2.5 + 15.0 + 6.0 + 3.0) / 4)
    assert KIND["pooled_median_subdataset"] == KIND["pooled_median"] == "pooled-median"


def test_sub_datasets_and_bad_input():
    assert sub_dataset("deformable", "tshirt") == "tshirt"
    assert sub_dataset("rigid", "drop") == "rigid" == sub_dataset("rigid", None)
    assert sub_dataset("articulated", "cabinet") == "articulated"
    with pytest.raises(ValueError, match="deformable scene needs its subtype"):
        sub_dataset("deformable", None)
    e = {"mde": MDE}
    with pytest.raises(ValueError, match="needs its subtype"):
        summarize(e, {"mde": MDE[0]}, ["deformable", "rigid"], [None, "drop"])
    with pytest.raises(ValueError, match="1 subtypes for 2 scenes"):
        summarize(e, {"mde": MDE[0]}, ["rigid", "rigid"], ["drop"])
    with pytest.raises(ValueError, match="no 'mde'"):
        summarize({"mse": MSE}, {"mse": MSE[0]}, ["rigid", "rigid"])
    with pytest.raises(ValueError, match="like those of mde"):
        summarize({"mde": MDE, "mse": MSE[:2]}, {"mde": MDE[0], "mse": MSE[0]},
                  ["rigid", "rigid"])


def _scene(eid, mde, mse, category="rigid", subtype="drop"):
    return {"episode_id": eid, "category": category, "subtype": subtype, "num_points": 4,
            "errors": {"mde": list(mde), "mse": list(mse), "chamfer": list(mde),
                       "emd": list(mde)},
            "medoid": {"mde": min(mde), "mse": min(mse), "chamfer": min(mde),
                       "emd": min(mde)}, "curves": {}}


def test_intervals_of_best_of_s_by_mde_and_none_for_pooled_kinds():
    assert set(INTERVAL_STATISTICS) == set(PER_SCENE_STATISTICS) == {
        "first", "mean", "medoid", "oracle", "oracle_mde"}
    a = _scene("a", MDE[:, 0], MSE[:, 0])
    b = _scene("b", MDE[:, 1], MSE[:, 1])
    assert scene_value(a, "oracle_mde", "mse") == pytest.approx(0.4)  # sample 2
    assert scene_value(b, "oracle_mde", "mse") == pytest.approx(0.2)  # sample 1
    assert scene_table([a, b], "oracle_mde", "mse")["rigid"] == {"a": 0.4, "b": 0.2}
    ci = result_intervals([a, b], ["mde", "mse"], resamples=200)["ci95"]
    lo, hi = ci["oracle_mde"]["mse"]["overall"]
    # resampled means of two scenes lie between the two values
    assert 0.2 - 1e-12 <= lo <= 0.3 <= hi <= 0.4 + 1e-12
    assert "pooled_median" not in ci and "pooled_median_subdataset" not in ci
    for pooled in ("pooled_median", "pooled_median_subdataset"):
        with pytest.raises(ValueError, match="no per-scene value, so no interval"):
            scene_value(a, pooled, "mde")
    no_mde = {**a, "errors": {"mse": a["errors"]["mse"]}}
    with pytest.raises(ValueError, match=r"x.json: scenes\[0\]: .*no 'mde' errors"):
        scene_table([no_mde], "oracle_mde", "mse", where="x.json")
    short = {**a, "errors": {**a["errors"], "mde": [1.0]}}
    with pytest.raises(ValueError, match="1 mde errors but 3 mse errors"):
        scene_value(short, "oracle_mde", "mse")


def test_mse_display_units():
    assert display_units("mse") == ("1e-2 m^2", "cm^2") and display_units("mde") == ("cm",)
    cm2 = shown_in("mse", "cm^2")
    # 1 m^2 = 1e4 cm^2 = 100 x (1e-2 m^2)
    assert cm2.scale == 1e4 and shown_in("mse").scale == 100.0
    assert cm2.column == "MSE [cm^2]" and cm2.html_unit == "cm²"
    with pytest.raises(ValueError, match="mse is shown in 1e-2 m\\^2 or cm\\^2, not 'mm'"):
        shown_in("mse", "mm")
    assert tuple(bench_cli.MSE_UNITS.values()) == display_units("mse")
    assert bench_cli.STATISTIC_NAMES == STATISTICS


def _results(name="m", unit=None):
    scenes = [_scene("a", MDE[:, 0], MSE[:, 0]),
              _scene("b", MDE[:, 1], MSE[:, 1], "deformable", "towel")]
    res = assemble_results(scenes, model=name)
    if unit:
        res["display_units"] = {"mse": unit}
    return res


def test_results_round_trip_keeps_the_unit_and_the_new_statistics(tmp_path):
    res = _results(unit="cm^2")
    path = write_results(res, tmp_path / "r.json")
    back = load_results(path)
    assert back["display_units"] == {"mse": "cm^2"}
    assert set(back["summary"]) == set(STATISTICS)
    assert set(back["intervals"]["ci95"]) == set(INTERVAL_STATISTICS)
    assert back["summary"]["oracle_mde"]["mse"]["overall"] == pytest.approx(0.3)
    # values stay in m^2 in the file; the table shows them in cm^2:
    # oracle_mde MSE, rigid scene a: 0.4 m^2 = 4000 cm^2; deformable scene b: 0.2 m^2
    text = markdown_table([back], "oracle_mde")
    assert "MSE [cm^2]" in text and "| **4000.00** [4000.00, 4000.00] |" in text
    # overall: the mean of 4000 and 2000 cm^2, its interval between the two scenes
    assert "| **3000.00** [2000.00, 4000.00] |" in text
    assert "best-of-S by MDE" in text and "MSE in cm^2" in text
    # the file's unit can be overridden: 0.4 m^2 = 40.00 x 1e-2 m^2
    text = markdown_table([back], "oracle_mde", units={"mse": "1e-2 m^2"})
    assert "MSE [1e-2 m^2]" in text and "| **40.00** [40.00, 40.00] |" in text
    tex = latex_table([back], "pooled_median_subdataset")
    assert r"$\mathrm{cm}^2$" in tex and "sub-dataset" in tex
    # a file of the default unit says so, and an old file without the key loads
    assert _results()["display_units"] == {"mse": "1e-2 m^2"}
    old = {k: v for k, v in res.items() if k != "display_units"}
    assert "MSE [1e-2 m^2]" in markdown_table([check_results(old, "old.json")])


def test_files_in_different_units_need_a_choice():
    a, b = _results("a", "cm^2"), _results("b")
    with pytest.raises(ValueError, match=r"show MSE in different units \(cm\^2: results 1 "
                                         r"\(a\); 1e-2 m\^2: results 2 \(b\)\)"):
        markdown_table([a, b])
    assert table_units([a, b], {"mse": "cm^2"}) == {"mse": "cm^2"}
    assert table_units([a, b], strict=False) == {"mse": "1e-2 m^2"}
    assert table_data([a, b], units={"mse": "cm^2"}).metric("mse").scale == 1e4
    with pytest.raises(ValueError, match="'mde' has no choice of display unit"):
        table_units([a], {"mde": "mm"})
    with pytest.raises(ValueError, match="not 'm\\^2'"):
        table_units([a], {"mse": "m^2"})


@pytest.mark.parametrize(("units", "problem"), [
    ("cm^2", r"display_units is not an object \(a string\)"),
    ({"mse": "mm^2"}, r"display_units\['mse'\] is 'mm\^2', not a unit mse is shown in"),
    ({"mse": 100}, r"display_units\['mse'\] is not a string \(100\)"),
    ({"mde": "cm"}, r"display_units\['mde'\] is not a metric with a choice of display unit"),
])
def test_results_checker_refuses_bad_display_units(units, problem):
    res = {**_results(), "display_units": units}
    with pytest.raises(ResultsFileError, match=r"r.json: " + problem):
        check_results(res, "r.json")


def test_results_checker_refuses_a_bad_subtype_and_pooled_intervals():
    res = _results()
    res["scenes"][0]["subtype"] = ["drop"]
    with pytest.raises(ResultsFileError, match=r"scenes\]?\[0\]\['subtype'\] is not a string"):
        check_results(res, "r.json")
    res = _results()
    res["intervals"]["ci95"]["pooled_median_subdataset"] = {}
    with pytest.raises(ResultsFileError, match="not a statistic with intervals"):
        check_results(res, "r.json")


def test_cli_run_unit_and_table_statistics(dataset_dir, tmp_path, capsys, caplog):
    out = tmp_path / "static.json"
    assert pz(["bench", "run", "--model", "static", "--data", str(dataset_dir), "--split",
               "all", "--samples", "2", "--num-points", "64", "--out", str(out),
               "--no-progress", "--mse-unit", "cm2"]) == 0
    res = json.loads(out.read_text())
    assert res["display_units"] == {"mse": "cm^2"}
    assert set(res["summary"]) == set(STATISTICS)
    capsys.readouterr()
    for stat in ("oracle_mde", "pooled_median_subdataset"):
        assert pz(["bench", "table", str(out), "--statistic", stat]) == 0
        text = capsys.readouterr().out
        assert f"static-{stat}" in text and "MSE [cm^2]" in text
    assert pz(["bench", "table", str(out), "--mse-unit", "1e-2m2"]) == 0
    assert "MSE [1e-2 m^2]" in capsys.readouterr().out
    # a statistic or unit that does not exist is a usage error (exit 2)
    with pytest.raises(SystemExit) as exc:
        pz(["bench", "table", str(out), "--statistic", "best"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        pz(["bench", "table", str(out), "--mse-unit", "mm2"])
    assert exc.value.code == 2
    # two files in different units: refused, unless a unit is chosen
    other = tmp_path / "other.json"
    other.write_text(json.dumps({**res, "display_units": {"mse": "1e-2 m^2"}}))
    assert pz(["bench", "table", str(out), str(other)]) == 2
    assert "show MSE in different units" in caplog.text
    assert pz(["bench", "table", str(out), str(other), "--mse-unit", "cm2"]) == 0


def test_leaderboard_shows_the_files_unit_or_the_default(tmp_path, caplog):
    import logging

    from benchmarks.leaderboard import build_leaderboard

    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "a.json").write_text(json.dumps(_results("a", "cm^2")))
    (folder / "b.json").write_text(json.dumps(_results("b", "cm^2")))
    page = build_leaderboard(folder, tmp_path / "site").read_text()
    data = json.loads((tmp_path / "site" / "results.json").read_text())
    assert data["display_units"] == {"mse": "cm^2"} and "MSE in cm²" in page
    assert {c["unit"] for c in data["columns"] if c["metric"] == "mse"} == {"cm²"}
    assert set(data["tables"]) == set(STATISTICS)
    # oracle_mde MSE overall: (0.4 + 0.2) / 2 m^2 = 3000 cm^2
    c = [(col["group"], col["metric"]) for col in data["columns"]].index(("overall", "mse"))
    assert data["tables"]["oracle_mde"]["values"][0][c] == 3000.0
    (folder / "b.json").write_text(json.dumps(_results("b")))
    with caplog.at_level(logging.WARNING, logger="benchmarks.leaderboard"):
        build_leaderboard(folder, tmp_path / "site2")
    assert "different units" in caplog.text
    data = json.loads((tmp_path / "site2" / "results.json").read_text())
    assert data["display_units"] == {"mse": "1e-2 m^2"}
    assert data["tables"]["oracle_mde"]["values"][0][c] == 30.0
