"""Camera-frame and world-frame inputs: samples, augmentation, entries, checkpoints."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

import pz_dataset
from pz_dataset.config import from_dict
from pz_dataset.frames import check_frame, frame_to_world, from_frame, to_frame
from pz_dataset.loader import AugmentConfig, InputMap, SampleReader, normalization
from pz_dataset.torch import PointTrackDataset, denormalize, make_loader
from pz_train.checkpoint import Checkpoint, load_checkpoint
from pz_train.trainer import Trainer

NP = 256


def _reader(path, **kw) -> SampleReader:
    kw.setdefault("num_points", NP)
    kw.setdefault("image_size", None)
    return SampleReader(str(path), **kw)


def _pose(path, index: int) -> np.ndarray:
    return np.asarray(pz_dataset.open(path)[index].cam_to_world[0], np.float64)


# ----------------------------------------------------------------------- samples


@pytest.mark.parametrize("points_from", ["tracks", "depth"])
def test_camera_samples_are_world_samples_through_the_inverse_pose(loader_dir, points_from):
    """Before augmentation, in metres and normalized: camera = world mapped through the
    inverse of cam_to_world[0]."""
    for normalize in (False, True):
        cam = _reader(loader_dir, frame="camera", normalize=normalize, points_from=points_from)
        world = _reader(loader_dir, frame="world", normalize=normalize, points_from=points_from)
        for index in range(len(cam)):
            pose = _pose(loader_dir, index)
            c, w = cam.sample(index, 2), world.sample(index, 2)
            np.testing.assert_array_equal(c["point_idx"], w["point_idx"])
            np.testing.assert_array_equal(c["visible"], w["visible"])
            np.testing.assert_array_equal(c["cond_mask"], w["cond_mask"])
            np.testing.assert_array_equal(c["to_world"], pose.astype(np.float32))
            np.testing.assert_array_equal(w["to_world"], np.eye(4, dtype=np.float32))
            assert c["scale"] == pytest.approx(float(w["scale"]), rel=1e-6)
            na = int(c["cond_mask"].sum())
            if not normalize:  # metres: x_cam = (x_world - t) @ R
                for k in ("points", "tracks"):
                    np.testing.assert_allclose(c[k], to_frame(w[k], pose), atol=2e-6, err_msg=k)
                np.testing.assert_allclose(c["cond_tracks"][:, :na],
                                           to_frame(w["cond_tracks"][:, :na], pose), atol=2e-6)
            else:  # normalized: the translation is gone, n_cam = n_world @ R
                R = pose[:3, :3]
                np.testing.assert_allclose(c["center"], to_frame(w["center"], pose), atol=2e-6)
                for k in ("points", "tracks", "cond_tracks"):
                    np.testing.assert_allclose(c[k], w[k] @ R, atol=2e-5, err_msg=k)
            assert (c["cond_tracks"][:, na:] == 0).all()
            # both come back to the same world metres
            ct = {k: torch.from_numpy(v) for k, v in c.items()}
            wt = {k: torch.from_numpy(v) for k, v in w.items()}
            torch.testing.assert_close(denormalize(ct["tracks"], ct),
                                       denormalize(wt["tracks"], wt), atol=2e-5, rtol=0)


def test_camera_points_are_the_depth_unprojected_with_K_only(loader_dir):
    """The camera frame is the paper's: pixels lifted with K and depth, no pose."""
    ep = pz_dataset.open(loader_dir)[1]
    r = _reader(loader_dir, frame="camera", normalize=False, points_from="depth")
    s = r.sample(1, 0)
    uv = np.asarray(ep.track_uv)[s["point_idx"]]
    K = np.asarray(ep.K, np.float64)
    z = s["points"][:, 2].astype(np.float64)
    assert (z > 0).all()  # in front of the camera
    pix = s["points"].astype(np.float64) @ K.T
    np.testing.assert_allclose(pix[:, :2] / pix[:, 2:], uv, atol=1e-3)
    depth = np.asarray(ep.depth[0])
    np.testing.assert_allclose(z, depth[np.rint(uv[:, 1]).astype(int),
                                        np.rint(uv[:, 0]).astype(int)], atol=1e-5)


