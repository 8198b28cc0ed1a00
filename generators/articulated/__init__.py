"""PartNet-style articulated objects on MuJoCo: ``pz generate articulated``.

A procedural object (``families.py``, ``round_families.py``) or a
PartNet-Mobility one (``partnet.py``) becomes an MJCF model (``mjcf.py``): a
fixed base standing on the floor and moving parts, each on one hinge or slide
joint. One joint is chosen; it moves from a random start to a random target
configuration in its range along a smooth path while the others stay at random
fixed configurations (``sampling.py``). Frames are kinematic: MuJoCo's forward
kinematics places the parts at each frame's joint values (``kinematics.py``), so
every frame is in static equilibrium by construction and the commanded path is
followed exactly. Parts are drawn from their pieces' triangles and collide
through their convex pieces (``pieces.py``): poses in which two bodies, or a part
and the floor, overlap are drawn again and in the end rejected (``parts_collide``,
``gates.py``). A virtual gripper holds the moving part's handle (``actuators``,
``generator.py``); the observer takes the largest displacements as conditioning
tracks.
"""

from generators.articulated.config import ArticulatedConfig
from generators.articulated.generator import GENERATOR, ArticulatedGenerator
from generators.articulated.kinematics import POSE_ATTEMPTS
from generators.articulated.mjcf import build_mjcf

__all__ = ["GENERATOR", "POSE_ATTEMPTS", "ArticulatedConfig", "ArticulatedGenerator",
           "build_mjcf"]
