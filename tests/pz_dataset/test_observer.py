"""The shared observer on hand-built scenes: exact tracking, appearance, gates."""

import numpy as np
import pytest

from generators.meshes import box, floor_quad
from pz_dataset.episode import Episode
from pz_dataset.errors import Rejected
from pz_dataset.observe.appearance import AppearanceConfig, LightingConfig
from pz_dataset.observe.camera import CameraConfig
from pz_dataset.observe.observer import GateConfig, ObserverConfig, observe
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.surroundings import SurroundingsConfig
from pz_dataset.validate import check_episode

T = 5


#: flat lighting: full white ambient, no AO, no highlights, exposure 1 (pixels show albedo)
FLAT = LightingConfig(ambient=(1.0, 1.0), ao_rays=0, sky_saturation=(0.0, 0.0),
                      ground_ambient=(1.0, 1.0), exposure=(1.0, 1.0))


def _cfg(lighting=FLAT, surroundings="none", **gates):
    return ObserverConfig(camera=CameraConfig(height=48, width=48, distance_m=(1.0, 1.0),
                                              elevation_deg=(50, 50), fov_deg=(50, 50)),
                          lighting=lighting, appearance=AppearanceConfig(specular=(0.0, 0.0)),
                          surroundings=SurroundingsConfig(mode=surroundings),
                          gates=GateConfig(**{"min_points": 30, **gates}))


def _floor():
    v, f, uv = floor_quad(2.0, 4)
    return MeshObject("floor", f, v, np.tile(np.eye(4), (T, 1, 1)), 0,
                      appearance=Appearance(colors=np.full((4, 3), 0.5)))


def _box(velocity=(0.3, 0.0, 0.0), color=(0.9, 0.1, 0.2), part=0, offset=(0, 0, 0.1)):
    v, f, _ = box(np.array([0.1, 0.1, 0.1]), subdivisions=1)
    poses = np.tile(np.eye(4), (T, 1, 1))
    poses[:, :3, 3] = np.asarray(offset) + np.arange(T)[:, None] * np.asarray(velocity) / 10
    return MeshObject("box", f, v, poses, 1, part=part,
                      appearance=Appearance(colors=np.tile(color, (len(v), 1))))


def _episode(obs):
    meta = {"episode_id": "e", "category": "rigid", "subtype": "t", "split": "train",
            "seed": 0, "fps": 10.0, "generator": "g", "generator_version": "1", "config": {},
            "versions": {}, "physics": {}, "stats": obs.stats}
    return Episode.from_arrays(meta, **obs.arrays)


def test_rigid_scene_validates_and_colors_are_albedo():
    scene = SceneTrajectory(10.0, [_box(), _floor()], center=np.array([0, 0, 0.1]))
    obs = observe(scene, _cfg(), np.random.default_rng(0))
    ep = _episode(obs)
    assert check_episode(ep) == []
    assert obs.stats["frame0_track_error_m"] < 1e-5
    # full ambient: every pixel of the box shows its albedo exactly
    px = ep.rgb[0][ep.instance[0] == 1]
    assert np.abs(px.astype(int) - [230, 26, 51]).max() <= 1  # barycentric rounding
    d = ep.tracks[-1] - ep.tracks[0]
    np.testing.assert_allclose(d, np.tile([0.12, 0, 0], (ep.dims["N"], 1)), atol=1e-6)


def test_deforming_mesh_tracks_material_points():
    n = 12
    g = np.linspace(-0.4, 0.4, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    rest = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 0.05)], axis=-1)
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            faces += [[a, b, c], [a, c, d]]
    verts = np.stack([rest + np.c_[np.zeros((len(rest), 2)),
                                   0.1 * t * np.sin(4 * rest[:, 0]) + 0.05 * t]
                      for t in range(T)])
    sheet = MeshObject("sheet", np.array(faces), verts, None, 1,
                       appearance=Appearance(colors=np.full((len(rest), 3), 0.8)))
    scene = SceneTrajectory(10.0, [sheet, _floor()])
    ep = _episode(observe(scene, _cfg(), np.random.default_rng(1)))
    # the deformation moves vertices only in z: material points keep x and y
    np.testing.assert_allclose(ep.tracks[:, :, :2], np.broadcast_to(ep.tracks[:1, :, :2],
                                                                    ep.tracks[:, :, :2].shape),
                               atol=1e-5)
    assert np.ptp(ep.tracks[-1, :, 2] - ep.tracks[0, :, 2]) > 0.05
    assert check_episode(ep) == []


def test_parts_and_actuator_conditioning():
    a = _box(offset=(0, -0.12, 0.1), part=0)
    b = _box(offset=(0, 0.12, 0.1), part=1, color=(0.1, 0.8, 0.3))
    paths = np.zeros((T, 2, 3))
    paths[:, 0, 0] = np.arange(T) * 0.03
    act = np.zeros((T, 1, 8))
    act[..., 3] = 1.0
    scene = SceneTrajectory(10.0, [a, b, _floor()], actuators=act, cond_paths=paths)
    ep = _episode(observe(scene, _cfg(), np.random.default_rng(2)))
    assert set(np.unique(ep.point_part)) == {0, 1}
    np.testing.assert_array_equal(ep.cond_idx, [-1, -1])
    np.testing.assert_allclose(ep.cond_tracks, paths)
    assert ep.actuators.shape == (T, 1, 8)
    assert check_episode(ep) == []


@pytest.mark.parametrize("scene, gates, reason", [
    (lambda: [_box(velocity=(0, 0, 0)), _floor()], {}, "no_motion"),
    (lambda: [_box(velocity=(500, 0, 0)), _floor()], {}, "explosion"),
    (lambda: [_box(offset=(30, 0, 0.1)), _floor()], {}, "too_few_points"),
    (lambda: [_box(velocity=(19, 0, 0)), _floor()], {"max_speed_mps": 100}, "left_view"),
])
def test_gates(scene, gates, reason):
    with pytest.raises(Rejected) as info:
        observe(SceneTrajectory(10.0, scene()), _cfg(**gates), np.random.default_rng(0))
    assert info.value.reason == reason


def test_nan_gate_and_scene_checks():
    bad = _box()
    bad.vertices = bad.vertices.copy()
    bad.vertices[0, 0] = np.nan
    with pytest.raises(Rejected, match="nan"):
        observe(SceneTrajectory(10.0, [bad, _floor()]), _cfg(), np.random.default_rng(0))
    short = _box()
    short.poses = short.poses[:3]
    with pytest.raises(ValueError, match="box: 3 frames"):
        SceneTrajectory(10.0, [_floor(), short]).check()
    tex = _box()
    tex.appearance = Appearance(texture=np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="uv"):
        SceneTrajectory(10.0, [tex]).check()


def test_same_seed_same_observation():
    scene = SceneTrajectory(10.0, [_box(), _floor()])
    a = observe(scene, _cfg(), np.random.default_rng(5)).arrays
    b = observe(scene, _cfg(), np.random.default_rng(5)).arrays
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
