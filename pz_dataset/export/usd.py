"""One episode as a USD stage (``pz export usd``), written with usd-core (``pxr``).

Stage layout (meters, z up, time code ``t`` = frame ``t``, ``T`` time codes)::

    /World                      Xform, the default prim; customData["pz"] = episode facts
      Points                    Points: tracks[t] at time code t, constant width,
                                displayColor (vertex), ids 0..N-1, primvars
                                visible (bool, vertex, per frame), point_instance,
                                point_part (int, vertex), displacement (float, vertex, m)
      ConditioningTracks        BasisCurves (linear): one curve of T vertices per
                                conditioning track; primvar cond_idx (int, uniform)
      ConditioningPoints        Points: cond_tracks[t] at time code t
      Actuators                 Xform, only when G > 0
        Actuator_<g>            Xform: translate + orient (quaternion w, x, y, z) per frame,
                                pz:closure (float, per frame)
          Body                  Cube, 3 cm edge
      Camera                    Camera: apertures and focal length from K, pose from
                                cam_to_world (time-sampled only when the camera moves),
                                pz:K (K as stored), pz:resolution (W, H)

No meshes: schema v1 stores the observed surfaces only as tracked points (the
generators' triangle meshes stay inside the ``SceneTrajectory`` and are not written to
episodes), so the stage has no ``Mesh`` prims. When a later schema carries meshes,
they belong under ``/World/Meshes``.

Conventions:

- Stage metadata: ``metersPerUnit = 1``, ``upAxis = Z``, ``startTimeCode = 0``,
  ``endTimeCode = T - 1``, ``timeCodesPerSecond = framesPerSecond = meta["fps"]``;
  ``customLayerData["pz"]`` holds the episode id, category, subtype, split, seed, fps,
  dimensions, format and toolkit versions and the whole meta as canonical JSON.
- USD cameras look down -z with +y up; ``cam_to_world`` uses OpenCV axes (x right,
  y down, z forward), so the camera's local-to-world matrix is
  ``cam_to_world @ diag(1, -1, -1, 1)``, transposed for USD's row vectors.
- Lens and filmback values are in tenths of a scene unit (decimeters here). The
  horizontal aperture is a 36 mm filmback (``0.36``), so the focal length reads as a
  35 mm-equivalent lens; ``focalLength / horizontalAperture = fx / W``,
  ``focalLength / verticalAperture = fy / H``, and the aperture offsets move the
  principal point away from the image center ``((W - 1) / 2, (H - 1) / 2)`` (pixel
  centers at integer coordinates). USD has no skew: a nonzero ``K[0, 1]`` is dropped
  with a warning.
- Colors are linear Rec.709 (USD's default color space); the palettes and the frame-0
  RGB are converted from sRGB.
"""

from __future__ import annotations

import logging
import os
import tempfile
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from pz_dataset.errors import ExportError

try:
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdUtils, Vt
except ImportError as exc:  # usd-core is an optional extra
    raise ImportError(f"USD export needs usd-core ({exc}): pip install "
                      "'pointzero-toolkit[export]'") from exc

from pz_dataset.episode import Episode, canonical_json
from pz_dataset.files import TMP_PREFIX, atomic_path
from pz_dataset.palette import instance_colors
from pz_dataset.schema import FORMAT_VERSION
from pz_dataset.untrusted import path_inside
from pz_dataset.version import __version__

__all__ = [
    "FILMBACK_WIDTH",
    "SUFFIXES",
    "ColorBy",
    "UsdExportError",
    "build_stage",
    "camera_attributes",
    "export_usd",
    "point_spacing",
]

log = logging.getLogger(__name__)

#: Output extensions: text (.usda), binary crate (.usdc, .usd), zip package (.usdz).
SUFFIXES = (".usda", ".usdc", ".usd", ".usdz")

#: Horizontal aperture [tenths of a meter]: a 36 mm filmback.
FILMBACK_WIDTH = 0.36

#: Edge of the cube that stands for an actuator [m].
ACTUATOR_SIZE_M = 0.03

#: Point width used when the spacing cannot be measured (fewer than 2 neighbours) [m].
FALLBACK_WIDTH_M = 0.005

#: Near clipping distance of the camera [m] (USD's fallback, 1 unit, would clip at 1 m).
NEAR_CLIP_M = 0.01

# Displacement ramp, sRGB anchors from no motion (first) to the largest motion (last).
_RAMP_SRGB = np.array([[0.17, 0.19, 0.55], [0.10, 0.58, 0.62], [0.96, 0.84, 0.22],
                       [0.86, 0.20, 0.12]])
