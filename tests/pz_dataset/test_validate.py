"""Each corrupted field is reported, naming the episode and the field."""

import json
import subprocess
import sys

import numpy as np
import pytest
import zarr

import pz_dataset
from pz_dataset.episode import Episode
from pz_dataset.validate import check_episode, validate_dataset


@pytest.fixture(scope="module")
def clean(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    return ds[0], ds.entries[0]


def _with(ep, **changes):
    arrays = {**ep.arrays(), **changes}
    return Episode(dict(ep.meta), arrays)


def _fields(problems):
    return {p.field for p in problems}


def test_clean_episode_and_dataset_pass(dataset_dir, clean):
    ep, entry = clean
    assert check_episode(ep, entry) == []
    report = validate_dataset(str(dataset_dir))
    assert report.ok and report.problems == [] and report.episodes_checked == 6


def _corruptions(ep):
    T, N = ep.dims["T"], ep.dims["N"]
    W = ep.dims["W"]
    depth_nan = ep.depth.copy()
    depth_nan[0, 0, 0] = np.nan
    depth_neg = ep.depth.copy()
    depth_neg[1, 2, 3] = -1.0
    inst = ep.instance.copy()
    inst[0][inst[0] == 0] = 1  # frame-0 foreground grows: N no longer matches
    K = ep.K.copy()
    K[0, 0] = -5
    cam = ep.cam_to_world.copy()
    cam[:, 0, 0] *= 1.5
    uv = ep.track_uv.copy()
    uv[0] = [W + 3, 1]
    tracks = ep.tracks.copy()
    tracks[0, :10] += 0.005
    vis0 = ep.visible.copy()
    vis0[0, 0] = False
    far = ep.tracks.copy()
    far[T - 1, :5] = far[T - 1, :5] + 100.0 * np.array([1, 1, -1], dtype=np.float32)
    vis_far = ep.visible.copy()
    vis_far[T - 1, :5] = True
    pinst = ep.point_instance.copy()
    pinst[3] = 0
    pinst2 = ep.point_instance.copy()
    pinst2[3] = pinst2[3] + 7
    cond = ep.cond_tracks.copy()
    cond[-1, 0] += 0.1
    cidx = ep.cond_idx.copy()
    cidx[0] = N + 4
    act = np.zeros((T, 1, 8), dtype=np.float32)
    act[..., 3] = 2.0
    return {
        "rgb": dict(rgb=ep.rgb.astype(np.int16)),
        "depth": dict(depth=depth_nan),
        "depth-negative": dict(depth=depth_neg),
        "track_uv": dict(track_uv=uv),
        "track_uv-count": dict(instance=inst),
        "K": dict(K=K),
        "cam_to_world": dict(cam_to_world=cam),
        "tracks": dict(tracks=tracks),
        "tracks-nan": dict(tracks=np.where(tracks > 0, np.nan, tracks).astype(np.float32)),
        "visible": dict(visible=vis0),
        "visible-outside": dict(tracks=far, visible=vis_far, cond_tracks=far[:, ep.cond_idx]),
        "point_instance": dict(point_instance=pinst),
        "point_instance-mismatch": dict(point_instance=pinst2),
        "point_part": dict(point_part=ep.point_part.astype(np.int32)),
        "cond_tracks": dict(cond_tracks=cond),
        "cond_idx": dict(cond_idx=cidx),
        "actuators": dict(actuators=act),
        "instance": dict(instance=ep.instance[:, :-1]),
        "cond_idx-shape": dict(cond_idx=np.zeros(5, dtype=np.int32)),
    }


CASES = ["rgb", "depth", "depth-negative", "track_uv", "track_uv-count", "K", "cam_to_world",
         "tracks", "tracks-nan", "visible", "visible-outside", "point_instance",
         "point_instance-mismatch", "point_part", "cond_tracks", "cond_idx", "actuators",
         "instance", "cond_idx-shape"]


@pytest.mark.parametrize("case", CASES)
def test_each_corrupted_field_is_named(clean, case):
    ep, _ = clean
    changes = _corruptions(ep)[case]
    problems = check_episode(_with(ep, **changes))
    expected = case.split("-")[0]
    if case == "instance":
        expected = "instance"
    assert expected in _fields(problems), problems
    assert all(p.episode == ep.episode_id for p in problems)


def test_meta_problems(clean):
    ep, entry = clean
    meta = dict(ep.meta)
    del meta["generator"]
    bad = Episode(meta, ep.arrays())
    assert _fields(check_episode(bad)) == {"meta"}
    wrong_split = Episode({**ep.meta, "split": "test" if ep.meta["split"] != "test" else "val"},
                          ep.arrays())
    assert "manifest" in _fields(check_episode(wrong_split, entry))


def test_checksum_mismatch_on_disk_is_found_by_the_cli(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    e = ds.entries[2]
    group = zarr.open_group(str(dataset_copy / "shards" / e["shard"]), mode="r+")
    arr = group["episodes"][e["episode_id"]]["rgb"]
    arr[0, 0, 0] = (arr[0, 0, 0] + 1) % 255
    report = validate_dataset(str(dataset_copy))
    assert not report.ok
    assert [(p.episode, p.field) for p in report.errors] == [(e["episode_id"], "manifest")]
    assert "checksum" in report.errors[0].message
    proc = subprocess.run([sys.executable, "-m", "pz_dataset.cli", "validate",
                           str(dataset_copy)], capture_output=True, text=True)
    assert proc.returncode == 1
    assert e["episode_id"] in proc.stdout and "[manifest]" in proc.stdout


def test_dataset_level_problems(dataset_copy):
    info = json.loads((dataset_copy / "info.json").read_text())
    info["num_episodes"] = 99
    (dataset_copy / "info.json").write_text(json.dumps(info))
    report = validate_dataset(str(dataset_copy))
    assert "info" in {p.field for p in report.errors}
    shard = pz_dataset.open(dataset_copy).entries[0]["shard"]
    import shutil

    shutil.rmtree(dataset_copy / "shards" / shard)
    report = validate_dataset(str(dataset_copy))
    assert any("not on disk" in p.message for p in report.errors)


def test_unreadable_array_is_an_error_not_a_crash(dataset_copy):
    e = pz_dataset.open(dataset_copy).entries[4]
    chunk = dataset_copy / "shards" / e["shard"] / "episodes" / e["episode_id"] / "depth" / "c"
    first = sorted(p for p in chunk.rglob("*") if p.is_file())[0]
    first.write_bytes(b"garbage")
    report = validate_dataset(str(dataset_copy))
    assert [(p.episode, p.field) for p in report.errors] == [(e["episode_id"], "depth")]
    assert e["shard"] in report.errors[0].message
    assert report.episodes_checked == 6


def test_missing_chunk_file_is_named(dataset_copy):
    e = pz_dataset.open(dataset_copy).entries[1]
    c = dataset_copy / "shards" / e["shard"] / "episodes" / e["episode_id"] / "visible" / "c"
    sorted(p for p in c.rglob("*") if p.is_file())[0].unlink()
    report = validate_dataset(str(dataset_copy))
    fields = {(p.episode, p.field) for p in report.errors}
    assert (e["episode_id"], "visible") in fields
    assert any("chunk files missing" in p.message for p in report.errors)


def test_orphan_group_and_shard_entries(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    e = ds.entries[0]
    shard = zarr.open_group(str(dataset_copy / "shards" / e["shard"]), mode="r+")
    shard["episodes"].create_group("stray-episode")
    report = validate_dataset(str(dataset_copy))
    assert report.ok and any("unlisted episode groups" in p.message for p in report.warnings)
    attrs = dict(shard.attrs["pz"])
    attrs["entries"] = attrs["entries"][1:]
    shard.attrs["pz"] = attrs
    report = validate_dataset(str(dataset_copy))
    assert (e["episode_id"], "shard") in {(p.episode, p.field) for p in report.errors}
