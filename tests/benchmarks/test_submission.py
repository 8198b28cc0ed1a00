"""Predictions files, their validation and scoring, and pinned split files."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import zarr

from benchmarks.harness import run_model
from benchmarks.protocol import get_model
from benchmarks.splits import (
    SplitFileError,
    SplitMismatchError,
    load_split_file,
    make_split_file,
    split_hash,
    write_split_file,
)
from benchmarks.submission import (
    PredictionsWriter,
    SubmissionError,
    predictions_sha256,
    score_predictions,
    write_model_predictions,
)
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset

NPTS = 128
CARD = {"name": "team-x", "parameters": 12, "training_data": "none",
        "code": "https://example.org/x"}


@pytest.fixture(scope="module")
def ds(dataset_dir):
    return open_dataset(str(dataset_dir))


@pytest.fixture(scope="module")
def good(ds, tmp_path_factory):
    """A valid predictions file of the rigid-fit entry (2 samples)."""
    out = tmp_path_factory.mktemp("pred") / "good.zarr"
    write_model_predictions(get_model("rigid-fit"), ds, out, split="all", samples=2,
                            num_points=NPTS, progress=False)
    return out


@pytest.fixture
def bad(good, tmp_path):
    """A private copy of :func:`good` to break."""
    dst = tmp_path / "bad.zarr"
    shutil.copytree(good, dst)
    return dst


def _score(path, ds, **kw):
    kw.setdefault("samples", 2)
    return score_predictions(path, ds, split="all", num_points=NPTS, progress=False, **kw)


def test_scoring_a_file_reproduces_the_model_run(ds, good):
    res = _score(good, ds)
    ref = run_model(get_model("rigid-fit"), ds, split="all", samples=2, num_points=NPTS,
                    progress=False)
    assert res["model"] == "rigid-fit" and res["num_scenes"] == len(ds)
    assert res["split_hash"] == ref["split_hash"]
    assert res["predictions_sha256"] == predictions_sha256(good)
    for a, b in zip(res["scenes"], ref["scenes"], strict=True):
        assert a["episode_id"] == b["episode_id"]
        for m in ("mse", "mde", "chamfer", "emd"):
            assert a["errors"][m] == pytest.approx(b["errors"][m], rel=1e-5, abs=1e-9)


def test_hash_changes_with_content(good, bad):
    assert predictions_sha256(bad) == predictions_sha256(good)
    g = zarr.open_group(str(bad), mode="r+")
    name = next(iter(g["tracks"].array_keys()))
    arr = g["tracks"][name]
    data = arr[...]
    data[0, -1, 0, 0] += 0.001
    arr[...] = data
    assert predictions_sha256(bad) != predictions_sha256(good)


def test_every_problem_is_listed_and_nothing_is_written(ds, bad, tmp_path):
    g = zarr.open_group(str(bad), mode="r+")
    ids = sorted(g["tracks"].array_keys())
    # missing episode, wrong dtype, wrong shape, NaN, shuffled points, extra episode
    del g["tracks"][ids[0]]
    a1 = g["tracks"][ids[1]][...]
    del g["tracks"][ids[1]]
    g["tracks"].create_array(ids[1], data=a1.astype(np.float64))
    a2 = g["tracks"][ids[2]][...]
    del g["tracks"][ids[2]]
    g["tracks"].create_array(ids[2], data=np.ascontiguousarray(a2[:, :, :-1]))
    a3 = g["tracks"][ids[3]][...]
    a3[1, 2, 3, 0] = np.nan
    g["tracks"][ids[3]][...] = a3
    a4 = g["tracks"][ids[4]][...]
    g["tracks"][ids[4]][...] = a4[:, :, np.random.default_rng(0).permutation(a4.shape[2])]
    g["tracks"].create_array("not-an-episode", data=np.zeros((2, 6, 5, 3), np.float32))
    out = tmp_path / "res.json"
    assert pz(["bench", "score", str(bad), "--data", str(ds.url), "--split", "all",
               "--num-points", str(NPTS), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists() and not list(tmp_path.glob("*.json"))
    with pytest.raises(SubmissionError) as err:
        _score(bad, ds)
    text = "\n".join(err.value.problems)
    assert f"episode {ids[0]}: missing" in text
    assert f"episode {ids[1]}: dtype float64" in text
    assert f"episode {ids[2]}: shape" in text
    assert f"episode {ids[3]}: 1 NaN" in text
    assert f"episode {ids[4]}: frame 0" in text and "out of order" in text
    assert "episode not-an-episode: not in the split" in text
    assert "episode_ids in the attributes" in text
    assert len(err.value.problems) == 7


def test_card_version_and_count_problems(ds, bad):
    g = zarr.open_group(str(bad), mode="r+")
    attrs = dict(g.attrs)
    g.attrs.update({"pz_predictions_version": "99", "card": {"name": "x", "parameters": "big"},
                    "num_points": 64})
    with pytest.raises(SubmissionError) as err:
        _score(bad, ds)
    text = "\n".join(err.value.problems)
    assert "pz_predictions_version is '99'" in text
    assert "card: 'parameters' must be int" in text and "card: missing field 'code'" in text
    assert "num_points is 64" in text
    g.attrs.update({**attrs, "samples": 0})
    with pytest.raises(SubmissionError, match="samples is 0; the benchmark pins 2"):
        _score(bad, ds)


def test_oversized_and_missing_files_are_refused(ds, good, tmp_path):
    with pytest.raises(SubmissionError, match="oversized"):
        _score(good, ds, max_bytes=1000)
    with pytest.raises(SubmissionError, match="not found"):
        _score(tmp_path / "nothing.zarr", ds)
    (tmp_path / "junk.zarr").mkdir()
    (tmp_path / "junk.zarr" / "zarr.json").write_text("{not json")
    with pytest.raises(SubmissionError, match="not a zarr"):
        _score(tmp_path / "junk.zarr", ds)


def test_writer_is_atomic_and_checks_its_input(tmp_path):
    out = tmp_path / "p.zarr"
    with pytest.raises(ValueError, match="card: missing field 'code'"):
        PredictionsWriter(out, {"name": "a", "parameters": 1, "training_data": "x"},
                          samples=2, num_points=8)
    with pytest.raises(RuntimeError, match="boom"):
        with PredictionsWriter(out, CARD, samples=2, num_points=8) as w:
            w.add("ep-a", np.zeros((2, 3, 8, 3)))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    w = PredictionsWriter(out, CARD, samples=2, num_points=8)
    with pytest.raises(ValueError, match="expected"):
        w.add("ep-a", np.zeros((3, 3, 8, 3)))
    w.add("ep-a", np.zeros((2, 3, 8, 3)))
    with pytest.raises(ValueError, match="added twice"):
        w.add("ep-a", np.zeros((2, 3, 8, 3)))
    w.close()
    g = zarr.open_group(str(out), mode="r")
    assert g.attrs["episode_ids"] == ["ep-a"] and g["tracks"]["ep-a"].dtype == np.float32
    assert [p.name for p in tmp_path.iterdir()] == ["p.zarr"]


def test_split_file_round_trip_and_mismatch(ds, good, tmp_path):
    pinned = make_split_file(ds, split="all", name="tiny", num_points=NPTS, samples=2)
    path = write_split_file(pinned, tmp_path / "split.json")
    loaded = load_split_file(path)
    assert loaded == pinned and len(loaded["episodes"]) == len(ds)
    res = score_predictions(good, ds, split_file=loaded, progress=False)
    assert res["split_file"] == {"name": "tiny", "split_version": "1", "hash": pinned["hash"]}
    assert res["split_hash"] == pinned["hash"]
    # the dataset differs from the pinned content: every difference is listed
    changed = json.loads(json.dumps(pinned))
    changed["episodes"][0]["checksum"] = "0" * 64
    changed["episodes"].append({"episode_id": "ghost", "checksum": "1" * 64,
                                "category": "rigid"})

    changed["hash"] = split_hash((e["episode_id"], e["checksum"]) for e in changed["episodes"])
    with pytest.raises(SplitMismatchError) as err:
        run_model(get_model("static"), ds, split="test", samples=1, split_file=changed,
                  progress=False)
    assert len(err.value.problems) == 2
    assert "content differs" in err.value.problems[0] and "ghost" in err.value.problems[1]
    # an edited file whose hash was not updated, and a wrong version, are refused
    changed["hash"] = pinned["hash"]
    (tmp_path / "edited.json").write_text(json.dumps(changed))
    with pytest.raises(SplitFileError, match="hash does not match"):
        load_split_file(tmp_path / "edited.json")
    (tmp_path / "v2.json").write_text(json.dumps({**pinned, "split_version": "2"}))
    with pytest.raises(SplitFileError, match="split_version"):
        load_split_file(tmp_path / "v2.json")
    out = tmp_path / "res.json"
    assert pz(["bench", "run", "--model", "static", "--data", str(ds.url), "--split-file",
               str(tmp_path / "edited.json"), "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_split_predict_score(ds, tmp_path, capsys):
    split = tmp_path / "split.json"
    assert pz(["bench", "split", str(ds.url), "--split", "all", "--num-points", "64",
               "--samples", "2", "--out", str(split)]) == 0
    preds = tmp_path / "p.zarr"
    assert pz(["bench", "predict", "--model", "static", "--data", str(ds.url),
               "--split-file", str(split), "--samples", "3", "--out", str(preds),
               "--no-progress"]) == 2  # the split file pins 2
    assert pz(["bench", "predict", "--model", "static", "--data", str(ds.url),
               "--split-file", str(split), "--out", str(preds), "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "res.json"
    assert pz(["bench", "score", str(preds), "--data", str(ds.url), "--split-file", str(split),
               "--out", str(out), "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    res = json.loads(out.read_text())
    assert printed["predictions_sha256"] == res["predictions_sha256"] == predictions_sha256(preds)
    assert res["num_points"] == 64 and res["samples"] == 2
    assert res["scenes"][0]["num_points"] <= 64
    # scored in two processes: the same scenes, values and order; MSE shown in cm^2
    # changes only the unit the file records (values stay in m^2)
    out2 = tmp_path / "res2.json"
    assert pz(["bench", "score", str(preds), "--data", str(ds.url), "--split-file", str(split),
               "--out", str(out2), "--no-progress", "--workers", "2", "--mse-unit", "cm2"]) == 0
    res2 = json.loads(out2.read_text())
    assert res2["scenes"] == res["scenes"] and res2["summary"] == res["summary"]
    assert res["display_units"] == {"mse": "1e-2 m^2"} and res2["display_units"] == {
        "mse": "cm^2"}