_COND_SRGB = (1.0, 0.0, 0.85)
_ACTUATOR_SRGB = (0.15, 0.15, 0.15)


class ColorBy(StrEnum):
    """What ``displayColor`` of ``/World/Points`` shows."""

    INSTANCE = "instance"          # pz_dataset.palette by point_instance
    DISPLACEMENT = "displacement"  # largest distance from the frame-0 position, blue -> red
    RGB = "rgb"                    # the frame-0 pixel color at track_uv


class UsdExportError(ExportError, ValueError):
    """The export was asked for something it cannot do (extension, option)."""


def export_usd(episode: Episode, out: str | os.PathLike[str], *,
               color_by: str | ColorBy = ColorBy.INSTANCE,
               point_width: float | None = None) -> Path:
    """Write one episode as a USD stage, atomically.

    The stage is built in memory, exported to a temporary file in the folder of
    ``out`` with the same extension, then renamed over ``out``; readers see the old
    file or the new one, never half of one.

    Args:
        episode: the episode (arrays are read as needed; ``rgb`` only for
            ``color_by="rgb"``).
        out: a local path ending in ``.usda`` (text), ``.usdc`` or ``.usd`` (binary
            crate) or ``.usdz`` (zip package of a crate file).
        color_by: ``instance``, ``displacement`` or ``rgb`` (see :class:`ColorBy`).
        point_width: diameter of the drawn points [m]; default: the median distance
            between neighbouring points at frame 0 (:func:`point_spacing`).

    Returns:
        The path written.

    Raises:
        UsdExportError: unknown extension, ``color_by`` or a non-positive width.
        InvalidName: ``out`` is a symbolic link (it is never written through).
        OSError: the file cannot be written.
    """
    out = Path(out)
    out = path_inside(out.parent, out.name)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsdExportError(f"{out}: unknown USD extension {out.suffix!r}; use one of "
                             f"{', '.join(SUFFIXES)}")
    stage = build_stage(episode, color_by=color_by, point_width=point_width)
    try:
        with atomic_path(out) as tmp:
            if suffix == ".usdz":
                _write_usdz(stage.GetRootLayer(), out.stem, tmp)
            elif not stage.GetRootLayer().Export(str(tmp)):
                raise OSError(f"cannot write {tmp}")
    except RuntimeError as exc:  # pxr.Tf.ErrorException
        raise OSError(f"cannot write {out}: {exc}") from exc
    d = episode.dims
    log.info("wrote %s: episode %s, %d frames, %d points, %d conditioning tracks, "
             "%d actuators", out, episode.episode_id, d["T"], d["N"], d["Na"], d["G"])
    return out


def build_stage(episode: Episode, *, color_by: str | ColorBy = ColorBy.INSTANCE,
                point_width: float | None = None) -> Usd.Stage:
    """The episode as an in-memory stage (layout in the module docstring).

    Args and errors as in :func:`export_usd`.
    """
    try:
        color_by = ColorBy(color_by)
    except ValueError:
        raise UsdExportError(f"unknown color_by {color_by!r}; use one of "
                             f"{', '.join(c.value for c in ColorBy)}") from None
    if point_width is not None and not (np.isfinite(point_width) and point_width > 0):
        raise UsdExportError(f"point_width must be a positive length in meters, "
                             f"got {point_width}")
    meta = episode.meta
    d = episode.dims
    T, H, W = d["T"], d["H"], d["W"]
    fps = float(meta["fps"])

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(T - 1)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    facts = _episode_facts(episode)
    stage.SetMetadata("comment", f"PointZero episode {episode.episode_id} "
                      f"({meta['category']}/{meta['subtype']}), exported by pz_dataset "
                      f"{__version__}")
    stage.SetMetadata("customLayerData", {"pz": {**facts, "meta_json": canonical_json(meta)}})

    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    world.GetPrim().SetCustomDataByKey("pz", facts)

    tracks = np.asarray(episode.tracks, dtype=np.float32)  # (T, N, 3) m, world
    if point_width is None:
        point_width = point_spacing(episode.track_uv, tracks[0], H, W)
        log.debug("point width %.4g m (median neighbour spacing at frame 0)", point_width)
    _define_points(stage, episode, tracks, float(point_width), color_by)
    _define_conditioning(stage, episode, float(point_width))
    if d["G"] > 0:
        _define_actuators(stage, np.asarray(episode.actuators, dtype=np.float32))
    _define_camera(stage, episode, tracks)
    return stage


