"""USD export (``pz export usd``): the stage read back with pxr."""

from __future__ import annotations

import logging

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom  # noqa: E402

import pz_dataset  # noqa: E402
from pz_dataset import cli  # noqa: E402
from pz_dataset.episode import Episode, canonical_json  # noqa: E402
from pz_dataset.export import usd  # noqa: E402
from pz_dataset.geometry import project, quat_to_matrix  # noqa: E402
from pz_dataset.io.layout import TMP_PREFIX  # noqa: E402
from pz_dataset.palette import instance_colors  # noqa: E402


@pytest.fixture(scope="module")
def ds(dataset_dir):
    return pz_dataset.open(dataset_dir)


@pytest.fixture(scope="module")
def ep(ds):
    return ds[0]


@pytest.fixture(scope="module")
def usda_stage(ep, tmp_path_factory):
    path = usd.export_usd(ep, tmp_path_factory.mktemp("usd") / "ep.usda")
    return Usd.Stage.Open(str(path))


def _arr(value) -> np.ndarray:
    return np.asarray(value)


def _moving_episode(ep: Episode, num_actuators: int = 2) -> Episode:
    """``ep`` with a camera that slides for t > 0 and ``num_actuators`` spinning actuators."""
    arrays = ep.arrays()
    T = arrays["tracks"].shape[0]
    c2w = arrays["cam_to_world"].copy()
    c2w[:, :3, 3] += np.arange(T)[:, None] * np.array([0.02, -0.01, 0.005], np.float32)
    rng = np.random.default_rng(7)
    act = np.zeros((T, num_actuators, 8), np.float32)
    act[..., :3] = rng.uniform(-0.3, 0.3, (T, num_actuators, 3))
    q = rng.standard_normal((T, num_actuators, 4))
    act[..., 3:7] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    act[..., 7] = np.linspace(0, 1, T)[:, None]
    arrays.update(cam_to_world=c2w, actuators=act)
    return Episode.from_arrays(ep.meta, **arrays)


def _project_usd(stage: Usd.Stage, points: np.ndarray, time: float) -> np.ndarray:
    """Pixel (u, v) of world points (M, 3) through /World/Camera's Gf frustum at ``time``."""
    fields = stage.GetRootLayer().customLayerData["pz"]
    W, H = fields["W"], fields["H"]
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera")).GetCamera(Usd.TimeCode(time))
    frustum = cam.frustum
    m = frustum.ComputeViewMatrix() * frustum.ComputeProjectionMatrix()
    ndc = np.array([m.Transform(Gf.Vec3d(*p)) for p in points.astype(np.float64).tolist()])
    u = -0.5 + 0.5 * (ndc[:, 0] + 1.0) * W   # NDC x right, image covers [-0.5, W - 0.5)
    v = -0.5 + 0.5 * (1.0 - ndc[:, 1]) * H   # NDC y up, image v down
    return np.stack([u, v], axis=1)


def test_prims_and_stage_metadata(usda_stage, ep):
    stage, d = usda_stage, ep.dims
    types = {str(p.GetPath()): p.GetTypeName() for p in stage.Traverse()}
    assert types == {"/World": "Xform", "/World/Points": "Points",
                     "/World/ConditioningTracks": "BasisCurves",
                     "/World/ConditioningPoints": "Points", "/World/Camera": "Camera"}
    assert d["G"] == 0 and not stage.GetPrimAtPath("/World/Actuators")
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == d["T"] - 1
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == ep.meta["fps"]
    facts = stage.GetRootLayer().customLayerData["pz"]
    for key in ("episode_id", "category", "subtype", "split", "fps", "seed"):
        assert facts[key] == ep.meta[key], key
    assert facts["toolkit_version"] == pz_dataset.__version__
    assert facts["format_version"] == pz_dataset.FORMAT_VERSION
    assert {k: facts[k] for k in d} == d
    assert facts["meta_json"] == canonical_json(ep.meta)
    assert stage.GetPrimAtPath("/World").GetCustomDataByKey("pz")["episode_id"] == ep.episode_id


