"""TAPVid-3D interop: the metrics against a loop reference, the .npz converter and
reader, the harness columns and ``pz bench tapvid3d``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks.errors import MetricInputError
from benchmarks.harness import run_model, score_scene
from benchmarks.metrics import CAMERA_METRICS, METRICS, PAPER_METRICS
from benchmarks.protocol import get_model
from benchmarks.stats import summarize
from benchmarks.tables import markdown_table, table_data
from benchmarks.tapvid3d import (
    PIXEL_THRESHOLDS,
    TrackCamera,
    camera_metrics,
    eval_intrinsics,
    tapvid3d_metrics,
)
from benchmarks.tapvid3d_score import ClipScoringError, score_clips
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset
from pz_dataset.tapvid3d import (
    TapVid3DFormatError,
    episode_to_npz,
    read_npz,
    world_to_camera,
    write_npz,
)

# ---------------------------------------------------------------- reference


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    k = len(xs)
    return xs[k // 2] if k % 2 else 0.5 * (xs[k // 2 - 1] + xs[k // 2])


def reference(gt, gt_vis, pred, pred_vis, intr, scaling="median", query_t=None):
    """TAPVid-3D's definitions (paper Sec. 4), one point at a time, plain Python."""
    T, N = len(gt), len(gt[0])
    norm = lambda p: math.sqrt(sum(c * c for c in p))  # noqa: E731
    if scaling == "none":
        scale = [[1.0] * N for _ in range(T)]
    elif scaling == "per_trajectory":
        scale = [[gt[query_t[n]][n][2] / pred[query_t[n]][n][2] for n in range(N)]
                 for _ in range(T)]
    else:
        g = [norm(gt[t][n]) for t in range(T) for n in range(N) if gt_vis[t][n] and pred_vis[t][n]]
        p = [norm(pred[t][n]) for t in range(T) for n in range(N)
             if gt_vis[t][n] and pred_vis[t][n]]
        if not g:
            s = None
        elif scaling == "median":
            s = _median(g) / _median(p)
        else:
            s = (sum(g) / len(g)) / (sum(p) / len(p))
        scale = [[s] * N for _ in range(T)]
    f = math.sqrt(intr[0] * intr[1])
    agree = sum(gt_vis[t][n] == pred_vis[t][n] for t in range(T) for n in range(N))
    out = {"occlusion_accuracy": agree / (T * N)}
    n_vis = sum(gt_vis[t][n] for t in range(T) for n in range(N))
    fracs, jacs = [], []
    for d in PIXEL_THRESHOLDS:
        correct = tp = fp = 0
        for t in range(T):
            for n in range(N):
                s = scale[t][n]
                if s is None:
                    within = False
                else:
                    err = norm([s * pred[t][n][k] - gt[t][n][k] for k in range(3)])
                    within = err < d * gt[t][n][2] / f
                if within and gt_vis[t][n]:
                    correct += 1
                    if pred_vis[t][n]:
                        tp += 1
                if pred_vis[t][n] and (not gt_vis[t][n] or not within):
                    fp += 1
        fracs.append(correct / n_vis)
        jacs.append(tp / (n_vis + fp))
        out[f"pts_within_{d}"] = fracs[-1]
        out[f"jaccard_{d}"] = jacs[-1]
    out["average_pts_within_thresh"] = sum(fracs) / len(fracs)
    out["average_jaccard"] = sum(jacs) / len(jacs)
    return out


def _clip(rng, T=5, N=40):
    gt = rng.normal(size=(T, N, 3)) * [0.3, 0.3, 0.2] + [0, 0, 2.0]
    vis = rng.random((T, N)) < 0.8
    vis[0, 0] = True
    return gt, vis


INTR = np.array([120.0, 110.0, 64.0, 48.0])

# ---------------------------------------------------------------- metrics


@pytest.mark.parametrize("scaling", ["median", "mean", "none", "per_trajectory"])
def test_metrics_match_the_loop_reference_on_random_cases(scaling):
    rng = np.random.default_rng(7)
    for trial in range(4):
        gt, vis = _clip(rng)
        pred = (gt + rng.normal(scale=0.02 * (trial + 1), size=gt.shape)) * rng.uniform(0.5, 2)
        pvis = rng.random(vis.shape) < 0.7
        q = rng.integers(0, gt.shape[0], size=gt.shape[1])
        got = tapvid3d_metrics(gt, vis, pred, pvis, INTR, scaling=scaling, query_t=q)
        want = reference(gt.tolist(), vis.tolist(), pred.tolist(), pvis.tolist(), INTR,
                         scaling, q.tolist())
        assert set(got) == set(want)
        for k, v in want.items():
            assert float(got[k]) == pytest.approx(v, abs=1e-12), k


