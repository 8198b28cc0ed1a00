"""The test-scene generator: ``pz generate test-scene``.

Textured boxes and spheres move along known rigid trajectories (constant
velocity and spin) above a textured floor. There is no simulator: the motion
is written down, handed to the shared observer as a ``SceneTrajectory`` and
rendered and tracked exactly like the physics categories. It is real data for
the format's tests and the first demo, and the format's fixture. Objects move
kinematically and do not collide; the category is ``rigid``, the subtype
``test_scene``. The config is in ``config.py``, each shape's draw in
``sampling.py``, the scene and the generator in ``generator.py``.
"""

from generators.test_scene.config import TestSceneConfig
from generators.test_scene.generator import GENERATOR, TestSceneGenerator, build_scene

__all__ = ["GENERATOR", "TestSceneConfig", "TestSceneGenerator", "build_scene"]