def camera_attributes(K: np.ndarray, width: int, height: int) -> dict[str, float]:
    """USD camera lens and filmback values that reproduce a pinhole ``K``.

    Args:
        K: intrinsics [px], shape (3, 3), OpenCV, pixel centers at integer (u, v).
        width: image width W [px].
        height: image height H [px].

    Returns:
        ``focalLength``, ``horizontalAperture``, ``verticalAperture``,
        ``horizontalApertureOffset``, ``verticalApertureOffset`` in tenths of a scene
        unit. With ``f, a_h, a_v, o_h, o_v`` these values:
        ``fx = W f / a_h``, ``fy = H f / a_v``, ``cx = (W - 1) / 2 - W o_h / a_h``,
        ``cy = (H - 1) / 2 + H o_v / a_v`` (USD's window offset points right and up,
        image v points down).
    """
    K = np.asarray(K, dtype=np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    h_ap = FILMBACK_WIDTH
    focal = fx * h_ap / width
    v_ap = focal * height / fy
    return {
        "focalLength": float(focal),
        "horizontalAperture": float(h_ap),
        "verticalAperture": float(v_ap),
        "horizontalApertureOffset": float(((width - 1) / 2.0 - cx) * h_ap / width),
        "verticalApertureOffset": float((cy - (height - 1) / 2.0) * v_ap / height),
    }


def point_spacing(track_uv: np.ndarray, points: np.ndarray, height: int, width: int) -> float:
    """Median distance from each point to its nearest image-grid neighbour [m].

    The tracked points are the foreground pixels of frame 0, so a point's nearest
    neighbours in space are, except at depth edges, its 4-connected pixel neighbours.
    This measures the spacing in O(N) without a k-d tree.

    Args:
        track_uv: pixel (u, v) of each point in frame 0 [px], shape (N, 2).
        points: the points at frame 0 [m], shape (N, 3).
        height: image height H [px].
        width: image width W [px].

    Returns:
        The median over points of the distance to the closest 4-neighbour, or
        ``FALLBACK_WIDTH_M`` when no point has a neighbour.
    """
    uv = np.rint(np.asarray(track_uv, dtype=np.float64)).astype(np.int64)
    u = np.clip(uv[:, 0], 0, width - 1)
    v = np.clip(uv[:, 1], 0, height - 1)
    pts = np.asarray(points, dtype=np.float64)
    grid = np.full((height, width), -1, dtype=np.int64)
    grid[v, u] = np.arange(len(pts))
    nearest = np.full(len(pts), np.inf)
    for a, b in ((grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :])):
        pair = (a >= 0) & (b >= 0)
        i, j = a[pair], b[pair]
        dist = np.linalg.norm(pts[i] - pts[j], axis=1)
        np.minimum.at(nearest, i, dist)
        np.minimum.at(nearest, j, dist)
    found = nearest[np.isfinite(nearest) & (nearest > 0)]
    if found.size == 0:
        return FALLBACK_WIDTH_M
    return float(np.median(found))


def _episode_facts(episode: Episode) -> dict[str, Any]:
    meta = episode.meta
    seed = meta["seed"]
    facts: dict[str, Any] = {
        "episode_id": episode.episode_id,
        "category": str(meta["category"]),
        "subtype": str(meta["subtype"]),
        "split": str(meta["split"]),
        "seed": int(seed) if isinstance(seed, int) and abs(seed) < 2**63 else str(seed),
        "fps": float(meta["fps"]),
        "generator": str(meta["generator"]),
        "generator_version": str(meta["generator_version"]),
        "format_version": FORMAT_VERSION,
        "toolkit_version": __version__,
    }
    facts.update({k: int(v) for k, v in episode.dims.items()})
    return facts


