"""Drawing a rigid scene: the bodies (shape, pose, release velocity, material), then
the floor's friction, in this order from the episode's ``rng``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import uniform
from generators.rigid.config import RigidConfig
from generators.rigid.shapes import RigidShape, load_user_meshes, make_shape, user_shape
from pz_dataset.geometry import mujoco_matrix_to_quat, random_rotation

__all__ = ["Body", "RigidWorld", "sample_bodies", "sample_world"]


@dataclass(frozen=True)
class Body:
    """One free body: its shape, material and initial state."""

    shape: RigidShape
    position: np.ndarray  # (3,) [m]
    quat: np.ndarray  # (4,) w, x, y, z
    velocity: np.ndarray  # (3,) [m/s]
    angular_velocity: np.ndarray  # (3,) [rad/s], world frame
    density: float  # [kg/m^3]
    friction: float
    damping_ratio: float  # MuJoCo contact solref damping ratio: < 1 bounces


@dataclass(frozen=True)
class RigidWorld:
    """The sampled scene: the bodies at release and the floor's friction."""

    bodies: tuple[Body, ...]
    #: sliding friction coefficient of the floor
    floor_friction: float


def _sample_body(config: RigidConfig, user: list, placed: list[Body],
                 rng: np.random.Generator) -> Body:
    """One body, released clear of the bodies ``placed`` so far (``user``: the loaded
    user meshes)."""
    size = uniform(rng, config.size_m)
    if user and (not config.families or rng.random() < config.mesh_probability):
        shape = user_shape(user[int(rng.integers(len(user)))], size)
    else:
        shape = make_shape(str(rng.choice(list(config.families))), size, rng)
    R = random_rotation(rng)
    low = float((shape.vertices @ R.T)[:, 2].min())
    for _try in range(50):  # a release spot clear of the bodies placed so far
        xy = rng.uniform(-1, 1, 2) * config.spawn_radius_m
        z = uniform(rng, config.drop_height_m) - low
        pos = np.array([*xy, z])
        if all(np.linalg.norm(pos - b.position) > shape.radius + b.shape.radius
               for b in placed):
            break
        pos[2] += 2 * shape.radius * (_try + 1)  # stack upwards
        if all(np.linalg.norm(pos - b.position) > shape.radius + b.shape.radius
               for b in placed):
            break
    vel, omega = np.zeros(3), np.zeros(3)
    if rng.random() < config.throw_probability:
        if config.throw_box_mps > 0:  # Kubric MOVi's toss (movi_def_worker.py:264)
            a = config.throw_box_mps
            horizontal = rng.uniform(-a, a, 2) - pos[:2]
        else:  # aimed at the center, within 0.6 rad
            to_center = -pos[:2] / max(np.linalg.norm(pos[:2]), 1e-6)
            ang = rng.uniform(-0.6, 0.6)
            c, s = np.cos(ang), np.sin(ang)
            d = np.array([c * to_center[0] - s * to_center[1],
                          s * to_center[0] + c * to_center[1]])
            horizontal = d * uniform(rng, config.throw_speed_mps)
        vel = np.array([*horizontal, uniform(rng, config.throw_up_mps)])
        axis = rng.standard_normal(3)
        omega = axis / np.linalg.norm(axis) * uniform(rng, config.spin_radps)
    q = mujoco_matrix_to_quat(R)
    return Body(shape, pos, q, vel, omega, uniform(rng, config.density),
                uniform(rng, config.friction), uniform(rng, config.damping_ratio))


def sample_bodies(config: RigidConfig, rng: np.random.Generator) -> tuple[Body, ...]:
    """One to three bodies (``num_objects_probs``), procedural shapes or user meshes."""
    p = np.asarray(config.num_objects_probs, dtype=float)
    n = int(rng.choice([1, 2, 3], p=p / p.sum()))
    user = load_user_meshes(config.mesh_folder) if config.mesh_folder else []
    bodies: list[Body] = []
    for _ in range(n):
        bodies.append(_sample_body(config, user, bodies, rng))
    return tuple(bodies)


def sample_world(config: RigidConfig, rng: np.random.Generator) -> RigidWorld:
    """The bodies, then the floor's friction."""
    bodies = sample_bodies(config, rng)
    return RigidWorld(bodies, uniform(rng, config.floor_friction))
