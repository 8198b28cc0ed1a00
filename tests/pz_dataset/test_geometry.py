"""pz_dataset.geometry's rotations and quaternions: each order and backend against the
others and against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from pz_dataset.geometry import (
    matrix_to_quat_xyzw,
    quat_to_matrix,
    quat_z_to,
    random_rotation,
    rotation_between,
)


def _rotations(n: int) -> list[np.ndarray]:
    """Half turns about each axis (the trace <= 0 branches) and ``n`` random rotations."""
    rng = np.random.default_rng(0)
    mats = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    return mats + [random_rotation(rng) for _ in range(n)]


def test_quat_to_matrix_is_batched_and_normalizes():
    q = np.array([[1.0, 0, 0, 0], [0, 0, 0, 2.0], [np.cos(0.3), 0, 0, np.sin(0.3)]])
    R = quat_to_matrix(q)
    assert R.shape == (3, 3, 3)
    np.testing.assert_allclose(R[0], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R[1], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)  # half turn z
    c, s = np.cos(0.6), np.sin(0.6)  # (w, x, y, z) order: a turn of 0.6 rad about z
    np.testing.assert_allclose(R[2], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)


def test_matrix_to_quat_xyzw_inverts_quat_to_matrix():
    for R in _rotations(200):
        x, y, z, w = matrix_to_quat_xyzw(R)
        np.testing.assert_allclose(quat_to_matrix(np.array([w, x, y, z])), R, atol=1e-9)
        assert w >= 0


def test_mujoco_quaternions_agree_with_numpy():
    pytest.importorskip("mujoco")
    from pz_dataset.geometry import mujoco_matrix_to_quat, mujoco_quat_to_matrix

    for R in _rotations(50):
        q = mujoco_matrix_to_quat(R)  # (w, x, y, z)
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(mujoco_quat_to_matrix(q), R, atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(q), R, atol=1e-12)
        xyzw = matrix_to_quat_xyzw(R)
        np.testing.assert_allclose(abs(np.dot(q[[1, 2, 3, 0]], xyzw)), 1.0, atol=1e-12)


def test_quat_z_to_turns_z_onto_the_direction():
    rng = np.random.default_rng(1)
    for v in [*rng.normal(size=(20, 3)), np.array([0, 0, -2.0]), np.array([0, 0, 3.0])]:
        turned = quat_to_matrix(quat_z_to(v)) @ np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(turned, v / np.linalg.norm(v), atol=1e-12)


def test_rotation_between_is_the_smallest_rotation():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b = (u / np.linalg.norm(u) for u in rng.normal(size=(2, 3)))
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ a, b, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        axis = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
        np.testing.assert_allclose(R @ axis, axis, atol=1e-12)  # about a x b
        angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
        assert angle == pytest.approx(np.arccos(np.dot(a, b)), abs=1e-9)
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(rotation_between(z, z), np.eye(3))
    R = rotation_between(z, -z)  # opposite: a half turn
    np.testing.assert_allclose(R @ z, -z, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
