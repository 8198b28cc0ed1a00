"""Running MuJoCo on the object's MJCF: forward kinematics of every frame.

Frames are kinematic: each frame's joint values place the parts exactly (a
position-controlled joint would only add settling error), and collision detection
on the posed model rejects poses whose parts overlap (``gates.check_parts_apart``;
for PartNet-Mobility meshes, which carry no collision geometry, the mesh check of
``overlap.py``).

"Static equilibrium" for a kinematically moved object: every stored frame is a
configuration at rest (no velocities, no dynamics between frames); the object
holds it as if each joint were locked there, so nothing but the commanded joint
changes from frame to frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from generators.articulated.config import ArticulatedConfig
from generators.articulated.gates import check_parts_apart
from generators.articulated.mjcf import build_mjcf
from generators.articulated.overlap import PartOverlap, surface_points
from generators.articulated.sampling import (
    ArticulatedObject,
    JointPlan,
    sample_joint_plan,
    sample_mover,
)
from pz_dataset.errors import Rejected

__all__ = ["POSE_ATTEMPTS", "Kinematics", "movable_joints", "moving_part", "part_overlap",
           "record_kinematics", "record_poses"]

#: draws of the fixed joints and the moving joint's start and target before a scene
#: whose parts collide is rejected (``parts_collide``)
POSE_ATTEMPTS = 8


@dataclass(frozen=True)
class Kinematics:
    """The MuJoCo model of the object and the recorded motion of its one moving joint."""

    model: Any  # mujoco.MjModel
    #: the moving joint, its range and its start and target values
    mover: int
    joint_range: tuple[float, float]
    q_start: float
    q_target: float
    #: body ids of the parts (the base first), their poses (T, parts, 4, 4)
    bodies: tuple[int, ...]
    poses: np.ndarray
    #: the moving joint's axis and anchor in the world at the last frame
    axis_world: np.ndarray
    anchor_world: np.ndarray
    #: the moving part: the index among ``bodies`` of the mover's body, or of the
    #: first drawn body that moves with it where that one has nothing to draw
    part: int

    def body_name(self, part: int) -> str:
        """The MJCF name of part ``part`` (0 = ``base``)."""
        import mujoco

        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, self.bodies[part])


def record_poses(model, data, plan: JointPlan, mover: int, bodies: tuple[int, ...],
                 max_penetration_m: float) -> np.ndarray:
    """Poses (T, parts, 4, 4) of ``bodies`` with the joints at ``plan.q_fixed`` and
    the mover along ``plan.path``, by MuJoCo's forward kinematics.

    Raises:
        Rejected: ``parts_collide``, when two bodies' collision geoms (or a part's
            and the floor) overlap by more than ``max_penetration_m`` at a frame.
    """
    import mujoco

    poses = np.tile(np.eye(4), (len(plan.path), len(bodies), 1, 1))
    for t, q in enumerate(plan.path):
        data.qpos[:] = plan.q_fixed
        data.qpos[model.jnt_qposadr[mover]] = q
        mujoco.mj_fwdPosition(model, data)  # kinematics and collision detection
        check_parts_apart(model, data, t, max_penetration_m)
        for k, b in enumerate(bodies):
            poses[t, k, :3, :3] = data.xmat[b].reshape(3, 3)
            poses[t, k, :3, 3] = data.xpos[b]
    return poses


def movable_joints(model, obj: ArticulatedObject) -> list[int]:
    """The joints that may move, in MuJoCo's order: every joint of a procedural
    object; of a PartNet-Mobility one, its revolute and prismatic joints with a
    usable range (``PartSpec.movable``)."""
    import mujoco

    return sorted(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"j_{p.name}")
                  for p in obj.spec.parts if p.movable)


def _body_poses(model, data, bodies: tuple[int, ...]) -> np.ndarray:
    out = np.tile(np.eye(4), (len(bodies), 1, 1))
    for k, b in enumerate(bodies):
        out[k, :3, :3] = data.xmat[b].reshape(3, 3)
        out[k, :3, 3] = data.xpos[b]
    return out


def _moves_with(model, body: int, moving: int) -> bool:
    """``body`` is ``moving`` or hangs on it."""
    while body > 0:
        if body == moving:
            return True
        body = int(model.body_parentid[body])
    return False


def moving_part(model, obj: ArticulatedObject, mover: int, bodies: tuple[int, ...]) -> int:
    """The index among ``bodies`` of the part seen to move with joint ``mover``: its
    body, or where that one has nothing to draw (a PartNet-Mobility helper link) the
    first drawn body hanging on it."""
    import mujoco

    moving = int(model.jnt_bodyid[mover])
    meshes = {p.name: p.mesh for p in obj.spec.parts}
    for k, b in enumerate(bodies):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        drawn = obj.spec.base_mesh is None or meshes.get(name) is not None
        if _moves_with(model, b, moving) and drawn:
            return k
    raise ValueError(f"{obj.family}: nothing drawn moves with joint {mover}")


def part_overlap(model, data, obj: ArticulatedObject, mover: int, bodies: tuple[int, ...],
                 num_points: int) -> tuple[PartOverlap, np.ndarray] | None:
    """The mesh check of a PartNet-Mobility object's moving joint ``mover`` and the
    bodies' rest poses (bodies, 4, 4), every joint at the value of its range nearest
    to 0; None for a procedural object (its convex pieces collide in MuJoCo)."""
    import mujoco

    if obj.spec.base_mesh is None:
        return None
    parts = {p.name: p for p in obj.spec.parts}
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies)
    moving = int(model.jnt_bodyid[mover])
    meshes = []
    for b, name in zip(bodies, names, strict=True):
        mesh = obj.spec.base_mesh if name == "base" else parts[name].mesh
        skip = mesh is None or _moves_with(model, b, moving)
        meshes.append(None if skip else (mesh[0] * obj.scale, mesh[1]))
    drawn = moving_part(model, obj, mover, bodies)
    mv = parts[names[drawn]].mesh
    points = surface_points(mv[0] * obj.scale, mv[1], num_points)
    data.qpos[:] = np.clip(0.0, model.jnt_range[:, 0], model.jnt_range[:, 1])
    mujoco.mj_fwdPosition(model, data)
    rest = _body_poses(model, data, bodies)
    return PartOverlap(drawn, names, points, tuple(meshes)), rest


def record_kinematics(config: ArticulatedConfig, obj: ArticulatedObject,
                      rng: np.random.Generator) -> Kinematics:
    """The MJCF model; one movable joint (:func:`movable_joints`) from start to target
    along a smoothstep, the others at fixed values; the parts' poses by MuJoCo's
    forward kinematics. Values are drawn again (up to ``POSE_ATTEMPTS`` times) while
    parts collide (MuJoCo's contacts, or for PartNet-Mobility meshes
    :class:`~generators.articulated.overlap.PartOverlap`)."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(obj.spec, obj.scale, obj.yaw))
    data = mujoco.MjData(model)
    mover = sample_mover(movable_joints(model, obj), rng)
    lo, hi = model.jnt_range[mover]
    bodies = tuple(range(1, model.nbody))
    partnet = config.partnet_settings()
    overlap = part_overlap(model, data, obj, mover, bodies,
                           partnet.overlap_points if partnet else 0)
    for attempt in range(POSE_ATTEMPTS):
        plan = sample_joint_plan(model.jnt_range, mover, config.num_frames,
                                 config.min_motion_fraction, rng)
        try:
            poses = record_poses(model, data, plan, mover, bodies, config.max_penetration_m)
            if overlap is not None:
                overlap[0].check(poses, overlap[1], partnet.max_overlap_per_mille)
            break
        except Rejected:
            if attempt == POSE_ATTEMPTS - 1:
                raise
    return Kinematics(model, mover, (float(lo), float(hi)), plan.q_start, plan.q_target,
                      bodies, poses, data.xaxis[mover].copy(), data.xanchor[mover].copy(),
                      moving_part(model, obj, mover, bodies))
