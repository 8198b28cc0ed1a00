"""The observer: a simulated ``SceneTrajectory`` in, an episode's arrays out.

Steps: sample a camera and the lighting; put the scene in a random room
(static background meshes, instance 0); ray-cast every frame (depth, instance,
color shaded with shadows, ambient occlusion and specular highlights); lift
every foreground pixel of frame 0 to the surface point it sees (face and
barycentric coordinates) and follow that point on the simulated geometry
through all frames; visibility by a depth test; conditioning tracks;
quality gates. The observer knows nothing about physics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from pz_dataset.config import (
    DISTRIBUTION,
    NonNegative,
    Positive,
    PositiveInt,
    Probability,
    check_values,
)
from pz_dataset.errors import Rejected
from pz_dataset.geometry import project, unproject
from pz_dataset.observe.appearance import (
    AppearanceConfig,
    Lighting,
    LightingConfig,
    Shader,
    apply_texture_dir,
    background_colors,
    encode_srgb8,
    sample_materials,
)
from pz_dataset.observe.camera import CameraConfig, sample_camera
from pz_dataset.observe.conditioning import select_largest_displacement
from pz_dataset.observe.points import shuffle_points
from pz_dataset.observe.render import Hits, SceneMesh, pixel_directions
from pz_dataset.observe.scene import SceneTrajectory
from pz_dataset.observe.surroundings import SurroundingsConfig, add_surroundings
from pz_dataset.observe.visibility import depth_test_visibility


@dataclass
class GateConfig:
    """Quality gates; a sample failing one is rejected, never written."""

    #: fewest tracked (foreground) pixels in frame 0
    min_points: PositiveInt = 200
    #: fewest visible tracked points at the last frame, as a fraction of N
    min_visible_last: Probability = 0.05
    #: smallest 2D motion from frame 0 to the last of the 1 % fastest tracked points [px]
    #: (the 99th percentile, so that a small moving part on a still body counts)
    min_flow_px: NonNegative = 1.0
    #: largest vertex speed between frames [m/s] (explosion)
    max_speed_mps: Positive = 20.0


@dataclass
class ObserverConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    surroundings: SurroundingsConfig = field(default_factory=SurroundingsConfig)
    gates: GateConfig = field(default_factory=GateConfig)
    #: color rays per pixel side (1 = one ray through the center; s = s x s rays averaged
    #: in linear light); depth, instance ids and tracks always come from the center ray
    supersample: int = 1
    #: probability of 1, 2 and 3 conditioning tracks (largest-displacement selection)
    num_cond_probs: Annotated[tuple[float, float, float], DISTRIBUTION] = (1 / 3, 1 / 3, 1 / 3)
    #: keep conditioning points apart on the object
    cond_spread: bool = True

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad value (:func:`check_values` first: the
        rules of each field's type)."""
        check_values(self, where="observer")
        self.camera.validate()
        self.lighting.validate()
        self.appearance.validate()
        if not 1 <= self.supersample <= 8:
            raise ValueError(f"supersample must lie in 1..8, got {self.supersample}")


@dataclass
class Observation:
    """The arrays of an episode (schema names), summary numbers for ``meta["stats"]``
    and wall-clock timings (kept out of the episode, which must be deterministic)."""

    arrays: dict[str, np.ndarray]
    stats: dict[str, Any]
    #: seconds: ``render_s`` (camera, lights, room, mesh and every frame), its parts
    #: ``scene_s`` (camera, lights, room and its textures, materials), ``mesh_s`` (the
    #: ray-cast mesh and its BVH, every frame's vertices) and ``frames_s`` (the frames'
    #: rays, shading and encoding), and ``track_s``
    timings: dict[str, float] = field(default_factory=dict)


#: how frames are shaded: numpy on the host (ray casts on the device), or all in Warp kernels
SHADING = ("numpy", "warp")


