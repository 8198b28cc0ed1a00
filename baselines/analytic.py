"""Analytic baselines: no training, only the observed points and the conditioning tracks.

Every function maps the observed points at frame 0, ``points`` (N, 3), and the
conditioning tracks ``cond`` (T, k, 3) (k >= 1; frame 0 is where each track
starts) to predicted tracks (T, N, 3) in world units. Each is a real lower bar
that a learned model must clear.

- :func:`static`: nothing moves.
- :func:`nearest_track`: each point copies the displacement of its nearest
  conditioning point at frame 0 (``mode="nearest"``), or an inverse-distance
  weighted blend of all of them (``mode="idw"``, weights 1 / d^power).
- :func:`rigid_fit`: the rigid motion that best explains the tracks, per frame.
  With k >= 3 tracks not on one line: the least-squares rotation and translation
  (Kabsch, via SVD). With 2 tracks (or k >= 3 on one line, using the two farthest
  apart): the smallest rotation turning the segment's direction at frame 0 into
  its direction at frame t, about the segment's midpoint, plus the midpoint's
  translation (a rotation about the segment itself cannot be seen and is taken as
  none). With 1 track: its translation.

Each is a benchmark entry through :class:`AnalyticModel`, registered in the
``pointzero.models`` entry-point group (``pyproject.toml``) by the factories
:func:`make_static`, :func:`make_nearest_track` and :func:`make_rigid_fit`.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np

from benchmarks.protocol import Scene
from pz_dataset.geometry import rotation_between

__all__ = ["BASELINES", "AnalyticModel", "make_nearest_track", "make_rigid_fit", "make_static",
           "nearest_track", "rigid_fit", "static"]


def _check(points: np.ndarray, cond: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=np.float64)
    c = np.asarray(cond, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if c.ndim != 3 or c.shape[2] != 3 or c.shape[1] < 1 or c.shape[0] < 1:
        raise ValueError(f"cond must have shape (T, k >= 1, 3), got {c.shape}")
    return p, c


def static(points: np.ndarray, cond: np.ndarray) -> np.ndarray:
    """Every point stays where it is: (T, N, 3)."""
    p, c = _check(points, cond)
    return np.repeat(p[None], c.shape[0], axis=0)


def nearest_track(points: np.ndarray, cond: np.ndarray, *, mode: str = "nearest",
                  power: float = 2.0) -> np.ndarray:
    """Points follow the displacement of the nearest track, or an inverse-distance blend."""
    p, c = _check(points, cond)
    disp = c - c[:1]  # (T, k, 3)
    d = np.linalg.norm(p[:, None] - c[0][None], axis=-1)  # (N, k)
    if mode == "nearest":
        w = np.zeros_like(d)
        w[np.arange(len(p)), d.argmin(axis=1)] = 1.0
    elif mode == "idw":
        w = 1.0 / np.maximum(d, 1e-9) ** power
        w /= w.sum(axis=1, keepdims=True)
    else:
        raise ValueError(f"mode must be nearest or idw, got {mode!r}")
    return p[None] + np.einsum("nk,tkd->tnd", w, disp)


def _kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    H = (src - cs).T @ (dst - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cd - R @ cs


def rigid_fit(points: np.ndarray, cond: np.ndarray) -> np.ndarray:
    """Points move with the rigid motion that best explains the tracks: (T, N, 3)."""
    p, c = _check(points, cond)
    T, k, _ = c.shape
    out = np.empty((T, len(p), 3))
    src = c[0]
    centered = src - src.mean(axis=0)
    sv = np.linalg.svd(centered, compute_uv=False) if k >= 2 else np.zeros(1)
    collinear = k < 3 or sv[1] <= 1e-6 * max(sv[0], 1e-300)
    if k >= 2 and collinear:
        d = np.linalg.norm(src[:, None] - src[None], axis=-1)
        a, b = np.unravel_index(int(d.argmax()), d.shape)
    for t in range(T):
        if k == 1:
            R, tr = np.eye(3), c[t, 0] - src[0]
        elif collinear:
            u0 = src[b] - src[a]
            ut = c[t, b] - c[t, a]
            if np.linalg.norm(u0) < 1e-12 or np.linalg.norm(ut) < 1e-12:
                R = np.eye(3)
            else:
                R = rotation_between(u0 / np.linalg.norm(u0), ut / np.linalg.norm(ut))
            m0, mt = 0.5 * (src[a] + src[b]), 0.5 * (c[t, a] + c[t, b])
            tr = mt - R @ m0
        else:
            R, tr = _kabsch(src, c[t])
        out[t] = p @ R.T + tr
    return out


#: entry name -> function (points (N, 3), cond (T, k, 3)) -> tracks (T, N, 3)
BASELINES = {"static": static, "nearest-track": nearest_track, "rigid-fit": rigid_fit}
#: entry name -> the model card's description
_DESCRIPTIONS = {"static": "nothing moves",
                 "nearest-track": "each point follows its nearest conditioning track",
                 "rigid-fit": "the rigid motion that best explains the conditioning tracks"}


class AnalyticModel:
    """An analytic baseline ``f(points (N, 3), cond (T, k, 3)) -> (T, N, 3)`` as a
    benchmark entry (:class:`benchmarks.protocol.Model`); every sample is the same."""

    deterministic = True

    def __init__(self, name: str, fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 description: str):
        self.name = name
        self.fn = fn
        self.card = {"name": name, "parameters": 0, "training_data": "none",
                     "code": "baselines/analytic.py", "description": description}

    def predict(self, scene: Scene, num_samples: int,
                rng: np.random.Generator) -> np.ndarray:
        out = self.fn(scene.points, scene.cond_tracks).astype(np.float32)
        return np.repeat(out[None], num_samples, axis=0)


def _entry(name: str) -> AnalyticModel:
    return AnalyticModel(name, BASELINES[name], _DESCRIPTIONS[name])


#: the ``pointzero.models`` factories of the three entries (pyproject.toml)
make_static = partial(_entry, "static")
make_nearest_track = partial(_entry, "nearest-track")
make_rigid_fit = partial(_entry, "rigid-fit")
