"""Rerun interop: ``pz convert --to rerun`` and ``pz show --rerun`` write ``.rrd``
recordings, read back here with rerun-sdk's own reader (``rerun.chunk.RrdReader``)
and compared with the episode, array for array."""

from __future__ import annotations

import json
import logging
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from pz_dataset.cli import main as pz
from pz_dataset.episode import Episode
from pz_dataset.io.reader import open_dataset
from pz_dataset.palette import instance_colors

rerun = pytest.importorskip("rerun", reason="the rerun extra (rerun-sdk) is not installed")
from rerun.chunk import RrdReader  # noqa: E402

from pz_dataset.export.rrd import (  # noqa: E402
    ENTITIES,
    RerunExportError,
    export_rerun,
    recording_id,
)

PER_FRAME = {"camera", "rgb", "depth", "instance", "points", "trails", "cond_points",
             "cond_trails"}
STATIC = {"world", "pinhole", "meta"}


def read_rrd(path: Path) -> tuple[list, dict[str, list[dict]]]:
    """(recordings in the file, rows per entity path sorted by frame), through rerun's
    reader; each row maps column name -> value of that row (the row id left out)."""
    reader = RrdReader(path)
    rows: dict[str, list[dict]] = defaultdict(list)
    for chunk in reader.stream():
        cols = chunk.to_record_batch().to_pydict()
        cols.pop("rerun.controls.RowId", None)
        for i in range(chunk.num_rows):
            rows[chunk.entity_path.lstrip("/")].append({k: v[i] for k, v in cols.items()})
    for r in rows.values():
        r.sort(key=lambda row: row.get("frame", -1))
    return reader.recordings(), dict(rows)


def rgba(packed: list[int]) -> np.ndarray:
    """Rerun's packed 0xRRGGBBAA colors as (n, 4) uint8."""
    return np.asarray(packed, ">u4").view(np.uint8).reshape(-1, 4)


def col_major(values: list[float]) -> np.ndarray:
    """A 3x3 matrix stored column by column (Rerun's Mat3x3)."""
    return np.asarray(values, np.float64).reshape(3, 3).T