@pytest.mark.parametrize("frame", ["camera", "world"])
@pytest.mark.parametrize("rotation", ["none", "z", "so3"])
def test_conditioning_points_coincide_with_their_tracks(loader_dir, frame, rotation):
    """Noise off: each conditioning track is the target track of its point, whatever the
    frame and rotation (all points drawn, so each conditioning point is in the sample)."""
    aug = AugmentConfig.off()
    aug.rotation = rotation
    ds = PointTrackDataset(str(loader_dir), num_points=20_000, image_size=None, frame=frame,
                           augment=aug)
    eps = pz_dataset.open(loader_dir)
    for index in range(len(ds)):
        s = ds[(index, 1, 3)]
        cond_idx = np.asarray(eps[index].cond_idx)
        assert (cond_idx >= 0).all()
        pidx = s["point_idx"].numpy()
        for j, i in enumerate(cond_idx):
            at = int(np.flatnonzero(pidx == i)[0])
            torch.testing.assert_close(s["cond_tracks"][:, j], s["tracks"][:, at], atol=1e-5,
                                       rtol=0)
            torch.testing.assert_close(s["cond_tracks"][0, j], s["points"][at], atol=1e-5,
                                       rtol=0)


def test_camera_z_rotation_is_a_roll_about_the_line_of_sight(loader_dir):
    """Camera frame, rotation "z": the axis is the line from the camera centre to the
    centroid, so the camera centre stays put and every point keeps its distance to it."""
    aug = AugmentConfig.off()
    aug.rotation = "z"
    for normalize in (True, False):
        rot = _reader(loader_dir, frame="camera", augment=aug, normalize=normalize)
        plain = _reader(loader_dir, frame="camera", augment=None, normalize=normalize)
        angles = []
        for index in range(len(rot)):
            a, p = rot.sample(index, 4), plain.sample(index, 4)
            R = a["rotation"].astype(np.float64)
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
            sight = to_frame(pz_dataset.open(loader_dir)[index].tracks[0][p["point_idx"]],
                             p["to_world"]).mean(0)
            sight /= np.linalg.norm(sight)
            np.testing.assert_allclose(R @ sight, sight, atol=1e-5)  # the axis
            angles.append(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
            # the camera centre (origin of the camera frame) in sample units, both ways
            s = float(a["scale"])
            eye_rot = ((np.zeros(3) - a["center"]) / s) @ R.T
            eye_plain = (np.zeros(3) - p["center"]) / s
            np.testing.assert_allclose(eye_rot, eye_plain, atol=1e-5)
            d_rot = np.linalg.norm(a["tracks"] - eye_rot, axis=-1)
            d_plain = np.linalg.norm(p["tracks"] - eye_plain, axis=-1)
            np.testing.assert_allclose(d_rot, d_plain, atol=1e-4)
            # world metres are the same with and without the augmentation
            at = {k: torch.from_numpy(v) for k, v in a.items()}
            pt = {k: torch.from_numpy(v) for k, v in p.items()}
            torch.testing.assert_close(denormalize(at["tracks"], at),
                                       denormalize(pt["tracks"], pt), atol=2e-5, rtol=0)
        assert max(angles) > 0.3  # the rotations are not all (near) identity


def test_camera_frame_samples_are_deterministic(loader_dir):
    aug = AugmentConfig(image_p=1.0)
    a = PointTrackDataset(str(loader_dir), num_points=NP, image_size=32, augment=aug, seed=5)
    b = PointTrackDataset(str(loader_dir), num_points=NP, image_size=32, augment=aug, seed=5)
    assert a.frame == "camera"  # the default, as in the paper
    keys = [(0, 1, 0), (3, 1, 1), (3, 1, 2), (2, 4, 0)]
    for key in keys:
        x, y = a[key], b[key]
        assert x.keys() == y.keys()
        for k in x:
            assert torch.equal(x[k], y[k]), (key, k)
    assert not torch.equal(a[(3, 1, 1)]["tracks"], a[(3, 1, 2)]["tracks"])
    batch = next(iter(make_loader(a, 4, sampler=keys, num_workers=0, frame="camera")))
    for i, key in enumerate(keys):
        for k, v in b[key].items():
            assert torch.equal(batch[k][i], v), (key, k)


def test_denormalize_to_the_sample_frame_or_world(loader_dir):
    ds = PointTrackDataset(str(loader_dir), num_points=NP, image_size=None,
                           augment=AugmentConfig(point_noise_std=0, cond_noise_std=0))
    ep = pz_dataset.open(loader_dir)[2]
    s = ds[(2, 0)]
    idx = s["point_idx"].numpy()
    local = denormalize(s["tracks"], s, world=False).numpy()
    np.testing.assert_allclose(local, to_frame(ep.tracks[:, idx], _pose(loader_dir, 2)),
                               atol=2e-5)
    np.testing.assert_allclose(denormalize(s["tracks"], s).numpy(), ep.tracks[:, idx],
                               atol=2e-5)


def test_frame_errors_are_clear(loader_dir):
    with pytest.raises(ValueError, match="frame must be one of 'camera', 'world'"):
        _reader(loader_dir, frame="cam")
    ds = PointTrackDataset(str(loader_dir), num_points=NP, image_size=None, frame="world")
    with pytest.raises(ValueError, match="'world' frame; build it with frame='camera'"):
        make_loader(ds, 2, frame="camera")
    with pytest.raises(ValueError, match="make_loader frame must be one of"):
        make_loader(ds, 2, frame="xyz")
    with pytest.raises(ValueError, match="episode e1: cam_to_world of frame 0 is not a rigid"):
        frame_to_world("camera", np.diag([2.0, 1.0, 1.0, 1.0]), where="episode e1")
    with pytest.raises(ValueError, match="shape"):
        frame_to_world("camera", np.eye(3))
    assert check_frame("world") == "world"
    np.testing.assert_array_equal(frame_to_world("world", np.full((4, 4), np.nan)), np.eye(4))


def test_input_map_round_trip_and_world_map_unchanged(loader_dir):
    ep = pz_dataset.open(loader_dir)[0]
    tracks = np.asarray(ep.tracks, np.float64)
    pose = np.asarray(ep.cam_to_world[0], np.float64)
    cam = InputMap.of_scene(tracks[0], pose, "camera")
    world = InputMap.of_scene(tracks[0], pose, "world")
    # the stored float32 pose is orthonormal to ~1e-7, which bounds the round trip
    np.testing.assert_allclose(cam.denormalize(cam.normalize(tracks)), tracks, atol=1e-6)
    np.testing.assert_allclose(cam.normalize(tracks), world.normalize(tracks) @ pose[:3, :3],
                               atol=1e-5)
    c, s = normalization(tracks[0])
    np.testing.assert_array_equal(world.normalize(tracks), (tracks - c) / s)
    np.testing.assert_allclose(from_frame(cam.center, pose), c, atol=1e-6)
    with pytest.raises(ValueError, match="points must have shape"):
        InputMap.of_scene(tracks[0, :, :2], pose, "camera")


# ------------------------------------------------------------ checkpoints, entries


def _checkpoint_with(tmp_path, frame_cfg: dict) -> Checkpoint:
    info = {"step": 1, "task": "pointzero", "config": {"data": frame_cfg}}
    return Checkpoint(tmp_path, info, {}, None)


def test_checkpoint_frame_and_mismatch(tmp_path):
    assert _checkpoint_with(tmp_path, {"frame": "camera"}).frame == "camera"
    # written before the option existed: the loader had the world frame only
    assert _checkpoint_with(tmp_path, {"path": "x"}).frame == "world"
    ckpt = _checkpoint_with(tmp_path, {"frame": "world"})
    assert ckpt.require_frame("world", use="test") == "world"
    with pytest.raises(ValueError, match="trained in the 'world' frame .* 'camera' frame was "
                                         "asked for"):
        ckpt.require_frame("camera", use="the entry x")
    with pytest.raises(ValueError, match="data.frame must be one of"):
        _ = _checkpoint_with(tmp_path, {"frame": "up"}).frame


def _reference_run(loader_dir, out, frame: str, **kw):
    """A PointZero regression run whose one step has lr 0: the fresh model, which
    predicts no motion (zero-initialized head, x offset)."""
    from reference_model.config import TrainConfig

    base = {"out_dir": str(out), "model": {"size": "tiny", "visual": "none"},
            "objective": {"kind": "reg"},
            "data": {"path": str(loader_dir), "split": "all", "num_points": 64,
                     "num_workers": 0, "frame": frame},
            "steps": 1, "batch_size": 2, "checkpoint_every": 100, "log_every": 1,
            "resume": None, "tensorboard": False, "ema_decay": 0.0,
            "optim": {"lr": 0.0, "warmup_steps": 1}, **kw}
    Trainer(from_dict(TrainConfig, base), progress=False).fit()
    return out


@pytest.fixture(scope="module")
def static_runs(loader_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("frames")
    return {f: _reference_run(loader_dir, root / f, f) for f in ("camera", "world")}


def _scene(loader_dir, num_points: int = 64):
    from benchmarks.harness import benchmark_scenes, select_entries

    view, entries = select_entries(pz_dataset.open(str(loader_dir)), "all", limit=2)
    return [s for s, _ in benchmark_scenes(view, entries, num_points, progress=False)]


def test_reference_entry_round_trip_camera_to_world(static_runs, loader_dir):
    from reference_model.entry import PointZeroEntry

    assert load_checkpoint(static_runs["camera"]).info["config"]["data"]["frame"] == "camera"
    cam = PointZeroEntry(static_runs["camera"], device="cpu")
    world = PointZeroEntry(static_runs["world"], device="cpu", frame="world")
    assert (cam.frame, world.frame) == ("camera", "world") and cam.card["frame"] == "camera"
    for scene in _scene(loader_dir):
        a = cam.predict(scene, 1, np.random.default_rng(0))
        b = world.predict(scene, 1, np.random.default_rng(0))
        still = np.broadcast_to(scene.points, a.shape[1:])
        np.testing.assert_allclose(a[0], still, atol=1e-5)  # world metres, not camera
        np.testing.assert_allclose(a, b, atol=1e-5)
        # the model saw the scene in its frame: camera = world inputs @ R
        ia, _ = cam._inputs(scene)
        ib, _ = world._inputs(scene)
        R = torch.from_numpy(np.asarray(scene.cam_to_world, np.float64)[:3, :3]).float()
        torch.testing.assert_close(ia["points"], ib["points"] @ R, atol=1e-5, rtol=0)
        torch.testing.assert_close(ia["cond_tracks"], ib["cond_tracks"] @ R, atol=1e-5, rtol=0)


def test_reference_entry_refuses_another_frame(static_runs, monkeypatch, tmp_path):
    from reference_model.entry import PointZeroEntry, make_reg

    with pytest.raises(ValueError, match="the entry pointzero-reg: .* trained in the 'camera' "
                                         "frame"):
        PointZeroEntry(static_runs["camera"], device="cpu", frame="world")
    for var in ("PZ_CHECKPOINT_REG", "POINTZERO_CHECKPOINT"):
        monkeypatch.delenv(var, raising=False)
    cfg = tmp_path / "entries.json"
    cfg.write_text(json.dumps({"pointzero-reg": {"checkpoint": str(static_runs["world"]),
                                                 "device": "cpu", "frame": "camera"}}))
    monkeypatch.setenv("POINTZERO_ENTRY_CONFIG", str(cfg))
    monkeypatch.setenv("PZ_DEVICE", "cpu")
    with pytest.raises(ValueError, match="trained in the 'world' frame"):
        make_reg()
    # a checkpoint from before the option is a world-frame one
    legacy = tmp_path / "legacy"
    shutil.copytree(load_checkpoint(static_runs["world"]).path, legacy)
    info = json.loads((legacy / "config.json").read_text())
    del info["config"]["data"]["frame"]
    (legacy / "config.json").write_text(json.dumps(info))
    assert PointZeroEntry(legacy, device="cpu").frame == "world"
    with pytest.raises(ValueError, match="trained in the 'world' frame"):
        PointZeroEntry(legacy, device="cpu", frame="camera")


def test_resume_in_another_frame_is_refused(static_runs, loader_dir, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(static_runs["camera"], out)
    with pytest.raises(ValueError, match="resuming .* trained in the 'camera' frame"):
        _reference_run(loader_dir, out, "world", resume="auto", steps=2)


def test_baseline_entry_round_trip_and_mismatch(loader_dir, tmp_path):
    from baselines.entry import BaselineEntry
    from baselines.particleformer import ParticleFormerRunConfig, ParticleFormerTask

    runs = {}
    for frame in ("camera", "world"):
        cfg = from_dict(ParticleFormerRunConfig, {
            "out_dir": str(tmp_path / frame),
            "model": {"num_particles": 16, "width": 32, "heads": 2, "depth": 1},
            "rollout": {"num_frames": 10},
            "data": {"path": str(loader_dir), "split": "all", "num_points": 64,
                     "num_workers": 0, "frame": frame},
            "steps": 1, "batch_size": 2, "checkpoint_every": 100, "resume": None,
            "tensorboard": False, "ema_decay": 0.0, "optim": {"lr": 0.0, "warmup_steps": 1}})
        Trainer(cfg, progress=False).fit()
        runs[frame] = tmp_path / frame
    cam = BaselineEntry(ParticleFormerTask, runs["camera"], device="cpu")
    world = BaselineEntry(ParticleFormerTask, runs["world"], device="cpu", frame="world")
    assert cam.frame == "camera" and cam.card["frame"] == "camera"
    for scene in _scene(loader_dir):
        a = cam.predict(scene, 1, np.random.default_rng(0))
        b = world.predict(scene, 1, np.random.default_rng(0))
        np.testing.assert_allclose(a, b, atol=1e-5)
        np.testing.assert_array_equal(a[0, 0], scene.points)
    with pytest.raises(ValueError, match="the entry particleformer: .* 'camera' frame"):
        BaselineEntry(ParticleFormerTask, runs["camera"], device="cpu", frame="world")


def test_eef_features_in_the_camera_frame(loader_dir, tmp_path):
    """Post-training end-effector states go through the same frame map as the points:
    an actuator that follows the first conditioning track sits on it, in any frame."""
    from pz_dataset import DatasetWriter, Episode
    from pz_dataset.geometry import quat_to_matrix
    from reference_model.posttrain import ActuatorTrackDataset

    out = tmp_path / "act"
    with DatasetWriter(str(out)) as w:
        for ep in pz_dataset.open(str(loader_dir)):
            arrays = ep.arrays()
            n = arrays["tracks"].shape[0]
            ang = np.linspace(0, 0.5, n)
            act = np.zeros((n, 1, 8), np.float32)
            act[:, 0, :3] = arrays["cond_tracks"][:, 0]
            act[:, 0, 3], act[:, 0, 6] = np.cos(ang / 2), np.sin(ang / 2)  # about world z
            act[:, 0, 7] = np.linspace(0, 1, n)
            arrays["actuators"] = act
            w.write(Episode.from_arrays(ep.meta, **arrays))
    aug = AugmentConfig.off()
    aug.rotation = "so3"
    for frame in ("camera", "world"):
        ds = ActuatorTrackDataset(str(out), num_points=64, image_size=None, frame=frame,
                                  augment=aug, slots=1)
        for key in ((0, 0), [(1, 0), (2, 0)]):
            s = ds[key]
            torch.testing.assert_close(s["eef"][..., 0, :3], s["cond_tracks"][..., 0, :],
                                       atol=1e-5, rtol=0)
        s = ds[(1, 0)]
        pose = s["to_world"].double().numpy()
        R = s["rotation"].double().numpy()
        acts = np.asarray(pz_dataset.open(str(out))[1].actuators, np.float64)
        want = R @ pose[:3, :3].T @ quat_to_matrix(acts[:, 0, 3:7])  # (F, 3, 3)
        got = s["eef"][:, 0, 3:9].double().numpy().reshape(-1, 2, 3)  # columns 0 and 1
        np.testing.assert_allclose(got, want[..., :2].swapaxes(-1, -2), atol=1e-5)


def test_training_passes_the_frame_to_the_loader(loader_dir):
    from pz_train.task import point_track_dataset
    from reference_model.config import TrainConfig

    for frame in ("camera", "world"):
        cfg = from_dict(TrainConfig, {"data": {"path": str(loader_dir), "split": "all",
                                               "frame": frame}})
        assert point_track_dataset(cfg, num_frames=4, image_size=None).frame == frame
    assert from_dict(TrainConfig, {}).data.frame == "camera"  # the paper's, by default
    with pytest.raises(ValueError, match="data.frame"):
        from_dict(TrainConfig, {"data": {"frame": "gravity"}})
