"""`pz show`: contact sheets and videos of an episode with its projected tracks."""

from __future__ import annotations

import logging

import cv2
import numpy as np
import pytest

import pz_dataset
from pz_dataset import Episode, show
from pz_dataset.cli import main
from pz_dataset.geometry import look_at
from pz_dataset.palette import instance_colors
from pz_dataset.show import HIGHLIGHT, NO_DEPTH


@pytest.fixture(scope="module")
def ep(dataset_dir) -> Episode:
    """An episode of the session dataset with every array loaded once."""
    e = pz_dataset.open(dataset_dir)[0]
    e.arrays()
    return e


def _layout(ep, n_frames, **kw):
    d = ep.dims
    return show.sheet_layout(d["H"], d["W"], n_frames + 2, **kw)


def _tile(img, lay, i):
    y, x = lay.tile_origin(i)
    return img[y:y + lay.tile_h, x:x + lay.tile_w]


def _with(ep, **arrays) -> Episode:
    """A copy of ``ep`` in memory with some arrays replaced."""
    return Episode.from_arrays(dict(ep.meta), **{**ep.arrays(), **arrays})


# ---------------------------------------------------------------------------- projection

def test_projection_of_frame_zero_lands_on_track_uv(ep):
    uv, z = show.project(ep.tracks[0], ep.K, ep.cam_to_world[0])
    assert uv.shape == (ep.dims["N"], 2) and z.shape == (ep.dims["N"],)
    assert (z > 0).all()
    np.testing.assert_allclose(uv, ep.track_uv, atol=0.01, rtol=0)


def test_projection_hand_case():
    K = np.array([[100.0, 0, 30], [0, 100.0, 20], [0, 0, 1]])
    c2w = look_at(eye=[0.0, -2.0, 1.0], target=[0.0, 0.0, 1.0])  # looks along +y
    # 2 m ahead, 0.1 m right (+x), 0.2 m up (+z): v goes up, i.e. smaller
    uv, z = show.project(np.array([[0.1, 0.0, 1.2], [0.0, 0.0, 1.0]]), K, c2w)
    np.testing.assert_allclose(z, [2.0, 2.0])
    np.testing.assert_allclose(uv, [[30 + 100 * 0.1 / 2, 20 - 100 * 0.2 / 2], [30, 20]])


# ---------------------------------------------------------------------------- layout

@pytest.mark.parametrize("frames, shown", [(None, 6), (3, 3), ([0, 5], 2), (1, 1)])
def test_sheet_shape_follows_frames_and_layout(ep, frames, shown):
    img = show.contact_sheet(ep, frames=frames)
    lay = _layout(ep, shown)
    assert img.dtype == np.uint8 and img.shape == lay.shape
    assert lay.scale == 4 and (lay.tile_h, lay.tile_w) == (48 * 4, 64 * 4)
    assert lay.rows * lay.columns >= shown + 2 > (lay.rows - 1) * lay.columns
    # the last two cells are frame 0's depth and instance panels
    near, far = show.depth_range(ep.depth[0], ep.instance[0])
    depth = np.kron(show.depth_colors(ep.depth[0], near, far), np.ones((4, 4, 1), np.uint8))
    # the shared palette, background black
    inst = np.kron(instance_colors(ep.instance[0], background=0), np.ones((4, 4, 1), np.uint8))
    np.testing.assert_array_equal(_tile(img, lay, shown), depth)
    np.testing.assert_array_equal(_tile(img, lay, shown + 1), inst)


def test_columns_and_scale_options(ep):
    img = show.contact_sheet(ep, frames=2, columns=1, scale=2)
    lay = _layout(ep, 2, columns=1, scale=2)
    assert img.shape == lay.shape and lay.rows == 4 and lay.tile_w == 128
    assert lay.shape[1] == 128 + 2 * 6
    assert show.sheet_layout(480, 640, 12).scale == 1
    assert show.sheet_layout(480, 640, 12).columns == 4
    assert show.sheet_layout(48, 64, 8).columns == 4


def test_frame_selection():
    np.testing.assert_array_equal(show.select_frames(10, 4), [0, 3, 6, 9])
    np.testing.assert_array_equal(show.select_frames(3, 5), [0, 1, 2])
    np.testing.assert_array_equal(show.select_frames(4, None), [0, 1, 2, 3])
    with pytest.raises(ValueError):
        show.select_frames(4, 0)
    with pytest.raises(ValueError):
        show.select_frames(4, [1, 4])
    sel = show.select_tracks(1000, 300, seed=1)
    assert sel.shape == (300,) and np.all(np.diff(sel) > 0)
    np.testing.assert_array_equal(sel, show.select_tracks(1000, 300, seed=1))
    np.testing.assert_array_equal(show.select_tracks(5, 300), np.arange(5))


