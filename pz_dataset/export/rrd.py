"""One episode as a Rerun recording (``.rrd``), written with rerun-sdk.

``pz convert DATASET --to rerun --out DIR`` writes ``DIR/<episode_id>.rrd`` per
episode and ``pz show DATASET --episode ID --rerun FILE.rrd`` one file; open
either with the Rerun viewer (``rerun FILE.rrd``, the ``rerun`` command that
``pip install rerun-sdk`` brings). Entity tree (meters, world frame, z up)::

    world                           ViewCoordinates RIGHT_HAND_Z_UP (static)
      camera                        Transform3D per frame: cam_to_world[t]
                                    (parent_from_child: camera -> world)
        image                       Pinhole (static): image_from_camera = K,
                                    resolution (W, H), camera_xyz RDF (OpenCV)
          rgb                       Image per frame: rgb[t] (RGB, uint8)
          depth                     DepthImage per frame: depth[t], meter = 1
          instance                  SegmentationImage per frame: instance[t]
      tracks
        points                      Points3D per frame: tracks[t] of the first
                                    max_points points; colors by instance or the
                                    frame-0 pixel, darkened where occluded;
                                    "visible" (bool per point)
        trails                      LineStrips3D per frame: tracks[0..t] of the
                                    first max_tracks points, the same colors
      conditioning
        points                      Points3D per frame: cond_tracks[t], magenta,
                                    larger; "cond_idx" (int per track)
        trails                      LineStrips3D per frame: cond_tracks[0..t]
      actuators                     Boxes3D per frame (only when G > 0): 3 cm boxes
                                    at the actuators' poses, colored by closure
    episode/meta                    TextDocument (static): the meta as JSON

Two timelines: ``frame`` (sequence, frame index t) and ``time`` (duration,
``t / meta["fps"]`` seconds). Rerun's automatic ``log_time`` and ``log_tick``
timelines are off and the recording id is derived from the episode id and
checksum, so the same episode gives the same recording content (the bytes differ:
Rerun's row and chunk ids come from the clock).

``K`` goes in as stored: Rerun's depth cloud unprojects pixel (u, v) at integer
coordinates, as the episode format does, so the depth image's 3D points meet
``tracks[0]``. The first ``max_points`` (``max_tracks``) points are a uniform
random subset, since episodes store their points in a seeded random order.
"""

from __future__ import annotations

import json
import logging
import os
import uuid
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from pz_dataset.episode import Episode
from pz_dataset.errors import ExportError
from pz_dataset.files import atomic_path
from pz_dataset.palette import instance_colors
from pz_dataset.untrusted import path_inside

__all__ = ["APPLICATION_ID", "DEFAULT_MAX_TRACKS", "ENTITIES", "FRAME_TIMELINE", "SUFFIX",
           "TIME_TIMELINE", "ColorBy", "RerunExportError", "check_options", "export_rerun",
           "import_rerun", "log_episode", "point_colors", "recording_id"]

log = logging.getLogger(__name__)

SUFFIX = ".rrd"
APPLICATION_ID = "pointzero"
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"
#: entity paths, by role
ENTITIES = {
    "world": "world",
    "camera": "world/camera",
    "pinhole": "world/camera/image",
    "rgb": "world/camera/image/rgb",
    "depth": "world/camera/image/depth",
    "instance": "world/camera/image/instance",
    "points": "world/tracks/points",
    "trails": "world/tracks/trails",
    "cond_points": "world/conditioning/points",
    "cond_trails": "world/conditioning/trails",
    "actuators": "world/actuators",
    "meta": "episode/meta",
}
#: line strips drawn by default
DEFAULT_MAX_TRACKS = 300
#: color of the conditioning tracks (RGB)
COND_COLOR = (255, 0, 217)
#: occluded points keep this fraction of their color
OCCLUDED_SHADE = 0.35
#: radii in UI points (screen-space, independent of the zoom)
POINT_RADIUS_UI = 1.5
TRAIL_RADIUS_UI = 0.5
COND_POINT_RADIUS_UI = 5.0
COND_TRAIL_RADIUS_UI = 2.0
#: half the edge of an actuator's box [m]
ACTUATOR_HALF_SIZE_M = 0.015


class ColorBy(StrEnum):
    """Colors of the tracked points and their trails."""

    INSTANCE = "instance"  # pz_dataset.palette by point_instance
    RGB = "rgb"            # the frame-0 pixel color at track_uv