def test_points_per_frame(usda_stage, ep):
    T, N = ep.dims["T"], ep.dims["N"]
    points = UsdGeom.Points(usda_stage.GetPrimAtPath("/World/Points"))
    attr = points.GetPointsAttr()
    assert attr.GetTimeSamples() == list(range(T))
    for t in range(T):
        got = _arr(attr.Get(t))
        assert got.dtype == np.float32 and np.array_equal(got, ep.tracks[t])
        lo, hi = _arr(points.GetExtentAttr().Get(t))
        assert np.all(lo <= got.min(0)) and np.all(hi >= got.max(0))
    primvars = UsdGeom.PrimvarsAPI(points)
    vis = primvars.GetPrimvar("visible")
    assert vis.GetInterpolation() == UsdGeom.Tokens.vertex
    assert vis.GetAttr().GetTimeSamples() == list(range(T))
    for t in range(T):
        assert np.array_equal(_arr(vis.Get(t)), ep.visible[t])
    assert np.array_equal(_arr(primvars.GetPrimvar("point_instance").Get()), ep.point_instance)
    assert np.array_equal(_arr(primvars.GetPrimvar("point_part").Get()), ep.point_part)
    color = points.GetDisplayColorPrimvar()
    assert color.GetInterpolation() == UsdGeom.Tokens.vertex
    assert _arr(color.Get()).shape == (N, 3)
    assert np.array_equal(_arr(points.GetIdsAttr().Get()), np.arange(N))
    widths = _arr(points.GetWidthsAttr().Get())
    assert points.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert widths.shape == (1,) and widths[0] == pytest.approx(
        usd.point_spacing(ep.track_uv, ep.tracks[0], ep.dims["H"], ep.dims["W"]), rel=1e-6)
    assert 1e-4 < widths[0] < 0.05  # a few mm to cm for the small test scenes


def test_conditioning_tracks(usda_stage, ep):
    T, Na = ep.dims["T"], ep.dims["Na"]
    curves = UsdGeom.BasisCurves(usda_stage.GetPrimAtPath("/World/ConditioningTracks"))
    assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert list(curves.GetCurveVertexCountsAttr().Get()) == [T] * Na
    path = _arr(curves.GetPointsAttr().Get()).reshape(Na, T, 3)
    assert np.array_equal(path, ep.cond_tracks.transpose(1, 0, 2))
    idx = UsdGeom.PrimvarsAPI(curves).GetPrimvar("cond_idx")
    assert idx.GetInterpolation() == UsdGeom.Tokens.uniform
    assert np.array_equal(_arr(idx.Get()), ep.cond_idx)
    marks = UsdGeom.Points(usda_stage.GetPrimAtPath("/World/ConditioningPoints"))
    assert marks.GetPointsAttr().GetTimeSamples() == list(range(T))
    assert np.array_equal(_arr(marks.GetPointsAttr().Get(T - 1)), ep.cond_tracks[-1])


