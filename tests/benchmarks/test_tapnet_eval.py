"""Our TAPVid-3D scoring against tapnet's own evaluation, on our clips in its layout.

tapnet (google-deepmind/tapnet) is not on PyPI and may not be copied here, so the
tests that run its code need it importable: a checkout of it on ``PYTHONPATH`` (its
``tapnet/tapvid3d`` folder is enough) and its ``tapvid3d_eval`` packages (einops,
absl-py; tqdm, pillow and numpy are ours too). Without it they are skipped, saying
so; the rest (a hand-computed case, the per-source averaging of ``score_layout``)
always run. docs/benchmark.md says how to run them.
"""

from __future__ import annotations

import importlib.util
import io
import json
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from benchmarks.tapvid3d import tapvid3d_metrics
from benchmarks.tapvid3d_score import ClipScoringError, score_clips, score_layout
from pz_dataset.cli import main as pz
from pz_dataset.tapvid3d import write_npz
from pz_dataset.tapvid3d_layout import assign_splits, read_splits, write_splits

ROOT = Path(__file__).resolve().parents[2]
SKIP = ("tapnet's evaluation is not importable: put a checkout of google-deepmind/tapnet "
        "on PYTHONPATH and pip install einops absl-py (docs/benchmark.md)")


def _tapnet():
    try:
        from tapnet.tapvid3d.evaluation import evaluate_model, metrics
    except ImportError:
        pytest.skip(SKIP)
    return evaluate_model, metrics


# ------------------------------------------------ a case computed by hand

#: T = 2 frames, N = 2 points, f = 100 px at the 256-px evaluation size
HAND_GT = np.array([[[0, 0, 1.0], [0, 0, 2.0]],
                    [[0, 0, 1.0], [0, 0, 2.0]]])
HAND_VIS = np.array([[True, True], [False, True]])
#: twice the truth, except frame 1 of point 1, 3 cm off in x before the scaling
HAND_PRED = 2 * (HAND_GT + np.array([[[0, 0, 0], [0, 0, 0]], [[0, 0, 0], [0.03, 0, 0]]]))
HAND_PVIS = np.array([[True, True], [True, False]])
HAND_INTR = np.array([100.0, 100.0, 128.0, 128.0])
# By hand: median scaling over (t, n) visible in both, (0, 0) and (0, 1): median |G|
# = 1.5 m, median |P| = 3 m, factor 1/2, so the scaled prediction is the truth but
# (1, 1), 3 cm off at 2 m depth where a pixel is 2 cm: within d px for d >= 2 only.
# Visible: 3. OA: (0,0), (0,1) agree, (1,0), (1,1) do not: 2/4.
# pts_within: d = 1: 2/3, d >= 2: 3/3; APD = (2/3 + 4) / 5 = 14/15.
# TP (within, visible, predicted visible) = (0,0), (0,1) = 2 for every d; FP (predicted
# visible and occluded or not within) = (1,0) = 1; Jaccard = 2 / (3 + 1) = 1/2 for every d.
HAND = {"occlusion_accuracy": 0.5, "pts_within_1": 2 / 3, "pts_within_2": 1.0,
        "pts_within_16": 1.0, "average_pts_within_thresh": 14 / 15, "jaccard_1": 0.5,
        "jaccard_16": 0.5, "average_jaccard": 0.5}


def test_our_metrics_on_the_hand_case():
    got = tapvid3d_metrics(HAND_GT, HAND_VIS, HAND_PRED, HAND_PVIS, HAND_INTR)
    for k, v in HAND.items():
        assert float(got[k]) == pytest.approx(v, abs=1e-12), k


def test_tapnets_metrics_on_the_hand_case():
    _, metrics = _tapnet()
    got = metrics.compute_tapvid3d_metrics(
        gt_occluded=~HAND_VIS, gt_tracks=HAND_GT, pred_occluded=~HAND_PVIS,
        pred_tracks=HAND_PRED, intrinsics_params=HAND_INTR, scaling="median", order="t n")
    for k, v in HAND.items():
        assert float(got[k][0]) == pytest.approx(v, abs=1e-12), k