def test_batched_predictions_score_each_sample_alone():
    rng = np.random.default_rng(1)
    gt, vis = _clip(rng)
    pred = gt[None] + rng.normal(scale=0.03, size=(3, *gt.shape))
    pvis = rng.random((3, *vis.shape)) < 0.8
    got = tapvid3d_metrics(gt, vis, pred, pvis, INTR)
    assert got["average_jaccard"].shape == (3,)
    for s in range(3):
        one = tapvid3d_metrics(gt, vis, pred[s], pvis[s], INTR)
        for k in got:
            assert got[k][s] == pytest.approx(float(one[k]), abs=1e-12)


def test_hand_made_case_with_known_answers():
    # 1 frame, depth 1 m, f = 100 px: one pixel is 1 cm at the truth
    gt = np.array([[[0, 0, 1.0], [0.1, 0, 1.0], [0.2, 0, 1.0], [0.3, 0, 1.0]]])
    pred = gt + np.array([[[0, 0, 0], [0.015, 0, 0], [0.05, 0, 0], [0, 0, 0]]])
    vis = np.array([[True, True, True, False]])
    got = tapvid3d_metrics(gt, vis, pred, np.ones_like(vis), [100, 100, 0, 0], scaling="none")
    assert got["pts_within_1"] == pytest.approx(1 / 3)
    assert got["pts_within_2"] == pytest.approx(2 / 3)
    assert got["pts_within_8"] == pytest.approx(1.0)
    assert got["average_pts_within_thresh"] == pytest.approx(11 / 15)
    assert got["jaccard_1"] == pytest.approx(1 / 6)
    assert got["jaccard_4"] == pytest.approx(2 / 5)
    assert got["jaccard_16"] == pytest.approx(3 / 4)
    assert got["average_jaccard"] == pytest.approx((1 / 6 + 2 / 5 + 2 / 5 + 3 / 4 + 3 / 4) / 5)
    assert got["occlusion_accuracy"] == pytest.approx(3 / 4)


def test_perfect_prediction_scores_one_and_scale_is_aligned_away():
    rng = np.random.default_rng(2)
    gt, vis = _clip(rng)
    perfect = tapvid3d_metrics(gt, vis, gt, vis, INTR)
    for k in ("average_pts_within_thresh", "average_jaccard", "occlusion_accuracy"):
        assert perfect[k] == pytest.approx(1.0)
    for scaling in ("median", "mean"):
        scaled = tapvid3d_metrics(gt, vis, 3.7 * gt, vis, INTR, scaling=scaling)
        assert scaled["average_jaccard"] == pytest.approx(1.0)
    q = np.zeros(gt.shape[1], int)
    assert tapvid3d_metrics(gt, vis, 0.4 * gt, vis, INTR, scaling="per_trajectory",
                            query_t=q)["average_jaccard"] == pytest.approx(1.0)
    assert tapvid3d_metrics(gt, vis, 3.7 * gt, vis, INTR, scaling="none")[
        "average_jaccard"] < 0.05
    # any global scale of the prediction leaves median-scaled metrics unchanged
    pred = gt + rng.normal(scale=0.02, size=gt.shape)
    pvis = rng.random(vis.shape) < 0.9
    a = tapvid3d_metrics(gt, vis, pred, pvis, INTR)
    b = tapvid3d_metrics(gt, vis, 0.25 * pred, pvis, INTR)
    for k in a:
        assert a[k] == pytest.approx(b[k], abs=1e-12)


