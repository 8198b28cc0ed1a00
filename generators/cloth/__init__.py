"""Cloth: towels, t-shirts and shorts on Newton (VBD solver): ``pz generate cloth``.

A procedural garment (``garments.py``) is dropped from a random pose onto the
table (the plane z = 0) and settles, flat or crumpled, optionally pre-folded;
then one or two grippers fold, lift or drop it, or a kinematic pusher slides it
(``actions.py``), while T frames are recorded. Newton's VBD solver (on Warp)
integrates the cloth with self-contact (``sim.py``; ``sim.solver=style3d`` selects
Newton's Style3D solver instead); the shared observer renders and tracks the
deforming mesh. The grasp (or pusher) paths are the conditioning tracks, with
``cond_idx = -1``; gripper and pusher poses are the ``actuators``.

Many episodes can share one Newton model as separate worlds
(:meth:`ClothGenerator.simulate_batch`, ``--set worlds=K``): on a GPU
(``--set sim.device=cuda:0``) that is how throughput is had.

The modules, in the order an episode passes through them: ``config.py`` (the
:class:`ClothConfig`), ``garments.py`` and ``sampling.py`` (the frozen world and
action plans drawn from the episode's rng; ``actions.py`` holds the plans' paths),
``sim.py`` (the Newton model of the worlds and its solver), ``commands.py`` (the
grippers' and pushers' commanded state), ``recording.py`` (the simulation's phases, each
returning what it recorded), ``equilibrium.py`` (the ``static_equilibrium`` mode's
solves), ``quality.py`` (the gates)
and ``generator.py`` (the registered generator, which turns a recording into a scene).
"""

from generators.cloth.config import ClothConfig
from generators.cloth.generator import GENERATOR, ClothGenerator

__all__ = ["GENERATOR", "ClothConfig", "ClothGenerator"]