def test_convert_writes_recordings_that_read_back_as_the_episode(dataset_dir, tmp_path):
    out = tmp_path / "rrd"
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(out), "--index", "0",
               "--max-tracks", "7", "--no-progress"]) == 0
    ep = open_dataset(str(dataset_dir))[0]
    files = sorted(out.glob("*.rrd"))
    assert [f.name for f in files] == [f"{ep.episode_id}.rrd"]
    assert not list(out.glob(".tmp-*"))
    recs, rows = read_rrd(files[0])
    assert [(r.application_id, r.recording_id) for r in recs] == [("pointzero",
                                                                   recording_id(ep))]
    T, H, W, N = (ep.dims[k] for k in ("T", "H", "W", "N"))
    fps = float(ep.meta["fps"])
    assert ep.dims["G"] == 0
    expected = {ENTITIES[k] for k in PER_FRAME | STATIC}
    assert set(rows) - {"__properties"} == expected
    for key in PER_FRAME:
        r = rows[ENTITIES[key]]
        assert [row["frame"] for row in r] == list(range(T)), key
        assert [row["time"].total_seconds() for row in r] == pytest.approx(
            [t / fps for t in range(T)])
    for key in STATIC:
        assert len(rows[ENTITIES[key]]) == 1 and "frame" not in rows[ENTITIES[key]][0]

    (pin,) = rows[ENTITIES["pinhole"]]
    K = col_major(pin["Pinhole:image_from_camera"][0])
    np.testing.assert_allclose(K, np.asarray(ep.K), rtol=1e-7)
    assert (K[0, 0], K[1, 1]) == pytest.approx((float(ep.K[0, 0]), float(ep.K[1, 1])))
    assert pin["Pinhole:resolution"][0] == [W, H]
    assert json.loads(rows[ENTITIES["meta"]][0]["TextDocument:text"][0]) == ep.meta

    tracks, visible = np.asarray(ep.tracks), np.asarray(ep.visible)
    palette = instance_colors(np.asarray(ep.point_instance))
    for t in range(T):
        cam = rows[ENTITIES["camera"]][t]
        c2w = np.asarray(ep.cam_to_world[t], np.float64)
        np.testing.assert_allclose(col_major(cam["Transform3D:mat3x3"][0]), c2w[:3, :3],
                                   atol=1e-6)
        np.testing.assert_allclose(cam["Transform3D:translation"][0], c2w[:3, 3], atol=1e-6)
        pts = rows[ENTITIES["points"]][t]
        xyz = np.asarray(pts["Points3D:positions"], np.float32)
        assert xyz.shape == (N, 3)
        np.testing.assert_array_equal(xyz, tracks[t])  # float32, bit for bit
        np.testing.assert_array_equal(pts["visible"], visible[t])
        colors = rgba(pts["Points3D:colors"])
        np.testing.assert_array_equal(colors[visible[t], :3], palette[visible[t]])
        assert (colors[~visible[t], :3] < palette[~visible[t]].clip(1)).all()  # darkened
        strips = rows[ENTITIES["trails"]][t]["LineStrips3D:strips"]
        assert len(strips) == 7 and all(len(s) == t + 1 for s in strips)
        np.testing.assert_array_equal(np.asarray(strips, np.float32),
                                      tracks[: t + 1, :7].transpose(1, 0, 2))
        cond = rows[ENTITIES["cond_points"]][t]
        np.testing.assert_array_equal(np.asarray(cond["Points3D:positions"], np.float32),
                                      np.asarray(ep.cond_tracks[t]))
        assert cond["cond_idx"] == np.asarray(ep.cond_idx).tolist()
        assert len(rows[ENTITIES["cond_trails"]][t]["LineStrips3D:strips"][0]) == t + 1
        depth = rows[ENTITIES["depth"]][t]
        assert depth["DepthImage:meter"] == [1.0]
        np.testing.assert_array_equal(
            np.frombuffer(bytes(depth["DepthImage:buffer"][0]), "<f4").reshape(H, W),
            np.asarray(ep.depth[t]))
        img = rows[ENTITIES["rgb"]][t]["Image:buffer"][0]
        np.testing.assert_array_equal(np.frombuffer(bytes(img), np.uint8).reshape(H, W, 3),
                                      np.asarray(ep.rgb[t]))
        seg = rows[ENTITIES["instance"]][t]["SegmentationImage:buffer"][0]
        np.testing.assert_array_equal(np.frombuffer(bytes(seg), "<u2").reshape(H, W),
                                      np.asarray(ep.instance[t]))


def test_show_rerun_options_and_determinism(dataset_dir, tmp_path, capsys):
    ds = open_dataset(str(dataset_dir))
    ep = ds[1]
    f = tmp_path / "one.rrd"
    assert pz(["show", str(dataset_dir), "--index", "1", "--rerun", str(f),
               "--max-tracks", "0"]) == 0
    assert capsys.readouterr().out.strip() == str(f)
    _, rows = read_rrd(f)
    assert ENTITIES["trails"] not in rows  # no trails asked for
    assert len(rows[ENTITIES["points"]]) == ep.dims["T"]
    # --max-points and --color-by rgb: the first points, colored by their frame-0 pixel
    out = tmp_path / "rgb"
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(out),
               "--episode", ep.episode_id, "--max-points", "10", "--color-by", "rgb",
               "--no-progress"]) == 0
    _, rows = read_rrd(out / f"{ep.episode_id}.rrd")
    uv = np.rint(np.asarray(ep.track_uv)[:10]).astype(int)
    pixel = np.asarray(ep.rgb[0])[uv[:, 1], uv[:, 0]]
    p0 = rows[ENTITIES["points"]][0]
    np.testing.assert_array_equal(np.asarray(p0["Points3D:positions"], np.float32),
                                  np.asarray(ep.tracks[0])[:10])
    vis0 = np.asarray(ep.visible[0])[:10]
    np.testing.assert_array_equal(rgba(p0["Points3D:colors"])[vis0, :3], pixel[vis0])
    # the same episode gives the same recording, in content and id
    a, b = export_rerun(ep, tmp_path / "a.rrd"), export_rerun(ep, tmp_path / "b.rrd")
    (ra, rows_a), (rb, rows_b) = read_rrd(a), read_rrd(b)
    assert rows_a == rows_b and ra[0].recording_id == rb[0].recording_id