@pytest.mark.parametrize("scaling", ["median", "mean", "none", "per_trajectory"])
def test_tapnets_metrics_equal_ours_on_random_cases(scaling):
    _, metrics = _tapnet()
    rng = np.random.default_rng(11)
    for trial in range(5):
        T, N = 6, 50
        gt = rng.normal(size=(T, N, 3)) * [0.3, 0.3, 0.2] + [0, 0, 2.0]
        vis = rng.random((T, N)) < 0.8
        pred = (gt + rng.normal(scale=0.01 * (trial + 1), size=gt.shape)) * rng.uniform(0.5, 2)
        pvis = rng.random((T, N)) < 0.7
        q_t = rng.integers(0, T, size=N)
        queries_tyx = np.stack([q_t, rng.random(N), rng.random(N)], axis=-1)
        # batched ("b t n"): tapnet's per_trajectory scaling fails on unbatched input
        # (test_tapnets_per_trajectory_fails_unbatched)
        want = metrics.compute_tapvid3d_metrics(
            gt_occluded=~vis[None], gt_tracks=gt[None], pred_occluded=~pvis[None],
            pred_tracks=pred[None], intrinsics_params=np.array([[120.0, 110.0, 64.0, 48.0]]),
            scaling=scaling, query_points=queries_tyx[None], order="b t n")
        got = tapvid3d_metrics(gt, vis, pred, pvis, [120.0, 110.0, 64.0, 48.0],
                               scaling=scaling, query_t=q_t)
        assert set(got) == set(want)
        for k in want:
            assert float(got[k]) == pytest.approx(float(want[k][0]), abs=1e-12), (k, trial)


def test_tapnets_per_trajectory_fails_unbatched():
    """What evaluate_model.py passes (order "t n", queries (N, 3)) makes tapnet's
    per_trajectory scaling raise; the script catches it and scores the clip as zero.
    Ours scores it (the batched call above is the reference)."""
    _, metrics = _tapnet()
    with pytest.raises(ValueError, match="same number of dimensions"):
        metrics.compute_tapvid3d_metrics(
            gt_occluded=~HAND_VIS, gt_tracks=HAND_GT, pred_occluded=~HAND_PVIS,
            pred_tracks=HAND_PRED, intrinsics_params=HAND_INTR, scaling="per_trajectory",
            query_points=np.zeros((2, 3)), order="t n")
    got = tapvid3d_metrics(HAND_GT, HAND_VIS, HAND_PRED, HAND_PVIS, HAND_INTR,
                           scaling="per_trajectory", query_t=np.zeros(2, int))
    # per track, G_z / P_z at frame 0 = 1/2: the same alignment as the median's here
    assert float(got["average_jaccard"]) == pytest.approx(0.5)


# ------------------------------------------------ clips in tapnet's layout


def _jpeg(h: int, w: int) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((h, w, 3), 128, np.uint8)).save(buf, format="JPEG")
    return buf.getvalue()


def _hand_layout(root: Path, preds: Path) -> None:
    """The hand case as two clips of source ``hand`` (frames 256 x 320: the intrinsics
    are those of the evaluation size) and a perfect clip of source ``other``."""
    arrays = {"images_jpeg_bytes": np.array([_jpeg(256, 320)] * 2, np.bytes_),
              "tracks_XYZ": HAND_GT, "visibility": HAND_VIS,
              "queries_xyt": np.array([[128.0, 128.0, 0], [128.0, 128.0, 0]]),
              "fx_fy_cx_cy": HAND_INTR}
    for source, name in (("hand", "h1.npz"), ("hand", "h2.npz"), ("other", "o1.npz")):
        write_npz(arrays, root / source / name)
        (preds / source).mkdir(parents=True, exist_ok=True)
        if source == "hand":
            np.savez(preds / source / name, tracks_XYZ=HAND_PRED, visibility=HAND_PVIS)
        else:
            np.savez(preds / source / name, tracks_XYZ=HAND_GT, visibility=HAND_VIS)
    write_splits(root, assign_splits({"hand": ["h1.npz", "h2.npz"], "other": ["o1.npz"]}))


