"""The analytic test-scene generator: ``pz generate test-scene``.

Textured boxes and spheres move along known rigid trajectories (constant
velocity and spin) above a checkered floor, seen by a randomized static camera.
Rendering is exact ray casting (:mod:`generators.test_scene.render`), so depth,
instance mask and tracks agree with each other to float32 precision. It is real
data for the format's tests and the first demo, and the format's fixture.
Objects move kinematically and do not collide; the category is ``rigid``, the
subtype ``test_scene``.
"""

from __future__ import annotations

import numpy as np

from generators.registry import Rejected
from generators.test_scene.config import TestSceneConfig
from generators.test_scene.render import Floor, Shape, render
from pz_dataset.config import to_dict
from pz_dataset.episode import Episode
from pz_dataset.geometry import (
    axis_angle_to_matrix,
    intrinsics_from_fov,
    look_at,
    random_rotation,
    unproject,
)
from pz_dataset.observe import (
    depth_test_visibility,
    select_largest_displacement,
    shuffle_points,
    split_for_seed,
)

__all__ = ["GENERATOR", "TestSceneConfig", "TestSceneGenerator"]


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _palette(rng: np.random.Generator) -> np.ndarray:
    """Two contrasting albedos in [0, 1]."""
    a = rng.uniform(0.05, 0.95, 3)
    b = np.clip(1.0 - a + rng.normal(0, 0.15, 3), 0.05, 0.95)
    return np.stack([a, b])


