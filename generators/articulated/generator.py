"""The articulated generator: sample the object, pose it, then draw it, hold it, frame it.

``simulate`` runs the phases in the order of their random draws: the object
(``sampling.py``), its MJCF and the poses MuJoCo gives each frame
(``kinematics.py``), one textured mesh per part and the floor, the gripper on the
moving part's handle, and the camera fitted to the object.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from generators.articulated.config import ArticulatedConfig
from generators.articulated.gates import observed_gates
from generators.articulated.kinematics import Kinematics, record_kinematics
from generators.articulated.pieces import part_mesh
from generators.articulated.sampling import ArticulatedObject, sample_object
from generators.common import floor_object
from generators.contract import Simulated
from generators.episodes import EpisodeGenerator
from pz_dataset.geometry import mujoco_matrix_to_quat
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.camera import CameraConfig
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "ArticulatedGenerator", "fit_camera", "gripper_track", "part_meshes"]


def part_meshes(config: ArticulatedConfig, obj: ArticulatedObject, kin: Kinematics,
                rng: np.random.Generator) -> list[MeshObject]:
    """One textured mesh per part (instance 1, part k) on its recorded poses, then the
    floor. A part whose mesh pieces bring looks of their own (PartNet-Mobility
    materials) is one mesh per piece, each with its own texture; its pieces without
    one take the part's procedural texture (drawn for every part alike)."""
    part_specs = {p.name: p for p in obj.spec.parts}
    objects = []
    for k in range(len(kin.bodies)):
        name = kin.body_name(k)
        pieces = obj.spec.base if name == "base" else part_specs[name].pieces
        mesh = obj.spec.base_mesh if name == "base" else part_specs[name].mesh
        looks = obj.spec.base_looks if name == "base" else part_specs[name].looks
        if mesh is None and obj.spec.base_mesh is not None:
            continue  # a PartNet-Mobility link without visuals: its children draw it
        if mesh is None:
            mesh = part_mesh(pieces)
        if mesh is None:
            raise ValueError(f"{obj.family}: part {name} has nothing to draw")
        v, f, uv = mesh[0] * obj.scale, mesh[1], mesh[2]
        texture = procedural_texture(rng)
        if not looks:
            objects.append(MeshObject(name, f, v, kin.poses[:, k], instance=1, part=k,
                                      appearance=Appearance(texture=texture, uv=uv)))
            continue
        for i, (v0, v1, f0, f1, look) in enumerate(looks):
            app = (Appearance(texture=texture, uv=uv[f0:f1]) if look is None
                   else Appearance(texture=look.texture, uv=look.uv))
            objects.append(MeshObject(f"{name}#{i}", f[f0:f1] - v0, v[v0:v1], kin.poses[:, k],
                                      instance=1, part=k, appearance=app))
    objects.append(floor_object(6.0, config.num_frames, rng, tiles=(4.0, 16.0)))
    return objects


def gripper_track(obj: ArticulatedObject, kin: Kinematics) -> tuple[int, np.ndarray]:
    """The moving part's index (``Kinematics.part``) and the gripper holding its
    handle: actuators
    (T, 1, 8) = handle position, the part's orientation (w, x, y, z), closed."""
    part = kin.part
    handle = {p.name: p for p in obj.spec.parts}[kin.body_name(part)].handle
    handle = handle * obj.scale
    act = np.zeros((len(kin.poses), 1, 8))
    for t, P in enumerate(kin.poses[:, part]):
        act[t, 0, :3] = P[:3, :3] @ handle + P[:3, 3]
        act[t, 0, 3:7] = mujoco_matrix_to_quat(P[:3, :3])
        act[t, 0, 7] = 1.0
    return part, act


def fit_camera(config: ArticulatedConfig, obj: ArticulatedObject,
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
        obj = sample_object(config, rng)
        kin = record_kinematics(config, obj, rng)
        objects = part_meshes(config, obj, kin, rng)
        part, actuators = gripper_track(obj, kin)
        vertices = np.concatenate([o.world_vertices(0) for o in objects[:-1]])  # no floor
        camera = fit_camera(config, obj, vertices)
        physics = {
            "family": obj.family, "scale": obj.scale, "yaw_rad": obj.yaw,
            "num_joints": int(kin.model.njnt), "moving_part": kin.body_name(part),
            "moving_part_id": part,
            "joint_type": "revolute"
            if kin.model.jnt_type[kin.mover] == mujoco.mjtJoint.mjJNT_HINGE else "prismatic",
            "joint_range": list(kin.joint_range), "q_start": kin.q_start,
            "q_target": kin.q_target, "joint_axis_world": kin.axis_world.tolist(),
            "joint_anchor_world": kin.anchor_world.tolist(),
            "camera_distance_m": list(camera.distance_m),
        }
        if obj.spec.looks is not None:  # a PartNet-Mobility object: its mesh files' looks
            physics["mesh_looks"] = dict(obj.spec.looks)
            physics["procedural_texture"] = obj.spec.looks["none"] > 0
        scene = SceneTrajectory(config.fps, objects, actuators=actuators,
                                center=vertices.mean(axis=0), physics=physics,
                                simulator={"name": "mujoco (kinematics)",
                                           "version": mujoco.__version__})
        return Simulated(scene, obj.family, gates=observed_gates(config, part),
                         timings={"simulate_s": time.perf_counter() - t0},
                         observer=dataclasses.replace(config.observer, camera=camera))


GENERATOR = ArticulatedGenerator()
