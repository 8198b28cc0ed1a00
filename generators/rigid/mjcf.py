"""The sampled bodies as MJCF text (the builder; ``sim.py`` runs it): a floor plane
and one free body per ``Body``, with its collision geoms and contact material."""

from __future__ import annotations

from collections.abc import Sequence

from generators.mathutil import fmt_floats as _fmt
from generators.rigid.sampling import Body

__all__ = ["build_mjcf"]


def build_mjcf(bodies: Sequence[Body], *, timestep: float, floor_friction: float) -> str:
    """An MJCF model: a floor plane and one free body per ``Body``."""
    assets, world = [], []
    for i, b in enumerate(bodies):
        geoms = []
        for j, g in enumerate(b.shape.geoms):
            common = (f'pos="{_fmt(g.pos)}" quat="{_fmt(g.quat)}" density="{b.density:.6g}" '
                      f'friction="{b.friction:.6g} 0.005 0.0001" '
                      f'solref="{2 * timestep:.6g} {b.damping_ratio:.6g}" condim="4"')
            if g.type == "mesh":
                name = f"m{i}_{j}"
                assets.append(f'<mesh name="{name}" vertex="{_fmt(g.vertices)}"/>')
                geoms.append(f'<geom type="mesh" mesh="{name}" {common}/>')
            else:
                geoms.append(f'<geom type="{g.type}" size="{_fmt(g.size)}" {common}/>')
        world.append(f'<body name="b{i}" pos="{_fmt(b.position)}" quat="{_fmt(b.quat)}">'
                     f'<freejoint/>{"".join(geoms)}</body>')
    return (f'<mujoco model="pz-rigid"><option timestep="{timestep}" integrator="implicitfast"/>'
            f'<asset>{"".join(assets)}</asset><worldbody>'
            f'<geom name="floor" type="plane" size="0 0 1" friction="{floor_friction:.6g} 0.005 '
            f'0.0001" condim="4"/>{"".join(world)}</worldbody></mujoco>')
