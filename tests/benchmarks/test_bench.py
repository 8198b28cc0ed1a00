"""The benchmark harness and ``pz bench`` on a small generated dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.harness import ScenePool, run_model
from benchmarks.protocol import Scene, available_models, get_model
from benchmarks.splits import benchmark_points, entries_hash
from benchmarks.tables import markdown_table
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset


class _Noisy:
    """A stochastic model: the truth-free static guess plus seeded noise."""

    name = "noisy-static"
    deterministic = False
    card = {"name": "noisy-static"}

    def predict(self, scene: Scene, num_samples: int, rng: np.random.Generator):
        base = np.repeat(scene.points[None], scene.num_frames, axis=0)
        return base[None] + rng.normal(scale=0.01, size=(num_samples, *base.shape))


def test_registry_lists_the_analytic_entries():
    assert {"static", "nearest-track", "rigid-fit"} <= set(available_models())
    assert get_model("rigid-fit").deterministic
    with pytest.raises(KeyError, match="unknown model"):
        get_model("no-such-model")


def test_benchmark_points_are_fixed_per_episode():
    a = benchmark_points("ep-1", 5000, 2048)
    assert len(a) == 2048 and len(np.unique(a)) == 2048
    np.testing.assert_array_equal(a, benchmark_points("ep-1", 5000, 2048))
    assert not np.array_equal(a, benchmark_points("ep-2", 5000, 2048))
    np.testing.assert_array_equal(benchmark_points("ep-1", 100, 2048), np.arange(100))


def test_run_scores_static_as_its_known_error(dataset_dir):
    ds = open_dataset(str(dataset_dir))
    res = run_model(get_model("static"), ds, split="all", samples=3, num_points=256,
                    progress=False)
    assert res["num_scenes"] == len(ds)
    assert res["split_hash"] == entries_hash(ds.entries)
    for scene in res["scenes"]:
        ep = ds[scene["episode_id"]]
        idx = benchmark_points(ep.episode_id, ep.tracks.shape[1], 256)
        tr = np.asarray(ep.tracks)[:, idx].astype(np.float64)
        mde = np.linalg.norm(tr[-1] - tr[0], axis=-1).mean()
        assert scene["errors"]["mde"] == pytest.approx([mde] * 3, rel=1e-6)
        assert scene["curves"]["mde"][0] == pytest.approx(0.0, abs=1e-9)
        assert len(scene["curves"]["mse"]) == ep.tracks.shape[0]
    s = res["summary"]
    assert s["first"]["mde"]["overall"] == pytest.approx(s["oracle"]["mde"]["overall"])


def test_stochastic_model_statistics_and_reproducibility(dataset_dir):
    ds = open_dataset(str(dataset_dir))
    a = run_model(_Noisy(), ds, split="all", samples=4, num_points=128, progress=False)
    b = run_model(_Noisy(), ds, split="all", samples=4, num_points=128, progress=False)
    assert a["scenes"] == b["scenes"]
    s = a["summary"]
    for m in ("mse", "mde", "chamfer", "emd"):
        assert s["oracle"][m]["overall"] <= s["mean"][m]["overall"] + 1e-12
    c = run_model(_Noisy(), ds, split="all", samples=4, num_points=128, seed=1,
                  progress=False)
    assert c["scenes"] != a["scenes"]


@pytest.mark.parametrize("model", ["static", "noisy"])
def test_scoring_in_worker_processes_gives_the_same_results(dataset_dir, model):
    """Two scoring processes (deterministic: first sample only travels; stochastic:
    every sample) give every scene's values, in the same order, as one process."""
    ds = open_dataset(str(dataset_dir))
    m = get_model("static") if model == "static" else _Noisy()
    one = run_model(m, ds, split="all", samples=3, num_points=128, progress=False)
    two = run_model(m, ds, split="all", samples=3, num_points=128, progress=False, workers=2)
    assert [s["episode_id"] for s in two["scenes"]] == [e["episode_id"] for e in ds.entries]
    assert two["scenes"] == one["scenes"]
    assert two["summary"] == one["summary"]
    assert all(len(s["errors"]["emd"]) == 3 for s in two["scenes"])


def test_scene_pool_refuses_no_workers_and_keeps_order_when_full():
    with pytest.raises(ValueError, match="workers must be >= 1"):
        ScenePool(0)
    rng = np.random.default_rng(0)
    gts = [rng.random((3, 20, 3)) for _ in range(7)]
    out = []
    with ScenePool(2) as pool:  # 7 scenes through at most 4 in flight
        for i, gt in enumerate(gts):
            out += pool.submit({"i": i}, gt[None] + 0.1 * i, gt, True)
            assert len(pool._pending) <= 4
        out += pool.finish()
    assert [o["i"] for o in out] == list(range(7))
    for i, o in enumerate(out):  # every point moved by 0.1 * i along each axis
        assert o["errors"]["mde"] == pytest.approx([0.1 * i * np.sqrt(3)])


def test_bad_predictions_are_refused(dataset_dir):
    class Bad(_Noisy):
        def predict(self, scene, num_samples, rng):
            out = super().predict(scene, num_samples, rng)
            out[0, -1, 0, 0] = np.nan
            return out

    class Short(_Noisy):
        def predict(self, scene, num_samples, rng):
            return super().predict(scene, num_samples, rng)[:, :, :-1]

    ds = open_dataset(str(dataset_dir))
    with pytest.raises(ValueError, match="NaN"):
        run_model(Bad(), ds, split="all", samples=2, num_points=64, progress=False)
    with pytest.raises(ValueError, match="expected"):
        run_model(Short(), ds, split="all", samples=2, num_points=64, progress=False)
    with pytest.raises(ValueError, match="unknown split 'nosuchsplit'"):
        run_model(Bad(), ds, split="nosuchsplit", samples=2, progress=False)
    empty = next(s for s in ("val", "test") if not any(e.split == s for e in ds.entries))
    with pytest.raises(ValueError, match="no episodes"):
        run_model(Bad(), ds, split=empty, samples=2, progress=False)


def test_cli_run_and_table(dataset_dir, tmp_path, capsys):
    outs = []
    for model in ("static", "nearest-track"):
        out = tmp_path / f"{model}.json"
        assert pz(["bench", "run", "--model", model, "--data", str(dataset_dir), "--split",
                   "all", "--samples", "2", "--num-points", "128", "--out", str(out),
                   "--no-progress", "--workers", "2" if model == "static" else "1"]) == 0
        outs.append(str(out))
    res = json.loads((tmp_path / "static.json").read_text())
    assert res["model"] == "static" and res["samples"] == 2
    capsys.readouterr()
    assert pz(["bench", "table", *outs]) == 0
    text = capsys.readouterr().out
    assert "static-mean" in text and "nearest-track-mean" in text and "**" in text
    assert pz(["bench", "run", "--model", "nope", "--data", str(dataset_dir), "--out",
               str(tmp_path / "x.json")]) == 2
    with pytest.raises(ValueError, match="statistic"):
        markdown_table([res], "best")


def test_table_ties_share_their_mark():
    def res(name, v):
        stat = {m: {"rigid": v, "overall": v} for m in ("mse", "mde", "chamfer", "emd")}
        return {"model": name, "num_scenes": 1, "summary": {"mean": stat}}

    text = markdown_table([res("a", 0.010001), res("b", 0.010002), res("c", 0.5)])
    rows = {line.split(" | ")[1]: line for line in text.splitlines()[2:5]}
    assert "**1.00**" in rows["a-mean"] and "**1.00**" in rows["b-mean"]
    assert "<u>50.00</u>" in rows["c-mean"]
