"""The rigid generator: sample the bodies, simulate the drop, draw what was recorded.

``simulate`` runs the phases in the order of their random draws: the world
(``sampling.py``), MuJoCo's run of it (``mjcf.py``, ``sim.py``) and its gates
(``gates.py``), then one textured mesh per body and the floor.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from generators.common import floor_object
from generators.contract import Simulated
from generators.episodes import EpisodeGenerator
from generators.rigid.config import RigidConfig
from generators.rigid.gates import check_simulation
from generators.rigid.sampling import RigidWorld, sample_world
from generators.rigid.sim import SimResult, settle_static
from generators.rigid.sim import simulate as simulate_bodies
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "RigidGenerator", "body_meshes", "physics_facts"]


def body_meshes(config: RigidConfig, world: RigidWorld, sim: SimResult,
                rng: np.random.Generator) -> list[MeshObject]:
    """One textured mesh per body (instance i, from 1) on its recorded poses, then the
    floor."""
    objects = []
    for i, b in enumerate(world.bodies, start=1):
        objects.append(MeshObject(
            f"{b.shape.family}{i}", b.shape.faces, b.shape.vertices, sim.poses[:, i - 1],
            instance=i, appearance=Appearance(texture=procedural_texture(rng), uv=b.shape.uv)))
    objects.append(floor_object(config.floor_half_m, config.num_frames, rng))
    return objects


def physics_facts(world: RigidWorld, sim: SimResult) -> dict:
    """``meta.physics``: every body's material and release velocity, the floor's
    friction, the penetrations and the first contact's time."""
    return {
        "objects": [{"family": b.shape.family, "radius_m": b.shape.radius,
                     "density": b.density, "mass_kg": float(m), "friction": b.friction,
                     "damping_ratio": b.damping_ratio, "velocity_mps": b.velocity.tolist(),
                     "angular_velocity_radps": b.angular_velocity.tolist(),
                     **({"static": True} if b.static else {})}
                    for b, m in zip(world.bodies, sim.masses, strict=True)],
        "floor_friction": world.floor_friction,
        "max_penetration_m": sim.max_penetration,
        "max_transient_penetration_m": sim.max_transient_penetration,
        "first_contact_s": None if np.isinf(sim.first_contact_time)
        else sim.first_contact_time,
    }


class RigidGenerator(EpisodeGenerator):
    """Generator object registered as ``rigid``."""

    __test__ = False
    name = "rigid"
    # 2.0.0: the kubric preset is the default; configs record preset. 2.1.0: kubric has
    # MOVi's static distractors (0-2, one tossed object) and 12 fps. 2.2.0: kubric's static
    # objects within 3.5 m (in view) instead of MOVi's 7 m
    version = "2.2.0"
    category = "rigid"
    subtype = "drop"
    config_cls = RigidConfig
    packages = ("mujoco", "trimesh", "warp")

    def simulate(self, config: RigidConfig, rng: np.random.Generator) -> Simulated:
        """Sample the bodies, drop or throw them, record their poses; the physics
        gates (non-finite state, penetration) reject here."""
        import mujoco

        t0 = time.perf_counter()
        world = sample_world(config, rng)
        world = dataclasses.replace(world, bodies=settle_static(  # no-op without static ones
            world.bodies, timestep=config.timestep_s, floor_friction=world.floor_friction))
        sim = simulate_bodies(world.bodies, num_frames=config.num_frames, fps=config.fps,
                              timestep=config.timestep_s, floor_friction=world.floor_friction)
        check_simulation(config, sim)
        objects = body_meshes(config, world, sim, rng)
        moving = [i for i, b in enumerate(world.bodies) if not b.static]
        start = np.mean([world.bodies[i].position for i in moving], axis=0)
        end = sim.poses[-1, moving, :3, 3].mean(axis=0)
        center = (np.zeros(3) if config.look_at_origin
                  else np.array([*(0.5 * (start[:2] + end[:2])), 0.1]))
        scene = SceneTrajectory(config.fps, objects, center=center,
                                physics=physics_facts(world, sim),
                                simulator={"name": "mujoco", "version": mujoco.__version__,
                                           "timestep_s": config.timestep_s})
        return Simulated(scene, self.subtype, stats={"num_objects": len(world.bodies)},
                         timings={"simulate_s": time.perf_counter() - t0})


GENERATOR = RigidGenerator()
