"""Grasp points and scripted action trajectories for the cloth generator.

An :class:`ActionPlan` tells, for any time ``t`` after the recording starts,
which particles are held and where they are (fold, lift, drop), or where the
pusher is (push). Every path is smooth: positions follow a smoothstep in time,
so velocities start and end at zero.

Grasp modes pick the grasped vertex on the rest pattern:

- ``corner``: outline vertices where the outline turns most sharply;
- ``edge``: any outline vertex;
- ``keypoint``: vertices on the outline's convex hull (sleeve ends, hem and waist
  corners, shoulders: the points a folding robot reaches for);
- ``random``: any vertex.

A gripper holds every particle within ``grasp_radius_m`` of the grasped vertex.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from generators.mathutil import smoothstep, smoothstep_rate
from pz_dataset.geometry import quat_z_to

ACTIONS = ("fold", "lift", "drop", "push")
GRASP_MODES = ("corner", "edge", "keypoint", "random")

#: gripper pointing down: rotation by pi about x, quaternion (w, x, y, z)
DOWN_WXYZ = np.array([0.0, 1.0, 0.0, 0.0])


def boundary_loop(faces: np.ndarray) -> np.ndarray:
    """Vertices of the longest boundary loop, in order."""
    f = np.asarray(faces)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(directed, axis=1)
    uniq, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inv.ravel()] == 1]
    nxt = {int(a): int(b) for a, b in boundary}
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen and v in nxt:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(loop)
    return np.asarray(max(loops, key=len), dtype=np.int64)


def turning_angles(points2d: np.ndarray, loop: np.ndarray, span: int = 2) -> np.ndarray:
    """Absolute turning angle [rad] of the outline at each loop vertex, measured between
    neighbors ``span`` steps away (robust to the resampled outline's small steps)."""
    p = points2d[loop]
    a = p - np.roll(p, span, axis=0)
    b = np.roll(p, -span, axis=0) - p
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = (a * b).sum(axis=1)
    return np.abs(np.arctan2(cross, dot))


def grasp_candidates(rest: np.ndarray, faces: np.ndarray, mode: str) -> np.ndarray:
    """Vertex ids a grasp of ``mode`` may pick on the rest pattern ``rest`` (V, 3)."""
    if mode not in GRASP_MODES:
        raise ValueError(f"unknown grasp mode {mode!r}; known: {', '.join(GRASP_MODES)}")
    if mode == "random":
        return np.arange(len(rest))
    loop = boundary_loop(faces)
    if mode == "edge":
        return loop
    p2 = rest[:, :2]
    if mode == "corner":
        ang = turning_angles(p2, loop)
        # local maxima above 30 degrees, else the four sharpest turns
        peak = (ang >= np.roll(ang, 1)) & (ang >= np.roll(ang, -1)) & (ang > np.deg2rad(30))
        picked = loop[peak]
        if len(picked) < 2:
            picked = loop[np.argsort(-ang)[:4]]
        return _dedupe(picked, p2, min_dist=0.03)
    from scipy.spatial import ConvexHull

    hull = ConvexHull(p2[loop]).vertices
    return _dedupe(loop[hull], p2, min_dist=0.05)


def _dedupe(ids: np.ndarray, p2: np.ndarray, min_dist: float) -> np.ndarray:
    keep: list[int] = []
    for i in ids:
        if all(np.linalg.norm(p2[i] - p2[j]) >= min_dist for j in keep):
            keep.append(int(i))
    return np.asarray(keep, dtype=np.int64)


@dataclass(frozen=True)
class Pusher:
    """The kinematic capsule of a push: it slides ``distance_m`` along ``direction``.

    Attributes:
        start: the capsule's center at t = 0 [m], shape (3,).
        direction: the horizontal unit push direction, shape (3,).
        distance_m: how far the center travels [m].
        radius_m: the capsule's radius [m].
        half_length_m: half the length of its cylinder part [m].
    """

    start: np.ndarray
    direction: np.ndarray
    distance_m: float
    radius_m: float
    half_length_m: float


@dataclass(frozen=True)
class ActionPlan:
    """A scripted action, from ``t = 0`` (first recorded frame) to ``duration_s``.

    Attributes:
        kind: fold, lift, drop or push.
        grasp_vertices: the grasped vertex of each gripper (cloth-local ids), shape (G,).
        held: per gripper, the held particle ids (cloth-local).
        start: per gripper, the grasp point at t = 0 [m], shape (G, 3).
        held_start: per gripper, the held particles' positions at t = 0 [m].
        duration_s: the motion lasts this long.
        release_s: the grippers open at this time (drop), else infinity.
        params: the action's parameters: ``lift_offset`` (lift, drop), ``fold_mid``,
            ``arc_height_ratio`` and ``end_lift_m`` (fold), ``direction`` and
            ``distance_m`` (push), and the ``grasp_mode``.
        pusher: the pusher of a push, else None.
    """

    kind: str
    grasp_vertices: np.ndarray
    held: tuple[np.ndarray, ...]
    start: np.ndarray
    held_start: tuple[np.ndarray, ...]
    duration_s: float
    release_s: float = np.inf
    params: dict = field(default_factory=dict)
    pusher: Pusher | None = None

    def sigma(self, t: float | np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(t, dtype=np.float64) / self.duration_s, 0.0, 1.0)

    def grasp_points(self, t: float | np.ndarray) -> np.ndarray:
        """Commanded grasp points [m], shape (..., G, 3) (the pusher's front for push)."""
        t = np.asarray(t, dtype=np.float64)
        s = self.sigma(t)
        if self.kind == "push":
            p = self.pusher
            c = p.start + p.direction * p.distance_m * smoothstep(s)[..., None]
            return (c + p.direction * p.radius_m)[..., None, :]
        return self.start + self._offset(s)

    def grasp_velocities(self, t: float) -> np.ndarray:
        eps = 1e-5
        return (self.grasp_points(t + eps) - self.grasp_points(t - eps)) / (2 * eps)

    def _offset(self, s: np.ndarray) -> np.ndarray:
        p = self.params
        g = smoothstep(s)[..., None, None]
        if self.kind in ("lift", "drop"):
            return g * np.asarray(p["lift_offset"])
        # fold: half a turn around the fold line, in the vertical plane of start -> target
        mid = np.asarray(p["fold_mid"])
        rel = self.start - mid  # (G, 3), horizontal
        ang = np.pi * smoothstep(s)[..., None, None]
        up = np.array([0.0, 0.0, 1.0])
        height = float(p["arc_height_ratio"])
        lift = float(p["end_lift_m"]) * smoothstep(s)[..., None, None]
        pos = mid + rel * np.cos(ang) + up * np.linalg.norm(rel, axis=-1, keepdims=True) \
            * height * np.sin(ang) + up * lift
        return pos - self.start

    def held_now(self, t: float) -> bool:
        return self.kind != "push" and t < self.release_s

    def pusher_pose(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pusher center [m], quaternion (x, y, z, w) and velocity [m/s] at time t."""
        p = self.pusher
        s = float(self.sigma(t))
        c = p.start + p.direction * p.distance_m * float(smoothstep(s))
        v = p.direction * p.distance_m * float(smoothstep_rate(s)) / self.duration_s
        if s >= 1.0:
            v = np.zeros(3)
        return c, self._pusher_quat_xyzw(), v

    def pusher_poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`pusher_pose` at each of the times ``t`` (S,), vectorized, the same float64
        numbers: centers (S, 3), the quaternion (x, y, z, w) (4,), velocities (S, 3)."""
        p = self.pusher
        s = self.sigma(np.asarray(t, dtype=np.float64))
        c = p.start + p.direction * p.distance_m * smoothstep(s)[:, None]
        v = p.direction * p.distance_m * smoothstep_rate(s)[:, None] / self.duration_s
        v[s >= 1.0] = 0.0
        return c, self._pusher_quat_xyzw(), v

    def _pusher_quat_xyzw(self) -> np.ndarray:
        # the capsule's axis (its local z) lies horizontal, across the push direction
        d = self.pusher.direction
        axis_dir = np.array([-d[1], d[0], 0.0])
        return quat_z_to(axis_dir)[[1, 2, 3, 0]]  # Newton's (x, y, z, w)

    def actuators(self, times: np.ndarray) -> np.ndarray:
        """Gripper or pusher poses at ``times``: shape (T, G, 8) = xyz, quaternion wxyz,
        closure (1 holding, 0 open; the pusher reports 0)."""
        times = np.asarray(times, dtype=np.float64)
        if self.kind == "push":
            out = np.zeros((len(times), 1, 8))
            q = self._pusher_quat_xyzw()
            for k, t in enumerate(times):
                out[k, 0, :3] = self.pusher_pose(float(t))[0]
                out[k, 0, 3:7] = [q[3], q[0], q[1], q[2]]
            return out
        pts = self.grasp_points(times)
        out = np.zeros((len(times), pts.shape[1], 8))
        out[..., :3] = pts
        out[..., 3:7] = DOWN_WXYZ
        out[..., 7] = (times < self.release_s).astype(np.float64)[:, None]
        return out


def held_patch(points: np.ndarray, vertex: int, radius: float) -> np.ndarray:
    """Particles within ``radius`` of ``vertex`` (always including it)."""
    d = np.linalg.norm(points - points[vertex], axis=1)
    ids = np.nonzero(d <= radius)[0]
    return ids if vertex in ids else np.append(ids, vertex)
