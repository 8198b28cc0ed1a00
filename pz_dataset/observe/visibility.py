"""Per-frame visibility of tracked points by a depth test."""

from __future__ import annotations

import numpy as np

from pz_dataset.geometry import in_image, project

#: A point is visible when the rendered depth at its pixel is within
#: ``abs_tol + rel_tol * z`` of the point's own depth (same instance).
DEFAULT_ABS_TOL = 0.005  # m
DEFAULT_REL_TOL = 0.02


def depth_test_visibility(points: np.ndarray, point_instance: np.ndarray, depth: np.ndarray,
                          instance: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray, *,
                          abs_tol: float = DEFAULT_ABS_TOL,
                          rel_tol: float = DEFAULT_REL_TOL) -> np.ndarray:
    """Whether each point is seen at one frame.

    A point is visible when it projects inside the image, in front of the
    camera, onto a pixel of its own instance whose rendered depth agrees with
    the point's depth within the tolerance.

    Args:
        points: world positions [m], shape (N, 3).
        point_instance: instance id of each point, shape (N,).
        depth: rendered z-depth of the frame [m], shape (H, W).
        instance: rendered instance ids of the frame, shape (H, W).
        K: intrinsics, shape (3, 3); cam_to_world: pose of the frame, shape (4, 4).

    Returns:
        bool, shape (N,).
    """
    H, W = depth.shape
    uv, z = project(points, K, cam_to_world)
    ok = in_image(uv, z, H, W)
    col = np.clip(np.rint(uv[:, 0]), 0, W - 1).astype(np.int64)
    row = np.clip(np.rint(uv[:, 1]), 0, H - 1).astype(np.int64)
    d = depth[row, col]
    ok &= instance[row, col] == point_instance
    ok &= np.abs(d - z) <= abs_tol + rel_tol * z
    return ok
