"""MuJoCo simulation of rigid bodies dropped or thrown onto a floor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import fmt_floats as _fmt
from generators.rigid.shapes import Geom, RigidShape


@dataclass
class Body:
    """One free body: its shape, material and initial state."""

    shape: RigidShape
    position: np.ndarray  # (3,) [m]
    quat: np.ndarray  # (4,) w, x, y, z
    velocity: np.ndarray  # (3,) [m/s]
    angular_velocity: np.ndarray  # (3,) [rad/s], world frame
    density: float  # [kg/m^3]
    friction: float
    damping_ratio: float  # MuJoCo contact solref damping ratio: < 1 bounces


@dataclass
class SimResult:
    poses: np.ndarray  # (T, n, 4, 4) body -> world at the frame times
    masses: np.ndarray  # (n,) [kg]
    max_penetration: float  # deepest contact at the recorded frames [m], >= 0
    max_transient_penetration: float  # deepest contact over all steps [m], >= 0
    first_contact_time: float  # [s], inf if none
    finite: bool



def build_mjcf(bodies: list[Body], *, timestep: float, floor_friction: float) -> str:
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


def simulate(bodies: list[Body], *, num_frames: int, fps: float, timestep: float = 0.002,
             floor_friction: float = 0.8) -> SimResult:
    """Step MuJoCo and record every body's pose at ``t = k / fps``, k < num_frames."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(bodies, timestep=timestep,
                                                      floor_friction=floor_friction))
    data = mujoco.MjData(model)
    for i, b in enumerate(bodies):  # free joint: qvel = linear (world), angular (body)
        adr = model.jnt_dofadr[i]
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, np.asarray(b.quat, dtype=np.float64))
        data.qvel[adr:adr + 3] = b.velocity
        data.qvel[adr + 3:adr + 6] = R.reshape(3, 3).T @ b.angular_velocity
    mujoco.mj_forward(model, data)
    n = len(bodies)
    poses = np.tile(np.eye(4), (num_frames, n, 1, 1))
    steps_per_frame = 1.0 / (fps * timestep)
    max_pen, max_transient, first_contact, finite = 0.0, 0.0, np.inf, True
    step = 0
    for k in range(num_frames):
        target = int(round(k * steps_per_frame))
        while step < target:
            mujoco.mj_step(model, data)
            step += 1
            if data.ncon:
                dist = min(data.contact[c].dist for c in range(data.ncon))
                max_transient = max(max_transient, -dist)
                first_contact = min(first_contact, data.time)
        if not np.isfinite(data.qpos).all():
            finite = False
            break
        if data.ncon:
            max_pen = max(max_pen, -min(data.contact[c].dist for c in range(data.ncon)))
        for i in range(n):
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, data.xquat[i + 1])
            poses[k, i, :3, :3] = R.reshape(3, 3)
            poses[k, i, :3, 3] = data.xpos[i + 1]
    return SimResult(poses, np.array(model.body_mass[1:]), max_pen, max_transient,
                     first_contact, finite)


__all__ = ["Body", "Geom", "SimResult", "build_mjcf", "simulate"]
