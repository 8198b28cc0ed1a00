"""Coordinate frames of training samples and model inputs: ``"camera"`` or ``"world"``.

- ``"camera"`` (the default, as in the paper): the OpenCV frame of the frame-0
  camera, x right, y down, z forward [m], origin at the camera centre. These are
  the coordinates of a point cloud unprojected from depth with ``K`` alone, what
  a user of a real RGB-D camera has without calibrating its pose.
- ``"world"``: the episode's world frame [m], right-handed, z up, gravity -z.

Whatever the frame, a sample or a converted scene carries ``to_world``, the
4x4 rigid map of its coordinates to world metres: ``cam_to_world[0]`` in the
camera frame, the identity in the world frame. ``x_world = x @ R.T + t`` with
``R = to_world[:3, :3]`` and ``t = to_world[:3, 3]``.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from pz_dataset.geometry import rotation_error

__all__ = ["DEFAULT_FRAME", "FRAMES", "LEGACY_FRAME", "Frame", "check_frame", "from_frame",
           "frame_to_world", "to_frame"]

Frame = Literal["camera", "world"]
#: every frame name
FRAMES: tuple[str, ...] = get_args(Frame)
#: the paper's frame, the default of the loader, the configs and the entries
DEFAULT_FRAME: Frame = "camera"
#: the frame of configs and checkpoints written before the option existed (world only)
LEGACY_FRAME: Frame = "world"
#: largest deviation of a pose's rotation from orthonormal that is accepted
_RIGID_TOL = 1e-3


def check_frame(frame: object, where: str = "frame") -> Frame:
    """``frame`` if it names a frame.

    Raises:
        ValueError: anything else (the message names ``where`` and the choices).
    """
    if frame not in FRAMES:
        raise ValueError(f"{where} must be one of {', '.join(map(repr, FRAMES))}, "
                         f"got {frame!r}")
    return frame  # type: ignore[return-value]


def frame_to_world(frame: Frame, cam_to_world: np.ndarray, *, where: str = "scene") -> np.ndarray:
    """The 4x4 float64 map from ``frame`` coordinates to world metres.

    Args:
        frame: ``"camera"`` or ``"world"``.
        cam_to_world: the frame-0 camera pose, shape (4, 4) (OpenCV axes).
        where: what the pose belongs to, for error messages.

    Raises:
        ValueError: an unknown frame, or (camera frame) a pose that is not a finite
            rigid transform.
    """
    check_frame(frame)
    if frame == "world":
        return np.eye(4)
    pose = np.asarray(cam_to_world, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"{where}: cam_to_world of frame 0 must have shape (4, 4), got "
                         f"{pose.shape}")
    if not np.isfinite(pose).all():
        raise ValueError(f"{where}: cam_to_world of frame 0 is not finite")
    if rotation_error(pose[:3, :3]) > _RIGID_TOL or abs(np.linalg.det(pose[:3, :3]) - 1) > 0.01:
        raise ValueError(f"{where}: cam_to_world of frame 0 is not a rigid transform (its "
                         "rotation part is not a rotation)")
    return pose


def to_frame(x: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """World points [m] (..., 3) -> the frame of ``to_world``, float64: ``(x - t) @ R``."""
    T = np.asarray(to_world, dtype=np.float64)
    return (np.asarray(x, dtype=np.float64) - T[:3, 3]) @ T[:3, :3]


def from_frame(x: np.ndarray, to_world: np.ndarray) -> np.ndarray:
    """Points [m] (..., 3) in the frame of ``to_world`` -> world, float64: ``x @ R.T + t``."""
    T = np.asarray(to_world, dtype=np.float64)
    return np.asarray(x, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