def test_all_occluded_prediction():
    rng = np.random.default_rng(3)
    gt, vis = _clip(rng)
    none_visible = np.zeros_like(vis)
    got = tapvid3d_metrics(gt, vis, gt, none_visible, INTR)
    assert got["occlusion_accuracy"] == pytest.approx(1 - vis.mean())
    assert got["average_jaccard"] == 0.0
    # no point visible in both: the median scale is undefined, no position counts
    assert got["average_pts_within_thresh"] == 0.0
    unscaled = tapvid3d_metrics(gt, vis, gt, none_visible, INTR, scaling="none")
    assert unscaled["average_pts_within_thresh"] == pytest.approx(1.0)
    assert unscaled["average_jaccard"] == 0.0
    # predicting no occlusion at all: OA is the fraction of visible points
    assert tapvid3d_metrics(gt, vis, gt, None, INTR)["occlusion_accuracy"] == \
        pytest.approx(vis.mean())


def test_bad_input_is_refused_by_name():
    rng = np.random.default_rng(4)
    gt, vis = _clip(rng)
    with pytest.raises(MetricInputError, match="no visible point"):
        tapvid3d_metrics(gt, np.zeros_like(vis), gt, vis, INTR)
    with pytest.raises(MetricInputError, match="pred_tracks"):
        tapvid3d_metrics(gt, vis, gt[:, :3], vis, INTR)
    with pytest.raises(MetricInputError, match="gt_visible"):
        tapvid3d_metrics(gt, vis.astype(np.uint8), gt, vis, INTR)
    with pytest.raises(MetricInputError, match="NaN"):
        tapvid3d_metrics(gt, vis, np.full_like(gt, np.nan), vis, INTR)
    with pytest.raises(MetricInputError, match="scaling"):
        tapvid3d_metrics(gt, vis, gt, vis, INTR, scaling="local")
    with pytest.raises(MetricInputError, match="query_t"):
        tapvid3d_metrics(gt, vis, gt, vis, INTR, scaling="per_trajectory")
    with pytest.raises(MetricInputError, match="fx"):
        tapvid3d_metrics(gt, vis, gt, vis, [0, 1, 0, 0])


def test_eval_intrinsics_resize_the_shorter_side_to_256():
    np.testing.assert_allclose(eval_intrinsics([480, 480, 320, 240], (480, 640)),
                               np.array([256, 256, 320 * 256 / 480, 128]))


# ------------------------------------------------------ registry and harness