class TestSceneGenerator:
    """Generator object registered as ``test-scene``."""

    __test__ = False
    name = "test-scene"
    version = "1.0.0"
    category = "rigid"
    subtype = "test_scene"
    config_cls = TestSceneConfig

    def generate(self, config: TestSceneConfig, *, seed: int, episode_id: str) -> Episode:
        config.validate()
        rng = np.random.default_rng(seed)
        T, H, W = config.num_frames, config.height, config.width
        times = np.arange(T) / config.fps

        # -- scene: objects and their rigid trajectories
        n_obj = int(rng.integers(config.num_objects[0], config.num_objects[1] + 1))
        shapes, physics = [], []
        for _ in range(n_obj):
            kind = str(rng.choice(list(config.shapes)))
            size = _uniform(rng, config.size_m)
            if kind == "box":
                extent = 0.5 * size * rng.uniform(*config.box_aspect, 3)
                radius = float(np.linalg.norm(extent))
            else:
                extent = np.array([0.5 * size, 0.0, 0.0])
                radius = 0.5 * size
            center = np.array([*rng.uniform(-0.35, 0.35, 2), radius + rng.uniform(0.0, 0.2)])
            heading = rng.uniform(0, 2 * np.pi)
            speed = _uniform(rng, config.speed_mps)
            velocity = speed * np.array([np.cos(heading), np.sin(heading), rng.uniform(0, 0.3)])
            axis = rng.standard_normal(3)
            axis /= np.linalg.norm(axis)
            spin = _uniform(rng, config.spin_radps)
            R0 = random_rotation(rng)
            rotations = np.stack([axis_angle_to_matrix(axis * spin * t) @ R0 for t in times])
            positions = center + times[:, None] * velocity
            shapes.append(Shape(kind, extent, rotations, positions, _palette(rng),
                                cells=float(rng.integers(1, 4)),
                                pattern=str(rng.choice(["checker", "stripes"]))))
            physics.append({"shape": kind, "extent_m": extent.tolist(),
                            "velocity_mps": velocity.tolist(), "spin_axis": axis.tolist(),
                            "spin_radps": spin})
        floor = Floor(config.floor_half_m, _palette(rng) * 0.8,
                      cell_m=float(rng.uniform(0.1, 0.3)),
                      pattern=str(rng.choice(["checker", "stripes"])))
        background = rng.uniform(0.5, 1.0, 3)

        # -- camera on a spherical shell, static
        dist = _uniform(rng, config.cam_distance_m)
        elev = np.deg2rad(_uniform(rng, config.cam_elevation_deg))
        azim = np.deg2rad(_uniform(rng, config.cam_azimuth_deg))
        target = np.array([0.0, 0.0, 0.15]) + rng.uniform(-1, 1, 3) * config.look_at_jitter_m
        eye = target + dist * np.array([np.cos(elev) * np.cos(azim),
                                        np.cos(elev) * np.sin(azim), np.sin(elev)])
        cam = look_at(eye, target)
        fov = np.deg2rad(_uniform(rng, config.fov_deg))
        offset = rng.uniform(-1, 1, 2) * config.principal_jitter_px
        K = intrinsics_from_fov(fov, H, W, (float(offset[0]), float(offset[1])))
        light = rng.standard_normal(3)
        light[2] = abs(light[2]) + 0.5
        light /= np.linalg.norm(light)
        ambient = _uniform(rng, config.ambient)

        frames = [render(shapes, floor, t, K, cam, H, W, light, ambient, background)
                  for t in range(T)]
        depth = np.stack([f.depth for f in frames]).astype(np.float32)
        instance = np.stack([f.instance for f in frames])

        # -- exact tracks: frame-0 foreground pixels, followed on each shape
        rows, cols = np.nonzero(instance[0] > 0)
        N = len(rows)
        if N < config.min_points:
            raise Rejected("too_few_points", f"{N} foreground pixels < {config.min_points}")
        perm = shuffle_points(N, rng)
        rows, cols = rows[perm], cols[perm]
        point_instance = instance[0, rows, cols]
        track_uv = np.stack([cols, rows], axis=-1).astype(np.float32)
        # frame-0 surface points from the stored float32 depth, so that tracks[0]
        # is the unprojection of what the episode holds
        p0 = unproject(track_uv, depth[0, rows, cols], K, cam)
        tracks = np.empty((T, N, 3))
        for i, s in enumerate(shapes, start=1):
            sel = point_instance == i
            local = (p0[sel] - s.positions[0]) @ s.rotations[0]
            for t in range(T):
                tracks[t, sel] = local @ s.rotations[t].T + s.positions[t]
        tracks = tracks.astype(np.float32)
        cam_to_world = np.repeat(cam[None].astype(np.float32), T, axis=0)
        K32 = K.astype(np.float32)
        visible = np.stack([
            depth_test_visibility(tracks[t], point_instance, depth[t], instance[t], K32,
                                  cam_to_world[t]) for t in range(T)])

        # -- conditioning: the k points of largest displacement
        k = int(rng.integers(config.num_cond_tracks[0], config.num_cond_tracks[1] + 1))
        cond_idx = select_largest_displacement(tracks, min(k, N))

        disp = np.linalg.norm(tracks[-1] - tracks[0], axis=-1)
        meta = {
            "episode_id": episode_id,
            "category": self.category,
            "subtype": self.subtype,
            "split": split_for_seed(seed, config.split_fractions),
            "seed": int(seed),
            "fps": float(config.fps),
            "generator": self.name,
            "generator_version": self.version,
            "config": to_dict(config),
            "versions": _versions(),
            "physics": {"objects": physics, "kinematic": True},
            "stats": {"num_points": int(N), "num_objects": n_obj,
                      "mean_final_displacement_m": float(disp.mean()),
                      "visible_fraction_last": float(visible[-1].mean())},
        }
        return Episode.from_arrays(
            meta,
            rgb=np.stack([f.rgb for f in frames]),
            depth=depth,
            instance=instance,
            K=K32,
            cam_to_world=cam_to_world,
            track_uv=track_uv,
            tracks=tracks,
            visible=visible,
            point_instance=point_instance.astype(np.uint16),
            point_part=np.zeros(N, dtype=np.uint16),
            cond_tracks=tracks[:, cond_idx],
            cond_idx=cond_idx,
            actuators=np.zeros((T, 0, 8), dtype=np.float32),
        )


def _versions() -> dict[str, str]:
    import pz_dataset

    return {"pz": pz_dataset.__version__, "numpy": np.__version__}


GENERATOR = TestSceneGenerator()
