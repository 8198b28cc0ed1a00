"""The test-scene generator: shapes on written-down rigid trajectories, no simulator."""

from __future__ import annotations

import time

import numpy as np

from generators.common import floor_object
from generators.contract import Simulated
from generators.episodes import EpisodeGenerator
from generators.test_scene.config import TestSceneConfig
from generators.test_scene.sampling import sample_shape
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "TestSceneGenerator", "build_scene"]


def build_scene(config: TestSceneConfig, rng: np.random.Generator) -> SceneTrajectory:
    """Sample the objects, their rigid trajectories and their appearance (each
    shape's texture drawn right after the shape), then the floor."""
    T = config.num_frames
    times = np.arange(T) / config.fps
    n_obj = int(rng.integers(config.num_objects[0], config.num_objects[1] + 1))
    objects, physics = [], []
    for k in range(1, n_obj + 1):
        shape = sample_shape(config, rng)
        objects.append(MeshObject(f"{shape.kind}{k}", shape.faces, shape.vertices,
                                  shape.poses(times), instance=k,
                                  appearance=Appearance(texture=procedural_texture(rng),
                                                        uv=shape.uv)))
        physics.append({"shape": shape.kind, "extent_m": shape.extent.tolist(),
                        "velocity_mps": shape.velocity.tolist(),
                        "spin_axis": shape.axis.tolist(), "spin_radps": shape.spin})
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