class RerunExportError(ExportError, ValueError):
    """The export was asked for something it cannot do (extension, option)."""


def import_rerun() -> Any:
    """The ``rerun`` module (rerun-sdk), or an ImportError naming the extra to install."""
    try:
        import rerun
    except ImportError as exc:  # rerun-sdk is an optional extra
        raise ImportError(f"Rerun export needs rerun-sdk ({exc}): pip install "
                          "'pointzero-toolkit[rerun]'") from exc
    return rerun


def check_options(max_points: int | None, max_tracks: int, color_by: str) -> ColorBy:
    """Check the options of :func:`log_episode`; returns ``color_by`` as a :class:`ColorBy`.

    Raises:
        RerunExportError: a count below its minimum or an unknown ``color_by``.
    """
    if max_points is not None and max_points < 1:
        raise RerunExportError(f"max_points must be >= 1, got {max_points}")
    if max_tracks < 0:
        raise RerunExportError(f"max_tracks must be >= 0, got {max_tracks}")
    try:
        return ColorBy(color_by)
    except ValueError:
        raise RerunExportError(f"unknown color_by {color_by!r}; choose one of "
                               f"{', '.join(c.value for c in ColorBy)}") from None


def point_colors(ep: Episode, color_by: str | ColorBy, n: int) -> np.ndarray:
    """(n, 3) uint8 RGB of the first ``n`` tracked points (see :class:`ColorBy`)."""
    if ColorBy(color_by) is ColorBy.INSTANCE:
        return instance_colors(np.asarray(ep.point_instance)[:n]).astype(np.uint8)
    rgb0 = np.asarray(ep.rgb[0])
    H, W = rgb0.shape[:2]
    uv = np.rint(np.asarray(ep.track_uv)[:n]).astype(np.int64)
    u, v = np.clip(uv[:, 0], 0, W - 1), np.clip(uv[:, 1], 0, H - 1)
    return rgb0[v, u].astype(np.uint8)


def recording_id(ep: Episode, checksum: str | None = None) -> str:
    """The recording id of an episode's recording: a UUID from its id and content
    checksum (``checksum``, when the caller has it, saves computing it)."""
    checksum = checksum or ep.checksum()
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"pointzero:{ep.episode_id}:{checksum}"))


