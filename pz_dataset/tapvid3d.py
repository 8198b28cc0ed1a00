"""TAPVid-3D interop: episodes as TAPVid-3D ``.npz`` clips, and such clips read back.

TAPVid-3D (Koppula et al., NeurIPS 2024; google-deepmind/tapnet, ``tapnet/tapvid3d``)
stores one clip per ``.npz`` file. The keys, as its generation scripts write them
and its ``evaluate_model.py`` and colab read them:

================== ================ ========= =================================================
key                shape            dtype     meaning
================== ================ ========= =================================================
images_jpeg_bytes  (T,)             bytes     one JPEG per frame
tracks_XYZ         (T, N, 3)        float64   point positions in the camera frame of frame t [m]
visibility         (T, N)           bool      point visible at frame t
queries_xyt        (N, 3)           float64   query pixel (x, y) and query frame t
fx_fy_cx_cy        (4,)             float64   pinhole intrinsics in pixels of the JPEG frames
extrinsics_w2c     (T, 4, 4)        float64   world -> camera per frame (optional)
================== ================ ========= =================================================

Camera axes are OpenCV's (x right, y down, z forward), the same as ours, so a
camera point ``p`` projects to ``(fx * p_x / p_z + cx, fy * p_y / p_z + cy)``.

Converting an episode (:func:`episode_to_npz`) maps world positions into the
camera frame of every frame with the inverse of that frame's ``cam_to_world``
(our cameras are static, but the pose of each frame is used), writes
``extrinsics_w2c`` so that the world positions can be recovered, and sets each
point's query to its first visible frame (frame 0 for every tracked point of a
valid episode, since tracked points are the foreground pixels of frame 0) and
the point's projection there. ``max_points`` keeps the first points, a uniform
random subset because episodes store their points in a seeded random order.
Pixel coordinates keep our convention (pixel centers at integer coordinates);
``cx, cy`` are ours, so projections agree with ``track_uv`` exactly.

Reading (:func:`read_npz`) gives a :class:`Clip` with every key checked for
shape and dtype; JPEG frames are decoded on demand (:meth:`Clip.frames`).
A clip is an untrusted file: it is read by
:func:`pz_dataset.untrusted_npz.read_npz_bounded` (no link followed, shapes and
dtypes checked from the ``.npy`` headers before anything is decompressed, at
most :data:`MAX_CLIP_BYTES`, other members ignored) and without unpickling:
TAPVid-3D's scripts save the JPEGs as a list of ``bytes``, which numpy stores
as a fixed-width bytes array, so their clips read as they are; an object array
is refused with a clear error.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pz_dataset.episode import Episode
from pz_dataset.errors import FormatError
from pz_dataset.files import atomic_path
from pz_dataset.untrusted import path_inside

__all__ = ["NPZ_SUFFIX", "Clip", "TapVid3DFormatError", "episode_to_npz", "read_npz",
           "world_to_camera", "write_npz"]

NPZ_SUFFIX = ".npz"


class TapVid3DFormatError(FormatError, ValueError):
    """A ``.npz`` file is not a valid TAPVid-3D clip."""


@dataclass(frozen=True)
class Clip:
    """One TAPVid-3D clip (see the module docstring for the keys).

    Attributes:
        name: the file's stem (TAPVid-3D matches predictions to clips by file name).
        tracks_xyz: (T, N, 3) float64, camera frame of each frame [m].
        visibility: (T, N) bool.
        queries_xyt: (N, 3) float64: pixel x, pixel y, query frame.
        fx_fy_cx_cy: (4,) float64 intrinsics in pixels of the stored frames.
        images_jpeg_bytes: T JPEG-encoded frames.
        extrinsics_w2c: (T, 4, 4) float64 world -> camera, or None (static camera
            without a world frame, as in TAPVid-3D's Panoptic Studio clips).
    """

    name: str
    tracks_xyz: np.ndarray
    visibility: np.ndarray
    queries_xyt: np.ndarray
    fx_fy_cx_cy: np.ndarray
    images_jpeg_bytes: tuple[bytes, ...]
    extrinsics_w2c: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.tracks_xyz.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.tracks_xyz.shape[1])

    def image_hw(self) -> tuple[int, int]:
        """(height, width) of the frames, from the first JPEG's header.

        Raises:
            TapVid3DFormatError: the first frame is not a readable image.
        """
        from PIL import Image

        try:
            with Image.open(io.BytesIO(self.images_jpeg_bytes[0])) as im:
                return int(im.height), int(im.width)
        except (OSError, ValueError, Image.DecompressionBombError) as exc:
            raise TapVid3DFormatError(f"{self.name}: frame 0 is not a readable JPEG "
                                      f"({exc})") from None

    def frames(self) -> np.ndarray:
        """The decoded frames, (T, H, W, 3) uint8 RGB."""
        from PIL import Image

        out = []
        for b in self.images_jpeg_bytes:
            with Image.open(io.BytesIO(b)) as im:
                out.append(np.asarray(im.convert("RGB")))
        return np.stack(out)

    def tracks_world(self) -> np.ndarray:
        """(T, N, 3) positions in the world frame, through ``extrinsics_w2c``."""
        if self.extrinsics_w2c is None:
            raise TapVid3DFormatError(f"{self.name}: the clip has no extrinsics_w2c, so "
                                      "it has no world frame (static camera)")
        c2w = np.linalg.inv(self.extrinsics_w2c)
        return np.einsum("tij,tnj->tni", c2w[:, :3, :3], self.tracks_xyz) + c2w[:, None, :3, 3]


def world_to_camera(points: np.ndarray, cam_to_world: np.ndarray) -> np.ndarray:
    """World points (..., T, N, 3) into the camera frame of each frame t, given the
    camera poses ``cam_to_world`` (T, 4, 4); float64."""
    c2w = np.asarray(cam_to_world, np.float64)
    rot, trans = c2w[:, :3, :3], c2w[:, :3, 3]
    p = np.asarray(points, np.float64) - trans[:, None, :]
    # R^T (p - t): the rigid inverse, exact for a rotation R
    return np.einsum("tji,...tnj->...tni", rot, p)


def _jpeg(frame: np.ndarray, quality: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(frame, np.uint8)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def episode_to_npz(ep: Episode, *, max_points: int | None = None,
                   jpeg_quality: int = 95) -> dict[str, np.ndarray]:
    """The TAPVid-3D arrays of one episode (see the module docstring)."""
    if max_points is not None and max_points < 1:
        raise ValueError(f"max_points must be >= 1, got {max_points}")
    if not 1 <= jpeg_quality <= 100:
        raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality}")
    n = int(np.asarray(ep.track_uv).shape[0])
    keep = slice(0, n if max_points is None else min(n, max_points))
    tracks = np.asarray(ep.tracks)[:, keep]
    visible = np.asarray(ep.visible)[:, keep].astype(bool)
    c2w = np.asarray(ep.cam_to_world, np.float64)
    K = np.asarray(ep.K, np.float64)
    xyz = world_to_camera(tracks, c2w)
    t_query = np.where(visible.any(axis=0), visible.argmax(axis=0), 0)
    at_query = xyz[t_query, np.arange(xyz.shape[1])]
    z = at_query[:, 2]
    if np.any(z <= 0):
        raise ValueError(f"{ep.episode_id}: {int((z <= 0).sum())} points lie behind the "
                         "camera at their query frame")
    qx = K[0, 0] * at_query[:, 0] / z + K[0, 2]
    qy = K[1, 1] * at_query[:, 1] / z + K[1, 2]
    rgb = np.asarray(ep.rgb)
    jpegs = [_jpeg(f, jpeg_quality) for f in rgb]
    return {
        # fixed-width bytes (numpy strips only trailing NULs, and a JPEG ends in FF D9),
        # so the file loads without allow_pickle
        "images_jpeg_bytes": np.array(jpegs, dtype=np.bytes_),
        "tracks_XYZ": xyz,
        "visibility": visible,
        "queries_xyt": np.stack([qx, qy, t_query.astype(np.float64)], axis=-1),
        "fx_fy_cx_cy": np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], np.float64),
        "extrinsics_w2c": np.linalg.inv(c2w),
    }


def write_npz(arrays: dict[str, np.ndarray], path: str | os.PathLike[str]) -> Path:
    """Write TAPVid-3D arrays to ``path`` atomically (uncompressed, as TAPVid-3D's
    scripts write them); returns the path.

    Raises:
        InvalidName: ``path`` is a symbolic link (it is never written through).
    """
    final = Path(path)
    final = path_inside(final.parent, final.name)
    with atomic_path(final, fsync=True) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return final


#: bytes a clip's arrays may declare at most (TAPVid-3D's largest clips hold far less)
MAX_CLIP_BYTES = 1 << 30
_CLIP_KEYS = ("tracks_XYZ", "tracks_xyz", "visibility", "queries_xyt", "fx_fy_cx_cy",
              "intrinsics", "images_jpeg_bytes", "extrinsics_w2c")
_NUMBERS = "iuf"


def _clip_keys(headers) -> tuple[str, str]:
    """The spellings of the tracks and intrinsics keys a clip uses."""
    xyz = "tracks_XYZ" if "tracks_XYZ" in headers or "tracks_xyz" not in headers \
        else "tracks_xyz"
    intr = "fx_fy_cx_cy" if "fx_fy_cx_cy" in headers or "intrinsics" not in headers \
        else "intrinsics"
    return xyz, intr


def _check_clip_headers(headers) -> None:
    """Refuse a clip whose shapes and dtypes do not fit together, from the headers."""
    xyz_key, k_key = _clip_keys(headers)
    for key in (xyz_key, k_key):
        if key not in headers:
            raise TapVid3DFormatError(f"no key {key!r} (has {', '.join(sorted(headers))})")
    for key, h in headers.items():
        if key == "images_jpeg_bytes" and h.dtype.kind != "S":
            raise TapVid3DFormatError(f"{key} must be fixed-width bytes (one JPEG per frame), "
                                      f"got {h.dtype}")
        if key != "images_jpeg_bytes" and h.dtype.kind not in (
                "b" + _NUMBERS if key == "visibility" else _NUMBERS):
            raise TapVid3DFormatError(f"{key} must hold numbers, got {h.dtype}")
    xyz = headers[xyz_key].shape
    if len(xyz) != 3 or xyz[-1] != 3:
        raise TapVid3DFormatError(f"{xyz_key} must be (T, N, 3), got {xyz}")
    T, N = xyz[:2]
    if T < 1 or N < 1:
        raise TapVid3DFormatError(f"{xyz_key} has shape {xyz}: a clip needs at least one "
                                  "frame and one point")
    for key, shape, dims in (("visibility", (T, N), "(T, N)"), ("queries_xyt", (N, 3), "(N, 3)"),
                             ("extrinsics_w2c", (T, 4, 4), "(T, 4, 4)")):
        if key in headers and headers[key].shape != shape:
            raise TapVid3DFormatError(f"{key} must be {dims} = {shape}, got "
                                      f"{headers[key].shape}")
    if math.prod(headers[k_key].shape) != 4:
        raise TapVid3DFormatError(f"{k_key} must hold fx, fy, cx, cy, got "
                                  f"{headers[k_key].shape}")
    if headers["images_jpeg_bytes"].shape != (T,):
        raise TapVid3DFormatError(f"images_jpeg_bytes must be (T,) = ({T},), one JPEG per "
                                  f"frame of the tracks, got {headers['images_jpeg_bytes'].shape}")


def read_npz(path: str | os.PathLike[str], *, max_bytes: int = MAX_CLIP_BYTES) -> Clip:
    """Read and check one TAPVid-3D ``.npz`` clip, an untrusted file.

    Accepts the key spellings of TAPVid-3D's README as well (``tracks_xyz``,
    ``intrinsics``) where the files lack the ones its code reads. The file is read
    with :func:`pz_dataset.untrusted_npz.read_npz_bounded`: a link or special file is
    refused, members other than the clip's keys are ignored, and every shape and
    dtype is checked from the ``.npy`` headers before anything is decompressed.

    Args:
        path: the clip.
        max_bytes: the most bytes the clip's arrays may declare together.

    Raises:
        TapVid3DFormatError: not a readable file, a key missing, a shape or dtype
            wrong, more than ``max_bytes``, or values out of range; the file named.
    """
    from pz_dataset.errors import UntrustedInputError
    from pz_dataset.untrusted_npz import read_npz_bounded

    where = os.fspath(path)
    try:
        z = read_npz_bounded(path, where, _CLIP_KEYS, max_bytes=max_bytes,
                             required=("visibility", "queries_xyt", "images_jpeg_bytes"),
                             check=_check_clip_headers)
    except UntrustedInputError as exc:  # the header check's errors too, with the file
        raise TapVid3DFormatError(str(exc)) from None
    xyz_key, k_key = _clip_keys(z)
    xyz = np.asarray(z[xyz_key], np.float64)
    vis = z["visibility"]
    queries = np.asarray(z["queries_xyt"], np.float64)
    intr = np.asarray(z[k_key], np.float64).reshape(-1)
    w2c = np.asarray(z["extrinsics_w2c"], np.float64) if "extrinsics_w2c" in z else None
    if vis.dtype != bool and not np.isin(vis, (0, 1)).all():
        raise TapVid3DFormatError(f"{where}: visibility must be boolean, got {vis.dtype} "
                                  "values other than 0 and 1")
    if not np.isfinite(xyz).all():
        raise TapVid3DFormatError(f"{where}: {xyz_key} holds NaN or infinite values")
    frames = tuple(bytes(b) for b in z["images_jpeg_bytes"])
    return Clip(Path(where).stem, xyz, vis.astype(bool), queries, intr, frames, w2c)
