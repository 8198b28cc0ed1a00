"""The test-scene generator: ``pz generate test-scene``.

Textured boxes and spheres move along known rigid trajectories (constant
velocity and spin) above a textured floor. There is no simulator: the motion
is written down, handed to the shared observer as a ``SceneTrajectory`` and
rendered and tracked exactly like the physics categories. It is real data for
the format's tests and the first demo, and the format's fixture. Objects move
kinematically and do not collide; the category is ``rigid``, the subtype
``test_scene``.
"""

from __future__ import annotations

import time

import numpy as np

from generators.common import floor_object
from generators.contract import Simulated
from generators.episodes import EpisodeGenerator
from generators.mathutil import uniform
from generators.meshes import box, uv_sphere
from generators.test_scene.config import TestSceneConfig
from pz_dataset.geometry import axis_angle_to_matrix, random_rotation
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "TestSceneConfig", "TestSceneGenerator", "build_scene"]


def build_scene(config: TestSceneConfig, rng: np.random.Generator) -> SceneTrajectory:
    """Sample the objects, their rigid trajectories and their appearance."""
    T = config.num_frames
    times = np.arange(T) / config.fps
    n_obj = int(rng.integers(config.num_objects[0], config.num_objects[1] + 1))
    objects, physics = [], []
    for k in range(1, n_obj + 1):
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
        R0 = random_rotation(rng)
        poses = np.tile(np.eye(4), (T, 1, 1))
        for t, tt in enumerate(times):
            poses[t, :3, :3] = axis_angle_to_matrix(axis * spin * tt) @ R0
            poses[t, :3, 3] = center + tt * velocity
        objects.append(MeshObject(f"{kind}{k}", faces, verts, poses, instance=k,
                                  appearance=Appearance(texture=procedural_texture(rng), uv=uv)))
        physics.append({"shape": kind, "extent_m": extent.tolist(),
                        "velocity_mps": velocity.tolist(), "spin_axis": axis.tolist(),
                        "spin_radps": spin})
    objects.append(floor_object(config.floor_half_m, T, rng))
    return SceneTrajectory(fps=config.fps, objects=objects, center=np.array([0.0, 0.0, 0.15]),
                           physics={"objects": physics, "kinematic": True},
                           simulator={"name": "none (kinematic)"})


class TestSceneGenerator(EpisodeGenerator):
    """Generator object registered as ``test-scene``."""

    __test__ = False
    name = "test-scene"
    version = "2.0.0"
    category = "rigid"
    subtype = "test_scene"
    config_cls = TestSceneConfig
    packages = ("warp",)

    def simulate(self, config: TestSceneConfig, rng: np.random.Generator) -> Simulated:
        t0 = time.perf_counter()
        scene = build_scene(config, rng)
        return Simulated(scene, self.subtype, stats={"num_objects": len(scene.objects) - 1},
                         timings={"simulate_s": time.perf_counter() - t0})


GENERATOR = TestSceneGenerator()
