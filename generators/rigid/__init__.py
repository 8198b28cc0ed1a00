"""Kubric-like rigid drops and throws on MuJoCo: ``pz generate rigid``.

One to three objects from a procedural shape library (``shapes.py``) or a
user's mesh folder are dropped or thrown onto a textured floor
(``sampling.py``); the bodies become an MJCF model (``mjcf.py``), MuJoCo
integrates them at a fixed step (``sim.py``), the physics gates check the run
(``gates.py``) and the shared observer renders and tracks the recorded poses
(``generator.py``).
"""

from generators.rigid.config import RigidConfig
from generators.rigid.generator import GENERATOR, RigidGenerator

__all__ = ["GENERATOR", "RigidConfig", "RigidGenerator"]
