"""Private test inputs (pz bench export-inputs), submissions made from them, and the
submission checks' frame hint and one-line-per-root-cause reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import zarr

from benchmarks.harness import benchmark_scenes, run_model, select_entries
from benchmarks.inputs import (
    INPUTS_FILE,
    SCENE_ARRAYS,
    InputsError,
    export_inputs,
    read_inputs,
)
from benchmarks.protocol import get_model
from benchmarks.splits import (
    benchmark_points,
    make_split_file,
    split_hash,
    write_split_file,
)
from benchmarks.submission import (
    PredictionsWriter,
    SubmissionError,
    score_predictions,
    write_model_predictions,
)
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset

NPTS = 128
ROOT = Path(__file__).resolve().parents[2]
CARD = {"name": "team-x", "parameters": 1, "training_data": "none",
        "code": "https://example.org/x"}
#: results fields that say where a file came from and how long it took, not what it scored
PROVENANCE = ("predictions", "seconds")


@pytest.fixture(scope="module")
def ds(dataset_dir):
    return open_dataset(str(dataset_dir))


@pytest.fixture(scope="module")
def split_path(ds, tmp_path_factory):
    pinned = make_split_file(ds, split="all", name="tiny", num_points=NPTS, samples=2)
    return write_split_file(pinned, tmp_path_factory.mktemp("split") / "split.json")


@pytest.fixture(scope="module")
def inputs_dir(ds, split_path, tmp_path_factory):
    from benchmarks.splits import load_split_file

    out = tmp_path_factory.mktemp("inputs") / "inputs"
    export_inputs(ds, load_split_file(split_path), out, progress=False)
    return out


@pytest.fixture
def inputs_copy(inputs_dir, tmp_path):
    import shutil

    dst = tmp_path / "inputs"
    shutil.copytree(inputs_dir, dst)
    return dst


def test_inputs_hold_the_scenes_and_no_ground_truth(ds, inputs_dir, split_path):
    pinned = json.loads(Path(split_path).read_text())
    manifest = json.loads((inputs_dir / INPUTS_FILE).read_text())
    assert manifest["pz_inputs_version"] == "1"
    assert manifest["split_file"] == {"name": "tiny", "split_version": "1",
                                      "hash": pinned["hash"]}
    assert (manifest["split"], manifest["samples"], manifest["num_points"]) == ("all", 2, NPTS)
    assert [s["episode_id"] for s in manifest["scenes"]] == \
        [e["episode_id"] for e in pinned["episodes"]]
    files = sorted(p.name for p in (inputs_dir / "scenes").iterdir())
    assert files == sorted(f"{e['episode_id']}.npz" for e in pinned["episodes"])
    assert sorted(p.name for p in inputs_dir.iterdir()) == [INPUTS_FILE, "scenes"]
    view, entries = select_entries(ds, "all")
    for entry in entries:
        path = inputs_dir / "scenes" / f"{entry.episode_id}.npz"
        with zipfile.ZipFile(path) as zf:  # exactly the protocol's arrays, nothing else
            assert sorted(zf.namelist()) == sorted(f"{k}.npy" for k in SCENE_ARRAYS)
        with np.load(path, allow_pickle=False) as z:
            ep = view[entry.episode_id]
            tracks = np.asarray(ep.tracks)
            n = min(NPTS, tracks.shape[1])
            assert z["points"].shape == (n, 3) and z["cond_tracks"].shape[0] == tracks.shape[0]
            idx = benchmark_points(entry.episode_id, tracks.shape[1], NPTS)
            # frame 0 of the benchmark points, frame 0 of the images, the conditioning
            # tracks: the protocol's inputs (the seven arrays above, nothing else)
            np.testing.assert_array_equal(z["points"], tracks[0, idx])
            np.testing.assert_array_equal(z["point_uv"], np.asarray(ep.track_uv)[idx])
            np.testing.assert_array_equal(z["rgb"], np.asarray(ep.rgb)[0])
            np.testing.assert_array_equal(z["cam_to_world"], np.asarray(ep.cam_to_world)[0])
            np.testing.assert_array_equal(z["cond_tracks"], np.asarray(ep.cond_tracks))


def test_scenes_from_inputs_equal_scenes_from_the_dataset(ds, inputs_dir):
    inputs = read_inputs(inputs_dir)
    view, entries = select_entries(ds, "all")
    full = [s for s, _ in benchmark_scenes(view, entries, NPTS, progress=False)]
    mine = list(inputs.scenes())
    assert [s.episode_id for s in mine] == [s.episode_id for s in full] == inputs.episode_ids
    for a, b in zip(mine, full, strict=True):
        assert a.num_frames == b.num_frames and a.meta == b.meta
        for key in ("points", "rgb", "depth", "K", "cam_to_world", "point_uv", "cond_tracks"):
            x, y = getattr(a, key), getattr(b, key)
            assert x.dtype == y.dtype and x.shape == y.shape, key
            np.testing.assert_array_equal(x, y)


def _results(path):
    res = json.loads(Path(path).read_text())
    return {k: v for k, v in res.items() if k not in PROVENANCE}


def test_a_submission_from_inputs_scores_as_one_from_the_data(ds, split_path, tmp_path,
                                                              capsys, caplog):
    inputs = tmp_path / "inputs"
    assert pz(["bench", "export-inputs", str(ds.url), "--split-file", str(split_path),
               "--out", str(inputs), "--no-progress"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["out"] == str(inputs) and printed["scenes"] == len(ds)
    for model in ("rigid-fit", "static"):
        preds = {}
        for name, data in (("data", str(ds.url)), ("inputs", str(inputs))):
            preds[name] = tmp_path / f"{model}-{name}.zarr"
            assert pz(["bench", "predict", data, "--model", model, "--split-file",
                       str(split_path), "--out", str(preds[name]), "--no-progress"]) == 0
        # without --split-file too: the inputs folder carries the split's S and points
        bare = tmp_path / f"{model}-bare.zarr"
        assert pz(["bench", "predict", str(inputs), "--model", model, "--out", str(bare),
                   "--no-progress"]) == 0
        res = {}
        for name, path in (*preds.items(), ("bare", bare)):
            res[name] = tmp_path / f"{model}-{name}.json"
            assert pz(["bench", "score", str(ds.url), str(path), "--split-file",
                       str(split_path), "--out", str(res[name]), "--no-progress"]) == 0
        ref = _results(res["data"])
        assert ref["num_scenes"] == len(ds) and ref["samples"] == 2
        assert _results(res["inputs"]) == ref  # bit-equal, the file's hash included
        assert _results(res["bare"]) == ref
    capsys.readouterr()
    # scoring needs the ground truth: an inputs folder as DATA is refused
    assert pz(["bench", "score", str(inputs), str(bare), "--split-file", str(split_path),
               "--out", str(tmp_path / "x.json"), "--no-progress"]) == 2
    assert "holds no ground truth" in caplog.text
    assert not (tmp_path / "x.json").exists()


def test_predict_refuses_another_split_file_or_samples(ds, inputs_dir, tmp_path):
    other = make_split_file(ds, split="all", name="other", num_points=64, samples=2)
    inputs = read_inputs(inputs_dir)
    with pytest.raises(InputsError, match="num_points is 128, the split file pins 64"):
        write_model_predictions(get_model("static"), inputs, tmp_path / "p.zarr",
                                split_file=other, progress=False)
    fewer = {**other, "num_points": NPTS, "episodes": other["episodes"][:3]}
    fewer["hash"] = split_hash((e["episode_id"], e["checksum"]) for e in fewer["episodes"])
    with pytest.raises(InputsError, match="exported from split file 'tiny'.*not from 'other'"):
        write_model_predictions(get_model("static"), inputs, tmp_path / "p.zarr",
                                split_file=fewer, progress=False)
    with pytest.raises(ValueError, match="pins 2 samples"):
        write_model_predictions(get_model("static"), inputs, tmp_path / "p.zarr", samples=3,
                                progress=False)
    assert not list(tmp_path.iterdir())


def _rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    np.savez_compressed(path, **arrays)


def test_reading_refuses_broken_folders_with_the_file_and_field(inputs_copy):
    manifest = json.loads((inputs_copy / INPUTS_FILE).read_text())
    first = manifest["scenes"][0]["episode_id"]
    scene = inputs_copy / "scenes" / f"{first}.npz"
    _rewrite(scene, depth=None)
    with pytest.raises(InputsError, match=rf"{first}\.npz: no key 'depth'"):
        list(read_inputs(inputs_copy).scenes())
    with np.load(scene, allow_pickle=False) as z:
        rgb = z["rgb"]
    _rewrite(scene, depth=np.zeros(rgb.shape[:2], np.float32), rgb=rgb[:-1])
    with pytest.raises(InputsError, match=r"array 'rgb' has shape .*expected .*height, width"):
        list(read_inputs(inputs_copy).scenes())
    _rewrite(scene, rgb=rgb, K=np.eye(3))  # float64
    with pytest.raises(InputsError, match="array 'K' has dtype float64, expected float32"):
        list(read_inputs(inputs_copy).scenes())
    _rewrite(scene, K=np.eye(3, dtype=np.float32))
    assert len(list(read_inputs(inputs_copy).scenes())) == len(manifest["scenes"])

    def edited(**kw):
        (inputs_copy / INPUTS_FILE).write_text(json.dumps({**manifest, **kw}))

    edited(pz_inputs_version="2")
    with pytest.raises(InputsError, match="pz_inputs_version '2' is not supported"):
        read_inputs(inputs_copy)
    edited(scenes=[{**manifest["scenes"][0], "num_cond": 4}])
    with pytest.raises(InputsError, match=r"scenes\[0\].*num_cond is 4, expected 1 to 3"):
        read_inputs(inputs_copy)
    edited(scenes=[{**manifest["scenes"][0], "episode_id": "../x"}])
    with pytest.raises(InputsError, match="episode id"):
        read_inputs(inputs_copy)
    edited()
    for p in list((inputs_copy / "scenes").iterdir())[:2]:
        p.unlink()
    with pytest.raises(InputsError, match=r"missing, and 2 of the 6 scenes"):
        read_inputs(inputs_copy)
    (inputs_copy / INPUTS_FILE).unlink()
    with pytest.raises(InputsError, match="not an inputs folder"):
        read_inputs(inputs_copy)


def test_a_link_in_the_folder_is_not_followed(inputs_copy, tmp_path):
    manifest = json.loads((inputs_copy / INPUTS_FILE).read_text())
    first = manifest["scenes"][0]["episode_id"]
    scene = inputs_copy / "scenes" / f"{first}.npz"
    elsewhere = tmp_path / "elsewhere.npz"
    scene.rename(elsewhere)
    os.symlink(elsewhere, scene)
    with pytest.raises(InputsError, match="missing"):
        read_inputs(inputs_copy)


def test_export_is_atomic_and_replaces_only_an_inputs_folder(ds, split_path, inputs_dir,
                                                             tmp_path, monkeypatch):
    from benchmarks import inputs as mod
    from benchmarks.splits import load_split_file
    from pz_dataset.errors import UsageError

    pinned = load_split_file(split_path)
    out = tmp_path / "inputs"
    export_inputs(ds, pinned, out, progress=False)
    before = {p.name: p.read_bytes() for p in (out / "scenes").iterdir()}
    calls = []
    real = mod._scene_arrays

    def failing(scene):
        calls.append(scene.episode_id)
        if len(calls) == 3:
            raise RuntimeError("disk full")
        return real(scene)

    monkeypatch.setattr(mod, "_scene_arrays", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        export_inputs(ds, pinned, out, progress=False)
    monkeypatch.undo()
    # the old folder is untouched and no temporary folder is left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inputs"]
    assert {p.name: p.read_bytes() for p in (out / "scenes").iterdir()} == before
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(UsageError, match="not an inputs folder; refusing"):
        export_inputs(ds, pinned, other, progress=False)
    assert (other / "notes.txt").read_text() == "keep me"


def _write(path, episode_tracks: dict[str, np.ndarray], samples: int = 2):
    with PredictionsWriter(path, CARD, samples=samples, num_points=NPTS, split="all") as w:
        for eid, tracks in episode_tracks.items():
            w.add(eid, tracks)
    return path


def _truth(ds):
    """The ground truth of every scene as a 2-sample prediction (S, T, N, 3), and the
    scene (a correct world-frame submission)."""
    view, entries = select_entries(ds, "all")
    return {s.episode_id: (np.repeat(gt[None], 2, axis=0).astype(np.float32), s)
            for s, gt in benchmark_scenes(view, entries, NPTS, progress=False)}


def test_camera_frame_output_is_named_with_its_fix_once(ds, tmp_path):
    truth = _truth(ds)
    res = score_predictions(_write(tmp_path / "ok.zarr", {e: t for e, (t, _) in truth.items()}),
                            ds, split="all", num_points=NPTS, samples=2, progress=False)
    assert res["summary"]["mean"]["mde"]["overall"] == pytest.approx(0, abs=1e-6)
    camera = {}
    for eid, (tracks, scene) in truth.items():
        pose = np.asarray(scene.cam_to_world, np.float64)
        rot, t = pose[:3, :3], pose[:3, 3]
        camera[eid] = ((tracks - t) @ rot).astype(np.float32)  # world -> camera frame
    with pytest.raises(SubmissionError) as err:
        score_predictions(_write(tmp_path / "cam.zarr", camera), ds, split="all",
                          num_points=NPTS, samples=2, progress=False)
    assert len(err.value.problems) == 1, err.value.problems
    text = err.value.problems[0]
    first = next(iter(truth))
    assert text.startswith(f"episode {first}: the prediction is in the camera frame")
    assert "map every frame by cam_to_world" in text and "InputMap" in text
    assert "5 more scenes, 6 of 6" in text
    # a shuffled world-frame prediction is still told as a point order problem
    eid, (tracks, _) = next(iter(truth.items()))
    shuffled = {**{e: t for e, (t, _) in truth.items()},
                eid: tracks[:, :, np.random.default_rng(0).permutation(tracks.shape[2])]}
    with pytest.raises(SubmissionError) as err:
        score_predictions(_write(tmp_path / "shuf.zarr", shuffled), ds, split="all",
                          num_points=NPTS, samples=2, progress=False)
    assert err.value.problems == [err.value.problems[0]]
    assert "out of order" in err.value.problems[0] and "camera" not in err.value.problems[0]


def test_one_wrong_shape_on_every_scene_is_one_problem(ds, tmp_path):
    truth = _truth(ds)
    short = {e: np.ascontiguousarray(t[:, :, :-1]) for e, (t, _) in truth.items()}
    with pytest.raises(SubmissionError) as err:
        score_predictions(_write(tmp_path / "short.zarr", short), ds, split="all",
                          num_points=NPTS, samples=2, progress=False)
    assert len(err.value.problems) == 1, err.value.problems
    first = next(iter(truth))
    text = err.value.problems[0]
    assert text.startswith(f"episode {first}: shape (2, 6, ")
    assert "(the same problem in 5 more scenes, 6 of 6:" in text
    # two different root causes stay two lines: a NaN on one scene besides the shapes
    nan = dict(short)
    nan[first] = np.ascontiguousarray(truth[first][0])
    nan[first][0, 3, 0, 0] = np.nan
    with pytest.raises(SubmissionError) as err:
        score_predictions(_write(tmp_path / "nan.zarr", nan), ds, split="all",
                          num_points=NPTS, samples=2, progress=False)
    assert len(err.value.problems) == 2, err.value.problems
    assert "(the same problem in 4 more scenes, 5 of 6:" in err.value.problems[0]
    assert err.value.problems[1] == f"episode {first}: 1 NaN or infinite values"
    # a file of another S: its declared samples and every array's samples axis are one
    # root cause, one line
    three = {e: np.concatenate([t, t[:1]]) for e, (t, _) in truth.items()}
    with pytest.raises(SubmissionError) as err:
        score_predictions(_write(tmp_path / "three.zarr", three, samples=3), ds, split="all",
                          num_points=NPTS, samples=2, progress=False)
    assert len(err.value.problems) == 1, err.value.problems
    assert err.value.problems[0].startswith("samples is 3; the benchmark pins 2 samples")
    assert (f"so the arrays of 6 of 6 scenes have the wrong shape too (first: episode "
            f"{first}: shape (3, 6,") in err.value.problems[0]


def test_numpy_example_submits_from_the_inputs_and_scores(ds, inputs_dir, split_path,
                                                          tmp_path):
    preds = tmp_path / "numpy.zarr"
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "submit_numpy.py"),
                           str(inputs_dir), "--out", str(preds)], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "6 scenes, 2 samples each" in proc.stdout
    out = tmp_path / "numpy.json"
    assert pz(["bench", "score", str(ds.url), str(preds), "--split-file", str(split_path),
               "--out", str(out), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    assert res["model"] == "numpy-nearest-track" and res["num_scenes"] == 6
    # the same rule as the nearest-track entry: the same errors, scene by scene
    ref = run_model(get_model("nearest-track"), ds, split="all", samples=2, num_points=NPTS,
                    progress=False)
    for a, b in zip(res["scenes"], ref["scenes"], strict=True):
        assert a["episode_id"] == b["episode_id"]
        for m in ("mse", "mde", "chamfer", "emd"):
            assert a["errors"][m] == pytest.approx(b["errors"][m], rel=1e-5, abs=1e-9)
    assert zarr.open_group(str(preds), mode="r").attrs["samples"] == 2


def test_sizes_and_links_are_bounded_by_the_manifest(inputs_copy, tmp_path):
    manifest = json.loads((inputs_copy / INPUTS_FILE).read_text())
    row = manifest["scenes"][0]
    scene = inputs_copy / "scenes" / f"{row['episode_id']}.npz"
    with np.load(scene, allow_pickle=False) as z:
        points = z["points"]
    # more points than the manifest declares: refused by the header, before decoding
    _rewrite(scene, points=np.concatenate([points, points]))
    with pytest.raises(InputsError, match=r"array 'points' has shape .*\(points, 3\)"):
        next(read_inputs(inputs_copy).scenes())
    _rewrite(scene, points=points)
    (inputs_copy / INPUTS_FILE).write_text(json.dumps(
        {**manifest, "scenes": [{**row, "height": 10**6}]}))
    with pytest.raises(InputsError, match="height is 1000000, expected 1 to 16384"):
        read_inputs(inputs_copy)
    (inputs_copy / INPUTS_FILE).write_text(json.dumps(
        {**manifest, "scenes": [{**row, "num_points": NPTS + 1}]}))
    with pytest.raises(InputsError, match=f"num_points is {NPTS + 1}, expected 1 to {NPTS}"):
        read_inputs(inputs_copy)
    (inputs_copy / INPUTS_FILE).write_text(json.dumps(manifest))
    link = tmp_path / "linked"
    os.symlink(inputs_copy, link)
    with pytest.raises(InputsError, match="a symbolic link"):
        read_inputs(link)
    real = tmp_path / "manifest.json"
    (inputs_copy / INPUTS_FILE).rename(real)
    os.symlink(real, inputs_copy / INPUTS_FILE)
    with pytest.raises(InputsError, match="symbolic link"):
        read_inputs(inputs_copy)


def test_export_refuses_a_dataset_that_does_not_match_and_writes_nothing(ds, split_path,
                                                                          tmp_path):
    pinned = json.loads(Path(split_path).read_text())
    pinned["episodes"][0]["checksum"] = "0" * 64
    pinned["hash"] = split_hash((e["episode_id"], e["checksum"]) for e in pinned["episodes"])
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(pinned))
    out = tmp_path / "inputs"
    assert pz(["bench", "export-inputs", str(ds.url), "--split-file", str(edited),
               "--out", str(out), "--no-progress"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["edited.json"]
