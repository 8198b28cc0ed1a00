"""Drawing a rigid scene: the bodies (shape, pose, release velocity, material), then
the floor's friction, in this order from the episode's ``rng``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import uniform
from generators.rigid.config import RigidConfig
from generators.rigid.shapes import RigidShape, load_user_meshes, make_shape, user_shape
from pz_dataset.geometry import mujoco_matrix_to_quat, random_rotation

__all__ = ["Body", "RigidWorld", "resting_rotation", "sample_bodies", "sample_world"]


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
    #: a Kubric MOVi static distractor: at rest on the floor at the start (free, so a
    #: moving body that strikes it can move it)
    static: bool = False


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
    shape = _draw_shape(config, user, rng)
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


def _draw_shape(config: RigidConfig, user: list, rng: np.random.Generator) -> RigidShape:
    size = uniform(rng, config.size_m)
    if user and (not config.families or rng.random() < config.mesh_probability):
        return user_shape(user[int(rng.integers(len(user)))], size)
    return make_shape(str(rng.choice(list(config.families))), size, rng)


def resting_rotation(shape: RigidShape, rng: np.random.Generator) -> np.ndarray:
    """A rotation that sets ``shape`` on the floor in one of its stable poses (trimesh's
    ``compute_stable_poses`` on the convex hull about the centre of mass, a pose drawn by
    its probability), turned about the vertical by a uniform angle."""
    import trimesh

    mesh = trimesh.Trimesh(shape.vertices, shape.faces, process=False)
    com = mesh.center_mass if mesh.is_volume else shape.vertices.mean(axis=0)
    with np.errstate(invalid="ignore"):  # trimesh's sqrt of a tiny negative is harmless
        transforms, probs = trimesh.poses.compute_stable_poses(mesh, center_mass=com)
    if len(probs) == 0:
        return random_rotation(rng)
    k = int(rng.choice(len(probs), p=np.asarray(probs) / np.sum(probs)))
    yaw = rng.uniform(0, 2 * np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ transforms[k][:3, :3]


def _sample_static(config: RigidConfig, user: list, placed: list[Body],
                   rng: np.random.Generator) -> Body | None:
    """One static body: at rest on the floor in a stable pose, its bounding circle clear
    of the static bodies placed so far; ``None`` (no such body) when 50 tries find no
    such spot (Kubric moves a static object until it overlaps nothing, lets it settle,
    then stops it)."""
    shape = _draw_shape(config, user, rng)
    R = resting_rotation(shape, rng)
    low = float((shape.vertices @ R.T)[:, 2].min())
    for _try in range(50):
        pos = np.array([*(rng.uniform(-1, 1, 2) * config.static_spawn_radius_m), -low])
        if all(np.linalg.norm(pos[:2] - b.position[:2]) > shape.radius + b.shape.radius
               for b in placed):
            break
    else:
        return None
    return Body(shape, pos, mujoco_matrix_to_quat(R), np.zeros(3), np.zeros(3),
                uniform(rng, config.density), uniform(rng, config.friction),
                uniform(rng, config.damping_ratio), static=True)


def sample_bodies(config: RigidConfig, rng: np.random.Generator) -> tuple[Body, ...]:
    """The static bodies first (``num_static_probs``: none unless the config asks), then
    one to three moving bodies (``num_objects_probs``), procedural shapes or user
    meshes; a moving body's release spot is clear of every body placed before it."""
    user = load_user_meshes(config.mesh_folder) if config.mesh_folder else []
    bodies: list[Body] = []
    q = np.asarray(config.num_static_probs, dtype=float)
    if q[0] < 1.0:  # no draw at all when no static body can come (configs without any)
        for _ in range(int(rng.choice([0, 1, 2], p=q / q.sum()))):
            body = _sample_static(config, user, bodies, rng)
            if body is not None:
                bodies.append(body)
    p = np.asarray(config.num_objects_probs, dtype=float)
    n = int(rng.choice([1, 2, 3], p=p / p.sum()))
    for _ in range(n):
        bodies.append(_sample_body(config, user, bodies, rng))
    return tuple(bodies)


def sample_world(config: RigidConfig, rng: np.random.Generator) -> RigidWorld:
    """The bodies, then the floor's friction."""
    bodies = sample_bodies(config, rng)
    return RigidWorld(bodies, uniform(rng, config.floor_friction))
