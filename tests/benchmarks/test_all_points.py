"""Scoring every observed point (``--num-points all``): scenes of different N through
split -> export-inputs -> predict -> score, the EMD path the results state, and the
refused combinations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zarr

import benchmarks.emd as emd_module
from benchmarks.emd import emd_assignment, emd_solver
from benchmarks.harness import run_model
from benchmarks.inputs import INPUTS_FILE, InputsError, read_inputs
from benchmarks.protocol import get_model
from benchmarks.results import ResultsFileError, check_results
from benchmarks.splits import (
    ALL_POINTS,
    SplitFileError,
    benchmark_points,
    check_num_points,
    load_split_file,
    make_split_file,
    resolve_num_points,
    split_hash,
    write_split_file,
)
from benchmarks.submission import SubmissionError, score_predictions, write_model_predictions
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset

CARD = {"name": "team-x", "parameters": 1, "training_data": "none",
        "code": "https://example.org/x"}


@pytest.fixture(scope="module")
def ds(dataset_dir):
    return open_dataset(str(dataset_dir))


@pytest.fixture(scope="module")
def board(ds, dataset_dir, tmp_path_factory):
    """The CLI's path: a split pinned with every point, its inputs folder, a rigid-fit
    submission predicted from that folder, and its score."""
    root = tmp_path_factory.mktemp("all")
    data = str(dataset_dir)
    split, inputs = root / "split.json", root / "inputs"
    pred, res = root / "rigid-fit.zarr", root / "rigid-fit.json"
    assert pz(["bench", "split", data, "--split", "all", "--num-points", "all",
               "--samples", "2", "--out", str(split)]) == 0
    assert pz(["bench", "export-inputs", data, "--split-file", str(split),
               "--out", str(inputs), "--no-progress"]) == 0
    assert pz(["bench", "predict", str(inputs), "--model", "rigid-fit", "--out", str(pred),
               "--no-progress"]) == 0
    assert pz(["bench", "score", data, str(pred), "--split-file", str(split), "--out",
               str(res), "--no-progress"]) == 0
    return {"split": split, "inputs": inputs, "pred": pred, "res": res}


def test_scenes_of_different_n_are_scored_on_every_point(ds, board):
    pinned = load_split_file(board["split"])
    assert pinned["num_points"] == ALL_POINTS
    n_of = {e.episode_id: e.N for e in ds.entries}
    assert len(set(n_of.values())) > 1, "the fixture's scenes must differ in N"
    # the inputs folder: every scene's N is its tracked points
    manifest = json.loads((board["inputs"] / INPUTS_FILE).read_text())
    assert manifest["num_points"] == ALL_POINTS
    assert {r["episode_id"]: r["num_points"] for r in manifest["scenes"]} == n_of
    # the predictions file: one array per scene, (S, T, N_scene, 3)
    g = zarr.open_group(str(board["pred"]), mode="r")
    assert g.attrs["num_points"] == ALL_POINTS
    for e in ds.entries:
        assert g["tracks"][e.episode_id].shape == (2, e.T, e.N, 3)
    # the results: every point of every scene, the same values as pz bench run
    res = json.loads(board["res"].read_text())
    assert res["num_points"] == ALL_POINTS and res["num_scenes"] == len(n_of)
    assert {s["episode_id"]: s["num_points"] for s in res["scenes"]} == n_of
    assert res["emd"] == {"solver": "benchmarks.emd", "exact": True, "rel_tol": 1e-4,
                          "largest_points": max(n_of.values()), "paths": ["sparse", "dense"],
                          "dense_matrix_max_points": 8192}
    check_results(res, "res.json")
    run = run_model(get_model("rigid-fit"), ds, split="all", samples=2, split_file=pinned,
                    progress=False)
    assert run["num_points"] == ALL_POINTS
    assert [s["errors"] for s in run["scenes"]] == [s["errors"] for s in res["scenes"]]
    assert run["summary"] == res["summary"] and run["emd"] == res["emd"]


def test_all_points_are_a_superset_of_the_subsample(ds):
    e = max(ds.entries, key=lambda e: e.N)
    every = benchmark_points(e.episode_id, e.N, ALL_POINTS)
    np.testing.assert_array_equal(every, np.arange(e.N))
    some = benchmark_points(e.episode_id, e.N, 64)
    assert len(some) == 64 and np.isin(some, every).all()
    # a count above N is every point too, in the same order
    np.testing.assert_array_equal(benchmark_points(e.episode_id, e.N, e.N + 1), every)


def test_large_n_takes_the_rows_path_and_the_results_say_so(ds, monkeypatch, tmp_path):
    """Above the matrix bound (8192 points; lowered here to 40 so that the fixture's
    scenes cross it) the dense path computes each row instead of an N x N matrix: the
    same EMDs, and the results name the path."""
    pinned = make_split_file(ds, split="all", num_points=ALL_POINTS, samples=1)
    static = get_model("static")  # frame 0 against the final frame: far pairs, dense
    before = run_model(static, ds, split="all", samples=1, split_file=pinned,
                       progress=False)
    assert before["emd"]["paths"] == ["sparse", "dense"]
    monkeypatch.setattr(emd_module, "_DENSE_MAX_ENTRIES", 40 * 40)
    after = run_model(static, ds, split="all", samples=1, split_file=pinned, progress=False)
    assert after["emd"]["paths"] == ["sparse", "rows"]
    assert after["emd"]["dense_matrix_max_points"] == 40
    for a, b in zip(before["scenes"], after["scenes"], strict=True):
        assert a["errors"]["emd"] == pytest.approx(b["errors"]["emd"], rel=2e-4)
    check_results(after, "after.json")


def test_rows_path_is_the_matrix_path_without_the_matrix():
    rng = np.random.default_rng(3)
    u = rng.random((300, 2)) * 0.3
    x = np.c_[u, 0.02 * np.sin(20 * u[:, 0])]
    th = 0.4
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    y = x @ rot.T + [0.06, 0.01, 0.05]
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    c = cdist(x, y)
    r, k = linear_sum_assignment(c)
    opt = c[r, k].mean()
    dense, rows = emd_assignment(x, y, method="dense"), emd_assignment(x, y, method="rows")
    assert (dense.method, rows.method) == ("dense", "rows")
    assert rows.value == dense.value and rows.lower == dense.lower
    np.testing.assert_array_equal(rows.perm, dense.perm)
    assert sorted(rows.perm) == list(range(300))
    assert rows.lower <= opt * (1 + 1e-12) and rows.value <= opt * (1 + 1e-4)
    with pytest.raises(ValueError, match="'rows'"):
        emd_assignment(x, y, method="matrix")


def test_sparse_hands_over_to_rows_instead_of_n2_edge_lists(monkeypatch):
    """Once its certificate rounds run out the sparse path took every pair as an edge
    (N^2 edge lists); above the matrix bound it now hands over to the rows path."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    rng = np.random.default_rng(5)
    x = rng.random((200, 3))
    y = x[rng.permutation(200)] + rng.normal(scale=0.01, size=(200, 3))
    c = cdist(x, y)
    r, k = linear_sum_assignment(c)
    opt = c[r, k].mean()
    assert emd_assignment(x, y, method="sparse", max_rounds=0).method == "sparse"
    monkeypatch.setattr(emd_module, "_DENSE_MAX_ENTRIES", 100 * 100)
    res = emd_assignment(x, y, method="sparse", max_rounds=0)
    assert res.method == "rows" and res.gap <= 1e-4
    assert res.lower <= opt * (1 + 1e-12) <= res.value * (1 + 1e-12) <= opt * (1 + 1e-4)