def test_camera_intrinsics_reproduce_K(ds):
    for ep in ds:  # six cameras with different fov and principal points
        stage = usd.build_stage(ep)
        cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
        W, H = ep.dims["W"], ep.dims["H"]
        f = cam.GetFocalLengthAttr().Get()
        ha, va = cam.GetHorizontalApertureAttr().Get(), cam.GetVerticalApertureAttr().Get()
        ho = cam.GetHorizontalApertureOffsetAttr().Get()
        vo = cam.GetVerticalApertureOffsetAttr().Get()
        fx, fy = W * f / ha, H * f / va
        cx = (W - 1) / 2 - W * ho / ha
        cy = (H - 1) / 2 + H * vo / va
        K = ep.K.astype(np.float64)
        np.testing.assert_allclose([fx, fy, cx, cy], [K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
                                   rtol=1e-4)
        assert ha == pytest.approx(usd.FILMBACK_WIDTH)
        assert tuple(cam.GetPrim().GetAttribute("pz:resolution").Get()) == (W, H)
        near, far = cam.GetClippingRangeAttr().Get()
        assert near <= 0.05 and far >= 10
        assert cam.GetProjectionAttr().Get() == UsdGeom.Tokens.perspective
        # static camera: one default value, no time samples
        assert not cam.TransformMightBeTimeVarying()


def test_frame0_projection_lands_on_track_uv(ds):
    for ep in ds:
        uv = _project_usd(usd.build_stage(ep), ep.tracks[0], 0)
        np.testing.assert_allclose(uv, ep.track_uv, atol=2e-3)


def test_moving_camera_and_actuators(ep):
    moving = _moving_episode(ep)
    T = moving.dims["T"]
    stage = usd.build_stage(moving)
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    assert cam.TransformMightBeTimeVarying()
    (op,) = cam.GetOrderedXformOps()
    assert op.GetTimeSamples() == list(range(T))
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    for t in range(T):
        m = np.array(cam.ComputeLocalToWorldTransform(t))
        np.testing.assert_allclose(m, (moving.cam_to_world[t] @ flip).T, atol=1e-6)
        uv_usd = _project_usd(stage, moving.tracks[t], t)
        uv_ref, _ = project(moving.tracks[t], moving.K, moving.cam_to_world[t])
        np.testing.assert_allclose(uv_usd, uv_ref, atol=2e-3)
    np.testing.assert_allclose(_project_usd(stage, moving.tracks[0], 0), moving.track_uv,
                               atol=2e-3)

    act = moving.actuators
    for g in range(act.shape[1]):
        prim = stage.GetPrimAtPath(f"/World/Actuators/Actuator_{g}")
        assert prim.GetTypeName() == "Xform"
        assert stage.GetPrimAtPath(f"/World/Actuators/Actuator_{g}/Body").GetTypeName() == "Cube"
        xf = UsdGeom.Xformable(prim)
        for op in xf.GetOrderedXformOps():
            assert op.GetTimeSamples() == list(range(T))
        closure = prim.GetAttribute("pz:closure")
        for t in range(T):
            m = np.array(xf.ComputeLocalToWorldTransform(t))
            np.testing.assert_allclose(m[3, :3], act[t, g, :3], atol=1e-6)
            np.testing.assert_allclose(m[:3, :3].T, quat_to_matrix(act[t, g, 3:7]), atol=1e-5)
            assert closure.Get(t) == pytest.approx(act[t, g, 7])


@pytest.mark.parametrize("suffix, magic", [(".usdc", b"PXR-USDC"), (".usd", b"PXR-USDC"),
                                           (".usdz", b"PK\x03\x04")])
def test_binary_round_trip(ep, tmp_path, suffix, magic):
    path = usd.export_usd(ep, tmp_path / f"ep{suffix}")
    assert path == tmp_path / f"ep{suffix}" and path.read_bytes()[:len(magic)] == magic
    stage = Usd.Stage.Open(str(path))
    attr = UsdGeom.Points(stage.GetPrimAtPath("/World/Points")).GetPointsAttr()
    assert attr.GetTimeSamples() == list(range(ep.dims["T"]))
    for t in range(ep.dims["T"]):
        assert np.array_equal(_arr(attr.Get(t)), ep.tracks[t])
    assert stage.GetRootLayer().customLayerData["pz"]["episode_id"] == ep.episode_id
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_usda_is_deterministic(ep, tmp_path):
    a = usd.export_usd(ep, tmp_path / "a" / "ep.usda")
    b = usd.export_usd(ep, tmp_path / "b" / "ep.usda")
    assert a.read_bytes() == b.read_bytes()


def test_atomic_replace_and_failure_keeps_old_file(ep, tmp_path, monkeypatch):
    out = tmp_path / "ep.usdz"
    out.write_bytes(b"old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(usd, "_write_usdz", boom)
    with pytest.raises(OSError, match="disk full"):
        usd.export_usd(ep, out)
    assert out.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(TMP_PREFIX)]
    monkeypatch.undo()
    usd.export_usd(ep, out)
    assert out.read_bytes()[:2] == b"PK"
    assert [p.name for p in tmp_path.iterdir()] == ["ep.usdz"]


def test_color_by(ep):
    N = ep.dims["N"]

    def colors(**kw):
        stage = usd.build_stage(ep, **kw)
        pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Points"))
        return _arr(pts.GetDisplayColorPrimvar().Get())

    inst = colors(color_by="instance")
    for k in np.unique(ep.point_instance):
        assert len(np.unique(inst[ep.point_instance == k], axis=0)) == 1
    assert len(np.unique(inst, axis=0)) == len(np.unique(ep.point_instance))
    srgb = instance_colors(ep.point_instance) / 255.0  # the shared palette, linearized
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(inst, linear, rtol=1e-6)

    disp = colors(color_by=usd.ColorBy.DISPLACEMENT)
    moved = np.linalg.norm(ep.tracks - ep.tracks[:1], axis=2).max(axis=0)
    ramp = usd._srgb_to_linear(usd._RAMP_SRGB)
    np.testing.assert_allclose(disp[np.argmax(moved)], ramp[-1], atol=1e-6)
    assert disp.shape == (N, 3) and len(np.unique(disp, axis=0)) > 1

    rgb = colors(color_by="rgb")
    u, v = np.rint(ep.track_uv).astype(int).T
    np.testing.assert_allclose(rgb, usd._srgb_to_linear(ep.rgb[0][v, u] / 255.0), atol=1e-6)

    with pytest.raises(usd.UsdExportError, match="color_by"):
        usd.build_stage(ep, color_by="depth")


def test_point_width_option_and_spacing(ep):
    stage = usd.build_stage(ep, point_width=0.02)
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Points"))
    assert _arr(pts.GetWidthsAttr().Get())[0] == pytest.approx(0.02)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(usd.UsdExportError, match="point_width"):
            usd.build_stage(ep, point_width=bad)
    # a 3 x 4 pixel patch of a plane 2 cm apart, plus an isolated pixel (no neighbour)
    jj, ii = np.meshgrid(np.arange(4), np.arange(3))
    uv = np.stack([jj.ravel(), ii.ravel()], 1).astype(np.float32)
    pts3 = np.stack([0.02 * jj.ravel(), 0.02 * ii.ravel(), np.ones(12)], 1)
    uv = np.vstack([uv, [[7, 5]]])
    pts3 = np.vstack([pts3, [[5.0, 5.0, 5.0]]])
    assert usd.point_spacing(uv, pts3, 6, 8) == pytest.approx(0.02)
    assert usd.point_spacing(uv[-1:], pts3[-1:], 6, 8) == usd.FALLBACK_WIDTH_M


def test_unknown_extension(ep, tmp_path):
    with pytest.raises(usd.UsdExportError, match="unknown USD extension"):
        usd.export_usd(ep, tmp_path / "ep.obj")
    assert not list(tmp_path.iterdir())


def test_cli_export(ds, dataset_dir, tmp_path, capsys):
    eid = ds.episode_ids[1]
    out = tmp_path / "sub" / "ep.usda"
    rc = cli.main(["export", "usd", str(dataset_dir), "--episode", eid, "--out", str(out),
                   "--color-by", "displacement", "--point-width", "0.01"])
    assert rc == 0 and out.is_file()
    assert capsys.readouterr().out.strip() == str(out)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetRootLayer().customLayerData["pz"]["episode_id"] == eid
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/Points"))
    assert _arr(pts.GetWidthsAttr().Get())[0] == pytest.approx(0.01)


@pytest.mark.parametrize("args, message", [
    (["--episode", "no-such-episode", "--out", "x.usda"], "no episode 'no-such-episode'"),
    (["--episode", "{eid}", "--out", "x.obj"], "unknown USD extension"),
    (["--episode", "{eid}", "--out", "x.usda", "--point-width", "-1"], "point_width"),
])
def test_cli_errors(ds, dataset_dir, tmp_path, caplog, args, message):
    args = [a.format(eid=ds.episode_ids[0]) for a in args]
    args[args.index("--out") + 1] = str(tmp_path / args[args.index("--out") + 1])
    with caplog.at_level(logging.ERROR, logger="pz"):
        rc = cli.main(["export", "usd", str(dataset_dir), *args])
    assert rc == 2
    assert message in caplog.text
    assert not list(tmp_path.iterdir())


def test_cli_color_choices_match_api(dataset_dir, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["export", "usd", str(dataset_dir), "--episode", "x", "--out", "x.usda",
                  "--color-by", "depth"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["export"]
    usd_parser = next(a for a in sub._actions if a.dest == "format").choices["usd"]
    color = next(a for a in usd_parser._actions if a.dest == "color_by")
    assert tuple(color.choices) == tuple(c.value for c in usd.ColorBy)
