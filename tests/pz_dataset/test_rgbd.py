"""``pz import rgbd``: recordings (RGB-D frames, 2D tracks) lifted into episodes.

Hand-made toy recordings check the lifting, the occlusion rule and the kept tracks by
hand; malformed folders check that each refusal names the file and the field; the round
trip exports the fixture's generated episodes to the layout (``pz convert --to rgbd``)
and imports them back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import pz_dataset
from pz_dataset import cli
from pz_dataset.errors import ConflictError, PZError, UntrustedInputError
from pz_dataset.geometry import project
from pz_dataset.rgbd import (
    IMPORTER,
    RecordingError,
    import_rgbd,
    lift_recording,
    read_recording,
)
from pz_dataset.validate import check_episode, validate_dataset

FX, FY, CX, CY = 100.0, 80.0, 3.0, 2.0
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1]])
T, H, W = 3, 5, 7


def _toy(tmp_path: Path, name: str = "toy-0", *, depth=None, tracks=None, visibility=None,
         doc=None, rgbd_extra=None, drop=(), tracks_extra=None) -> Path:
    """A recording of a fronto-parallel plane at z = 2 m (identity camera), 4 tracks:
    0 seen everywhere, 1 hidden at frame 1, 2 hidden at the last frame, 3 on a pixel
    without depth at frame 0."""
    folder = tmp_path / "rec" / name
    folder.mkdir(parents=True)
    if depth is None:
        depth = np.full((T, H, W), 2.0, np.float32)
        depth[0, 4, 6] = 0  # track 3's frame-0 pixel has no depth
    if tracks is None:
        tracks = np.array([[[1, 1], [2, 1], [4, 3], [6, 4]],
                           [[2, 1], [3, 2], [5, 3], [5, 4]],
                           [[3, 2], [4, 3], [6, 3], [4, 4]]], np.float32)
    if visibility is None:
        visibility = np.ones((T, 4), bool)
        visibility[1, 1] = False
        visibility[2, 2] = False
    body = {"rgbd_layout": 1, "category": "articulated", "subtype": "drawer", "fps": 10,
            "cond_idx": [0]}
    body.update(doc or {})
    for key in drop:
        body.pop(key)
    (folder / "episode.json").write_text(json.dumps(body))
    rgbd = {"rgb": np.full((T, H, W, 3), 100, np.uint8), "depth": depth, "K": K}
    rgbd.update(rgbd_extra or {})
    np.savez(folder / "rgbd.npz", **{k: v for k, v in rgbd.items() if v is not None})
    tr = {"tracks": tracks, "visibility": visibility, **(tracks_extra or {})}
    np.savez(folder / "tracks.npz", **tr)
    return folder


def _lift(uv, z):
    """The camera point of pixel ``uv`` at z-depth ``z``, by hand."""
    return np.array([(uv[0] - CX) / FX * z, (uv[1] - CY) / FY * z, z])


def _by_uv(ep, uv0):
    """The stored index of the point whose frame-0 pixel is ``uv0``."""
    return int(np.flatnonzero((ep.track_uv == np.float32(uv0)).all(axis=1))[0])


def test_toy_recording_is_lifted_by_hand_and_follows_the_occlusion_rule(tmp_path):
    ep = lift_recording(read_recording(_toy(tmp_path)))
    assert check_episode(ep) == []
    assert ep.dims == {"T": 3, "H": 5, "W": 7, "N": 2, "Na": 1, "G": 0}
    assert ep.meta["generator"] == IMPORTER and ep.meta["category"] == "articulated"
    assert ep.meta["split"] == "test" and ep.meta["stats"]["poses"] == "identity"
    s = ep.meta["stats"]
    assert (s["source_tracks"], s["kept_tracks"], s["dropped_unmeasured_frame0"],
            s["dropped_unmeasured_last"], s["interpolated_point_frames"]) == (4, 2, 1, 1, 1)
    a, b = _by_uv(ep, [1, 1]), _by_uv(ep, [2, 1])
    np.testing.assert_allclose(ep.tracks[:, a], [_lift([1, 1], 2), _lift([2, 1], 2),
                                                 _lift([3, 2], 2)], atol=1e-6)
    # track 1, hidden at frame 1: the midpoint of its frames 0 and 2, marked invisible
    mid = (_lift([2, 1], 2) + _lift([4, 3], 2)) / 2
    np.testing.assert_allclose(ep.tracks[1, b], mid, atol=1e-6)
    assert ep.visible[:, a].tolist() == [True, True, True]
    assert ep.visible[:, b].tolist() == [True, False, True]
    assert ep.cond_idx.tolist() == [a]
    np.testing.assert_array_equal(ep.cond_tracks[:, 0], ep.tracks[:, a])
    assert int((ep.instance[0] > 0).sum()) == 2 and ep.instance[0, 1, 1] == 1
    assert ep.instance[1, 2, 3] == 0  # track 1 is hidden at frame 1: no pixel there


def test_poses_uint16_depth_and_half_pixel_centers(tmp_path):
    c, s = np.cos(0.3), np.sin(0.3)
    pose = np.array([[c, -s, 0, 0.5], [s, c, 0, -1.0], [0, 0, 1, 0.25], [0, 0, 0, 1]])
    depth = np.full((T, H, W), 2345, np.uint16)
    tracks = np.full((T, 1, 2), [2.5, 1.5], np.float32)  # pixel (2, 1) in TAP-Vid's convention
    folder = _toy(tmp_path, depth=depth, tracks=tracks, visibility=np.ones((T, 1), bool),
                  doc={"depth_scale": 0.001, "pixel_center": 0.5, "split": "val"},
                  rgbd_extra={"cam_to_world": pose})
    ep = lift_recording(read_recording(folder))
    assert check_episode(ep) == [] and ep.meta["split"] == "val"
    assert ep.meta["stats"]["depth_quantum_m"] == 0.001 and ep.meta["stats"]["poses"] == "given"
    np.testing.assert_array_equal(ep.track_uv, [[2, 1]])
    want = pose[:3, :3] @ _lift([2, 1], 2.345) + pose[:3, 3]
    np.testing.assert_allclose(ep.tracks[:, 0], np.tile(want, (T, 1)), atol=2e-6)
    np.testing.assert_allclose(ep.cam_to_world, np.tile(pose, (T, 1, 1)), atol=1e-7)


def test_a_conditioning_track_hidden_at_the_end_becomes_a_held_path(tmp_path):
    ep = lift_recording(read_recording(_toy(tmp_path, doc={"cond_idx": [2, 0]})))
    assert check_episode(ep) == []
    a = _by_uv(ep, [1, 1])
    assert ep.cond_idx.tolist() == [-1, a] and ep.meta["stats"]["conditioning_paths"] == 1
    # track 2: measured at frames 0 and 1, held at its frame-1 position at frame 2
    np.testing.assert_allclose(ep.cond_tracks[:, 0], [_lift([4, 3], 2), _lift([5, 3], 2),
                                                      _lift([5, 3], 2)], atol=1e-6)


def test_cotracker_batch_dimensions_are_dropped(tmp_path):
    plain = lift_recording(read_recording(_toy(tmp_path, "plain")))
    tracks = np.array([[[1, 1], [2, 1], [4, 3], [6, 4]], [[2, 1], [3, 2], [5, 3], [5, 4]],
                       [[3, 2], [4, 3], [6, 3], [4, 4]]], np.float32)[None]  # (1, T, N, 2)
    vis = np.ones((1, T, 4, 1), bool)  # (B, T, N, 1)
    vis[0, 1, 1] = vis[0, 2, 2] = False
    batched = lift_recording(read_recording(_toy(tmp_path / "b", "plain", tracks=tracks,
                                                 visibility=vis)))
    assert batched.equals(plain)


def test_two_tracks_on_one_pixel_keep_the_conditioning_one(tmp_path):
    tracks = np.array([[[1, 1], [1.2, 0.9]], [[2, 1], [2, 2]], [[3, 1], [3, 3]]], np.float32)
    folder = _toy(tmp_path, tracks=tracks, visibility=np.ones((T, 2), bool),
                  doc={"cond_idx": [1]})
    ep = lift_recording(read_recording(folder))
    assert ep.dims["N"] == 1 and ep.meta["stats"]["dropped_shared_pixel"] == 1
    np.testing.assert_array_equal(ep.track_uv, np.float32([[1.2, 0.9]]))


BAD = [  # (how to make it, file, words of the message)
    (dict(drop=("category",)), "episode.json", "category: missing"),
    (dict(doc={"categroy": "rigid"}), "episode.json", "categroy: unknown key"),
    (dict(doc={"category": "fluid"}), "episode.json", "category: 'fluid' is not one of"),
    (dict(doc={"fps": 0}), "episode.json", "fps: 0 must be a positive number"),
    (dict(doc={"rgbd_layout": 2}), "episode.json", "rgbd_layout: 2; this toolkit reads"),
    (dict(doc={"cond_idx": []}), "episode.json", "cond_idx: [] must be a list of 1 to 3"),
    (dict(doc={"cond_idx": [9]}), "episode.json", "cond_idx: [9] outside the 4 tracks"),
    (dict(doc={"pixel_center": 1}), "episode.json", "pixel_center: 1 must be 0"),
    (dict(depth=np.full((T, H, W), 2000, np.uint16)), "episode.json",
     "depth_scale: missing: rgbd.npz's depth is uint16"),
    (dict(depth=np.ones((T, H, W + 1), np.float32)), "rgbd.npz", "depth: shape (3, 5, 8)"),
    (dict(depth=np.ones((T, H, W), np.int32)), "rgbd.npz", "depth: dtype int32"),
    (dict(rgbd_extra={"K": np.eye(3) * -1}), "rgbd.npz", "K: [[-1.0"),
    (dict(rgbd_extra={"K": None}), "rgbd.npz", "'K'"),
    (dict(rgbd_extra={"cam_to_world": np.diag([2.0, 1, 1, 1])}), "rgbd.npz",
     "cam_to_world: frame 0: the rotation is not orthonormal"),
    (dict(rgbd_extra={"cam_to_world": np.zeros((2, 4, 4))}), "rgbd.npz",
     "cam_to_world: shape (2, 4, 4)"),
    (dict(tracks=np.zeros((4, T, 2), np.float32)), "tracks.npz", "tracks: shape (4, 3, 2)"),
    (dict(visibility=np.ones((T, 4), np.float32)), "tracks.npz",
     "visibility: dtype float32, expected bool"),
    (dict(visibility=np.ones((T, 3), bool)), "tracks.npz", "visibility: shape (3, 3)"),
    (dict(doc={"cond_idx": [3]}), None, "cond_idx[0] = 3: the conditioning track is not "
     "measured at frame 0"),
    (dict(visibility=np.zeros((T, 4), bool), doc={"cond_idx": [0]}), None,
     "not measured at frame 0"),
]


@pytest.mark.parametrize("make,file,words", BAD, ids=[b[2][:30] for b in BAD])
def test_malformed_recordings_name_the_file_and_field(tmp_path, make, file, words):
    folder = _toy(tmp_path, **make)
    with pytest.raises(RecordingError) as exc:
        lift_recording(read_recording(folder))
    assert words in str(exc.value)
    assert str(folder / (file or "")).rstrip("/") in str(exc.value)
    assert isinstance(exc.value, UntrustedInputError) and isinstance(exc.value, PZError)
    out = tmp_path / "out"
    with pytest.raises(RecordingError):
        import_rgbd(folder.parent, out, progress=False)
    assert not out.exists()  # a failed import that committed nothing leaves no folder


def test_no_kept_track_links_and_bad_names_are_refused(tmp_path):
    vis = np.ones((T, 4), bool)
    vis[2] = False  # nothing is measured at the last frame, not even the conditioning track
    with pytest.raises(RecordingError, match="no track is measured both at frame 0 and"):
        lift_recording(read_recording(_toy(tmp_path, visibility=vis)))
    good = _toy(tmp_path, "good")
    os.symlink(good / "tracks.npz", tmp_path / "linked.npz")
    other = _toy(tmp_path, "linked-one")
    (other / "tracks.npz").unlink()
    os.symlink(tmp_path / "linked.npz", other / "tracks.npz")
    with pytest.raises(RecordingError, match="tracks.npz: not a regular file"):
        read_recording(other)
    (tmp_path / "rec2").mkdir()
    os.symlink(good, tmp_path / "rec2" / "ep")
    with pytest.raises(RecordingError, match="a symbolic link"):
        import_rgbd(tmp_path / "rec2", tmp_path / "o", progress=False)
    (tmp_path / "rec3" / "bad name").mkdir(parents=True)
    with pytest.raises(UntrustedInputError, match="episode folder name"):
        import_rgbd(tmp_path / "rec3", tmp_path / "o", progress=False)
    (tmp_path / "rec4").mkdir()
    with pytest.raises(RecordingError, match="no episode folder"):
        import_rgbd(tmp_path / "rec4", tmp_path / "o", progress=False)
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def round_trip(dataset_dir, tmp_path_factory):
    """The fixture's six generated episodes, exported with float32 and with uint16
    (millimetre) depth through ``pz convert --to rgbd`` and imported back."""
    root = tmp_path_factory.mktemp("rgbd")
    out = {}
    for flag, name in (([], "float"), (["--depth-mm"], "mm")):
        rec, data = root / f"rec-{name}", root / f"data-{name}"
        assert cli.main(["convert", str(dataset_dir), "--to", "rgbd", "--out", str(rec),
                         "--no-progress", *flag]) == 0
        assert cli.main(["import", "rgbd", str(rec), "--out", str(data), "--no-progress"]) == 0
        out[name] = (rec, data)
    return out


@pytest.mark.parametrize("depth,quantum", [("float", 0.0), ("mm", 0.001)])
def test_round_trip_tracks_within_the_depth_encoding_and_visibility(
        dataset_dir, round_trip, depth, quantum):
    src = pz_dataset.open(dataset_dir)
    rec, data = round_trip[depth]
    assert validate_dataset(str(data)).ok
    imported = pz_dataset.open(data)
    assert imported.episode_ids == src.episode_ids
    kept_total = 0
    for eid in src.episode_ids:
        a, b = imported.read_whole(eid), src.read_whole(eid)
        assert json.loads((rec / eid / "episode.json").read_text())["cond_idx"] == \
            [int(i) for i in b.cond_idx if i >= 0]
        key = {tuple(uv): i for i, uv in enumerate(b.track_uv.tolist())}
        idx = np.array([key[tuple(uv)] for uv in a.track_uv.tolist()])
        # kept: every original point visible at the last frame (all are at frame 0)
        assert sorted(idx.tolist()) == np.flatnonzero(b.visible[-1]).tolist()
        kept_total += len(idx)
        np.testing.assert_array_equal(a.visible, b.visible[:, idx])
        gt = b.tracks[:, idx].astype(np.float64)
        err = np.linalg.norm(a.tracks - gt, axis=-1)  # (T, N)
        # a lifted point lies on its pixel's ray, off by the depth error along it: at
        # frame 0 the pixel is the point's own, so the error is the encoding's (half a
        # quantum); later, the nearest pixel's rendered depth differs from the point's
        # by at most the observer's visibility tolerance (5 mm + 2 % of the depth)
        cams = np.asarray(b.cam_to_world)
        for t in range(len(cams)):
            uv, z = project(gt[t], b.K, cams[t])
            ray = np.linalg.norm(np.linalg.inv(b.K.astype(np.float64))
                                 @ np.c_[uv, np.ones(len(uv))].T, axis=0)
            vis = a.visible[t]
            if t == 0:
                assert (err[0] <= (quantum / 2) * ray + 2e-6).all()
                continue
            col = np.rint(uv[:, 0]).astype(int).clip(0, b.dims["W"] - 1)
            row = np.rint(uv[:, 1]).astype(int).clip(0, b.dims["H"] - 1)
            d_pix = np.asarray(b.depth)[t, row, col].astype(np.float64)
            bound = (np.abs(d_pix - z) + quantum / 2) * ray + 2e-6
            assert (err[t][vis] <= bound[vis]).all()
            assert (err[t][vis] <= (0.005 + 0.02 * z[vis] + quantum / 2) * ray[vis] + 2e-6).all()
        # hidden point-frames: the linear interpolation between the measured frames
        for n in np.flatnonzero(~a.visible.all(axis=0)):
            seen = np.flatnonzero(a.visible[:, n])
            for t in np.flatnonzero(~a.visible[:, n]):
                t0, t1 = seen[seen < t].max(), seen[seen > t].min()
                w = (t - t0) / (t1 - t0)
                want = (1 - w) * a.tracks[t0, n].astype(np.float64) + w * a.tracks[t1, n]
                np.testing.assert_allclose(a.tracks[t, n], want, atol=1e-6)
        stats = a.meta["stats"]
        assert stats["kept_tracks"] == len(idx) and stats["source_tracks"] == b.dims["N"]
        assert stats["depth_quantum_m"] == quantum
    assert kept_total > 300


def test_re_import_skips_and_other_content_conflicts(round_trip, tmp_path, capsys):
    rec, data = round_trip["float"]
    assert cli.main(["import", "rgbd", str(rec), "--out", str(data), "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["written"] == 0 and out["skipped"] == 6
    changed = tmp_path / "rec"
    first = sorted(rec.iterdir())[0]
    dst = changed / first.name
    dst.mkdir(parents=True)
    for f in first.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    doc = json.loads((dst / "episode.json").read_text())
    (dst / "episode.json").write_text(json.dumps({**doc, "fps": 30}))
    with pytest.raises(ConflictError, match=f"already holds episode {first.name}"):
        import_rgbd(changed, data, progress=False)
    assert cli.main(["import", "rgbd", str(changed), "--out", str(data),
                     "--no-progress"]) == 1


def test_a_declared_size_beyond_max_bytes_is_refused_before_reading(tmp_path, caplog):
    folder = _toy(tmp_path)
    assert cli.main(["import", "rgbd", str(folder.parent), "--out", str(tmp_path / "o"),
                     "--max-bytes", "500", "--no-progress"]) == 1
    assert str(folder / "rgbd.npz") in caplog.text and "500" in caplog.text
    assert not (tmp_path / "o").exists()
    from pz_dataset.cli import build_parser
    from pz_dataset.rgbd import MAX_RECORDING_BYTES

    args = build_parser(["import"]).parse_args(["import", "rgbd", "D", "--out", "o"])
    assert args.max_bytes == MAX_RECORDING_BYTES


def test_import_prints_only_its_result(tmp_path):
    import subprocess
    import sys

    folder = _toy(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "pz_dataset", "import", "rgbd",
                           str(folder.parent), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == {"out": str(tmp_path / "o"), "written": 1,
                                       "skipped": 0, "points": 2}
    assert len(proc.stdout.splitlines()) == 1 and "\r" not in proc.stderr


def test_one_recording_folder_imports_alone(tmp_path, monkeypatch):
    folder = _toy(tmp_path, "one-ep")
    _toy(tmp_path, "other")
    monkeypatch.chdir(folder)
    assert import_rgbd(".", tmp_path / "o", progress=False)["written"] == 1
    assert pz_dataset.open(tmp_path / "o").episode_ids == ["one-ep"]


HOSTILE = {  # episode folder -> what to do to it; each refused in one line, nothing written
    "deep-json": lambda f: (f / "episode.json").write_text("[" * 5000 + "]" * 5000),
    "nan-json": lambda f: (f / "episode.json").write_text('{"fps": NaN}'),
    "not-utf8": lambda f: (f / "episode.json").write_bytes(b"\xff\xfe{}"),
    "not-a-zip": lambda f: (f / "rgbd.npz").write_bytes(b"PK\x03\x04 nothing"),
    "npy-as-npz": lambda f: np.save(f / "tracks.npy", np.zeros(3)) or
    (f / "tracks.npy").rename(f / "tracks.npz"),
    "object-dtype": lambda f: np.savez(f / "tracks.npz", tracks=np.array([None, 1]),
                                       visibility=np.ones((T, 4), bool)),
    "json-link": lambda f: ((f / "episode.json").unlink(),
                            (f / "episode.json").symlink_to(f.parent.parent / "x.json")),
}


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_hostile_recordings_are_one_line_errors(tmp_path, caplog, capsys, kind):
    import logging

    folder = _toy(tmp_path)
    (tmp_path / "x.json").write_text("{}")
    HOSTILE[kind](folder)
    caplog.set_level(logging.ERROR)
    assert cli.main(["import", "rgbd", str(folder.parent), "--out", str(tmp_path / "o"),
                     "--no-progress"]) == 1
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "\n" not in errors[0] and str(folder) in errors[0], errors
    assert "Traceback" not in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cli_import_usage_errors(tmp_path, caplog):
    assert cli.main(["import", "rgbd", str(tmp_path / "none"), "--out", str(tmp_path / "o"),
                     "--no-progress"]) == 1
    assert "not a folder of recordings" in caplog.text
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["import", "rgbd", str(tmp_path), "--out", str(f)]) == 2
    assert cli.main(["import", "rgbd", str(_toy(tmp_path).parent), "--out",
                     str(tmp_path / "o"), "--episodes-per-shard", "0", "--no-progress"]) == 2
    assert "episodes_per_shard must be an integer >= 1" in caplog.text
    assert not (tmp_path / "o").exists()


def test_imported_episodes_load_for_training(round_trip):
    torch = pytest.importorskip("torch")
    from pz_dataset.torch import PointTrackDataset, denormalize

    _, data = round_trip["mm"]
    ep = pz_dataset.open(data)[2]
    for source in ("tracks", "depth"):
        ds = PointTrackDataset(str(data), num_points=32, num_frames=6, image_size=32,
                               augment=None, points_from=source)
        s = ds[(2, 0)]
        idx = s["point_idx"].numpy()
        world = denormalize(s["tracks"], s).numpy()
        np.testing.assert_allclose(world, ep.tracks[:, idx], atol=1e-5)
        np.testing.assert_array_equal(s["visible"].numpy(), ep.visible[:, idx])
        points = (s["points"] * s["scale"] + s["center"]).numpy()
        # frame 0's points from the depth map are the tracks' (the same pixel's depth)
        assert np.abs(points - (s["tracks"][0] * s["scale"] + s["center"]).numpy()).max() \
            < 1e-4
        assert isinstance(s["image"], torch.Tensor)