def test_emd_solver_names_the_paths_by_n():
    assert emd_solver(2048)["paths"] == ["sparse", "dense"]
    assert emd_solver(8192)["paths"] == ["sparse", "dense"]
    assert emd_solver(8193)["paths"] == ["sparse", "rows"]
    assert emd_solver(20_000)["exact"] is True


def test_point_counts_are_checked():
    assert check_num_points("all") == "all" and check_num_points(5) == 5
    for bad in (0, -1, True, 2.0, "ALL", "7", None):
        with pytest.raises(ValueError, match="positive integer"):
            check_num_points(bad)
    assert resolve_num_points(None, None) == 2048
    assert resolve_num_points("all", None) == "all"
    pinned = {"name": "p", "num_points": "all"}
    assert resolve_num_points(None, pinned) == resolve_num_points("all", pinned) == "all"
    with pytest.raises(ValueError, match="num_points=2048, but split file 'p' pins "
                                         "num_points=all"):
        resolve_num_points(2048, pinned)


def test_bad_combinations_are_refused(ds, dataset_dir, board, tmp_path, caplog):
    data, split = str(dataset_dir), str(board["split"])
    out = tmp_path / "r.json"
    # a count other than the pinned split's: exit 2, nothing written
    assert pz(["bench", "run", data, "--model", "static", "--split-file", split,
               "--num-points", "64", "--out", str(out), "--no-progress"]) == 2
    assert "num_points=64, but split file 'pointzero-all' pins num_points=all" in caplog.text
    assert pz(["bench", "score", data, str(board["pred"]), "--split-file", split,
               "--num-points", "2048", "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()
    small = write_split_file(make_split_file(ds, split="all", num_points=64, samples=2),
                             tmp_path / "s64.json")
    assert pz(["bench", "run", data, "--model", "static", "--split-file", small,
               "--num-points", "all", "--out", str(out), "--no-progress"]) == 2
    assert "num_points=all, but split file 'pointzero-all' pins num_points=64" in caplog.text
    # an inputs folder exported with every point: predict refuses another count
    assert pz(["bench", "predict", str(board["inputs"]), "--model", "static",
               "--num-points", "64", "--out", str(tmp_path / "p.zarr"),
               "--no-progress"]) == 2
    assert not (tmp_path / "p.zarr").exists()
    # not a count
    for text in ("0", "some", "ALL"):
        with pytest.raises(SystemExit) as exit_:
            pz(["bench", "split", data, "--num-points", text, "--out", str(out)])
        assert exit_.value.code == 2
    # a 2,048-point submission scored against the all-point split: one line for the
    # declared count, none per scene
    sub = tmp_path / "sub.zarr"
    write_model_predictions(get_model("static"), ds, sub, split="all", samples=2,
                            num_points=64, card=CARD, progress=False)
    with pytest.raises(SubmissionError) as err:
        score_predictions(sub, ds, split_file=load_split_file(split), progress=False)
    assert "num_points is 64; the benchmark uses 'all' (every tracked point" in \
        err.value.problems[0]


def test_damaged_all_point_files_are_refused(board, tmp_path):
    split = json.loads(Path(board["split"]).read_text())
    for bad in ("ALL", 0, "2048", True, None):
        p = tmp_path / "s.json"
        p.write_text(json.dumps({**split, "num_points": bad}))
        with pytest.raises(SplitFileError, match="num_points must be a positive integer"):
            load_split_file(p)
    # an inputs manifest: the count, and a scene's N above its image's pixels
    inputs = tmp_path / "inputs"
    import shutil

    shutil.copytree(board["inputs"], inputs)
    manifest = json.loads((inputs / INPUTS_FILE).read_text())
    (inputs / INPUTS_FILE).write_text(json.dumps({**manifest, "num_points": "every"}))
    with pytest.raises(InputsError, match="num_points must be int"):
        read_inputs(inputs)
    row = manifest["scenes"][0]
    big = {**row, "num_points": row["height"] * row["width"] + 1}
    (inputs / INPUTS_FILE).write_text(json.dumps({**manifest,
                                                  "scenes": [big, *manifest["scenes"][1:]]}))
    with pytest.raises(InputsError, match=f"num_points is {big['num_points']}, expected 1 "
                                          f"to {row['height'] * row['width']}"):
        read_inputs(inputs)
    # a results file: num_points and the emd block
    res = json.loads(board["res"].read_text())
    for key, value, message in (
            ("num_points", "some", "r.json: num_points is not an integer"),
            ("emd", {**res["emd"], "paths": ["approx"]}, "r.json: emd['paths'][0] is 'approx'"),
            ("emd", {**res["emd"], "exact": "yes"}, "r.json: emd['exact'] is a string"),
            ("emd", {**res["emd"], "rel_tol": 2}, "r.json: emd['rel_tol'] is 2")):
        with pytest.raises(ResultsFileError) as err:
            check_results({**res, key: value}, "r.json")
        assert str(err.value).startswith(message)
    assert split_hash((e["episode_id"], e["checksum"]) for e in split["episodes"]) == \
        split["hash"]
