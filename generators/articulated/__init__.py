"""PartNet-style articulated objects on MuJoCo: ``pz generate articulated``.

A procedural object (``families.py``) becomes an MJCF model: a fixed base
standing on the floor and moving parts, each on one hinge or slide joint. One
joint is chosen; it moves from a random start to a random target configuration
in its range along a smooth path while the others stay at random fixed
configurations. Frames are kinematic: MuJoCo's forward kinematics places the
parts at each frame's joint values, so every frame is in static equilibrium by
construction and the commanded path is followed exactly (a position-controlled
joint would only add settling error). A virtual gripper holds the moving part's
handle (``actuators``); conditioning tracks are the largest displacements.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from generators.articulated.families import FAMILIES, ArticulatedSpec
from generators.common import episode_meta, floor_object, package_versions
from generators.meshes import box
from pz_dataset.episode import Episode
from pz_dataset.geometry import project
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.observer import ObserverConfig, Rejected, observe
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS

__all__ = ["GENERATOR", "ArticulatedConfig", "ArticulatedGenerator", "build_mjcf"]


@dataclass
class ArticulatedConfig:
    """One joint of a procedural articulated object moves. Ranges are ``[low, high]``."""

    __test__ = False

    #: number of stored frames T
    num_frames: int = 10
    #: frame rate of the stored frames [1/s]
    fps: float = 10.0
    #: families to draw from
    families: tuple[str, ...] = tuple(FAMILIES)
    #: uniform scale of the whole object
    scale: tuple[float, float] = (0.85, 1.15)
    #: smallest joint motion, as a fraction of the joint's range
    min_motion_fraction: float = 0.3
    #: camera distance as multiples of the object's bounding radius
    camera_distance_radii: tuple[float, float] = (2.2, 3.4)
    #: the camera's azimuth stays within this angle of the object's front (+x) [deg]
    view_cone_deg: float = 75.0
    #: PartNet-Mobility folder (<id>/mobility.urdf); "" = procedural families only
    partnet_root: str = ""
    #: probability of a PartNet-Mobility object instead of a family, when partnet_root is set
    partnet_probability: float = 1.0
    #: up axis of the PartNet-Mobility files ("y" or "z")
    partnet_up: str = "y"
    #: height PartNet-Mobility objects are scaled to [m]
    partnet_height_m: tuple[float, float] = (0.4, 1.6)
    #: fewest tracked points on the moving part (else rejected: moving_part_hidden)
    min_moving_points: int = 100
    #: smallest mean 2D motion of the moving part's points [px] (else: invisible_motion)
    min_moving_flow_px: float = 3.0
    #: camera, lighting, quality gates and conditioning
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    #: split fractions, assigned from the episode seed
    split_fractions: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SPLIT_FRACTIONS))

    def validate(self) -> None:
        if self.num_frames < 2 or self.fps <= 0:
            raise ValueError("num_frames must be >= 2 and fps > 0")
        bad = set(self.families) - set(FAMILIES)
        if bad or not self.families:
            raise ValueError(f"families must be a non-empty subset of {sorted(FAMILIES)}, got "
                             f"{list(self.families)}")
        for name in ("scale", "camera_distance_radii"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {[lo, hi]}")
        if not 0 <= self.view_cone_deg <= 180:
            raise ValueError(f"view_cone_deg must lie in [0, 180], got {self.view_cone_deg}")
        if self.partnet_up not in ("y", "z"):
            raise ValueError(f"partnet_up must be 'y' or 'z', got {self.partnet_up!r}")
        if not 0 <= self.min_motion_fraction <= 1:
            raise ValueError("min_motion_fraction must lie in [0, 1]")
        self.observer.validate()


def _fmt(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def _geoms(boxes, scale: float) -> str:
    if not boxes:  # mesh parts: kinematics only, no collision geometry needed
        return '<inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>'
    return "".join(f'<geom type="box" size="{_fmt(h * scale)}" pos="{_fmt(c * scale)}"/>'
                   for h, c in boxes)


def build_mjcf(spec: ArticulatedSpec, scale: float, yaw: float) -> str:
    """MJCF of the object: a fixed base body and one jointed body per part."""
    by_parent: dict[str, list] = {}
    for p in spec.parts:
        by_parent.setdefault(p.parent, []).append(p)

    def children(name: str) -> str:
        out = []
        for p in by_parent.get(name, []):
            kind = "hinge" if p.joint_type == "hinge" else "slide"
            s = scale if kind == "slide" else 1.0  # lengths scale with the object, angles not
            rng = f"{p.range[0] * s:.9g} {p.range[1] * s:.9g}"
            out.append(f'<body name="{p.name}" pos="{_fmt(p.joint_pos * scale)}" '
                       f'quat="{_fmt(p.quat)}">'
                       f'<joint name="j_{p.name}" type="{kind}" axis="{_fmt(p.axis)}" '
                       f'range="{rng}" limited="true"/>{_geoms(p.boxes, scale)}'
                       f'{children(p.name)}</body>')
        return "".join(out)

    q = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    return (f'<mujoco model="pz-{spec.family}"><compiler angle="radian"/><worldbody>'
            f'<body name="base" pos="0 0 0" quat="{_fmt(q)}">{_geoms(spec.base, scale)}'
            f'{children("base")}</body></worldbody></mujoco>')


def _box_mesh(boxes, scale: float):
    verts, faces, uvs, off = [], [], [], 0
    for h, c in boxes:
        v, f, uv = box(h * scale, subdivisions=1)
        verts.append(v + c * scale)
        faces.append(f + off)
        uvs.append(uv)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(uvs)


def _smoothstep(s: np.ndarray) -> np.ndarray:
    return s * s * (3 - 2 * s)


class ArticulatedGenerator:
    """Generator object registered as ``articulated``."""

    __test__ = False
    name = "articulated"
    version = "1.0.0"
    category = "articulated"
    config_cls = ArticulatedConfig

    def generate(self, config: ArticulatedConfig, *, seed: int, episode_id: str) -> Episode:
        import mujoco

        config.validate()
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        family = str(rng.choice(list(config.families)))
        if config.partnet_root and rng.random() < config.partnet_probability:
            from generators.articulated.partnet import find_objects, load_partnet

            objects_found = find_objects(config.partnet_root)
            spec = load_partnet(objects_found[int(rng.integers(len(objects_found)))],
                                up=config.partnet_up)
            family = spec.family
            scale = float(rng.uniform(*config.partnet_height_m))
        else:
            spec = FAMILIES[family](rng)
            scale = float(rng.uniform(*config.scale))
        yaw = float(rng.uniform(0, 2 * np.pi))
        model = mujoco.MjModel.from_xml_string(build_mjcf(spec, scale, yaw))
        data = mujoco.MjData(model)
        T = config.num_frames
        # joint values: the moving joint from start to target, the others fixed
        q_fixed = np.array([rng.uniform(*model.jnt_range[j]) * rng.choice([0.0, 1.0])
                            for j in range(model.njnt)])
        mover = int(rng.integers(model.njnt))
        lo, hi = model.jnt_range[mover]
        span = hi - lo
        for _ in range(100):
            qa, qb = rng.uniform(lo, hi, 2)
            if abs(qb - qa) >= config.min_motion_fraction * span:
                break
        path = qa + (qb - qa) * _smoothstep(np.linspace(0.0, 1.0, T))
        bodies = list(range(1, model.nbody))
        poses = np.tile(np.eye(4), (T, len(bodies), 1, 1))
        for t in range(T):
            data.qpos[:] = q_fixed
            data.qpos[model.jnt_qposadr[mover]] = path[t]
            mujoco.mj_kinematics(model, data)
            for k, b in enumerate(bodies):
                poses[t, k, :3, :3] = data.xmat[b].reshape(3, 3)
                poses[t, k, :3, 3] = data.xpos[b]
        mover_body = int(model.jnt_bodyid[mover])
        part_specs = {p.name: p for p in spec.parts}
        objects = []
        for k, b in enumerate(bodies):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
            boxes = spec.base if name == "base" else part_specs[name].boxes
            mesh = spec.base_mesh if name == "base" else part_specs[name].mesh
            if mesh is not None:
                v, f, uv = mesh[0] * scale, mesh[1], mesh[2]
            else:
                v, f, uv = _box_mesh(boxes, scale)
            objects.append(MeshObject(name, f, v, poses[:, k], instance=1, part=k,
                                      appearance=Appearance(texture=procedural_texture(rng),
                                                            uv=uv)))
        objects.append(floor_object(6.0, T, rng, tiles=(4.0, 16.0)))
        # the gripper on the moving part's handle
        mover_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, mover_body)
        handle = part_specs[mover_name].handle * scale
        k_m = bodies.index(mover_body)
        act = np.zeros((T, 1, 8))
        for t in range(T):
            P = poses[t, k_m]
            act[t, 0, :3] = P[:3, :3] @ handle + P[:3, 3]
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, P[:3, :3].ravel())
            act[t, 0, 3:7] = quat
            act[t, 0, 7] = 1.0
        all_v = np.concatenate([o.world_vertices(0) for o in objects[:-1]])
        radius = float(np.linalg.norm(all_v - all_v.mean(0), axis=1).max())
        center = all_v.mean(axis=0)
        front = float(np.rad2deg(yaw))
        cam = dataclasses.replace(
            config.observer.camera,
            distance_m=tuple(radius * r for r in config.camera_distance_radii),
            azimuth_deg=(front - config.view_cone_deg, front + config.view_cone_deg))
        axis_world = data.xaxis[mover].copy()
        anchor_world = data.xanchor[mover].copy()
        physics = {
            "family": family, "scale": scale, "yaw_rad": yaw, "num_joints": int(model.njnt),
            "moving_part": mover_name, "moving_part_id": k_m,
            "joint_type": "revolute" if model.jnt_type[mover] == mujoco.mjtJoint.mjJNT_HINGE
            else "prismatic",
            "joint_range": [float(lo), float(hi)], "q_start": float(qa), "q_target": float(qb),
            "joint_axis_world": axis_world.tolist(), "joint_anchor_world": anchor_world.tolist(),
            "camera_distance_m": list(cam.distance_m),
        }
        scene = SceneTrajectory(config.fps, objects, actuators=act, center=center,
                                physics=physics, simulator={"name": "mujoco (kinematics)",
                                                            "version": mujoco.__version__})
        t_sim = time.perf_counter() - t0
        obs = observe(scene, dataclasses.replace(config.observer, camera=cam), rng)
        self.last_timings = {"simulate_s": t_sim, **obs.timings}
        a = obs.arrays
        moving = a["point_part"] == k_m
        if moving.sum() < config.min_moving_points:
            raise Rejected("moving_part_hidden", f"{int(moving.sum())} points on the moving part")
        uv_last, _ = project(a["tracks"][-1, moving], a["K"], a["cam_to_world"][-1])
        flow = float(np.linalg.norm(uv_last - a["track_uv"][moving], axis=-1).mean())
        if flow < config.min_moving_flow_px:
            raise Rejected("invisible_motion", f"moving part moves {flow:.1f} px")
        meta = episode_meta(self, config, seed=seed, episode_id=episode_id, subtype=family,
                            physics=physics,
                            stats={**obs.stats, "moving_points": int(moving.sum()),
                                   "moving_flow_px": flow},
                            versions=package_versions("mujoco", "warp"))
        return Episode.from_arrays(meta, **a)


GENERATOR = ArticulatedGenerator()