def observe(scene: SceneTrajectory, config: ObserverConfig,
            rng: np.random.Generator, *, device: str = "cpu",
            shading: str | None = None) -> Observation:
    """Render and track a scene on Warp's ``device`` (``"cpu"``, ``"cuda:0"``, ...).

    ``shading`` picks the renderer: ``"numpy"`` (:class:`Shader` on the host, the ray
    casts on ``device``) or ``"warp"`` (the whole frame in Warp kernels on ``device``,
    :mod:`pz_dataset.observe.warp_shading`); None (the default) means numpy on the CPU
    and Warp on a GPU. ``shading="warp"`` with ``device="cpu"`` runs the kernels on
    Warp's CPU device (tests). Tracks, visibility and gates are the same host code on
    both. Raises :class:`Rejected` when a gate fails, ``ValueError`` for an unknown
    ``shading``."""
    if shading is None:
        shading = "numpy" if device == "cpu" else "warp"
    if shading not in SHADING:
        raise ValueError(f"shading must be one of {', '.join(SHADING)}, got {shading!r}")
    scene.check()
    config.validate()
    if shading == "numpy" and config.lighting.ray_randoms == "device":
        raise ValueError("observer.lighting.ray_randoms = device needs the Warp shader "
                         "(a GPU device, or shading='warp'); the numpy shader draws them on "
                         "the host")
    cam_cfg, gates = config.camera, config.gates
    H, W, T = cam_cfg.height, cam_cfg.width, scene.num_frames
    verts = [np.concatenate([o.world_vertices(t) for o in scene.objects]) for t in range(T)]
    if not all(np.isfinite(v).all() for v in verts):
        raise Rejected("nan", "non-finite vertex positions")
    if T > 1:
        speed = max(np.linalg.norm(verts[t + 1] - verts[t], axis=-1).max() for t in range(T - 1))
        speed *= scene.fps
        if speed > gates.max_speed_mps:
            raise Rejected("explosion", f"vertex speed {speed:.1f} m/s > {gates.max_speed_mps}")

    t_start = time.perf_counter()
    K, cam = sample_camera(cam_cfg, scene.center, rng)
    light = Lighting.sample(config.lighting, rng, scene.center)
    scene = add_surroundings(scene, config.surroundings, cam, light.positions, rng)
    scene = apply_texture_dir(scene, config.appearance, rng)
    roughness, specular = sample_materials(scene, config.appearance, rng)
    t_mesh = time.perf_counter()
    mesh = SceneMesh(scene, device=device)
    verts = [mesh.vertices(t) for t in range(T)]
    t_frames = time.perf_counter()
    dirs = pixel_directions(K, cam, H, W)
    origin = cam[:3, 3]
    S = config.supersample
    offsets = [((i + 0.5) / S - 0.5, (j + 0.5) / S - 0.5) for j in range(S) for i in range(S)]
    sub_dirs = [pixel_directions(K, cam, H, W, o) for o in offsets] if S > 1 else []
    if shading == "warp":
        from pz_dataset.observe.warp_shading import WarpFrames

        frames = WarpFrames(mesh, np.stack(verts), light, roughness, specular, config.lighting,
                            rng, origin=origin, dirs=dirs, sub_dirs=sub_dirs,
                            row_offsets=[o[1] for o in offsets], height=H, width=W,
                            device=device).render()
        rgb, depth, instance, hits0 = frames.rgb, frames.depth, frames.instance, frames.hits0
    else:
        rgb, depth, instance, hits0 = _render_numpy(
            mesh, verts, Shader(mesh, light, roughness, specular, config.lighting, rng),
            light, origin, dirs, sub_dirs, offsets, H, W)
    t_render = time.perf_counter()

    # exact tracks: the surface point each frame-0 foreground pixel sees
    fg = np.nonzero(instance[0].ravel() > 0)[0]
    N = len(fg)
    if N < gates.min_points:
        raise Rejected("too_few_points", f"{N} foreground pixels < {gates.min_points}")
    fg = fg[shuffle_points(N, rng)]
    face, u, v = hits0.face[fg], hits0.u[fg], hits0.v[fg]
    rows, cols = fg // W, fg % W
    track_uv = np.stack([cols, rows], axis=-1).astype(np.float32)
    tracks = np.stack([mesh.points_at(face, u, v, t, verts[t]) for t in range(T)])
    # frame 0 agrees with the unprojected float32 depth (checked, not assumed)
    p0 = unproject(track_uv, depth[0, rows, cols], K, cam)
    err = float(np.linalg.norm(p0 - tracks[0], axis=-1).max())
    if err > 1e-3:
        raise Rejected("track_mismatch", f"frame-0 tracks off depth by {err * 1e3:.2f} mm")
    tracks = tracks.astype(np.float32)
    point_instance = mesh.face_instance[face]
    cam_to_world = np.repeat(cam[None].astype(np.float32), T, axis=0)
    K32 = K.astype(np.float32)
    visible = np.stack([depth_test_visibility(tracks[t], point_instance, depth[t], instance[t],
                                              K32, cam_to_world[t]) for t in range(T)])
    if visible[-1].mean() < gates.min_visible_last:
        raise Rejected("left_view", f"{visible[-1].mean():.1%} of points visible at the end")
    uv_last, _ = project(tracks[-1], K, cam)
    point_flow = np.linalg.norm(uv_last - track_uv, axis=-1)
    flow = float(point_flow.mean())
    flow99 = float(np.percentile(point_flow, 99))
    if flow99 < gates.min_flow_px:
        raise Rejected("no_motion", f"99th-percentile 2D motion {flow99:.2f} px < "
                       f"{gates.min_flow_px}")

    if scene.cond_paths is not None:
        cond_tracks = scene.cond_paths.astype(np.float32)
        cond_idx = np.full(cond_tracks.shape[1], -1, dtype=np.int32)
    else:
        p = np.asarray(config.num_cond_probs, dtype=float)
        k = int(rng.choice([1, 2, 3], p=p / p.sum()))
        cond_idx = select_largest_displacement(tracks, min(k, N), spread=config.cond_spread)
        cond_tracks = tracks[:, cond_idx]
    actuators = (scene.actuators.astype(np.float32) if scene.actuators is not None
                 else np.zeros((T, 0, 8), dtype=np.float32))
    disp = np.linalg.norm(tracks[-1] - tracks[0], axis=-1)
    arrays = {
        "rgb": rgb, "depth": depth, "instance": instance, "K": K32,
        "cam_to_world": cam_to_world, "track_uv": track_uv, "tracks": tracks,
        "visible": visible, "point_instance": point_instance.astype(np.uint16),
        "point_part": mesh.face_part[face].astype(np.uint16), "cond_tracks": cond_tracks,
        "cond_idx": cond_idx, "actuators": actuators,
    }
    stats = {"num_points": int(N), "mean_final_displacement_m": float(disp.mean()),
             "mean_flow_px": flow, "p99_flow_px": flow99,
             "visible_fraction_last": float(visible[-1].mean()),
             "frame0_track_error_m": err}
    t_end = time.perf_counter()
    return Observation(arrays, stats, {"render_s": t_render - t_start,
                                       "track_s": t_end - t_render,
                                       "frames_s": t_render - t_frames,
                                       "scene_s": t_mesh - t_start,
                                       "mesh_s": t_frames - t_mesh})