def test_actuators_are_boxes_at_their_poses(dataset_dir, tmp_path):
    ep = open_dataset(str(dataset_dir)).read_whole(0)
    T = ep.dims["T"]
    acts = np.zeros((T, 1, 8), np.float32)
    acts[:, 0, :3] = np.linspace([0, 0, 0.1], [0.2, 0, 0.3], T)
    acts[:, 0, 3] = 1.0  # identity quaternion, w first
    acts[:, 0, 7] = np.linspace(0, 1, T)
    with_acts = Episode.from_arrays(ep.meta, **{**ep.arrays(), "actuators": acts})
    _, rows = read_rrd(export_rerun(with_acts, tmp_path / "act.rrd"))
    boxes = rows[ENTITIES["actuators"]]
    assert [r["frame"] for r in boxes] == list(range(T))
    for t, r in enumerate(boxes):
        np.testing.assert_allclose(r["Boxes3D:centers"], acts[t, :, :3], atol=1e-7)
        np.testing.assert_allclose(r["Boxes3D:quaternions"], [[0, 0, 0, 1]])  # x, y, z, w


def test_errors_name_the_episode_the_out_path_and_the_extra(dataset_dir, tmp_path, caplog,
                                                            monkeypatch):
    out = tmp_path / "rrd"
    caplog.set_level(logging.ERROR)
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(out),
               "--episode", "nope", "--no-progress"]) == 2
    assert "no episode 'nope'" in caplog.text
    assert pz(["show", str(dataset_dir), "--index", "99", "--rerun",
               str(tmp_path / "x.rrd")]) == 2
    assert "out of range" in caplog.text
    caplog.clear()
    a_file = tmp_path / "file.rrd"
    a_file.write_bytes(b"")
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(a_file)]) == 2
    assert "is a file; this command writes a folder" in caplog.text
    caplog.clear()
    assert pz(["show", str(dataset_dir), "--rerun", str(tmp_path / "x.png")]) == 2
    assert "expected a file ending in .rrd" in caplog.text
    caplog.clear()
    assert pz(["show", str(dataset_dir), "--rerun", str(tmp_path)]) == 2
    assert "is a folder; this command writes a file" in caplog.text
    caplog.clear()
    assert pz(["convert", str(dataset_dir), "--to", "mcap", "--out", str(tmp_path / "m"),
               "--max-tracks", "3"]) == 2
    assert "max_tracks applies to --to rerun only" in caplog.text
    caplog.clear()
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(out),
               "--max-points", "0", "--no-progress"]) == 2
    assert "max_points must be >= 1" in caplog.text
    ep = open_dataset(str(dataset_dir))[0]
    with pytest.raises(RerunExportError, match="ends in .rrd"):
        export_rerun(ep, tmp_path / "x.rrdx")
    with pytest.raises(RerunExportError, match="unknown color_by 'time'"):
        export_rerun(ep, tmp_path / "x.rrd", color_by="time")
    with pytest.raises(RerunExportError, match="max_points must be >= 1"):
        export_rerun(ep, tmp_path / "x.rrd", max_points=0)
    assert not out.exists() and not (tmp_path / "x.rrd").exists()
    # without rerun-sdk: the command says which extra to install, and writes nothing
    monkeypatch.setitem(sys.modules, "rerun", None)
    caplog.clear()
    assert pz(["convert", str(dataset_dir), "--to", "rerun", "--out", str(out),
               "--no-progress"]) == 1
    assert "pip install 'pointzero-toolkit[rerun]'" in caplog.text
    assert not out.exists() or not list(out.iterdir())
    with pytest.raises(ImportError, match=r"pointzero-toolkit\[rerun\]"):
        export_rerun(ep, tmp_path / "y.rrd")
    assert pz(["show", str(dataset_dir), "--rerun", str(tmp_path / "z.rrd")]) == 1
    assert not (tmp_path / "z.rrd").exists()