def _define_points(stage: Usd.Stage, episode: Episode, tracks: np.ndarray, width: float,
                   color_by: ColorBy) -> None:
    T, N = tracks.shape[:2]
    points = UsdGeom.Points.Define(stage, "/World/Points")
    pos = points.CreatePointsAttr()
    extent = points.CreateExtentAttr()
    for t in range(T):
        frame = np.ascontiguousarray(tracks[t])
        pos.Set(Vt.Vec3fArray.FromNumpy(frame), Usd.TimeCode(t))
        extent.Set(_extent(frame, width), Usd.TimeCode(t))
    points.CreateWidthsAttr(Vt.FloatArray([width]))
    points.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    points.CreateIdsAttr(Vt.Int64Array.FromNumpy(np.arange(N, dtype=np.int64)))

    displacement = np.linalg.norm(tracks - tracks[:1], axis=2).max(axis=0)  # (N,) m
    point_instance = np.asarray(episode.point_instance)
    if color_by is ColorBy.INSTANCE:
        srgb = instance_colors(point_instance) / 255.0  # pz_dataset.palette
    elif color_by is ColorBy.DISPLACEMENT:
        top = float(displacement.max())
        srgb = _ramp(displacement / top if top > 0 else np.zeros(N))
    else:
        srgb = _pixel_colors(episode.rgb[0], episode.track_uv)
    color = points.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(Vt.Vec3fArray.FromNumpy(_srgb_to_linear(srgb)))

    primvars = UsdGeom.PrimvarsAPI(points)
    vis = primvars.CreatePrimvar("visible", Sdf.ValueTypeNames.BoolArray, UsdGeom.Tokens.vertex)
    visible = np.asarray(episode.visible, dtype=bool)
    for t in range(T):
        vis.Set(Vt.BoolArray.FromNumpy(np.ascontiguousarray(visible[t])), Usd.TimeCode(t))
    for name, values in (("point_instance", point_instance), ("point_part", episode.point_part)):
        pv = primvars.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        pv.Set(Vt.IntArray.FromNumpy(np.asarray(values, dtype=np.int32)))
    pv = primvars.CreatePrimvar("displacement", Sdf.ValueTypeNames.FloatArray,
                                UsdGeom.Tokens.vertex)
    pv.Set(Vt.FloatArray.FromNumpy(displacement.astype(np.float32)))


def _define_conditioning(stage: Usd.Stage, episode: Episode, width: float) -> None:
    cond = np.asarray(episode.cond_tracks, dtype=np.float32)  # (T, Na, 3) m
    T, Na = cond.shape[:2]
    color = Vt.Vec3fArray([Gf.Vec3f(*_srgb_to_linear(np.array(_COND_SRGB)).tolist())])

    curves = UsdGeom.BasisCurves.Define(stage, "/World/ConditioningTracks")
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray([T] * Na))
    path = np.ascontiguousarray(cond.transpose(1, 0, 2).reshape(Na * T, 3))
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(path))
    curves.CreateWidthsAttr(Vt.FloatArray([width]))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    curves.CreateExtentAttr(_extent(path, width))
    curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(color)
    idx = UsdGeom.PrimvarsAPI(curves).CreatePrimvar("cond_idx", Sdf.ValueTypeNames.IntArray,
                                                   UsdGeom.Tokens.uniform)
    idx.Set(Vt.IntArray.FromNumpy(np.asarray(episode.cond_idx, dtype=np.int32)))

    marks = UsdGeom.Points.Define(stage, "/World/ConditioningPoints")
    pos, extent = marks.CreatePointsAttr(), marks.CreateExtentAttr()
    for t in range(T):
        frame = np.ascontiguousarray(cond[t])
        pos.Set(Vt.Vec3fArray.FromNumpy(frame), Usd.TimeCode(t))
        extent.Set(_extent(frame, 3 * width), Usd.TimeCode(t))
    marks.CreateWidthsAttr(Vt.FloatArray([3 * width]))
    marks.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    marks.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(color)


def _define_actuators(stage: Usd.Stage, actuators: np.ndarray) -> None:
    """Actuators (T, G, 8): xyz [m], quaternion w, x, y, z, closure in [0, 1]."""
    T, G = actuators.shape[:2]
    UsdGeom.Xform.Define(stage, "/World/Actuators")
    half = 0.5 * ACTUATOR_SIZE_M
    color = Vt.Vec3fArray([Gf.Vec3f(*_srgb_to_linear(np.array(_ACTUATOR_SRGB)).tolist())])
    for g in range(G):
        xf = UsdGeom.Xform.Define(stage, f"/World/Actuators/Actuator_{g}")
        translate = xf.AddTranslateOp()
        orient = xf.AddOrientOp()
        closure = xf.GetPrim().CreateAttribute("pz:closure", Sdf.ValueTypeNames.Float)
        for t in range(T):
            a = actuators[t, g].astype(np.float64)
            q = a[3:7]
            norm = np.linalg.norm(q)
            if not norm > 0:
                log.warning("actuator %d, frame %d: zero quaternion, using identity", g, t)
                q, norm = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
            q = q / norm
            time = Usd.TimeCode(t)
            translate.Set(Gf.Vec3d(*a[:3]), time)
            orient.Set(Gf.Quatf(float(q[0]), Gf.Vec3f(*q[1:])), time)
            closure.Set(float(a[7]), time)
        body = UsdGeom.Cube.Define(stage, f"/World/Actuators/Actuator_{g}/Body")
        body.CreateSizeAttr(ACTUATOR_SIZE_M)
        body.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(-half), Gf.Vec3f(half)]))
        body.CreateDisplayColorAttr(color)