def _rigid(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = q, rng.normal(size=3)
    return m


def test_registry_holds_the_camera_metrics_after_the_papers():
    assert PAPER_METRICS == ("mse", "mde", "chamfer", "emd")
    assert CAMERA_METRICS == ("tapvid3d_apd", "tapvid3d_oa", "tapvid3d_aj")
    for name in CAMERA_METRICS:
        m = METRICS[name]
        assert m.higher_is_better and m.needs_camera and m.column.endswith("[%]")
        with pytest.raises(MetricInputError, match="camera"):
            m(np.zeros((2, 1, 3)), np.zeros((2, 1, 3)))


def test_camera_metrics_work_in_each_frames_camera():
    rng = np.random.default_rng(5)
    T, N = 4, 30
    c2w = np.stack([_rigid(rng) for _ in range(T)])
    cam = rng.normal(size=(T, N, 3)) * 0.2 + [0, 0, 1.5]
    world = np.einsum("tij,tnj->tni", c2w[:, :3, :3], cam) + c2w[:, None, :3, 3]
    np.testing.assert_allclose(world_to_camera(world, c2w), cam, atol=1e-12)
    vis = rng.random((T, N)) < 0.8
    camera = TrackCamera(c2w, INTR, vis)
    pred_cam = cam + rng.normal(scale=0.01, size=cam.shape)
    pred_world = np.einsum("tij,tnj->tni", c2w[:, :3, :3], pred_cam) + c2w[:, None, :3, 3]
    got = camera_metrics(pred_world[None], world, camera)
    want = tapvid3d_metrics(cam, vis, pred_cam, None, INTR)
    for k in want:
        assert got[k][0] == pytest.approx(float(want[k]), abs=1e-9)
    assert METRICS["tapvid3d_aj"](world[None], world, camera)[0] == pytest.approx(
        float(tapvid3d_metrics(cam, vis, cam, None, INTR)["average_jaccard"]))


def test_score_scene_adds_the_camera_metrics_only_when_given_a_camera():
    rng = np.random.default_rng(6)
    T, N = 3, 25
    gt = rng.normal(size=(T, N, 3)) * 0.1 + [0, 0, 1.0]
    vis = np.ones((T, N), bool)
    pred = gt[None] + rng.normal(scale=0.01, size=(2, T, N, 3))
    plain = score_scene(pred, gt)
    assert set(plain["errors"]) == set(PAPER_METRICS)
    camera = TrackCamera(np.repeat(np.eye(4)[None], T, 0), INTR, vis)
    full = score_scene(pred, gt, camera=camera)
    assert set(full["errors"]) == set(METRICS)
    assert set(full["curves"]) == set(plain["curves"])
    aj = tapvid3d_metrics(gt, vis, pred, None, INTR)["average_jaccard"]
    assert full["errors"]["tapvid3d_aj"] == pytest.approx(aj.tolist())
    for m in PAPER_METRICS:
        assert full["errors"][m] == plain["errors"][m]


def test_oracle_of_a_score_is_its_best_sample():
    errors = {"mde": np.array([[1.0, 2.0], [3.0, 0.5]]),
              "tapvid3d_aj": np.array([[0.2, 0.9], [0.6, 0.1]])}
    medoid = {k: v[0] for k, v in errors.items()}
    out = summarize(errors, medoid, ["rigid", "rigid"])
    assert out["oracle"]["mde"]["overall"] == pytest.approx((1.0 + 0.5) / 2)
    assert out["oracle"]["tapvid3d_aj"]["overall"] == pytest.approx((0.6 + 0.9) / 2)


def test_run_with_tapvid3d_and_tables_rank_scores_highest_first(dataset_dir):
    ds = open_dataset(str(dataset_dir))
    res = run_model(get_model("static"), ds, split="all", samples=1, num_points=64,
                    progress=False, tapvid3d=True)
    assert set(res["units"]) == set(METRICS)
    other = run_model(get_model("rigid-fit"), ds, split="all", samples=1, num_points=64,
                      progress=False, tapvid3d=True)
    for scene in res["scenes"]:
        for m in CAMERA_METRICS:
            assert 0.0 <= scene["errors"][m][0] <= 1.0
    plain = run_model(get_model("static"), ds, split="all", samples=1, num_points=64,
                      progress=False)
    assert "tapvid3d_aj" not in plain["units"]
    data = table_data([res, other], "mean")
    cols = [m for g, m in data.columns if g == "overall"]
    assert cols == list(METRICS)
    c = data.columns.index(("overall", "tapvid3d_aj"))
    a, b = data.values[0][c], data.values[1][c]
    if a != b:
        assert data.marks[0 if a > b else 1][c] == "best"
    assert "lower is better, except APD, OA and 3D-AJ: higher" in markdown_table([res, other])
    assert [m for g, m in table_data([plain]).columns if g == "overall"] == list(PAPER_METRICS)


# ------------------------------------------------------ converter and reader


def test_convert_writes_tapvid3d_clips_that_read_back(dataset_dir, tmp_path):
    out = tmp_path / "t3d"
    assert pz(["convert", str(dataset_dir), "--to", "tapvid3d", "--out", str(out),
               "--index", "0", "--max-points", "50", "--no-progress"]) == 0
    ds = open_dataset(str(dataset_dir))
    ep = ds[0]
    files = sorted(out.glob("*.npz"))
    assert [f.stem for f in files] == [ep.episode_id]
    with np.load(files[0]) as z:  # loads without pickles
        assert {k: (z[k].dtype.kind, z[k].shape) for k in z.files if k != "images_jpeg_bytes"} \
            == {"tracks_XYZ": ("f", (ep.tracks.shape[0], 50, 3)),
                "visibility": ("b", (ep.tracks.shape[0], 50)),
                "queries_xyt": ("f", (50, 3)), "fx_fy_cx_cy": ("f", (4,)),
                "extrinsics_w2c": ("f", (ep.tracks.shape[0], 4, 4))}
        assert z["tracks_XYZ"].dtype == np.float64
    clip = read_npz(files[0])
    np.testing.assert_allclose(clip.tracks_world(), np.asarray(ep.tracks)[:, :50], atol=1e-5)
    np.testing.assert_array_equal(clip.visibility, np.asarray(ep.visible)[:, :50])
    K = np.asarray(ep.K)
    np.testing.assert_allclose(clip.fx_fy_cx_cy, [K[0, 0], K[1, 1], K[0, 2], K[1, 2]])
    # queries: frame 0 and the point's pixel there
    assert (clip.queries_xyt[:, 2] == 0).all()
    np.testing.assert_allclose(clip.queries_xyt[:, :2], np.asarray(ep.track_uv)[:50], atol=1e-3)
    frames = clip.frames()
    assert frames.shape == np.asarray(ep.rgb).shape and frames.dtype == np.uint8
    assert np.abs(frames.astype(int) - np.asarray(ep.rgb)).mean() < 12  # JPEG
    # deterministic: the same episode gives the same arrays
    a, b = episode_to_npz(ep, max_points=50), episode_to_npz(ep, max_points=50)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_converted_clips_score_perfectly_against_themselves(dataset_dir, tmp_path, capsys):
    gt_dir, pred_dir = tmp_path / "gt", tmp_path / "pred"
    assert pz(["convert", str(dataset_dir), "--to", "tapvid3d", "--out", str(gt_dir),
               "--max-points", "40", "--no-progress"]) == 0
    capsys.readouterr()
    pred_dir.mkdir()
    for f in sorted(gt_dir.glob("*.npz")):
        with np.load(f) as z:
            np.savez(pred_dir / f.name, tracks_XYZ=2.0 * z["tracks_XYZ"],
                     visibility=z["visibility"])
    res = score_clips(gt_dir, pred_dir)
    assert res["num_clips"] == len(open_dataset(str(dataset_dir)))
    assert res["mean"]["average_jaccard"] == pytest.approx(1.0)
    assert res["mean"]["average_pts_within_thresh"] == pytest.approx(1.0)
    out = tmp_path / "res.json"
    assert pz(["bench", "tapvid3d", str(gt_dir), str(pred_dir), "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["aj"] == pytest.approx(1.0) and line["clips"] == res["num_clips"]
    assert json.loads(out.read_text())["mean"] == pytest.approx(res["mean"])
    # a missing and a malformed prediction are listed, never scored as zero
    first, second = sorted(pred_dir.glob("*.npz"))[:2]
    first.unlink()
    np.savez(second, tracks_XYZ=np.zeros((1, 1, 3)), visibility=np.zeros((1, 1), bool))
    with pytest.raises(ClipScoringError, match="2 problem") as err:
        score_clips(gt_dir, pred_dir)
    assert any("no prediction" in p for p in err.value.problems)
    assert any("tracks_XYZ has shape" in p for p in err.value.problems)


def test_read_npz_names_what_is_wrong(tmp_path, dataset_dir):
    ep = open_dataset(str(dataset_dir))[0]
    arrays = episode_to_npz(ep, max_points=10)
    del arrays["visibility"]
    write_npz(arrays, tmp_path / "a.npz")
    with pytest.raises(TapVid3DFormatError, match="no key 'visibility'"):
        read_npz(tmp_path / "a.npz")
    arrays = episode_to_npz(ep, max_points=10)
    arrays["queries_xyt"] = arrays["queries_xyt"][:5]
    write_npz(arrays, tmp_path / "b.npz")
    with pytest.raises(TapVid3DFormatError, match="queries_xyt"):
        read_npz(tmp_path / "b.npz")
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    with pytest.raises(TapVid3DFormatError, match="not a readable"):
        read_npz(tmp_path / "c.npz")
    # the README's spellings are read too
    arrays = episode_to_npz(ep, max_points=10)
    arrays["tracks_xyz"] = arrays.pop("tracks_XYZ")
    arrays["intrinsics"] = arrays.pop("fx_fy_cx_cy")
    arrays.pop("extrinsics_w2c")
    write_npz(arrays, tmp_path / "d.npz")
    clip = read_npz(tmp_path / "d.npz")
    assert clip.extrinsics_w2c is None and clip.num_points == 10
    with pytest.raises(TapVid3DFormatError, match="no extrinsics_w2c"):
        clip.tracks_world()


def test_convert_refuses_max_points_for_other_targets(dataset_dir, tmp_path):
    from pz_dataset.convert import convert

    with pytest.raises(ValueError, match="max_points"):
        convert(str(dataset_dir), str(tmp_path / "m"), to="mcap", max_points=5, progress=False)
    with pytest.raises(ValueError, match="max_points must be"):
        episode_to_npz(open_dataset(str(dataset_dir))[0], max_points=0)
