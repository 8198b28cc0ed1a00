"""PartNet-style articulated objects on MuJoCo: ``pz generate articulated``.

A procedural object (``families.py``) becomes an MJCF model: a fixed base
standing on the floor and moving parts, each on one hinge or slide joint. One
joint is chosen; it moves from a random start to a random target configuration
in its range along a smooth path while the others stay at random fixed
configurations. Frames are kinematic: MuJoCo's forward kinematics places the
parts at each frame's joint values, so every frame is in static equilibrium by
construction and the commanded path is followed exactly (a position-controlled
joint would only add settling error). Parts are drawn from their pieces'
triangles and collide through their convex pieces (``pieces.py``): poses in
which two bodies, or a part and the floor, overlap are drawn again and in the
end rejected (``parts_collide``). A virtual gripper holds the moving part's
handle (``actuators``); conditioning tracks are the largest displacements.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from generators.articulated.families import FAMILIES
from generators.articulated.partnet import find_objects, load_partnet
from generators.articulated.pieces import Piece, mjcf_geoms, part_mesh
from generators.articulated.spec import ArticulatedSpec
from generators.common import floor_object
from generators.contract import GeneratorConfig, Simulated
from generators.episodes import EpisodeGenerator
from generators.gates import PartMovesGate, PartSeenGate
from generators.mathutil import fmt_floats as _fmt
from generators.mathutil import matrix_to_quat, smoothstep
from pz_dataset.config import (
    Fraction,
    NonNegative,
    NonNegativeInt,
    PositiveRange,
    Probability,
)
from pz_dataset.errors import Rejected
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.camera import CameraConfig
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "POSE_ATTEMPTS", "ArticulatedConfig", "ArticulatedGenerator",
           "build_mjcf"]

#: draws of the fixed joints and the moving joint's start and target before a scene
#: whose parts collide is rejected (``parts_collide``)
POSE_ATTEMPTS = 8


@dataclass
class ArticulatedConfig(GeneratorConfig):
    """One joint of a procedural articulated object moves. Ranges are ``[low, high]``."""

    #: families to draw from
    families: tuple[str, ...] = tuple(FAMILIES)
    #: uniform scale of the whole object
    scale: PositiveRange = (0.85, 1.15)
    #: smallest joint motion, as a fraction of the joint's range
    min_motion_fraction: Fraction = 0.3
    #: camera distance as multiples of the object's bounding radius
    camera_distance_radii: PositiveRange = (2.2, 3.4)
    #: the camera's azimuth stays within this angle of the object's front (+x) [deg]
    view_cone_deg: float = 75.0
    #: PartNet-Mobility folder (<id>/mobility.urdf); "" = procedural families only
    partnet_root: str = ""
    #: probability of a PartNet-Mobility object instead of a family, when partnet_root is set
    partnet_probability: Probability = 1.0
    #: up axis of the PartNet-Mobility files ("y" or "z")
    partnet_up: str = "y"
    #: height PartNet-Mobility objects are scaled to [m]
    partnet_height_m: PositiveRange = (0.4, 1.6)
    #: fewest tracked points on the moving part (else rejected: moving_part_hidden)
    min_moving_points: NonNegativeInt = 100
    #: smallest mean 2D motion of the moving part's points [px] (else: invisible_motion)
    min_moving_flow_px: NonNegative = 3.0
    #: deepest overlap of two parts' collision geometry, or of a part's and the floor's,
    #: at any frame [m] (else rejected: parts_collide)
    max_penetration_m: NonNegative = 0.002

    def validate(self) -> None:
        super().validate()
        bad = set(self.families) - set(FAMILIES)
        if bad or not self.families:
            raise ValueError(f"families must be a non-empty subset of {sorted(FAMILIES)}, got "
                             f"{list(self.families)}")
        if not 0 <= self.view_cone_deg <= 180:
            raise ValueError(f"view_cone_deg must lie in [0, 180], got {self.view_cone_deg}")
        if self.partnet_up not in ("y", "z"):
            raise ValueError(f"partnet_up must be 'y' or 'z', got {self.partnet_up!r}")



def _body(pieces: list[Piece], name: str, scale: float) -> tuple[str, str]:
    """The geoms and mesh assets of one body; a body without collision geometry (a
    PartNet-Mobility part) gets an inertial so that it can carry a joint."""
    geoms, assets = mjcf_geoms([p.scaled(scale) for p in pieces], name)
    if not geoms:
        geoms = '<inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>'
    return geoms, assets


def build_mjcf(spec: ArticulatedSpec, scale: float, yaw: float) -> str:
    """MJCF of the object: a fixed base body and one jointed body per part, their
    collision geoms (primitives and convex meshes), and the floor plane.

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


@dataclass
class _Object:
    """The sampled object: its spec and how it stands."""

    spec: ArticulatedSpec
    family: str
    scale: float
    yaw: float


