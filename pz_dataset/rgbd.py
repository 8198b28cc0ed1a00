"""Real RGB-D recordings with 2D point tracks, as episodes: ``pz import rgbd DIR --out DATA``.

A recording folder holds one sub-folder per episode (docs/real_world.md is the
layout's written source)::

    DIR/
      <episode_id>/                 the folder's name is the episode id (the id rule)
        episode.json                {"rgbd_layout": 1, "category", "subtype", "fps",
                                     "cond_idx", optional "depth_scale", "split",
                                     "pixel_center"}
        rgbd.npz                    rgb (T, H, W, 3) uint8; depth (T, H, W) float32/float64
                                    [m x depth_scale] or uint16 [depth_scale m];
                                    K (3, 3); optional cam_to_world (T, 4, 4) or (4, 4)
        tracks.npz                  tracks (T, N, 2) float [px] (u, v);
                                    visibility (T, N) bool (CoTracker's leading batch of 1
                                    and trailing 1 are dropped)

:func:`lift_recording` turns one into an :class:`~pz_dataset.episode.Episode`: a
track's pixel at frame t is *measured* when the tracker marks it visible, it lies
inside the image and the depth at its nearest pixel is positive and finite; it is
then lifted to ``cam_to_world[t] @ (d * K^-1 [u, v, 1])``. A track is kept when it is
measured at frame 0 (the observed points) and at the last frame (the frame every
metric of the benchmark scores), and its frame-0 pixel is not taken by an earlier
kept track (conditioning tracks first); at the frames in between where it is not
measured its position is interpolated linearly in time between the measured frames
around it and ``visible`` is false. :func:`write_recording` writes an episode in
this layout (the round trip of the tests and the walkthrough); :func:`import_rgbd`
imports a folder into a dataset through :class:`~pz_dataset.io.writer.DatasetWriter`.

Recordings are untrusted input: every file is read without following a link, ``.npz``
members by :func:`pz_dataset.untrusted_npz.read_npz_bounded` (shapes and dtypes checked
from their headers before anything is decompressed), ``episode.json`` by
:func:`pz_dataset.untrusted.load_json`; every refusal is a :class:`RecordingError`
naming the file and the field.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import stat
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pz_dataset.episode import Episode
from pz_dataset.errors import ConflictError, UntrustedInputError
from pz_dataset.files import atomic_path, write_text_atomic
from pz_dataset.geometry import in_image, project, rotation_error, unproject
from pz_dataset.schema import Category, Split
from pz_dataset.untrusted import check_id, load_json, path_inside, read_no_follow
from pz_dataset.untrusted_npz import NpyHeader, read_npz_bounded
from pz_dataset.version import __version__

log = logging.getLogger(__name__)

__all__ = ["EPISODE_FILE", "IMPORTER", "IMPORTER_VERSION", "LAYOUT_VERSION",
           "MAX_RECORDING_BYTES", "RGBD_FILE", "TRACKS_FILE", "Recording", "RecordingError",
           "episode_folders", "import_rgbd", "lift_recording", "read_recording",
           "recording_from_episode", "write_recording"]

#: version of the folder layout (``episode.json``'s ``rgbd_layout``)
LAYOUT_VERSION = 1
EPISODE_FILE = "episode.json"
RGBD_FILE = "rgbd.npz"
TRACKS_FILE = "tracks.npz"
#: ``meta["generator"]`` and ``meta["generator_version"]`` of an imported episode
IMPORTER = "import-rgbd"
IMPORTER_VERSION = "1.0.0"
#: bytes the arrays of one ``.npz`` of a recording may declare at most, by default (each
#: array is allocated at its declared size before it is inflated: ``--max-bytes``)
MAX_RECORDING_BYTES = 8 << 30
_MAX_JSON_BYTES = 1 << 20
_EPISODE_KEYS = {"rgbd_layout", "category", "subtype", "fps", "cond_idx", "depth_scale",
                 "split", "pixel_center"}
_POSE_TOL = 1e-4


class RecordingError(UntrustedInputError):
    """A recording folder, one of its files or one of its fields is not the layout of
    docs/real_world.md (the message names the file and the field)."""


@dataclass(frozen=True)
class Recording:
    """One recording as read from its folder, checked for shapes, dtypes and values.

    Attributes:
        episode_id: the folder's name.
        category, subtype, split: as the episode's meta will hold them.
        fps: frame rate [1/s].
        rgb: (T, H, W, 3) uint8.
        depth_m: (T, H, W) float32 z-depth [m] after ``depth_scale``; 0 where the input
            has no depth (0, negative, NaN or infinite).
        depth_quantum_m: the depth encoding's step [m] (``depth_scale`` for uint16
            depth, 0 for float depth).
        K: (3, 3) float32 intrinsics [px].
        cam_to_world: (T, 4, 4) float32 camera poses (identity when none were given).
        poses_given: whether ``cam_to_world`` came from the file.
        uv: (T, N, 2) float32 track pixels [px] in the toolkit's convention (pixel
            centers at integers; ``pixel_center`` subtracted).
        visibility: (T, N) bool, the tracker's flags.
        cond_idx: (Na,) int indices into N of the conditioning tracks.
        pixel_center: ``episode.json``'s ``pixel_center`` (already subtracted from ``uv``).
        source: the folder it was read from (named by errors).
    """

    episode_id: str
    category: str
    subtype: str
    split: str
    fps: float
    rgb: np.ndarray
    depth_m: np.ndarray
    depth_quantum_m: float
    K: np.ndarray
    cam_to_world: np.ndarray
    poses_given: bool
    uv: np.ndarray
    visibility: np.ndarray
    cond_idx: np.ndarray
    pixel_center: float = 0.0
    source: str = ""


# -- reading ------------------------------------------------------------------------------

def _fail(where: str, field: str, message: str) -> RecordingError:
    return RecordingError(f"{where}: {field}: {message}")


def _read_episode_json(folder: Path, default_split: str) -> dict[str, Any]:
    where = str(folder / EPISODE_FILE)
    try:
        raw = read_no_follow(folder, EPISODE_FILE, _MAX_JSON_BYTES)
    except FileNotFoundError:
        raise RecordingError(f"{where}: missing (every episode folder needs one; "
                             "docs/real_world.md)") from None
    except UntrustedInputError as exc:
        raise RecordingError(f"{where}: {exc}") from None
    try:
        doc = load_json(raw, where)
    except ValueError as exc:  # (load_json's refusals name the file already)
        raise RecordingError(str(exc)) from None
    if not isinstance(doc, dict):
        raise RecordingError(f"{where}: must be a JSON object")
    unknown = sorted(set(doc) - _EPISODE_KEYS)
    if unknown:
        raise _fail(where, unknown[0], f"unknown key (known: {', '.join(sorted(_EPISODE_KEYS))})")
    for key in ("rgbd_layout", "category", "subtype", "fps", "cond_idx"):
        if key not in doc:
            raise _fail(where, key, "missing")
    if doc["rgbd_layout"] != LAYOUT_VERSION or isinstance(doc["rgbd_layout"], bool):
        raise _fail(where, "rgbd_layout", f"{doc['rgbd_layout']!r}; this toolkit reads layout "
                    f"{LAYOUT_VERSION}")
    categories = [c.value for c in Category]
    if doc["category"] not in categories:
        raise _fail(where, "category", f"{doc['category']!r} is not one of {categories}")
    if not isinstance(doc["subtype"], str) or not doc["subtype"]:
        raise _fail(where, "subtype", "must be a non-empty string")
    fps = doc["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not math.isfinite(fps) \
            or fps <= 0:
        raise _fail(where, "fps", f"{fps!r} must be a positive number [frames per second]")
    cond = doc["cond_idx"]
    if not isinstance(cond, list) or not 1 <= len(cond) <= 3 or any(
            isinstance(i, bool) or not isinstance(i, int) or i < 0 for i in cond):
        raise _fail(where, "cond_idx", f"{cond!r} must be a list of 1 to 3 track indices "
                    "(integers >= 0 into tracks.npz's N)")
    if len(set(cond)) != len(cond):
        raise _fail(where, "cond_idx", f"{cond!r} names a track twice")
    split = doc.get("split", default_split)
    splits = [s.value for s in Split]
    if split not in splits:
        raise _fail(where, "split", f"{split!r} is not one of {splits}")
    for key in ("depth_scale", "pixel_center"):
        v = doc.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)
                              or not math.isfinite(v)):
            raise _fail(where, key, f"{v!r} must be a number")
    if doc.get("depth_scale") is not None and doc["depth_scale"] <= 0:
        raise _fail(where, "depth_scale", f"{doc['depth_scale']!r} must be > 0 [m per unit]")
    if doc.get("pixel_center", 0.0) not in (0, 0.5):
        raise _fail(where, "pixel_center", f"{doc['pixel_center']!r} must be 0 (pixel "
                    "centers at integer coordinates, OpenCV, CoTracker) or 0.5 (TAP-Vid, "
                    "TAPIR: the image's corner at 0)")
    return {**doc, "split": split}


def _squeeze_batch(shape: tuple[int, ...], ndim: int) -> tuple[int, ...]:
    return shape[1:] if len(shape) == ndim + 1 and shape[0] == 1 else shape


def _read_npz(folder: Path, name: str, keys: dict[str, tuple[int, ...] | None],
              required: tuple[str, ...], check, max_bytes: int) -> dict[str, np.ndarray]:
    where = str(folder / name)
    path = folder / name
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise RecordingError(f"{where}: missing (docs/real_world.md)") from None
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISREG(st.st_mode):
        raise RecordingError(f"{where}: not a regular file (links are not followed)")
    try:
        return read_npz_bounded(path, where, keys, max_bytes=max_bytes,
                                required=required, check=check)
    except RecordingError:
        raise
    except UntrustedInputError as exc:
        raise RecordingError(str(exc)) from None


def _need(where: str, h: NpyHeader, kinds: str, dtype_text: str) -> None:
    if h.dtype.kind not in kinds or (h.dtype.kind == "f" and h.dtype.itemsize < 4):
        raise _fail(where, h.key, f"dtype {h.dtype}, expected {dtype_text}")


def read_recording(folder: str | os.PathLike[str], *, default_split: str = "test",
                   max_bytes: int = MAX_RECORDING_BYTES) -> Recording:
    """Read and check one episode folder of the layout (module docstring); each ``.npz``
    may declare at most ``max_bytes`` of arrays.

    Raises:
        RecordingError: a missing or malformed file, key, shape, dtype or value,
            naming the file and the field.
    """
    folder = Path(folder)
    name = Path(os.path.abspath(folder)).name  # (".", "ep/" name their folder too)
    eid = check_id(name, str(folder), "episode folder name")
    doc = _read_episode_json(folder, default_split)
    rgbd_where, tracks_where = str(folder / RGBD_FILE), str(folder / TRACKS_FILE)
    dims: dict[str, int] = {}

    def check_rgbd(headers: Mapping[str, NpyHeader]) -> None:
        rgb, depth, K = headers["rgb"], headers["depth"], headers["K"]
        if rgb.dtype != np.uint8 or len(rgb.shape) != 4 or rgb.shape[3] != 3:
            raise _fail(rgbd_where, "rgb", f"shape {rgb.shape} dtype {rgb.dtype}, expected "
                        "(T, H, W, 3) uint8")
        T, H, W = rgb.shape[:3]
        if T < 2 or H < 1 or W < 1:
            raise _fail(rgbd_where, "rgb", f"shape {rgb.shape}: at least 2 frames of 1 x 1 "
                        "pixels (the benchmark predicts frames 1..T-1 from frame 0)")
        if depth.shape != (T, H, W):
            raise _fail(rgbd_where, "depth", f"shape {depth.shape}, expected {(T, H, W)} "
                        "(T, H, W) from rgb; every frame's depth is needed to lift the tracks")
        _need(rgbd_where, depth, "fu", "float32, float64 or uint16")
        if depth.dtype.kind == "u" and depth.dtype != np.uint16:
            raise _fail(rgbd_where, "depth", f"dtype {depth.dtype}, expected float32, "
                        "float64 or uint16")
        if K.shape != (3, 3):
            raise _fail(rgbd_where, "K", f"shape {K.shape}, expected (3, 3)")
        _need(rgbd_where, K, "f", "float32 or float64")
        pose = headers.get("cam_to_world")
        if pose is not None:
            if pose.shape not in ((T, 4, 4), (4, 4)):
                raise _fail(rgbd_where, "cam_to_world", f"shape {pose.shape}, expected "
                            f"{(T, 4, 4)} (one pose per frame) or (4, 4) (a static camera)")
            _need(rgbd_where, pose, "f", "float32 or float64")
        dims.update(T=T, H=H, W=W)

    arrays = _read_npz(folder, RGBD_FILE, {"rgb": None, "depth": None, "K": None,
                                           "cam_to_world": None},
                       ("rgb", "depth", "K"), check_rgbd, max_bytes)
    T = dims["T"]

    def check_tracks(headers: Mapping[str, NpyHeader]) -> None:
        tr, vis = headers["tracks"], headers["visibility"]
        shape = _squeeze_batch(tr.shape, 3)
        if len(shape) != 3 or shape[0] != T or shape[2] != 2:
            raise _fail(tracks_where, "tracks", f"shape {tr.shape}, expected (T, N, 2) = "
                        f"({T}, N, 2) with T from {RGBD_FILE} (TAPIR's (N, T, 2): transpose "
                        "it, docs/real_world.md)")
        _need(tracks_where, tr, "f", "float32 or float64 pixels")
        if shape[1] < 1:
            raise _fail(tracks_where, "tracks", "no track (N = 0)")
        vshape = vis.shape[:-1] if len(vis.shape) == 4 and vis.shape[3] == 1 else vis.shape
        vshape = _squeeze_batch(vshape, 2)  # CoTracker's (1, T, N) or (1, T, N, 1)
        if vshape != shape[:2]:
            raise _fail(tracks_where, "visibility", f"shape {vis.shape}, expected "
                        f"{shape[:2]} (T, N) as tracks")
        if vis.dtype != np.bool_:
            raise _fail(tracks_where, "visibility", f"dtype {vis.dtype}, expected bool "
                        "(CoTracker's float visibility: store visibility > 0.5; TAPIR's "
                        "occluded: store ~occluded)")
        dims["N"] = shape[1]

    tracks = _read_npz(folder, TRACKS_FILE, {"tracks": None, "visibility": None},
                       ("tracks", "visibility"), check_tracks, max_bytes)
    N = dims["N"]
    uv = tracks["tracks"].reshape(T, N, 2).astype(np.float32)
    visibility = tracks["visibility"].reshape(T, N)
    cond_idx = np.asarray(doc["cond_idx"], np.int64)
    if (cond_idx >= N).any():
        raise _fail(str(folder / EPISODE_FILE), "cond_idx", f"{doc['cond_idx']} outside the "
                    f"{N} tracks of {TRACKS_FILE}")

    K = arrays["K"]
    if not np.isfinite(K).all() or not (K[0, 0] > 0 and K[1, 1] > 0 and K[1, 0] == 0
                                        and np.array_equal(K[2], [0, 0, 1])):
        raise _fail(rgbd_where, "K", f"{K.tolist()} is not a pinhole intrinsics matrix "
                    "[[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 [px]")
    pose = arrays.get("cam_to_world")
    if pose is None:
        cams = np.tile(np.eye(4, dtype=np.float32), (T, 1, 1))
    else:
        cams = np.broadcast_to(pose, (T, 4, 4)).astype(np.float32)
        _check_poses(rgbd_where, cams)
    depth = arrays["depth"]
    if depth.dtype == np.uint16:
        scale = doc.get("depth_scale")
        if scale is None:
            raise _fail(str(folder / EPISODE_FILE), "depth_scale", f"missing: {RGBD_FILE}'s "
                        "depth is uint16, so its unit must be given (metres per unit: "
                        "0.001 for millimetres)")
        depth_m = depth.astype(np.float64) * float(scale)
        quantum = float(scale)
    else:
        depth_m = depth.astype(np.float64) * float(doc.get("depth_scale", 1.0))
        quantum = 0.0
    with np.errstate(invalid="ignore"):
        depth_m = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0.0)
    center = float(doc.get("pixel_center", 0.0))
    return Recording(eid, doc["category"], doc["subtype"], doc["split"], float(doc["fps"]),
                     arrays["rgb"], depth_m.astype(np.float32), quantum,
                     K.astype(np.float32), cams, pose is not None,
                     (uv - np.float32(center)) if center else uv, visibility, cond_idx,
                     center, str(folder))


def _check_poses(where: str, cams: np.ndarray) -> None:
    if not np.isfinite(cams).all():
        raise _fail(where, "cam_to_world", "holds NaN or infinite values")
    bottom = ~np.all(np.isclose(cams[:, 3], [0, 0, 0, 1]), axis=1)
    if bottom.any():
        raise _fail(where, "cam_to_world", f"frame {int(np.argmax(bottom))}: the last row "
                    "must be [0, 0, 0, 1] (a camera-to-world rigid transform)")
    R = cams[:, :3, :3].astype(np.float64)
    err = rotation_error(R)
    bad = (err > _POSE_TOL) | (np.linalg.det(R) <= 0)
    if bad.any():
        t = int(np.argmax(bad))
        raise _fail(where, "cam_to_world", f"frame {t}: the rotation is not orthonormal "
                    f"with determinant +1 (error {err[t]:.2e}); poses are camera-to-world, "
                    "OpenCV camera axes (x right, y down, z forward)")


# -- lifting ------------------------------------------------------------------------------

def _measured(rec: Recording) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which point-frames are measured (T, N) bool, their nearest pixels' rows and
    columns (T, N) int."""
    T, H, W = rec.depth_m.shape
    u, v = rec.uv[..., 0].astype(np.float64), rec.uv[..., 1].astype(np.float64)
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(u) & np.isfinite(v) & (u >= -0.5) & (u < W - 0.5) \
            & (v >= -0.5) & (v < H - 0.5)
    col = np.clip(np.rint(np.where(inside, u, 0)), 0, W - 1).astype(np.int64)
    row = np.clip(np.rint(np.where(inside, v, 0)), 0, H - 1).astype(np.int64)
    d = rec.depth_m[np.arange(T)[:, None], row, col]
    return rec.visibility & inside & (d > 0), row, col