# ---------------------------------------------------------------------------- drawing

def _scaled_uv(ep, points, scale):
    """Projections (T, ..., 2) of world points (T, ..., 3) in the upscaled image [px]."""
    uv = np.stack([show.project(points[t], ep.K, ep.cam_to_world[t])[0]
                   for t in range(ep.dims["T"])])
    return (uv + 0.5) * scale - 0.5


def _dist_to_polyline(p, line):
    """Distance of point p (2,) to the polyline line (M, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    s = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
    return float(np.linalg.norm(a + s[:, None] * ab - p, axis=-1).min())


def _isolated_track_seed(ep, scale, clearance=14.0):
    """A seed whose single selected track is visible at every frame and far from
    every conditioning track, so nothing is drawn over it."""
    cond = _scaled_uv(ep, ep.cond_tracks, scale)  # (T, Na, 2)
    N = ep.dims["N"]
    for seed in range(300):
        (i,) = show.select_tracks(N, 1, seed)
        if not ep.visible[:, i].all():
            continue
        pts = _scaled_uv(ep, ep.tracks[:, i], scale)  # (T, 2)
        if all(_dist_to_polyline(p, cond[:, a]) > clearance
               for p in pts for a in range(cond.shape[1])):
            return seed, i, pts
    pytest.skip("no isolated track in this episode")


@pytest.mark.parametrize("color_by", ["time", "displacement"])
def test_drawn_track_has_the_track_color(ep, color_by):
    lay = _layout(ep, ep.dims["T"])
    seed, i, pts = _isolated_track_seed(ep, lay.scale)
    one = show.contact_sheet(ep, max_tracks=1, seed=seed, color_by=color_by)
    none = show.contact_sheet(ep, max_tracks=0, color_by=color_by)
    colors, _ = show.track_colors(ep.tracks[:, [i]], color_by)  # (T, 1, 3)
    px = np.round(pts).astype(int)  # (T, 2) as (u, v)
    for t in range(ep.dims["T"]):
        a, b = _tile(one, lay, t), _tile(none, lay, t)
        # the dot at frame t has the track's color at frame t
        np.testing.assert_array_equal(a[px[t, 1], px[t, 0]], colors[t, 0])
        # the trail passes every earlier position: those pixels changed
        for k in range(t + 1):
            assert (a[px[k, 1], px[k, 0]] != b[px[k, 1], px[k, 0]]).any(), (t, k)
        # nothing else changed far from the track
        far = np.ones(a.shape[:2], bool)
        for k in range(t + 1):
            u, v = px[k]
            far[max(v - 6, 0):v + 7, max(u - 6, 0):u + 7] = False
        if t > 0:
            far &= _far_from_polyline_mask(a.shape[:2], pts[:t + 1], 3.0)
        np.testing.assert_array_equal(a[far], b[far])


def _far_from_polyline_mask(shape, line, r):
    mask = np.zeros(shape, np.uint8)
    cv2.polylines(mask, [np.round(line).astype(np.int32)], False, 1, int(2 * r + 1))
    return mask == 0


def test_time_colors_run_along_the_colormap(ep):
    colors, max_disp = show.track_colors(ep.tracks[:, :5], "time")
    assert colors.shape == (ep.dims["T"], 5, 3) and max_disp == 0.0
    assert (colors[0] == colors[0, 0]).all() and not np.array_equal(colors[0], colors[-1])
    colors, max_disp = show.track_colors(ep.tracks[:, :5], "displacement")
    disp = np.linalg.norm(ep.tracks[:, :5] - ep.tracks[:1, :5], axis=-1)
    assert max_disp == pytest.approx(disp.max())
    np.testing.assert_array_equal(colors[0], np.broadcast_to(colors[0, 0], (5, 3)))  # zero
    with pytest.raises(ValueError, match="color_by"):
        show.contact_sheet(ep, color_by="speed")


def _highlight_pixels(img):
    return int((img == np.array(HIGHLIGHT, np.uint8)).all(axis=-1).sum())


def test_conditioning_tracks_are_highlighted(ep):
    T = ep.dims["T"]
    lay = _layout(ep, T)
    img = show.contact_sheet(ep, max_tracks=0)
    assert _highlight_pixels(ep.rgb) == 0  # the raw frames do not hold the color
    cond = _scaled_uv(ep, ep.cond_tracks, lay.scale)  # (T, Na, 2)
    seen = ep.visible[:, ep.cond_idx[ep.cond_idx >= 0]].any(axis=1)  # (T,) a marker is filled
    assert seen.any()
    for t in range(T):
        tile = _tile(img, lay, t)
        if seen[t]:  # an occluded conditioning point is drawn as a thin, blended ring only
            assert _highlight_pixels(tile) > 0
        for a in range(ep.dims["Na"]):  # the marker at frame t
            if ep.visible[t, ep.cond_idx[a]]:
                u, v = np.round(cond[t, a]).astype(int)
                if 0 <= u < lay.tile_w and 0 <= v < lay.tile_h:
                    np.testing.assert_array_equal(tile[v, u], HIGHLIGHT)
    # trails get longer: more highlight in the last frame than in the first
    assert _highlight_pixels(_tile(img, lay, T - 1)) > _highlight_pixels(_tile(img, lay, 0))


def test_actuator_paths_are_highlighted(ep):
    Na = ep.dims["Na"]
    act = _with(ep, cond_idx=np.full(Na, -1, np.int32))
    lay = _layout(act, ep.dims["T"])
    img = show.contact_sheet(act, max_tracks=0)
    cond = _scaled_uv(ep, ep.cond_tracks, lay.scale)
    for t in range(ep.dims["T"]):
        tile = _tile(img, lay, t)
        for a in range(Na):  # actuator paths have no visibility: always a filled diamond
            u, v = np.round(cond[t, a]).astype(int)
            if 0 <= u < lay.tile_w and 0 <= v < lay.tile_h:
                np.testing.assert_array_equal(tile[v, u], HIGHLIGHT)


def test_occluded_tracks_are_dimmed(ep):
    occ = _with(ep, visible=np.zeros_like(ep.visible))
    T = ep.dims["T"]
    lay = _layout(ep, T)
    seed, i, pts = _isolated_track_seed(ep, lay.scale)
    one = show.contact_sheet(occ, max_tracks=1, seed=seed)
    none = show.contact_sheet(occ, max_tracks=0)
    colors, _ = show.track_colors(ep.tracks[:, [i]], "time")
    px = np.round(pts).astype(int)
    a, b = _tile(one, lay, T - 1), _tile(none, lay, T - 1)
    changed = [(a[v, u] != b[v, u]).any() for u, v in px]
    assert all(changed)  # the trail is drawn, dimmed ...
    assert not (a[px[-1, 1], px[-1, 0]] == colors[-1, 0]).all()  # ... with no solid dot
    cond = _scaled_uv(ep, ep.cond_tracks, lay.scale)
    for t in range(T):  # occluded conditioning points get an open ring, not a disc
        for u, v in np.round(cond[t]).astype(int):
            if 0 <= u < lay.tile_w and 0 <= v < lay.tile_h:
                assert not (_tile(none, lay, t)[v, u] == HIGHLIGHT).all()


def test_depth_range_spans_the_foreground_not_the_room():
    rng = np.random.default_rng(0)
    depth = np.zeros((40, 60), np.float32)
    instance = np.zeros((40, 60), np.uint16)
    depth[:20] = rng.uniform(6.0, 9.0, size=(20, 60))  # far walls (background)
    depth[20:] = np.linspace(1.5, 6.0, 20)[:, None]  # the floor, near to far
    depth[10:30, 20:40] = obj = rng.uniform(2.0, 2.6, size=(20, 20))  # an object
    instance[10:30, 20:40] = 2
    depth[35, 5:10] = 0.0  # no surface
    near, far = show.depth_range(depth, instance, margin=(0, 0))
    assert (near, far) == pytest.approx(tuple(np.percentile(obj, show.DEPTH_PERCENTILES)))
    assert 2.0 <= near < far <= 2.6
    # the default margins: 5 % of the span nearer, 25 % farther
    lo, hi = show.depth_range(depth, instance)
    assert (lo, hi) == pytest.approx((near - 0.05 * (far - near), far + 0.25 * (far - near)))
    assert 1.9 < lo < hi < 2.8
    everything = show.depth_range(depth)  # without the mask: the walls stretch the map
    assert everything[0] < 2.0 and everything[1] > 8.0
    # no foreground pixel: every valid depth counts
    assert show.depth_range(depth, np.zeros_like(instance)) == everything
    assert show.depth_range(np.zeros((3, 3)), np.ones((3, 3), np.uint16)) == (0.0, 1.0)
    assert show.depth_range(depth, instance, percentiles=(0, 100), margin=(0, 0)) == pytest.approx(
        (float(obj.min()), float(obj.max())))
    with pytest.raises(ValueError, match="instance shape"):
        show.depth_range(depth, instance[:, :10])
    with pytest.raises(ValueError, match="percentiles"):
        show.depth_range(depth, instance, percentiles=(50, 10))
    with pytest.raises(ValueError, match="margins"):
        show.depth_range(depth, instance, margin=(-0.1, 0))


def test_trail_count_follows_max_tracks(ep):
    T = ep.dims["T"]
    lay = _layout(ep, T)
    none = _tile(show.contact_sheet(ep, max_tracks=0), lay, T - 1)

    def changed(k):
        return int((_tile(show.contact_sheet(ep, max_tracks=k), lay, T - 1) != none)
                   .any(axis=-1).sum())

    counts = [changed(k) for k in (1, 8, 40)]
    assert 0 < counts[0] < counts[1] < counts[2]
    assert ep.dims["N"] > show.DEFAULT_MAX_TRACKS  # so that the default subsamples
    np.testing.assert_array_equal(show.contact_sheet(ep),
                                  show.contact_sheet(ep, max_tracks=show.DEFAULT_MAX_TRACKS))
    assert not np.array_equal(show.contact_sheet(ep),
                              show.contact_sheet(ep, max_tracks=ep.dims["N"]))
    from pz_dataset.cli import build_parser

    args = build_parser(["show"]).parse_args(["show", "D", "--out", "x.png"])
    assert args.max_tracks == show.DEFAULT_MAX_TRACKS  # the command's default is the same


def test_trails_are_blended_over_the_frame(ep):
    # the motion exaggerated five times, so that the trail segments are long
    ep = _with(ep, tracks=(ep.tracks[:1] + 5.0 * (ep.tracks - ep.tracks[:1]))
               .astype(np.float32))
    lay = _layout(ep, ep.dims["T"])
    seed, i, pts = _isolated_track_seed(ep, lay.scale)
    T = ep.dims["T"]
    one = _tile(show.contact_sheet(ep, max_tracks=1, seed=seed), lay, T - 1).astype(int)
    none = _tile(show.contact_sheet(ep, max_tracks=0), lay, T - 1).astype(int)
    colors, _ = show.track_colors(ep.tracks[:, [i]], "time")
    checked = 0
    for k in range(T - 1):  # the middle of each segment, away from the dots
        a, b = pts[k], pts[k + 1]
        if np.linalg.norm(b - a) < 8:
            continue
        u, v = np.round((a + b) / 2).astype(int)
        c = colors[k + 1, 0].astype(int)
        under = none[v, u]
        if np.abs(c - under).max() < 40:
            continue
        got = one[v, u]
        # between the frame and the track color, and never the opaque track color
        assert np.all(got >= np.minimum(c, under) - 1) and np.all(got <= np.maximum(c, under) + 1)
        assert np.abs(got - c).max() >= 0.3 * np.abs(c - under).max() - 1
        checked += 1
    if not checked:
        pytest.skip("no long trail segment over a contrasting background")


def test_depth_panel_is_monotonic_with_depth(ep):
    ramp = np.linspace(0.5, 3.0, 64, dtype=np.float32)[None].repeat(2, axis=0)
    ramp[1, 10] = 0.0  # no surface
    rgb = show.depth_colors(ramp, 0.5, 3.0)
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_INFERNO)
    lut = lut[:, 0, ::-1].astype(int)
    idx = np.abs(rgb[0][:, None].astype(int) - lut[None]).sum(-1).argmin(-1)
    assert idx[0] == 255 and idx[-1] == 0  # near -> bright end, far -> dark end
    assert np.all(np.diff(idx) <= 0)
    np.testing.assert_array_equal(rgb[1, 10], NO_DEPTH)
    # on the sheet: the nearest and the farthest pixel of frame 0
    shown = 2
    img = show.contact_sheet(ep, frames=shown)
    lay = _layout(ep, shown)
    tile = _tile(img, lay, shown)
    d = np.where(ep.depth[0] > 0, ep.depth[0], np.nan)
    for pick, end in ((np.nanargmin, 255), (np.nanargmax, 0)):
        v, u = np.unravel_index(pick(d), d.shape)
        np.testing.assert_array_equal(tile[v * lay.scale, u * lay.scale], lut[end])
    if (ep.depth[0] == 0).any():
        v, u = np.argwhere(ep.depth[0] == 0)[0]
        np.testing.assert_array_equal(tile[v * lay.scale, u * lay.scale], NO_DEPTH)


# ---------------------------------------------------------------------------- files

def test_video_has_one_frame_per_episode_frame(ep, tmp_path):
    out = show.write_video(ep, tmp_path / "v.mp4")
    d = ep.dims
    lay = show.sheet_layout(d["H"], d["W"], 3, columns=3)
    h, w = lay.shape[0] + lay.shape[0] % 2, lay.shape[1] + lay.shape[1] % 2
    cap = cv2.VideoCapture(str(out))
    assert cap.isOpened()
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(ep.meta["fps"])
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    assert len(frames) == d["T"]
    assert {f.shape for f in frames} == {(h, w, 3)}
    # the frames are what video_frames yields (up to the lossy codec)
    first = next(show.video_frames(ep))[..., ::-1].astype(int)
    assert np.abs(frames[0].astype(int) - first).mean() < 8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]
    show.write_video(ep, tmp_path / "v5.mp4", fps=5)
    assert cv2.VideoCapture(str(tmp_path / "v5.mp4")).get(cv2.CAP_PROP_FPS) == pytest.approx(5)


def test_same_inputs_give_identical_png_bytes(ep, tmp_path):
    a = show.write_sheet(ep, tmp_path / "a.png", color_by="displacement", frames=3)
    b = show.write_sheet(ep, tmp_path / "b.png", color_by="displacement", frames=3)
    assert a.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert a.read_bytes() == b.read_bytes()
    c = show.write_sheet(ep, tmp_path / "c.png", color_by="displacement", frames=3,
                         max_tracks=20, seed=1)
    assert c.read_bytes() != a.read_bytes()
    decoded = cv2.imread(str(a))[..., ::-1]
    np.testing.assert_array_equal(decoded, show.contact_sheet(ep, color_by="displacement",
                                                              frames=3))


def test_atomic_write_leaves_no_temporary_files(ep, tmp_path, monkeypatch):
    out = tmp_path / "sub" / "s.png"
    show.write_sheet(ep, out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["s.png"]
    before = out.read_bytes()

    def broken(*args, **kw):  # fails after the first frame has been written
        yield from [next(iter(real(*args, **kw)))]
        raise RuntimeError("boom")

    real = show.video_frames
    monkeypatch.setattr(show, "video_frames", broken)
    video = out.parent / "v.mp4"
    video.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="boom"):
        show.write_video(ep, video)
    assert video.read_bytes() == b"old"
    monkeypatch.setattr(show, "contact_sheet", lambda *a, **k: np.zeros((4, 4, 3), np.uint8))
    monkeypatch.setattr(show.os, "replace", _raise_oserror)
    with pytest.raises(OSError):
        show.write_sheet(ep, out)
    assert out.read_bytes() == before
    assert sorted(p.name for p in out.parent.iterdir()) == ["s.png", "v.mp4"]


def _raise_oserror(*args):
    raise OSError("disk full")


def test_cli_show(dataset_dir, tmp_path, capsys):
    png, mp4 = tmp_path / "s.png", tmp_path / "s.mp4"
    ds = pz_dataset.open(dataset_dir)
    rc = main(["show", str(dataset_dir), "--episode", ds.episode_ids[2], "--out", str(png),
               "--video", str(mp4), "--frames", "3", "--max-tracks", "50",
               "--color-by", "displacement", "--video-fps", "4"])
    assert rc == 0
    assert capsys.readouterr().out.split() == [str(png), str(mp4)]
    expected = show.contact_sheet(ds[2], frames=3, max_tracks=50, color_by="displacement")
    np.testing.assert_array_equal(cv2.imread(str(png))[..., ::-1], expected)
    assert cv2.VideoCapture(str(mp4)).get(cv2.CAP_PROP_FRAME_COUNT) == ds[2].dims["T"]
    rc = main(["show", str(dataset_dir), "--index", "1", "--out", str(tmp_path / "i.png")])
    assert rc == 0 and (tmp_path / "i.png").is_file()
    assert main(["show", str(dataset_dir), "--out", str(tmp_path / "f.png")]) == 0
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "f.png"))[..., ::-1],
                                  show.contact_sheet(ds[0]))


@pytest.mark.parametrize("args, message", [
    (["--episode", "nope"], "no episode 'nope'"),
    (["--index", "99"], "out of range"),
])
def test_cli_unknown_episode_is_exit_code_2(dataset_dir, tmp_path, caplog, args, message):
    out = tmp_path / "x.png"
    with caplog.at_level(logging.ERROR, logger="pz"):
        rc = main(["show", str(dataset_dir), *args, "--out", str(out)])
    assert rc == 2 and message in caplog.text
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_needs_an_output(dataset_dir, caplog):
    with caplog.at_level(logging.ERROR, logger="pz"):
        assert main(["show", str(dataset_dir)]) == 2
    assert "--out" in caplog.text