@dataclass
class _Kinematics:
    """The MuJoCo model of the object and the recorded motion of its one moving joint."""

    model: Any  # mujoco.MjModel
    #: the moving joint, its range and its start and target values
    mover: int
    joint_range: tuple[float, float]
    q_start: float
    q_target: float
    #: body ids of the parts (the base first), their poses (T, parts, 4, 4)
    bodies: list[int]
    poses: np.ndarray
    #: the moving joint's axis and anchor in the world at the last frame
    axis_world: np.ndarray
    anchor_world: np.ndarray


class ArticulatedGenerator(EpisodeGenerator):
    """Generator object registered as ``articulated``."""

    __test__ = False
    name = "articulated"
    version = "2.0.0"  # 2: pieces and round families, parts_collide (episodes differ from 1)
    category = "articulated"
    config_cls = ArticulatedConfig
    packages = ("mujoco", "warp")

    def simulate(self, config: ArticulatedConfig, rng: np.random.Generator) -> Simulated:
        """Sample the object, move one joint, place the parts, the gripper and the
        camera. The moving part must then be seen to move (``Simulated.gates``)."""
        import mujoco

        t0 = time.perf_counter()
        obj = self.sample(config, rng)
        kin = self.kinematics(config, obj, rng)
        objects = self.meshes(config, obj, kin, rng)
        part, actuators = self.gripper(obj, kin)
        vertices = np.concatenate([o.world_vertices(0) for o in objects[:-1]])  # no floor
        camera = self.camera(config, obj, vertices)
        physics = {
            "family": obj.family, "scale": obj.scale, "yaw_rad": obj.yaw,
            "num_joints": int(kin.model.njnt), "moving_part": self._body_name(kin, part),
            "moving_part_id": part,
            "joint_type": "revolute"
            if kin.model.jnt_type[kin.mover] == mujoco.mjtJoint.mjJNT_HINGE else "prismatic",
            "joint_range": list(kin.joint_range), "q_start": kin.q_start,
            "q_target": kin.q_target, "joint_axis_world": kin.axis_world.tolist(),
            "joint_anchor_world": kin.anchor_world.tolist(),
            "camera_distance_m": list(camera.distance_m),
        }
        scene = SceneTrajectory(config.fps, objects, actuators=actuators,
                                center=vertices.mean(axis=0), physics=physics,
                                simulator={"name": "mujoco (kinematics)",
                                           "version": mujoco.__version__})
        return Simulated(scene, obj.family,
                         gates=(PartSeenGate(part, config.min_moving_points),
                                PartMovesGate(part, config.min_moving_flow_px)),
                         timings={"simulate_s": time.perf_counter() - t0},
                         observer=dataclasses.replace(config.observer, camera=camera))

    def sample(self, config: ArticulatedConfig, rng: np.random.Generator) -> _Object:
        """A procedural family's object, or a PartNet-Mobility one, its scale and yaw."""
        family = str(rng.choice(list(config.families)))
        if config.partnet_root and rng.random() < config.partnet_probability:
            found = find_objects(config.partnet_root)
            spec = load_partnet(found[int(rng.integers(len(found)))], up=config.partnet_up)
            family = spec.family
            scale = float(rng.uniform(*config.partnet_height_m))
        else:
            spec = FAMILIES[family](rng)
            scale = float(rng.uniform(*config.scale))
        return _Object(spec, family, scale, float(rng.uniform(0, 2 * np.pi)))

    def kinematics(self, config: ArticulatedConfig, obj: _Object,
                   rng: np.random.Generator) -> _Kinematics:
        """The MJCF model; the moving joint from start to target along a smoothstep, the
        others at fixed values; the parts' poses by MuJoCo's forward kinematics. Values
        are drawn again (up to ``POSE_ATTEMPTS`` times) while parts collide."""
        import mujoco

        model = mujoco.MjModel.from_xml_string(build_mjcf(obj.spec, obj.scale, obj.yaw))
        data = mujoco.MjData(model)
        T = config.num_frames
        mover = int(rng.integers(model.njnt))
        lo, hi = model.jnt_range[mover]
        span = hi - lo
        bodies = list(range(1, model.nbody))
        for attempt in range(POSE_ATTEMPTS):
            q_fixed = np.array([self._fixed_value(model.jnt_range[j], rng)
                                for j in range(model.njnt)])
            for _ in range(100):
                qa, qb = rng.uniform(lo, hi, 2)
                if abs(qb - qa) >= config.min_motion_fraction * span:
                    break
            path = qa + (qb - qa) * smoothstep(np.linspace(0.0, 1.0, T))
            try:
                poses = self._poses(model, data, q_fixed, mover, path, bodies,
                                    config.max_penetration_m)
                break
            except Rejected:
                if attempt == POSE_ATTEMPTS - 1:
                    raise
        return _Kinematics(model, mover, (float(lo), float(hi)), float(qa), float(qb), bodies,
                           poses, data.xaxis[mover].copy(), data.xanchor[mover].copy())

    @staticmethod
    def _fixed_value(joint_range: np.ndarray, rng: np.random.Generator) -> float:
        """A still joint's value: closed (0, or the limit nearest to it), anywhere in
        its range, or at its upper limit (fully open), each a third of the time."""
        lo, hi = float(joint_range[0]), float(joint_range[1])
        u = float(rng.uniform(lo, hi))
        return (min(max(0.0, lo), hi), u, hi)[int(rng.integers(3))]

    def _poses(self, model, data, q_fixed: np.ndarray, mover: int, path: np.ndarray,
               bodies: list[int], max_penetration_m: float) -> np.ndarray:
        """Poses (T, parts, 4, 4) of ``bodies`` with the joints at ``q_fixed`` and the
        mover along ``path`` (T,), by MuJoCo's forward kinematics.

        Raises:
            Rejected: ``parts_collide``, when two bodies' collision geoms (or a part's
                and the floor) overlap by more than ``max_penetration_m`` at a frame.
        """
        import mujoco

        poses = np.tile(np.eye(4), (len(path), len(bodies), 1, 1))
        for t, q in enumerate(path):
            data.qpos[:] = q_fixed
            data.qpos[model.jnt_qposadr[mover]] = q
            mujoco.mj_fwdPosition(model, data)  # kinematics and collision detection
            if data.ncon:
                depth = -data.contact.dist[:data.ncon]
                worst = int(np.argmax(depth))
                if depth[worst] > max_penetration_m:
                    a, b = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY,
                                              model.geom_bodyid[g])
                            for g in data.contact[worst].geom)
                    raise Rejected("parts_collide", f"{a} and {b} overlap by "
                                   f"{1000 * depth[worst]:.1f} mm at frame {t}")
            for k, b in enumerate(bodies):
                poses[t, k, :3, :3] = data.xmat[b].reshape(3, 3)
                poses[t, k, :3, 3] = data.xpos[b]
        return poses

    def meshes(self, config: ArticulatedConfig, obj: _Object, kin: _Kinematics,
               rng: np.random.Generator) -> list[MeshObject]:
        """One textured mesh per part (instance 1, part k), then the floor."""
        part_specs = {p.name: p for p in obj.spec.parts}
        objects = []
        for k in range(len(kin.bodies)):
            name = self._body_name(kin, k)
            pieces = obj.spec.base if name == "base" else part_specs[name].pieces
            mesh = obj.spec.base_mesh if name == "base" else part_specs[name].mesh
            if mesh is None:
                mesh = part_mesh(pieces)
            if mesh is None:
                raise ValueError(f"{obj.family}: part {name} has nothing to draw")
            v, f, uv = mesh[0] * obj.scale, mesh[1], mesh[2]
            objects.append(MeshObject(name, f, v, kin.poses[:, k], instance=1, part=k,
                                      appearance=Appearance(texture=procedural_texture(rng),
                                                            uv=uv)))
        objects.append(floor_object(6.0, config.num_frames, rng, tiles=(4.0, 16.0)))
        return objects

    def gripper(self, obj: _Object, kin: _Kinematics) -> tuple[int, np.ndarray]:
        """The moving part's index and the gripper holding its handle: actuators
        (T, 1, 8) = handle position, the part's orientation (w, x, y, z), closed."""
        part = kin.bodies.index(int(kin.model.jnt_bodyid[kin.mover]))
        handle = {p.name: p for p in obj.spec.parts}[self._body_name(kin, part)].handle
        handle = handle * obj.scale
        act = np.zeros((len(kin.poses), 1, 8))
        for t, P in enumerate(kin.poses[:, part]):
            act[t, 0, :3] = P[:3, :3] @ handle + P[:3, 3]
            act[t, 0, 3:7] = matrix_to_quat(P[:3, :3])
            act[t, 0, 7] = 1.0
        return part, act

    def camera(self, config: ArticulatedConfig, obj: _Object,
               vertices: np.ndarray) -> CameraConfig:
        """The observer's camera fitted to the object (``vertices``: its parts' at frame
        0, (V, 3) [m]): distance in multiples of its bounding radius, azimuth within
        the view cone about its front."""
        radius = float(np.linalg.norm(vertices - vertices.mean(0), axis=1).max())
        front = float(np.rad2deg(obj.yaw))
        return dataclasses.replace(
            config.observer.camera,
            distance_m=tuple(radius * r for r in config.camera_distance_radii),
            azimuth_deg=(front - config.view_cone_deg, front + config.view_cone_deg))

    @staticmethod
    def _body_name(kin: _Kinematics, part: int) -> str:
        import mujoco

        return mujoco.mj_id2name(kin.model, mujoco.mjtObj.mjOBJ_BODY, kin.bodies[part])


GENERATOR = ArticulatedGenerator()