def log_episode(rec: Any, ep: Episode, *, max_points: int | None = None,
                max_tracks: int = DEFAULT_MAX_TRACKS,
                color_by: str | ColorBy = ColorBy.INSTANCE) -> None:
    """Log one episode into the Rerun recording stream ``rec`` (the entity tree of the
    module docstring), e.g. one connected to a viewer by ``rec.spawn()``.

    Args:
        max_points: points drawn per frame, the first ones (default: all N).
        max_tracks: trails drawn, the first points' (0: none).
        color_by: ``instance`` or ``rgb`` (:class:`ColorBy`).
    """
    rr = import_rerun()
    color_by = check_options(max_points, max_tracks, color_by)
    fps = float(ep.meta["fps"])
    if not fps > 0:
        raise RerunExportError(f"{ep.episode_id}: meta fps must be > 0, got {fps}")
    E = ENTITIES
    tracks = np.asarray(ep.tracks, np.float32)
    T, N = tracks.shape[:2]
    n = N if max_points is None else min(N, max_points)
    k = min(N, max_tracks)
    visible = np.asarray(ep.visible, bool)
    base = point_colors(ep, color_by, max(n, k))
    shaded = (base * OCCLUDED_SHADE).astype(np.uint8)
    cond = np.asarray(ep.cond_tracks, np.float32)
    cond_idx = np.asarray(ep.cond_idx, np.int32)
    acts = np.asarray(ep.actuators, np.float32)
    c2w = np.asarray(ep.cam_to_world, np.float64)
    H, W = np.asarray(ep.rgb[0]).shape[:2]

    rec.send_recording_name(ep.episode_id)
    rec.log(E["world"], rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(E["pinhole"], rr.Pinhole(image_from_camera=np.asarray(ep.K, np.float64),
                                     resolution=[W, H], camera_xyz=rr.ViewCoordinates.RDF),
            static=True)
    rec.log(E["meta"], rr.TextDocument(json.dumps(ep.meta, indent=2, sort_keys=True),
                                       media_type="text/plain"), static=True)
    for t in range(T):
        rec.set_time(FRAME_TIMELINE, sequence=t)
        rec.set_time(TIME_TIMELINE, duration=t / fps)
        rec.log(E["camera"], rr.Transform3D(translation=c2w[t, :3, 3], mat3x3=c2w[t, :3, :3]))
        rec.log(E["rgb"], rr.Image(np.ascontiguousarray(ep.rgb[t]), color_model="RGB"))
        rec.log(E["depth"], rr.DepthImage(np.asarray(ep.depth[t], np.float32), meter=1.0))
        rec.log(E["instance"], rr.SegmentationImage(np.asarray(ep.instance[t], np.uint16)))
        vis = visible[t, :n]
        rec.log(E["points"],
                rr.Points3D(tracks[t, :n], colors=np.where(vis[:, None], base[:n], shaded[:n]),
                            radii=rr.Radius.ui_points(POINT_RADIUS_UI)),
                rr.AnyValues(visible=vis))
        if k:
            rec.log(E["trails"], rr.LineStrips3D(
                np.ascontiguousarray(tracks[: t + 1, :k].transpose(1, 0, 2)),
                colors=base[:k], radii=rr.Radius.ui_points(TRAIL_RADIUS_UI)))
        rec.log(E["cond_points"],
                rr.Points3D(cond[t], colors=COND_COLOR,
                            radii=rr.Radius.ui_points(COND_POINT_RADIUS_UI)),
                rr.AnyValues(cond_idx=cond_idx))
        rec.log(E["cond_trails"], rr.LineStrips3D(
            np.ascontiguousarray(cond[: t + 1].transpose(1, 0, 2)), colors=COND_COLOR,
            radii=rr.Radius.ui_points(COND_TRAIL_RADIUS_UI)))
        if acts.shape[1]:
            closure = np.clip(acts[t, :, 7], 0.0, 1.0)
            colors = np.stack([closure, np.full_like(closure, 0.2), 1.0 - closure], -1)
            quats = np.array([[a[4], a[5], a[6], a[3]] for a in acts[t]], np.float32)
            quats /= np.maximum(np.linalg.norm(quats, axis=-1, keepdims=True), 1e-12)
            rec.log(E["actuators"], rr.Boxes3D(
                centers=acts[t, :, :3], half_sizes=np.full((acts.shape[1], 3),
                                                           ACTUATOR_HALF_SIZE_M),
                quaternions=quats, colors=(colors * 255).astype(np.uint8)))


def export_rerun(episode: Episode, out: str | os.PathLike[str], *,
                 max_points: int | None = None, max_tracks: int = DEFAULT_MAX_TRACKS,
                 color_by: str | ColorBy = ColorBy.INSTANCE,
                 checksum: str | None = None) -> Path:
    """Write one episode as a Rerun recording, atomically; returns the path.

    The recording is streamed into a temporary file in the folder of ``out``
    (same extension), which is checked to open as a Rerun file holding this
    recording and then renamed over ``out``.

    Args:
        out: a local path ending in ``.rrd``.
        max_points, max_tracks, color_by: see :func:`log_episode`.
        checksum: the episode's :meth:`~pz_dataset.episode.Episode.checksum`, when
            the caller has it (it makes the recording id).

    Raises:
        RerunExportError: another extension, or a bad option.
        InvalidName: ``out`` is a symbolic link (it is never written through).
        ImportError: rerun-sdk is not installed (the ``rerun`` extra).
    """
    final = Path(out)
    final = path_inside(final.parent, final.name)
    if final.suffix.lower() != SUFFIX:
        raise RerunExportError(f"{final}: a Rerun recording ends in {SUFFIX}")
    rr = import_rerun()
    check_options(max_points, max_tracks, color_by)
    rid = recording_id(episode, checksum)
    with atomic_path(final, fsync=True) as tmp:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=rid, send_properties=False)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(tmp)
        try:
            log_episode(rec, episode, max_points=max_points, max_tracks=max_tracks,
                        color_by=color_by)
        finally:
            rec.flush()
            rec.disconnect()
        _verify(tmp, rid)
    log.info("%s: %d bytes", final, final.stat().st_size)
    return final


def _verify(path: Path, rid: str) -> None:
    """The written file opens with rerun's reader and holds recording ``rid``."""
    from rerun.chunk import RrdReader

    found = [s.recording_id for s in RrdReader(path).recordings()]
    if found != [rid]:
        raise RerunExportError(f"{path}: the written file holds recordings {found}, "
                               f"not {rid}")
