"""Analytic baselines recover the motions they model."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.analytic import BASELINES, nearest_track, rigid_fit, static
from pz_dataset.geometry import axis_angle_to_matrix


def _motion(T=6, seed=0):
    rng = np.random.default_rng(seed)
    Rs = [axis_angle_to_matrix(np.array([0.1, -0.3, 0.5]) * t / T) for t in range(T)]
    ts = [np.array([0.2, 0.0, -0.1]) * t / T for t in range(T)]
    pts = rng.normal(size=(100, 3))
    tracks = np.stack([pts @ R.T + tr for R, tr in zip(Rs, ts, strict=True)])
    return pts, tracks


def test_static_and_shapes():
    pts, tracks = _motion()
    for name, f in BASELINES.items():
        out = f(pts, tracks[:, :2])
        assert out.shape == tracks.shape, name
        np.testing.assert_allclose(out[0], pts, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(static(pts, tracks[:, :1])[-1], pts)
    with pytest.raises(ValueError, match="cond"):
        static(pts, np.zeros((5, 0, 3)))
    with pytest.raises(ValueError, match="points"):
        static(np.zeros((5, 2)), tracks[:, :1])


def test_rigid_fit_recovers_a_rigid_motion_from_three_tracks():
    pts, tracks = _motion()
    out = rigid_fit(pts, tracks[:, [3, 40, 77]])
    np.testing.assert_allclose(out, tracks, atol=1e-9)


def test_rigid_fit_rules_for_one_and_two_tracks():
    pts, _ = _motion()
    T = 5
    shift = np.linspace(0, 1, T)[:, None] * np.array([1.0, 2.0, 0.0])
    one = pts[None, :1] + shift[:, None]
    np.testing.assert_allclose(rigid_fit(pts, one), pts[None] + shift[:, None], atol=1e-12)
    # a rotation about z through the origin: two tracks on the x axis see all of it
    Rs = [axis_angle_to_matrix(np.array([0, 0, 0.4 * t])) for t in range(T)]
    seg = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    two = np.stack([seg @ R.T for R in Rs])
    expect = np.stack([pts @ R.T for R in Rs])
    np.testing.assert_allclose(rigid_fit(pts, two), expect, atol=1e-9)


def test_nearest_track_copies_or_blends_displacements():
    pts = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    cond = np.stack([np.array([[0.0, 0, 1], [10.0, 0, 1]]),
                     np.array([[1.0, 0, 1], [10.0, 0, 3]])])
    near = nearest_track(pts, cond)
    np.testing.assert_allclose(near[1], [[1.0, 0, 0], [10.0, 0, 2]])
    blend = nearest_track(pts, cond, mode="idw")
    assert 0 < blend[1, 0, 2] < 2 and 0 < blend[1, 1, 0] - 10 < 1
    with pytest.raises(ValueError, match="mode"):
        nearest_track(pts, cond, mode="mean")