def test_score_layout_averages_per_source_then_over_sources(tmp_path, capsys, caplog):
    gt, pred = tmp_path / "gt", tmp_path / "pred"
    _hand_layout(gt, pred)
    res = score_layout(gt, pred)
    assert res["split"] == "minival" and res["num_clips"] == 3
    assert res["sources"]["hand"]["num_clips"] == 2
    assert res["sources"]["hand"]["mean"]["average_jaccard"] == pytest.approx(0.5)
    assert res["sources"]["other"]["mean"]["average_jaccard"] == pytest.approx(1.0)
    # tapnet's mean: over the sources' means (0.5 and 1), not over the 3 clips
    assert res["mean"]["average_jaccard"] == pytest.approx(0.75)
    assert res["mean"]["average_pts_within_thresh"] == pytest.approx((14 / 15 + 1) / 2)
    assert res["mean"]["occlusion_accuracy"] == pytest.approx(0.75)
    assert [(c["source"], c["name"]) for c in res["clips"]] == [
        ("hand", "h1"), ("hand", "h2"), ("other", "o1")]
    # one source of the layout is a flat folder of clips: the same numbers
    flat = score_clips(gt / "hand", pred / "hand")
    assert flat["mean"] == pytest.approx(res["sources"]["hand"]["mean"])
    out = tmp_path / "res.json"
    assert pz(["bench", "tapvid3d", str(gt), str(pred), "--source", "hand",
               "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["split"] == "minival" and line["sources"] == ["hand"] and line["clips"] == 2
    assert line["aj"] == pytest.approx(0.5) and line["apd"] == pytest.approx(14 / 15)
    # a missing prediction is listed, never averaged in as zero (tapnet scores it 0)
    os.remove(pred / "other" / "o1.npz")
    with pytest.raises(ClipScoringError, match="1 problem") as err:
        score_layout(gt, pred)
    assert err.value.problems == [f"o1: no prediction {pred / 'other' / 'o1.npz'}"]
    assert pz(["bench", "tapvid3d", str(gt), str(pred), "--split", "full_eval",
               "--out", str(tmp_path / "r2.json")]) == 2
    assert "source 'hand' has no clip in full_eval" in caplog.text
    assert pz(["bench", "tapvid3d", str(gt / "hand"), str(pred / "hand"), "--split",
               "minival", "--out", str(tmp_path / "r3.json")]) == 2
    assert not (tmp_path / "r2.json").exists() and not (tmp_path / "r3.json").exists()


def test_tapnets_evaluate_data_source_reads_the_hand_layout(tmp_path):
    evaluate_model, _ = _tapnet()
    from absl import flags

    gt, pred = tmp_path / "gt", tmp_path / "pred"
    _hand_layout(gt, pred)
    if not flags.FLAGS.is_parsed():
        flags.FLAGS.mark_as_parsed()  # its debug flag is read inside the function
    lists = read_splits(gt)
    got = evaluate_model.evaluate_data_source(
        npz_filenames=list(lists.files("minival", "hand")), ground_truth_dir=str(gt / "hand"),
        predictions_dir=str(pred / "hand"), depth_scalings=["median"])["median"]
    for k, v in HAND.items():
        assert float(got[k]) == pytest.approx(v, abs=1e-12), k


def _example():
    spec = importlib.util.spec_from_file_location("tapnet_evaluate",
                                                  ROOT / "examples" / "tapnet_evaluate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def converted(dataset_dir, tmp_path):
    """Our clips in tapnet's layout (2 in minival), and predictions: the truth scaled
    by 1.7 with 4 mm of noise, every third visibility flipped."""
    gt, pred = tmp_path / "tapvid3d_dataset", tmp_path / "predictions"
    assert pz(["convert", str(dataset_dir), "--to", "tapvid3d", "--layout", "tapnet",
               "--minival-size", "2", "--max-points", "60", "--out", str(gt),
               "--no-progress"]) == 0
    rng = np.random.default_rng(5)
    for path in sorted(gt.glob("*/*.npz")):
        with np.load(path) as z:
            xyz, vis = z["tracks_XYZ"], z["visibility"].copy()
        vis.reshape(-1)[::3] ^= True
        (pred / path.parent.name).mkdir(parents=True, exist_ok=True)
        np.savez(pred / path.parent.name / path.name,
                 tracks_XYZ=1.7 * xyz + rng.normal(scale=0.004, size=xyz.shape),
                 visibility=vis)
    return gt, pred


def test_tapnets_main_scores_our_layout_as_we_do(converted, monkeypatch, caplog):
    evaluate_model, _ = _tapnet()
    from absl import flags

    gt, pred = converted
    example = _example()
    seen = []
    real = evaluate_model.evaluate_data_source

    def recording(**kw):  # tapnet's function, its result kept
        out = real(**kw)
        seen.append((kw["ground_truth_dir"], kw["npz_filenames"], out))
        return out

    monkeypatch.setattr(evaluate_model, "evaluate_data_source", recording)
    from tapnet.tapvid3d.splits import tapvid3d_splits
    for name in ("MINIVAL_FILES", "FULL_EVAL_FILES"):  # copies: undone after the test
        monkeypatch.setattr(tapvid3d_splits, name, dict(getattr(tapvid3d_splits, name)))
    for use_minival, split in ((True, "minival"), (False, "full_eval")):
        seen.clear()
        flags.FLAGS.unparse_flags()
        flags.FLAGS(["evaluate_model", f"--tapvid3d_dir={gt}",
                     f"--tapvid3d_predictions={pred}", f"--use_minival={use_minival}",
                     "--data_sources_to_evaluate=rigid", "--depth_scalings=median"])
        assert example.register_splits(str(gt)) == ("rigid",)
        with caplog.at_level(logging.INFO, logger="absl"):
            evaluate_model.main(["evaluate_model"])
        logged = [r.getMessage() for r in caplog.records]
        assert "Finished computing metrics!" in logged
        assert not [m for m in logged if "Failed" in m]
        (gt_dir, names, theirs), = seen
        assert gt_dir == str(gt / "rigid")
        assert names == list(read_splits(gt).files(split, "rigid"))
        ours = score_layout(gt, pred, split=split)
        assert ours["num_clips"] == len(names)
        for k, v in theirs["median"].items():
            assert ours["mean"][k] == pytest.approx(float(v), abs=1e-12), (split, k)
        assert 0.2 < ours["mean"]["average_jaccard"] < 0.9  # not a trivial score
    flags.FLAGS.unparse_flags()


def test_the_example_script_runs_tapnets_evaluation(converted):
    _tapnet()
    gt, pred = converted
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path])}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "tapnet_evaluate.py"),
         f"--tapvid3d_dir={gt}", f"--tapvid3d_predictions={pred}",
         "--data_sources_to_evaluate=rigid", "--use_minival=False"],
        capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Metrics for data source rigid" in proc.stderr
    assert "Finished computing metrics!" in proc.stderr and "Failed" not in proc.stderr
    # the last dict tapnet logs: the metrics averaged across the sources
    overall = proc.stderr.split("Metrics, averaged across all data sources:")[1]
    ours = score_layout(gt, pred, split="full_eval")["mean"]
    for key in ("average_jaccard", "average_pts_within_thresh", "occlusion_accuracy"):
        theirs = re.search(rf"'{key}': (?:np\.float64\()?([0-9.e+-]+)", overall).group(1)
        assert float(theirs) == pytest.approx(ours[key], abs=1e-12), key
