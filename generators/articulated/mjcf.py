"""The sampled object as MJCF text (the builder; MuJoCo runs it in ``kinematics.py``).

A fixed base body, one body per part on its hinge or slide joint, their collision
geoms (primitives and convex meshes, ``pieces.py``) and the floor plane.
"""

from __future__ import annotations

import numpy as np

from generators.articulated.pieces import Piece, mjcf_geoms
from generators.articulated.spec import ArticulatedSpec
from generators.mathutil import fmt_floats as _fmt

__all__ = ["build_mjcf"]


def _body(pieces: list[Piece], name: str, scale: float) -> tuple[str, str]:
    """The geoms and mesh assets of one body; a body without collision geometry (a
    PartNet-Mobility part) gets an inertial so that it can carry a joint."""
    geoms, assets = mjcf_geoms([p.scaled(scale) for p in pieces], name)
    if not geoms:
        geoms = '<inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>'
    return geoms, assets


def build_mjcf(spec: ArticulatedSpec, scale: float, yaw: float) -> str:
    """MJCF of the object scaled by ``scale`` and turned by ``yaw`` [rad] about z: a
    fixed base body and one jointed body per part, their collision geoms, the floor.

    Contacts between a part and its parent are kept (``filterparent`` off), except
    for parts that overlap their parent at the joint by design (``touches_parent``).
    """
    by_parent: dict[str, list] = {}
    for p in spec.parts:
        by_parent.setdefault(p.parent, []).append(p)
    assets: list[str] = []
    excludes = [f'<exclude body1="{p.parent}" body2="{p.name}"/>'
                for p in spec.parts if p.touches_parent]

    def children(name: str) -> str:
        out = []
        for p in by_parent.get(name, []):
            kind = "hinge" if p.joint_type == "hinge" else "slide"
            s = scale if kind == "slide" else 1.0  # lengths scale with the object, angles not
            rng = f"{p.range[0] * s:.9g} {p.range[1] * s:.9g}"
            geoms, a = _body(p.pieces, p.name, scale)
            assets.append(a)
            out.append(f'<body name="{p.name}" pos="{_fmt(p.joint_pos * scale)}" '
                       f'quat="{_fmt(p.quat)}">'
                       f'<joint name="j_{p.name}" type="{kind}" axis="{_fmt(p.axis)}" '
                       f'range="{rng}" limited="true"/>{geoms}'
                       f'{children(p.name)}</body>')
        return "".join(out)

    q = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    base_geoms, a = _body(spec.base, "base", scale)
    assets.append(a)
    bodies = children("base")
    return (f'<mujoco model="pz-{spec.family}"><compiler angle="radian"/>'
            f'<option><flag filterparent="disable"/></option>'
            f'<asset>{"".join(assets)}</asset><worldbody>'
            f'<geom name="floor" type="plane" size="0 0 1"/>'
            f'<body name="base" pos="0 0 0" quat="{_fmt(q)}">{base_geoms}'
            f'{bodies}</body></worldbody><contact>{"".join(excludes)}</contact></mujoco>')
