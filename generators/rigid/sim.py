"""MuJoCo simulation of rigid bodies dropped or thrown onto a floor: the model built
from ``mjcf.py``, stepped at a fixed step, the poses recorded at the frame times."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from generators.rigid.mjcf import build_mjcf
from generators.rigid.sampling import Body


@dataclass(frozen=True)
class SimResult:
    """What a run of :func:`simulate` recorded."""

    poses: np.ndarray  # (T, n, 4, 4) body -> world at the frame times
    masses: np.ndarray  # (n,) [kg]
    max_penetration: float  # deepest contact at the recorded frames [m], >= 0
    max_transient_penetration: float  # deepest contact over all steps [m], >= 0
    first_contact_time: float  # [s], inf if none
    finite: bool


def simulate(bodies: Sequence[Body], *, num_frames: int, fps: float, timestep: float = 0.002,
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


def settle_static(bodies: Sequence[Body], *, timestep: float, floor_friction: float,
                  seconds: float = 2.0) -> tuple[Body, ...]:
    """``bodies`` with every static one moved to where it comes to rest: the static
    bodies alone on the floor, stepped for ``seconds`` from their sampled poses, then
    stopped (Kubric MOVi lets its static objects settle for 100 frames and sets their
    velocities to zero before it adds the moving ones). The others are returned as
    they are."""
    import dataclasses

    import mujoco

    static = [b for b in bodies if b.static]
    if not static:
        return tuple(bodies)
    model = mujoco.MjModel.from_xml_string(build_mjcf(static, timestep=timestep,
                                                      floor_friction=floor_friction))
    data = mujoco.MjData(model)
    for _ in range(int(round(seconds / timestep))):
        mujoco.mj_step(model, data)
    if not np.isfinite(data.qpos).all():
        return tuple(b for b in bodies if not b.static)  # a settling that blew up: drop them
    settled = iter([dataclasses.replace(b, position=np.array(data.xpos[i + 1]),
                                        quat=np.array(data.xquat[i + 1]))
                    for i, b in enumerate(static)])
    return tuple(next(settled) if b.static else b for b in bodies)


__all__ = ["SimResult", "settle_static", "simulate"]
