"""Camera geometry shared by generators, the validator and the loader.

Conventions (docs/format.md): OpenCV pinhole camera, x right, y down, z forward;
pixel centers sit at integer (u, v), so pixel (row i, column j) is (u, v) = (j, i)
and the image covers u in [-0.5, W - 0.5), v in [-0.5, H - 0.5). World frame is
right-handed with z up. Units are meters.
"""

from __future__ import annotations

import numpy as np


def unproject(uv: np.ndarray, depth: np.ndarray, K: np.ndarray,
              cam_to_world: np.ndarray) -> np.ndarray:
    """Lift pixels with z-depth to world points.

    Args:
        uv: pixel coordinates [px], shape (..., 2).
        depth: z-depth along the optical axis [m], shape (...).
        K: intrinsics [px], shape (3, 3).
        cam_to_world: camera pose, shape (4, 4).

    Returns:
        World points [m], shape (..., 3), float64.
    """
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * (uv[..., 1] - K[1, 2]) / K[1, 1]) / K[0, 0]
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    cam = np.stack([x * z, y * z, z], axis=-1)
    return transform_points(np.asarray(cam_to_world, dtype=np.float64), cam)


def project(points: np.ndarray, K: np.ndarray,
            cam_to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image.

    Args:
        points: world points [m], shape (..., 3).
        K: intrinsics [px], shape (3, 3).
        cam_to_world: camera pose, shape (4, 4).

    Returns:
        ``(uv, z)``: pixel coordinates [px], shape (..., 2), and z-depth [m],
        shape (...). Points behind the camera get ``z <= 0`` and meaningless uv.
    """
    world_to_cam = invert_rigid(np.asarray(cam_to_world, dtype=np.float64))
    cam = transform_points(world_to_cam, np.asarray(points, dtype=np.float64))
    z = cam[..., 2]
    safe = np.where(np.abs(z) > 1e-12, z, 1e-12)
    pix = cam @ np.asarray(K, dtype=np.float64).T
    uv = pix[..., :2] / safe[..., None]
    return uv, z


def in_image(uv: np.ndarray, z: np.ndarray, height: int, width: int) -> np.ndarray:
    """Whether projected points lie in front of the camera and inside the image."""
    u, v = uv[..., 0], uv[..., 1]
    return (z > 0) & (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points of shape (..., 3)."""
    return points @ T[:3, :3].T + T[:3, 3]


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (rotation + translation)."""
    out = np.eye(4, dtype=np.float64)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def look_at(eye: np.ndarray, target: np.ndarray,
            up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV camera-to-world pose at ``eye`` looking at ``target``.

    Returns:
        4x4 float64 pose whose z axis points from eye to target and whose y axis
        points down in the image (towards ``-up``).
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(right) < 1e-8:  # looking straight along up: pick any right
        right = np.cross(forward, np.array([1.0, 0.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, forward, eye
    return T


def intrinsics_from_fov(fov_y: float, height: int, width: int,
                        principal_offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Pinhole K with square pixels from a vertical field of view [rad].

    ``principal_offset`` shifts the principal point from the image center [px].
    """
    f = 0.5 * height / np.tan(0.5 * fov_y)
    cx = (width - 1) / 2.0 + principal_offset[0]
    cy = (height - 1) / 2.0 + principal_offset[1]
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def rotation_error(R: np.ndarray) -> np.ndarray:
    """Max deviation of ``R^T R`` from identity, per matrix, for shape (..., 3, 3)."""
    eye = np.eye(3)
    RtR = np.swapaxes(R, -1, -2) @ R
    return np.abs(RtR - eye).max(axis=(-1, -2))


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for a rotation vector of shape (3,) [rad]."""
    theta = float(np.linalg.norm(axis_angle))
    if theta < 1e-12:
        return np.eye(3)
    k = np.asarray(axis_angle, dtype=np.float64) / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * (Kx @ Kx)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random rotation matrix (3, 3) from a unit quaternion."""
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
