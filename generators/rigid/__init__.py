"""Kubric-like rigid drops and throws on MuJoCo: ``pz generate rigid``.

One to three objects from a procedural shape library (or a user's mesh
folder) are dropped or thrown onto a textured floor; MuJoCo integrates them at
a fixed step and the shared observer renders and tracks the recorded poses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np

from generators.common import floor_object
from generators.contract import GeneratorConfig, Simulated
from generators.episodes import EpisodeGenerator
from generators.mathutil import matrix_to_quat, uniform
from generators.rigid.shapes import FAMILIES, load_user_meshes, make_shape, user_shape
from generators.rigid.sim import Body
from generators.rigid.sim import simulate as simulate_bodies
from pz_dataset.config import (
    DISTRIBUTION,
    NonNegative,
    NonNegativeRange,
    Positive,
    PositiveRange,
    Probability,
)
from pz_dataset.errors import Rejected
from pz_dataset.geometry import random_rotation
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "RigidConfig", "RigidGenerator"]


@dataclass
class RigidConfig(GeneratorConfig):
    """Objects dropped or thrown onto a floor. Ranges are ``[low, high]``, uniform.

    The recording, ``num_frames / fps``, covers the fall, the impacts and the settling.
    """

    #: probability of 1, 2 and 3 objects
    num_objects_probs: Annotated[tuple[float, float, float], DISTRIBUTION] = (0.4, 0.35, 0.25)
    #: shape families to draw from (box, cylinder, capsule, ellipsoid, hull, superquadric,
    #: compound)
    families: tuple[str, ...] = FAMILIES
    #: folder of OBJ/STL/GLB meshes to draw from as well ("" = none)
    mesh_folder: str = ""
    #: probability of a user mesh instead of a procedural shape, when mesh_folder is set
    mesh_probability: Probability = 0.5
    #: object extent [m]
    size_m: PositiveRange = (0.12, 0.35)
    #: density [kg/m^3]
    density: PositiveRange = (200.0, 2000.0)
    #: sliding friction coefficient (objects)
    friction: NonNegativeRange = (0.3, 1.0)
    #: sliding friction coefficient (floor)
    floor_friction: NonNegativeRange = (0.4, 1.0)
    #: contact damping ratio (MuJoCo solref); lower bounces more (restitution)
    damping_ratio: PositiveRange = (0.3, 1.0)
    #: height of the lowest point above the floor at release [m]
    drop_height_m: NonNegativeRange = (0.05, 0.5)
    #: probability that an object is thrown rather than dropped
    throw_probability: Probability = 0.5
    #: horizontal throw speed towards the scene center [m/s]
    throw_speed_mps: NonNegativeRange = (0.3, 1.5)
    #: upward throw speed [m/s]
    throw_up_mps: NonNegativeRange = (0.0, 1.5)
    #: spin of thrown objects [rad/s]
    spin_radps: NonNegativeRange = (0.0, 8.0)
    #: release positions lie within this radius of the center, horizontally [m]
    spawn_radius_m: NonNegative = 0.3
    #: MuJoCo time step [s]; contacts use a time constant of two steps
    timestep_s: float = 0.001
    #: deepest interpenetration allowed at a recorded frame [m] (soft contacts dip about
    #: impact speed x two time constants during an impact)
    max_penetration_m: NonNegative = 0.01
    #: half side of the floor square [m]
    floor_half_m: Positive = 3.0

    def validate(self) -> None:
        super().validate()
        bad = set(self.families) - set(FAMILIES)
        if bad or (not self.families and not self.mesh_folder):
            raise ValueError(f"families must be a subset of {list(FAMILIES)}, got "
                             f"{list(self.families)}")
        if not 0 < self.timestep_s <= 0.01:
            raise ValueError(f"timestep_s must lie in (0, 0.01], got {self.timestep_s}")
        if abs(round(1 / (self.fps * self.timestep_s)) * self.fps * self.timestep_s - 1) > 1e-6:
            raise ValueError("1 / (fps * timestep_s) must be a whole number of steps")


class RigidGenerator(EpisodeGenerator):
    """Generator object registered as ``rigid``."""

    __test__ = False
    name = "rigid"
    version = "1.0.0"
    category = "rigid"
    subtype = "drop"
    config_cls = RigidConfig
    packages = ("mujoco", "trimesh", "warp")

    def sample_bodies(self, config: RigidConfig, rng: np.random.Generator) -> list[Body]:
        p = np.asarray(config.num_objects_probs, dtype=float)
        n = int(rng.choice([1, 2, 3], p=p / p.sum()))
        user = load_user_meshes(config.mesh_folder) if config.mesh_folder else []
        bodies: list[Body] = []
        for _ in range(n):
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
                       for b in bodies):
                    break
                pos[2] += 2 * shape.radius * (_try + 1)  # stack upwards
                if all(np.linalg.norm(pos - b.position) > shape.radius + b.shape.radius
                       for b in bodies):
                    break
            vel, omega = np.zeros(3), np.zeros(3)
            if rng.random() < config.throw_probability:
                to_center = -pos[:2] / max(np.linalg.norm(pos[:2]), 1e-6)
                ang = rng.uniform(-0.6, 0.6)
                c, s = np.cos(ang), np.sin(ang)
                d = np.array([c * to_center[0] - s * to_center[1],
                              s * to_center[0] + c * to_center[1]])
                vel = np.array([*(d * uniform(rng, config.throw_speed_mps)),
                                uniform(rng, config.throw_up_mps)])
                axis = rng.standard_normal(3)
                omega = axis / np.linalg.norm(axis) * uniform(rng, config.spin_radps)
            q = matrix_to_quat(R)
            bodies.append(Body(shape, pos, q, vel, omega, uniform(rng, config.density),
                               uniform(rng, config.friction), uniform(rng, config.damping_ratio)))
        return bodies

    def simulate(self, config: RigidConfig, rng: np.random.Generator) -> Simulated:
        """Sample the bodies, drop or throw them, record their poses; the physics
        gates (non-finite state, penetration) reject here."""
        import mujoco

        t0 = time.perf_counter()
        bodies = self.sample_bodies(config, rng)
        floor_friction = uniform(rng, config.floor_friction)
        sim = simulate_bodies(bodies, num_frames=config.num_frames, fps=config.fps,
                              timestep=config.timestep_s, floor_friction=floor_friction)
        if not sim.finite:
            raise Rejected("nan", "MuJoCo state became non-finite")
        if sim.max_penetration > config.max_penetration_m:
            raise Rejected("penetration", f"{sim.max_penetration * 1000:.1f} mm deep contact")
        objects = []
        for i, b in enumerate(bodies, start=1):
            objects.append(MeshObject(
                f"{b.shape.family}{i}", b.shape.faces, b.shape.vertices, sim.poses[:, i - 1],
                instance=i, appearance=Appearance(texture=procedural_texture(rng), uv=b.shape.uv)))
        objects.append(floor_object(config.floor_half_m, config.num_frames, rng))
        start = np.mean([b.position for b in bodies], axis=0)
        end = sim.poses[-1, :, :3, 3].mean(axis=0)
        center = np.array([*(0.5 * (start[:2] + end[:2])), 0.1])
        physics = {
            "objects": [{"family": b.shape.family, "radius_m": b.shape.radius,
                         "density": b.density, "mass_kg": float(m), "friction": b.friction,
                         "damping_ratio": b.damping_ratio, "velocity_mps": b.velocity.tolist(),
                         "angular_velocity_radps": b.angular_velocity.tolist()}
                        for b, m in zip(bodies, sim.masses, strict=True)],
            "floor_friction": floor_friction,
            "max_penetration_m": sim.max_penetration,
            "max_transient_penetration_m": sim.max_transient_penetration,
            "first_contact_s": None if np.isinf(sim.first_contact_time)
            else sim.first_contact_time,
        }
        scene = SceneTrajectory(config.fps, objects, center=center, physics=physics,
                                simulator={"name": "mujoco", "version": mujoco.__version__,
                                           "timestep_s": config.timestep_s})
        return Simulated(scene, self.subtype, stats={"num_objects": len(bodies)},
                         timings={"simulate_s": time.perf_counter() - t0})


GENERATOR = RigidGenerator()
