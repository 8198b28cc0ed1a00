"""Camera geometry and rotations shared by generators, the validator, the loader, the
exporters and the models.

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


# Quaternions. The schema's order is (w, x, y, z) (``actuators``, MuJoCo); Newton, Warp
# and Foxglove take (x, y, z, w). Each function says its order in its name or docstring.


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) in (w, x, y, z) order,
    normalized first, in numpy (batched)."""
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion in (x, y, z, w) order, w >= 0, of a rotation matrix (3, 3), in
    numpy (Foxglove's order)."""
    R = np.asarray(R, np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def mujoco_matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the rotation matrix ``R`` (3, 3), by MuJoCo's
    ``mju_mat2Quat``: the generators' MJCF and actuator poses depend on its arithmetic bit
    for bit (MuJoCo, of the ``gen`` extra, is imported on first use)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).ravel())
    return q


def mujoco_quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion ``q`` (w, x, y, z), by MuJoCo's
    ``mju_quat2Mat`` (the generators' arithmetic; :func:`quat_to_matrix` is the batched
    numpy one for everything else)."""
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)


def quat_z_to(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) turning +z onto the direction of ``v`` (3,)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.asarray(v, dtype=np.float64) / np.linalg.norm(v)
    c = float(np.dot(z, v))
    if c < -0.999999:  # opposite: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([*np.cross(z, v), 1.0 + c])  # (x, y, z, w), normalized in this order
    q = q / np.linalg.norm(q)
    return q[[3, 0, 1, 2]]


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix (3, 3) taking unit vector ``a`` (3,) to unit vector
    ``b`` (3,); half a turn about an axis perpendicular to ``a`` when they are opposite."""
    v = np.cross(a, b)
    s, cos = np.linalg.norm(v), float(np.dot(a, b))
    if s < 1e-12:
        if cos > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    ang = np.arctan2(s, cos)
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K
