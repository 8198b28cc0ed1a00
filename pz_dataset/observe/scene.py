"""``SceneTrajectory``: the one interface between simulators and the observer.

A generator simulates a scene and hands the observer triangle meshes with their
motion, appearance and ids; the observer renders them and tracks their surface
points. Nothing here imports a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Appearance:
    """How a mesh looks. Either per-vertex colors, or a texture with per-corner UVs.

    Attributes:
        colors: per-vertex albedo in [0, 1], shape (V, 3), or None.
        texture: albedo image in [0, 1], shape (h, w, 3), or None.
        uv: texture coordinates of each face corner in [0, 1], shape (F, 3, 2);
            required with ``texture``.
        back_texture: texture seen from behind a face (two-sided cloth); None
            means the front texture.
        roughness: material roughness in [0.02, 1] (Blinn-Phong exponent
            ``2 / roughness ** 4 - 2``), or None to let the observer draw one.
        specular: specular reflectance in [0, 1], or None to let the observer draw one.
    """

    colors: np.ndarray | None = None
    texture: np.ndarray | None = None
    uv: np.ndarray | None = None
    back_texture: np.ndarray | None = None
    roughness: float | None = None
    specular: float | None = None


@dataclass
class MeshObject:
    """One triangle mesh: a rigid body, a rigid part of an articulated object,
    a deforming cloth, or the support (floor, table).

    Motion is given one of two ways:

    - rigid: ``vertices`` (V, 3) in the object frame and ``poses`` (T, 4, 4)
      object -> world per frame;
    - deforming: ``vertices`` (T, V, 3) in the world frame per frame and
      ``poses`` None.

    Attributes:
        name: label, for logs.
        faces: vertex indices of each triangle, shape (F, 3), int.
        instance: 0 for support or background, k >= 1 for object k (parts of
            one articulated object share it).
        part: rigid part id within the instance (0 for single-part objects).
        appearance: colors or texture.
    """

    name: str
    faces: np.ndarray
    vertices: np.ndarray
    poses: np.ndarray | None
    instance: int
    part: int = 0
    appearance: Appearance = field(default_factory=Appearance)

    @property
    def num_frames(self) -> int:
        return len(self.poses) if self.poses is not None else len(self.vertices)

    @property
    def is_static(self) -> bool:
        """Whether the mesh neither moves nor deforms over its frames."""
        if self.poses is not None:
            P = np.asarray(self.poses)
            return bool((P == P[:1]).all())
        V = np.asarray(self.vertices)
        return bool((V == V[:1]).all())

    def world_vertices(self, t: int) -> np.ndarray:
        """World positions of the vertices at frame ``t`` [m], shape (V, 3), float64."""
        if self.poses is None:
            return np.asarray(self.vertices[t], dtype=np.float64)
        P = np.asarray(self.poses[t], dtype=np.float64)
        return np.asarray(self.vertices, dtype=np.float64) @ P[:3, :3].T + P[:3, 3]


@dataclass
class SceneTrajectory:
    """A simulated scene, ready to be observed.

    Attributes:
        fps: frame rate of the frames [1/s].
        objects: the meshes, support included.
        actuators: gripper or pusher poses, shape (T, G, 8) (xyz, quaternion
            wxyz, closure), G >= 0.
        cond_paths: actuator-driven conditioning paths, shape (T, k, 3), or
            None to let the observer pick the largest-displacement points.
        center: point the camera looks at [m], shape (3,).
        physics: sampled physical parameters (JSON-ready).
        simulator: simulator name, version, time step and other facts.
    """

    fps: float
    objects: list[MeshObject]
    actuators: np.ndarray | None = None
    cond_paths: np.ndarray | None = None
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    physics: dict[str, Any] = field(default_factory=dict)
    simulator: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return self.objects[0].num_frames

    def check(self) -> None:
        """Raise ``ValueError`` naming the object whose data is inconsistent."""
        if not self.objects:
            raise ValueError("scene has no objects")
        T = self.num_frames
        if T < 2:
            raise ValueError(f"scene has {T} frames; at least 2 are needed")
        for o in self.objects:
            faces = np.asarray(o.faces)
            if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
                raise ValueError(f"{o.name}: faces must have shape (F, 3), got {faces.shape}")
            if o.num_frames != T:
                raise ValueError(f"{o.name}: {o.num_frames} frames, the scene has {T}")
            V = o.vertices.shape[-2]
            if faces.min() < 0 or faces.max() >= V:
                raise ValueError(f"{o.name}: face indices outside 0..{V - 1}")
            if o.poses is None and o.vertices.ndim != 3:
                raise ValueError(f"{o.name}: deforming vertices must have shape (T, V, 3)")
            if o.poses is not None and o.vertices.ndim != 2:
                raise ValueError(f"{o.name}: rigid vertices must have shape (V, 3)")
            a = o.appearance
            if a.texture is not None and (a.uv is None or a.uv.shape != (len(faces), 3, 2)):
                raise ValueError(f"{o.name}: a texture needs uv of shape (F, 3, 2)")
            if a.colors is not None and a.colors.shape != (V, 3):
                raise ValueError(f"{o.name}: colors must have shape (V, 3)")
            if a.roughness is not None and not 0.02 <= a.roughness <= 1:
                raise ValueError(f"{o.name}: roughness must lie in [0.02, 1], got {a.roughness}")
            if a.specular is not None and not 0 <= a.specular <= 1:
                raise ValueError(f"{o.name}: specular must lie in [0, 1], got {a.specular}")
            if o.instance < 0 or o.part < 0:
                raise ValueError(f"{o.name}: negative instance or part id")
        if self.actuators is not None and (self.actuators.ndim != 3 or
                                           self.actuators.shape[0] != T or
                                           self.actuators.shape[2] != 8):
            raise ValueError(f"actuators must have shape (T={T}, G, 8)")
        if self.cond_paths is not None and (self.cond_paths.ndim != 3 or
                                            self.cond_paths.shape[0] != T or
                                            not 1 <= self.cond_paths.shape[1] <= 3):
            raise ValueError(f"cond_paths must have shape (T={T}, 1..3, 3)")