def _define_camera(stage: Usd.Stage, episode: Episode, tracks: np.ndarray) -> None:
    d = episode.dims
    K = np.asarray(episode.K, dtype=np.float64)
    if abs(K[0, 1]) > 1e-6 * abs(K[0, 0]):
        log.warning("episode %s: K has skew %.4g px, which a USD camera cannot hold; "
                    "dropped", episode.episode_id, K[0, 1])
    cam = UsdGeom.Camera.Define(stage, "/World/Camera")
    cam.CreateProjectionAttr(UsdGeom.Tokens.perspective)
    attrs = camera_attributes(K, d["W"], d["H"])
    cam.CreateFocalLengthAttr(attrs["focalLength"])
    cam.CreateHorizontalApertureAttr(attrs["horizontalAperture"])
    cam.CreateVerticalApertureAttr(attrs["verticalAperture"])
    cam.CreateHorizontalApertureOffsetAttr(attrs["horizontalApertureOffset"])
    cam.CreateVerticalApertureOffsetAttr(attrs["verticalApertureOffset"])

    cam_to_world = np.asarray(episode.cam_to_world, dtype=np.float64)  # (T, 4, 4)
    eye = cam_to_world[:, None, :3, 3]  # (T, 1, 3)
    reach = float(np.linalg.norm(tracks - eye, axis=2).max())
    cam.CreateClippingRangeAttr(Gf.Vec2f(NEAR_CLIP_M, max(10.0, 4.0 * reach)))

    prim = cam.GetPrim()
    k_attr = prim.CreateAttribute("pz:K", Sdf.ValueTypeNames.Matrix3d)
    k_attr.Set(Gf.Matrix3d(*K.ravel().tolist()))
    k_attr.SetDocumentation("episode K [px] as stored: OpenCV, column vectors (not transposed)")
    prim.CreateAttribute("pz:resolution", Sdf.ValueTypeNames.Int2).Set(Gf.Vec2i(d["W"], d["H"]))

    usd_axes = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera axes -> USD camera axes
    local_to_world = cam_to_world @ usd_axes
    op = cam.AddTransformOp()
    if np.array_equal(cam_to_world, np.broadcast_to(cam_to_world[:1], cam_to_world.shape)):
        op.Set(Gf.Matrix4d(local_to_world[0].T.tolist()))
    else:
        for t in range(len(local_to_world)):
            op.Set(Gf.Matrix4d(local_to_world[t].T.tolist()), Usd.TimeCode(t))


def _write_usdz(layer: Sdf.Layer, stem: str, dst: Path) -> None:
    """Package the layer as ``dst`` (.usdz): a zip holding ``<stem>.usdc``."""
    with tempfile.TemporaryDirectory(prefix=TMP_PREFIX, dir=dst.parent) as folder:
        inner = Path(folder) / f"{stem}.usdc"
        if not layer.Export(str(inner)):
            raise OSError(f"cannot write {inner}")
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(inner)), str(dst)):
            raise OSError(f"cannot package {dst}")


def _extent(points: np.ndarray, width: float) -> Vt.Vec3fArray:
    """Bounding box of points (M, 3) grown by half a point width, as USD's extent."""
    lo = points.min(axis=0) - 0.5 * width
    hi = points.max(axis=0) + 0.5 * width
    return Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())])


def _ramp(x: np.ndarray) -> np.ndarray:
    """sRGB colors (M, 3) for values in [0, 1] along the displacement ramp."""
    pos = np.clip(x, 0.0, 1.0) * (len(_RAMP_SRGB) - 1)
    lo = np.minimum(pos.astype(np.int64), len(_RAMP_SRGB) - 2)
    frac = (pos - lo)[:, None]
    return (1 - frac) * _RAMP_SRGB[lo] + frac * _RAMP_SRGB[lo + 1]


def _pixel_colors(rgb0: np.ndarray, track_uv: np.ndarray) -> np.ndarray:
    """sRGB colors in [0, 1] (N, 3) of the frame-0 pixels (H, W, 3) under track_uv (N, 2)."""
    H, W = rgb0.shape[:2]
    uv = np.rint(np.asarray(track_uv, dtype=np.float64)).astype(np.int64)
    u, v = np.clip(uv[:, 0], 0, W - 1), np.clip(uv[:, 1], 0, H - 1)
    return np.asarray(rgb0)[v, u].astype(np.float64) / 255.0


def _srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB in [0, 1] -> linear Rec.709, float32, same shape."""
    c = np.clip(np.asarray(srgb, dtype=np.float64), 0.0, 1.0)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.ascontiguousarray(lin, dtype=np.float32)
