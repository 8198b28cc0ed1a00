"""Drawing one moving shape of the test scene: its kind, size, start and motion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import uniform
from generators.meshes import box, uv_sphere
from generators.test_scene.config import TestSceneConfig
from pz_dataset.geometry import axis_angle_to_matrix, random_rotation

__all__ = ["MovingShape", "sample_shape"]


@dataclass(frozen=True)
class MovingShape:
    """A box or sphere moving at a constant velocity and spin."""

    #: ``box`` or ``sphere``
    kind: str
    #: render mesh: vertices (V, 3) [m], faces (F, 3), texture coordinates (V, 2)
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    #: half extents (3,) [m]
    extent: np.ndarray
    #: position at t = 0 (3,) [m], velocity (3,) [m/s]
    center: np.ndarray
    velocity: np.ndarray
    #: unit spin axis (3,), spin rate [rad/s], orientation at t = 0 (3, 3)
    axis: np.ndarray
    spin: float
    rotation: np.ndarray

    def poses(self, times: np.ndarray) -> np.ndarray:
        """Body-to-world poses (T, 4, 4) at ``times`` (T,) [s]."""
        poses = np.tile(np.eye(4), (len(times), 1, 1))
        for t, tt in enumerate(times):
            poses[t, :3, :3] = axis_angle_to_matrix(self.axis * self.spin * tt) @ self.rotation
            poses[t, :3, 3] = self.center + tt * self.velocity
        return poses


def sample_shape(config: TestSceneConfig, rng: np.random.Generator) -> MovingShape:
    """One shape of ``config.shapes``, its size, its start above the floor and its
    constant velocity and spin."""
    kind = str(rng.choice(list(config.shapes)))
    size = uniform(rng, config.size_m)
    if kind == "box":
        extent = 0.5 * size * rng.uniform(*config.box_aspect, 3)
        verts, faces, uv = box(extent, subdivisions=2)
        radius = float(np.linalg.norm(extent))
    else:
        radius = 0.5 * size
        verts, faces, uv = uv_sphere(radius)
        extent = np.array([radius, radius, radius])
    center = np.array([*rng.uniform(-0.35, 0.35, 2), radius + rng.uniform(0.0, 0.2)])
    heading = rng.uniform(0, 2 * np.pi)
    speed = uniform(rng, config.speed_mps)
    velocity = speed * np.array([np.cos(heading), np.sin(heading), rng.uniform(0, 0.3)])
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    spin = uniform(rng, config.spin_radps)
    return MovingShape(kind, verts, faces, uv, extent, center, velocity, axis, spin,
                       random_rotation(rng))
