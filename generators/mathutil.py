"""Small math the generators share: range draws, smooth paths, rotations.

Quaternions are (w, x, y, z), MuJoCo's and the schema's order (``actuators``);
Newton's and Warp's transforms take (x, y, z, w), so cloth reorders at its boundary.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fmt_floats", "log_uniform", "matrix_to_quat", "quat_to_matrix", "quat_z_to",
           "smoothstep", "smoothstep_rate", "uniform"]


def uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One draw, uniform in the config range ``[low, high]``."""
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One draw, log-uniform in ``[low, high]`` (both > 0)."""
    return float(np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]))))


def smoothstep(s: np.ndarray | float) -> np.ndarray:
    """``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: 0 -> 0 and 1 -> 1, zero slope at both."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def smoothstep_rate(s: np.ndarray | float) -> np.ndarray:
    """d smoothstep / ds, 0 outside [0, 1]'s interior."""
    s = np.clip(s, 0.0, 1.0)
    return 6.0 * s * (1.0 - s)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the rotation matrix ``R`` (3, 3), by MuJoCo."""
    import mujoco  # the simulator of the generators that need it, imported on first use

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).ravel())
    return q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion ``q`` (w, x, y, z), by MuJoCo."""
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)


def quat_z_to(v: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) turning +z onto the direction of ``v``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.asarray(v, dtype=np.float64) / np.linalg.norm(v)
    c = float(np.dot(z, v))
    if c < -0.999999:  # opposite: half a turn about x
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([*np.cross(z, v), 1.0 + c])  # (x, y, z, w), normalized in this order
    q = q / np.linalg.norm(q)
    return q[[3, 0, 1, 2]]


def fmt_floats(x) -> str:
    """Numbers as one space-separated string of 9 significant digits (MJCF attributes)."""
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))