def _lift(rec: Recording, row: np.ndarray, col: np.ndarray) -> np.ndarray:
    """World positions (T, N, 3) float64 of every point-frame's pixel at its nearest
    pixel's depth (meaningless where that depth is 0), by
    :func:`pz_dataset.geometry.unproject` on the stored (float32) K, poses and depth,
    as ``pz validate`` recomputes frame 0."""
    T = rec.depth_m.shape[0]
    uv = np.where(np.isfinite(rec.uv), rec.uv, 0)
    return np.stack([unproject(uv[t], rec.depth_m[t, row[t], col[t]], rec.K,
                               rec.cam_to_world[t]) for t in range(T)])


def _interpolate(points: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """``points`` (T, N, 3) with each unmeasured point-frame replaced by the linear
    interpolation in time between the measured frames before and after it, or the
    last measured position after a point's last measured frame (every point is
    measured at frame 0)."""
    T = points.shape[0]
    t = np.arange(T)[:, None]
    prev = np.maximum.accumulate(np.where(measured, t, 0), axis=0)  # (T, N)
    nxt = np.minimum.accumulate(np.where(measured, t, T)[::-1], axis=0)[::-1]
    nxt = np.where(nxt == T, prev, nxt)  # nothing measured later: hold
    n = np.arange(points.shape[1])[None, :]
    span = np.maximum(nxt - prev, 1)
    w = ((t - prev) / span)[..., None]
    out = (1 - w) * points[prev, n] + w * points[nxt, n]
    return np.where(measured[..., None], points, out)


def lift_recording(rec: Recording) -> Episode:
    """The episode of a recording (the rule of the module docstring).

    Raises:
        RecordingError: no track is measured at frame 0 and the last frame, or a
            conditioning track is not measured at frame 0 (naming the recording's folder).
    """
    T, H, W = rec.depth_m.shape
    N = rec.uv.shape[1]
    where = rec.source or rec.episode_id
    measured, row, col = _measured(rec)
    world = _lift(rec, row, col)  # (T, N, 3) float64
    tracks32 = world.astype(np.float32)
    for t in range(T):  # a stored (float32) position must project back inside the image
        puv, z = project(tracks32[t], rec.K, rec.cam_to_world[t])
        measured[t] &= in_image(puv, z, H, W)
    ends = measured[0] & measured[-1]
    pixel0 = row[0] * W + col[0]
    conds = set(rec.cond_idx.tolist())
    order = list(rec.cond_idx.tolist()) + [i for i in range(N) if i not in conds]
    taken: dict[int, int] = {}
    keep = np.zeros(N, bool)
    shared = 0
    for i in order:
        if not ends[i]:
            continue
        p = int(pixel0[i])
        if p in taken:
            shared += 1
            continue
        taken[p] = i
        keep[i] = True
    for j, i in enumerate(rec.cond_idx.tolist()):
        if not measured[0, i]:
            raise RecordingError(f"{where}: cond_idx[{j}] = {i}: the conditioning track is "
                                 "not measured at frame 0 (invisible, outside the image or no "
                                 "depth at its pixel); a conditioning track starts at a seen "
                                 "pixel of frame 0")
    kept = np.flatnonzero(keep)
    if not len(kept):
        raise RecordingError(f"{where}: no track is measured both at frame 0 and at the last "
                             f"frame ({N} tracks; docs/real_world.md)")
    seed = zlib.crc32(rec.episode_id.encode())
    kept = kept[np.random.default_rng(seed).permutation(len(kept))]
    meas = measured[:, kept]
    tracks = _interpolate(world[:, kept], meas).astype(np.float32)
    visible = meas
    instance = np.zeros((T, H, W), np.uint16)
    for t in range(T):
        instance[t, row[t, kept][visible[t]], col[t, kept][visible[t]]] = 1
    instance[0, row[0, kept], col[0, kept]] = 1
    # a conditioning track kept as a point is that point's track; one that is not (not
    # measured at the last frame, or its pixel taken) is a path with index -1
    new_index = {int(i): k for k, i in enumerate(kept)}
    cond_idx = np.array([new_index.get(int(i), -1) for i in rec.cond_idx], np.int32)
    ci = rec.cond_idx
    cond_tracks = _interpolate(world[:, ci], measured[:, ci]).astype(np.float32)
    cond_tracks[:, cond_idx >= 0] = tracks[:, cond_idx[cond_idx >= 0]]
    n_kept = len(kept)
    stats = {"source_tracks": int(N), "kept_tracks": int(n_kept),
             "dropped_unmeasured_frame0": int((~measured[0]).sum()),
             "dropped_unmeasured_last": int((measured[0] & ~measured[-1]).sum()),
             "dropped_shared_pixel": int(shared),
             "interpolated_point_frames": int((~meas).sum()),
             "conditioning_paths": int((cond_idx < 0).sum()),
             "depth_quantum_m": rec.depth_quantum_m, "poses": "given" if rec.poses_given
             else "identity", "pixel_center": rec.pixel_center}
    meta = {"episode_id": rec.episode_id, "category": rec.category, "subtype": rec.subtype,
            "split": rec.split, "seed": int(seed), "fps": rec.fps, "generator": IMPORTER,
            "generator_version": IMPORTER_VERSION, "config": {"rgbd_layout": LAYOUT_VERSION},
            "versions": {"pz": __version__, "numpy": np.__version__}, "physics": {},
            "stats": stats}
    return Episode.from_arrays(
        meta, rgb=rec.rgb, depth=rec.depth_m, instance=instance, K=rec.K,
        cam_to_world=rec.cam_to_world, track_uv=rec.uv[0, kept], tracks=tracks,
        visible=visible, point_instance=np.ones(n_kept, np.uint16),
        point_part=np.zeros(n_kept, np.uint16), cond_tracks=cond_tracks,
        cond_idx=cond_idx, actuators=np.zeros((T, 0, 8), np.float32))


# -- importing a folder -------------------------------------------------------------------

def episode_folders(root: str | os.PathLike[str]) -> list[Path]:
    """The episode folders of a recording folder, by name: every sub-folder whose name
    does not start with ``.`` (plain files beside them are ignored); ``root`` itself
    when it holds an ``episode.json`` (one recording).

    Raises:
        RecordingError: ``root`` is not a folder, holds a link, a sub-folder name that
            breaks the id rule, or no episode folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise RecordingError(f"{root}: not a folder of recordings (docs/real_world.md)")
    if os.path.lexists(root / EPISODE_FILE):
        return [root]
    folders = []
    for entry in sorted(os.scandir(root), key=lambda e: e.name):
        if entry.name.startswith("."):
            continue
        if entry.is_symlink():
            raise RecordingError(f"{entry.path}: a symbolic link (links are not followed)")
        if entry.is_dir(follow_symlinks=False):
            check_id(entry.name, str(root), "episode folder name")
            folders.append(Path(entry.path))
    if not folders:
        raise RecordingError(f"{root}: no episode folder (one sub-folder per episode, each "
                             f"with {EPISODE_FILE}, {RGBD_FILE} and {TRACKS_FILE})")
    return folders


def import_rgbd(src: str | os.PathLike[str], out: str | os.PathLike[str], *,
                split: str = "test", episodes_per_shard: int = 64,
                max_bytes: int = MAX_RECORDING_BYTES, progress: bool = True
                ) -> dict[str, int]:
    """Import every episode folder of ``src`` into the dataset at ``out`` (created or
    extended; written by :class:`~pz_dataset.io.writer.DatasetWriter`, so each shard
    appears whole). ``split`` is the split of episodes whose ``episode.json`` names none;
    ``max_bytes`` bounds each ``.npz``'s declared arrays (:func:`read_recording`).

    An episode already in ``out`` with the same content is skipped (a re-run resumes);
    with other content it is a :class:`~pz_dataset.errors.ConflictError`. The target is
    created only once the first episode has been read and lifted; a failed import that
    committed nothing removes a target it created.

    Returns:
        counts of ``written`` and ``skipped`` episodes, and ``points`` written.
    """
    from tqdm import tqdm

    from pz_dataset.io.layout import INFO_FILE, Location, first_missing_folder, remove_created
    from pz_dataset.io.metadata import read_manifest
    from pz_dataset.io.writer import DatasetWriter

    if split not in [s.value for s in Split]:
        raise ValueError(f"split {split!r} is not one of {[s.value for s in Split]}")
    if isinstance(episodes_per_shard, bool) or not isinstance(episodes_per_shard, int) \
            or episodes_per_shard < 1:
        raise ValueError(f"episodes_per_shard must be an integer >= 1, got "
                         f"{episodes_per_shard!r}")
    folders = episode_folders(src)
    loc = Location(out)
    new_top = first_missing_folder(loc)
    have = {e.episode_id: e.checksum for e in read_manifest(loc)[1]} \
        if new_top is None and loc.exists(INFO_FILE) else {}
    counts = {"written": 0, "skipped": 0, "points": 0}
    writer = None
    try:
        for folder in tqdm(folders, desc="import rgbd", unit="ep", disable=not progress):
            ep = lift_recording(read_recording(folder, default_split=split,
                                               max_bytes=max_bytes))
            eid = ep.episode_id
            if writer is None:
                writer = DatasetWriter(out, episodes_per_shard=episodes_per_shard)
                have.update({e.episode_id: e.checksum for e in writer.entries})
            if eid in have:
                if have[eid] != ep.checksum():
                    raise ConflictError(f"{loc.url} already holds episode {eid} with other "
                                        f"content than {folder} makes (another recording, "
                                        "or one imported by another toolkit version); "
                                        "import into another folder, or rename the "
                                        "episode folder")
                counts["skipped"] += 1
                continue
            writer.write(ep, verify=True)
            have[eid] = ""
            counts["written"] += 1
            counts["points"] += ep.dims["N"]
        if writer is not None:
            writer.close()
    except BaseException:
        try:
            if writer is not None:
                writer.close()
        finally:
            if new_top is not None and (writer is None or writer.num_committed == 0):
                remove_created(loc, new_top)
        raise
    return counts


# -- writing the layout (the round trip) --------------------------------------------------

def recording_from_episode(ep: Episode, *, depth_dtype: str = "float32",
                           depth_scale: float = 0.001) -> dict[str, Any]:
    """An episode as the layout's three files' contents: ``{"episode.json": dict,
    "rgbd.npz": arrays, "tracks.npz": arrays}``.

    Each tracked point's 2D track is its pixel ``track_uv`` at frame 0 and its
    projection at every later frame, with the episode's ``visible`` as visibility;
    ``depth_dtype`` ``"uint16"`` stores depth in units of ``depth_scale`` metres
    (rounded to the nearest unit; beyond 65535 units stored as 0, no depth).
    Conditioning tracks that are actuator paths (``cond_idx = -1``) have no track index
    and are left out.

    Raises:
        ValueError: an unknown ``depth_dtype``, or no conditioning track with an index.
    """
    if depth_dtype not in ("float32", "uint16"):
        raise ValueError(f"depth_dtype must be 'float32' or 'uint16', got {depth_dtype!r}")
    cond = [int(i) for i in np.asarray(ep.cond_idx) if i >= 0]
    if not cond:
        raise ValueError(f"{ep.episode_id}: every conditioning track is an actuator path "
                         "(cond_idx -1), which a 2D track cannot name")
    cams = np.asarray(ep.cam_to_world)
    uv = np.stack([project(np.asarray(ep.tracks)[t], ep.K, cams[t])[0]
                   for t in range(len(cams))]).astype(np.float32)
    uv[0] = ep.track_uv  # frame 0: the query pixels themselves, as a tracker is given them
    depth = np.asarray(ep.depth)
    doc: dict[str, Any] = {"rgbd_layout": LAYOUT_VERSION, "category": ep.meta["category"],
                           "subtype": ep.meta["subtype"], "fps": ep.meta["fps"],
                           "cond_idx": cond, "split": ep.meta["split"]}
    if depth_dtype == "uint16":
        units = np.rint(depth.astype(np.float64) / depth_scale)
        depth = np.where(units <= 65535, units, 0).astype(np.uint16)
        doc["depth_scale"] = depth_scale
    return {EPISODE_FILE: doc,
            RGBD_FILE: {"rgb": np.asarray(ep.rgb), "depth": depth, "K": np.asarray(ep.K),
                        "cam_to_world": cams},
            TRACKS_FILE: {"tracks": uv, "visibility": np.asarray(ep.visible)}}


def write_recording(ep: Episode, root: str | os.PathLike[str], **options: Any) -> Path:
    """Write ``ep`` as ``root/<episode_id>/`` in the layout
    (:func:`recording_from_episode`'s ``options``); each file atomically. Returns the
    episode folder."""
    folder = path_inside(root, check_id(ep.episode_id, str(root)))
    folder.mkdir(parents=True, exist_ok=True)
    files = recording_from_episode(ep, **options)
    write_text_atomic(path_inside(folder, EPISODE_FILE),
                      json.dumps(files[EPISODE_FILE], indent=1) + "\n")
    for name in (RGBD_FILE, TRACKS_FILE):
        buf = io.BytesIO()
        np.savez_compressed(buf, **files[name])
        with atomic_path(path_inside(folder, name)) as tmp:
            tmp.write_bytes(buf.getvalue())
    return folder
