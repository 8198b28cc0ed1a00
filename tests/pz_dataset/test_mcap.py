"""MCAP episodes: lossless round trips, the reader, the Foxglove topics, validation."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

import pz_dataset
from pz_dataset.cli import main as pz
from pz_dataset.convert import convert
from pz_dataset.episode import Episode
from pz_dataset.geometry import quat_to_matrix
from pz_dataset.io import mcap_episodes
from pz_dataset.io.mcap_episodes import (
    ARRAY_TOPIC,
    PER_FRAME,
    VIEW_TOPICS,
    McapDataset,
    point_cloud_layout,
    write_episode_mcap,
)
from pz_dataset.palette import instance_colors
from pz_dataset.validate import validate_dataset


@pytest.fixture(scope="module")
def mcap_dir(dataset_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "episodes"
    assert pz(["convert", str(dataset_dir), "--to", "mcap", "--out", str(out),
               "--no-progress"]) == 0
    return out


def _with_actuators(ep: Episode) -> Episode:
    """The episode with one made-up actuator path (G = 1), for the scene topic."""
    arrays = ep.arrays()
    T = arrays["tracks"].shape[0]
    act = np.zeros((T, 1, 8), np.float32)
    act[:, 0, :3] = arrays["cond_tracks"][:, 0]
    act[:, 0, 3] = 1.0
    act[:, 0, 7] = np.linspace(0, 1, T)
    arrays["actuators"] = act
    return Episode.from_arrays(dict(ep.meta), **arrays)


def test_round_trip_is_bit_for_bit(dataset_dir, mcap_dir, tmp_path):
    src = pz_dataset.open(str(dataset_dir))
    assert sorted(p.name for p in mcap_dir.iterdir()) == sorted(
        f"{e}.mcap" for e in src.episode_ids)
    back = tmp_path / "back"
    assert pz(["convert", str(mcap_dir), "--to", "zarr", "--out", str(back),
               "--no-progress"]) == 0
    again = pz_dataset.open(str(back))
    via = pz_dataset.open(str(mcap_dir))
    assert sorted(again.episode_ids) == sorted(src.episode_ids)
    for eid in src.episode_ids:
        a, b, c = src[eid], via[eid], again[eid]
        for name in a.arrays():
            x, y, z = getattr(a, name), getattr(b, name), getattr(c, name)
            assert x.dtype == y.dtype == z.dtype and x.shape == y.shape == z.shape, name
            assert x.tobytes() == y.tobytes() == z.tobytes(), name
        assert a.meta == b.meta == c.meta
    by_src = {e["episode_id"]: e["checksum"] for e in src.entries}
    assert {e["episode_id"]: e["checksum"] for e in again.entries} == by_src
    assert not validate_dataset(str(back)).errors


def test_mcap_folder_opens_like_a_dataset(dataset_dir, mcap_dir):
    src = pz_dataset.open(str(dataset_dir))
    ds = pz_dataset.open(str(mcap_dir))
    assert isinstance(ds, McapDataset) and len(ds) == len(src)
    assert ds.info.num_episodes == len(src) and ds.info.counts == src.info.counts
    cols = ("episode_id", "category", "subtype", "split", "seed", "T", "H", "W", "N", "Na",
            "G", "checksum")
    s = {e["episode_id"]: e for e in src.entries}
    for e in ds.entries:
        assert {k: e[k] for k in cols} == {k: s[e["episode_id"]][k] for k in cols}
    view = ds.filter(split=src.entries[0]["split"])
    assert isinstance(view, McapDataset) and len(view) >= 1
    ep = ds[0]
    assert ep.tracks.shape == (ds.entries[0]["T"], ds.entries[0]["N"], 3)
    assert ep.checksum() == ds.entries[0]["checksum"]
    # resuming a conversion skips what is there
    counts = convert(str(dataset_dir), str(mcap_dir), to="mcap", progress=False)
    assert counts == {"written": 0, "skipped": len(src)}


def test_foxglove_topics_decode_to_the_episode(dataset_dir, tmp_path):
    ep = _with_actuators(pz_dataset.open(str(dataset_dir))[0])
    path = tmp_path / "ep.mcap"
    write_episode_mcap(ep, path)
    T, fps = ep.tracks.shape[0], float(ep.meta["fps"])
    frame_ns = [int(round(t * 1e9 / fps)) for t in range(T)]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name
                   for c in summary.channels.values()}
        assert schemas["/camera/rgb"] == schemas["/camera/depth"] == "foxglove.RawImage"
        assert schemas["/camera/calibration"] == "foxglove.CameraCalibration"
        assert schemas["/tf"] == "foxglove.FrameTransforms"
        assert schemas["/tracks"] == "foxglove.PointCloud"
        assert schemas["/conditioning"] == "foxglove.SceneUpdate"
        assert schemas[ARRAY_TOPIC + "tracks"] == "pz.NDArray"
        counts = {summary.channels[k].topic: n
                  for k, n in summary.statistics.channel_message_counts.items()}
        for topic in VIEW_TOPICS:
            assert counts[topic] == T, topic
        for name in ep.arrays():
            assert counts[ARRAY_TOPIC + name] == (T if name in PER_FRAME else 1)
        assert counts["/episode/meta"] == 1
        seen: dict[str, list] = {}
        for _, channel, message, decoded in reader.iter_decoded_messages(
                topics=list(VIEW_TOPICS)):
            seen.setdefault(channel.topic, []).append((message.log_time, decoded))
        meta_msgs = list(reader.iter_messages(topics=["/episode/meta"]))
        assert json.loads(meta_msgs[0][2].data) == ep.meta
        records = {r.name: r.metadata for r in reader.iter_metadata()}
    assert records["pz.episode"]["checksum"] == ep.checksum()
    back = pz_dataset.open(str(tmp_path))[0]  # G = 1 survives the round trip too
    assert back.equals(ep) and back.actuators.shape == (T, 1, 8)
    for topic, msgs in seen.items():
        assert [t for t, _ in msgs] == frame_ns, topic
    layout = point_cloud_layout()
    for t, (_, cloud) in enumerate(seen["/tracks"]):
        assert cloud.frame_id == "world" and cloud.point_stride == layout.itemsize
        assert {f.name: f.offset for f in cloud.fields} == {n: layout.fields[n][1]
                                                             for n in layout.names}
        pts = np.frombuffer(cloud.data, layout)
        np.testing.assert_array_equal(np.stack([pts["x"], pts["y"], pts["z"]], -1),
                                      ep.tracks[t])
        np.testing.assert_array_equal(pts["visible"].astype(bool), ep.visible[t])
        np.testing.assert_array_equal(pts["instance"], ep.point_instance)
        np.testing.assert_array_equal(np.stack([pts["red"], pts["green"], pts["blue"]], -1),
                                      instance_colors(ep.point_instance))  # the shared palette
        np.testing.assert_allclose(pts["displacement"],
                                   np.linalg.norm(ep.tracks[t] - ep.tracks[0], axis=-1),
                                   atol=1e-6)
    for t, (_, img) in enumerate(seen["/camera/depth"]):
        assert img.encoding == "32FC1" and (img.height, img.width) == ep.depth.shape[1:]
        np.testing.assert_array_equal(np.frombuffer(img.data, "<f4").reshape(img.height,
                                                                             img.width),
                                      ep.depth[t])
    _, rgb = seen["/camera/rgb"][-1]
    np.testing.assert_array_equal(np.frombuffer(rgb.data, np.uint8).reshape(ep.rgb.shape[1:]),
                                  ep.rgb[-1])
    _, cal = seen["/camera/calibration"][0]
    np.testing.assert_allclose(np.reshape(cal.K, (3, 3)), ep.K, rtol=1e-6)
    for t, (_, tf) in enumerate(seen["/tf"]):
        (x,) = tf.transforms
        assert (x.parent_frame_id, x.child_frame_id) == ("world", "camera")
        q = np.array([x.rotation.w, x.rotation.x, x.rotation.y, x.rotation.z])
        np.testing.assert_allclose(quat_to_matrix(q), ep.cam_to_world[t, :3, :3], atol=1e-6)
        np.testing.assert_allclose([x.translation.x, x.translation.y, x.translation.z],
                                   ep.cam_to_world[t, :3, 3], atol=1e-6)
    for t, (_, update) in enumerate(seen["/conditioning"]):
        ids = [e.id for e in update.entities]
        assert ids == [f"cond-{j}" for j in range(ep.cond_tracks.shape[1])] + ["actuator-0"]
        line = update.entities[0].lines[0]
        pts = np.array([[p.x, p.y, p.z] for p in line.points])
        np.testing.assert_allclose(pts[: t + 1], ep.cond_tracks[: t + 1, 0], atol=1e-6)
        cube = update.entities[-1].cubes[0]
        np.testing.assert_allclose([cube.pose.position.x, cube.pose.position.y,
                                    cube.pose.position.z], ep.actuators[t, 0, :3], atol=1e-6)


def test_viewing_topics_are_optional_and_writes_are_atomic(dataset_dir, tmp_path,
                                                           monkeypatch):
    ep = pz_dataset.open(str(dataset_dir))[0]
    lean = tmp_path / "lean.mcap"
    write_episode_mcap(ep, lean, viewing=False)
    with open(lean, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics == {ARRAY_TOPIC + n for n in ep.arrays()}

    def broken(ctx, episode):
        raise RuntimeError("disk full")

    monkeypatch.setattr(mcap_episodes, "_viewing_topics", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        write_episode_mcap(ep, tmp_path / "x.mcap")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lean.mcap"]


def test_validate_finds_corrupt_and_foreign_files(mcap_dir, tmp_path):
    import shutil

    folder = tmp_path / "m"
    shutil.copytree(mcap_dir, folder)
    assert not validate_dataset(str(folder)).errors
    victim = sorted(folder.iterdir())[1]
    data = bytearray(victim.read_bytes())
    for k in range(len(data) // 3, len(data) // 3 + 64):
        data[k] ^= 0x5A
    victim.write_bytes(bytes(data))
    report = validate_dataset(str(folder))
    assert report.errors
    assert any(victim.name in p.message and p.severity == "error" for p in report.problems)
    (folder / "stray.mcap").write_bytes(b"not an mcap file")
    report = validate_dataset(str(folder))
    assert any(p.episode == "stray.mcap" and p.severity == "error" for p in report.problems)
    with pytest.raises(RuntimeError, match="stray.mcap"):
        pz_dataset.open(str(folder))