def _render_numpy(mesh: SceneMesh, verts: list[np.ndarray], shader: Shader, light: Lighting,
                  origin: np.ndarray, dirs: np.ndarray, sub_dirs: list[np.ndarray],
                  offsets: list[tuple[float, float]], H: int, W: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, Hits]:
    """Every frame's rgb (T, H, W, 3), depth, instance and the frame-0 hits: the ray
    casts on the mesh's device, shading in numpy (:class:`Shader`)."""
    T = len(verts)
    rows = np.arange(H).repeat(W).astype(np.float64)
    backgrounds = [background_colors(light, H, W, rows + o[1]) for o in offsets]
    depth = np.zeros((T, H, W), dtype=np.float32)
    instance = np.zeros((T, H, W), dtype=np.uint16)
    rgb = np.zeros((T, H, W, 3), dtype=np.uint8)
    hits0 = None
    for t in range(T):
        hits = mesh.cast(t, origin, dirs)
        hit = hits.face >= 0
        depth[t] = np.where(hit, hits.t, 0.0).reshape(H, W)
        instance[t] = np.where(hit, mesh.face_instance[np.maximum(hits.face, 0)], 0).reshape(H, W)
        if not sub_dirs:
            linear = shader.shade(t, hits, origin, dirs, verts[t], backgrounds[0])
        else:
            linear = np.mean([shader.shade(t, mesh.cast(t, origin, d), origin, d, verts[t],
                                           backgrounds[k], batch=k + 1)
                              for k, d in enumerate(sub_dirs)], axis=0)
        rgb[t] = encode_srgb8(linear * light.exposure).reshape(H, W, 3)
        if t == 0:
            hits0 = hits
    assert hits0 is not None
    return rgb, depth, instance, hits0
