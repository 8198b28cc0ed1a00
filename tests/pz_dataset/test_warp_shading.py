"""The whole frame in Warp kernels (pz_dataset.observe.warp_shading) against the numpy
shader, both on Warp's CPU device (issue 30).

Bounds: depth and instance ids are the same camera rays against the same BVH, so they
must agree on all but a tiny fraction of pixels (at most 0.2 %, an edge ray whose hit
flips between two faces); every array that comes from them (tracks, visibility,
conditioning) follows. Colors are float32 kernels against float64 numpy: the mean
absolute difference must stay under 0.5 code values, and at most 1 % of pixel
channels may differ by more than 8 (a shadow or AO ray grazing an edge).
"""

import dataclasses

import numpy as np
import pytest

from generators.meshes import box, floor_quad
from generators.test_scene.config import TestSceneConfig
from generators.test_scene.generator import build_scene
from pz_dataset.episode import Episode
from pz_dataset.observe.appearance import Lighting, LightingConfig, Shader
from pz_dataset.observe.camera import CameraConfig
from pz_dataset.observe.observer import GateConfig, ObserverConfig, observe
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.surroundings import SurroundingsConfig
from pz_dataset.observe.textures import procedural_texture
from pz_dataset.validate import check_episode

H, W, T = 48, 64, 4
#: geometry that must match; rgb is compared with the tolerances of the module docstring
EXACT = ("depth", "instance", "K", "cam_to_world", "track_uv", "tracks", "visible",
         "point_instance", "point_part", "cond_tracks", "cond_idx", "actuators")


def _config(supersample=1, surroundings="room", lights=(0.0, 1.0)):
    return ObserverConfig(
        camera=CameraConfig(height=H, width=W),
        lighting=LightingConfig(num_lights_probs=lights),
        surroundings=SurroundingsConfig(mode=surroundings),
        gates=GateConfig(min_points=20, min_flow_px=0.0), supersample=supersample)


def _test_scene(seed):
    return build_scene(TestSceneConfig(num_frames=T), np.random.default_rng(seed))


def _assert_close(a, b):
    """``a`` and ``b`` (observations of one scene and seed) within the stated bounds."""
    for key in ("depth", "instance"):
        assert np.mean(a.arrays[key] != b.arrays[key]) <= 0.002, key
    if all(np.array_equal(a.arrays[k], b.arrays[k]) for k in ("depth", "instance")):
        for key in EXACT:  # the same hits: the same tracks, visibility, conditioning
            np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    diff = np.abs(a.arrays["rgb"].astype(np.int16) - b.arrays["rgb"].astype(np.int16))
    assert diff.mean() < 0.5, diff.mean()
    assert np.mean(diff > 8) <= 0.01, np.mean(diff > 8)


def _both(scene, config, seed):
    a = observe(scene, config, np.random.default_rng(seed))
    b = observe(scene, config, np.random.default_rng(seed), shading="warp")
    return a, b


@pytest.mark.parametrize("seed", [0, 2])
def test_warp_frame_matches_numpy_shader_on_the_test_scene(seed):
    a, b = _both(_test_scene(seed), _config(), 10 + seed)
    _assert_close(a, b)
    assert (b.arrays["instance"] > 0).any() and (b.arrays["depth"] > 0).any()
    assert b.arrays["rgb"].std() > 5  # a real image, not one flat color


def test_warp_frame_with_one_light_and_no_room():
    a, b = _both(_test_scene(4), _config(surroundings="none", lights=(1.0, 0.0)), 3)
    _assert_close(a, b)
    assert (b.arrays["depth"] == 0).any()  # background rays: the gradient, depth 0


def test_warp_supersampled_frame_matches_numpy_shader():
    scene = _test_scene(1)
    a, b = _both(scene, _config(supersample=2), 7)
    _assert_close(a, b)
    one = observe(scene, _config(), np.random.default_rng(7), shading="warp")
    np.testing.assert_array_equal(one.arrays["depth"], b.arrays["depth"])  # center rays
    assert not np.array_equal(one.arrays["rgb"], b.arrays["rgb"])  # colors averaged


def _mixed_scene():
    """Vertex colors (floor, moving box), no appearance (0.7 gray), and a moving sheet
    with a front and a back texture, half of it wound the other way (its back shows)."""
    rng = np.random.default_rng(3)
    still = np.tile(np.eye(4), (T, 1, 1))
    fv, ff, _ = floor_quad(2.0, 4)
    floor = MeshObject("floor", ff, fv, still, 0,
                       appearance=Appearance(colors=rng.uniform(0.2, 0.8, (len(fv), 3))))
    bv, bf, _ = box(np.array([0.08, 0.08, 0.08]), subdivisions=2)
    poses = still.copy()
    poses[:, :3, 3] = [[-0.2 + 0.03 * t, 0.1, 0.08] for t in range(T)]
    colored = MeshObject("box", bf, bv, poses, 1,
                         appearance=Appearance(colors=rng.uniform(0, 1, (len(bv), 3))))
    gv, gf, _ = box(np.array([0.05, 0.05, 0.05]), subdivisions=1)
    gposes = still.copy()
    gposes[:, :3, 3] = [0.25, -0.2, 0.05]
    gray = MeshObject("gray", gf, gv, gposes, 2)
    n = 6
    g = np.linspace(-0.15, 0.15, n + 1)
    X, Y = np.meshgrid(g, g, indexing="ij")
    base = np.stack([X.ravel(), Y.ravel(), 0.15 + 0.3 * np.abs(X.ravel())], axis=-1)
    quads = [(i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1,
              i * (n + 1) + j + 1) for i in range(n) for j in range(n)]
    faces = []
    for q in quads:
        for tri in ((q[0], q[1], q[2]), (q[0], q[2], q[3])):
            faces.append(tri if base[tri[0], 0] < 0 else tri[::-1])  # x > 0: back shows
    faces = np.array(faces, dtype=np.int64)
    uv_v = np.stack([(X.ravel() + 0.15) / 0.3 * 2, (Y.ravel() + 0.15) / 0.3 * 2], axis=-1)
    verts = np.stack([base + [0.02 * t, 0.0, 0.01 * np.sin(t)] for t in range(T)])
    sheet = MeshObject("sheet", faces, verts, None, 3, appearance=Appearance(
        texture=procedural_texture(rng, 32), uv=uv_v[faces],
        back_texture=procedural_texture(rng, 16)))
    return SceneTrajectory(10.0, [colored, gray, sheet, floor], center=np.array([0, 0, 0.1]))


def _close_camera(supersample=1):
    cfg = _config(supersample=supersample, surroundings="none")
    cfg.camera = CameraConfig(height=H, width=W, distance_m=(1.0, 1.0),
                              elevation_deg=(55, 55), fov_deg=(50, 50))
    return cfg


@pytest.mark.parametrize("supersample", [1, 2])
def test_warp_frame_with_textures_back_textures_and_vertex_colors(supersample):
    a, b = _both(_mixed_scene(), _close_camera(supersample), 5)
    _assert_close(a, b)
    for k in (1, 2, 3):  # every object is on screen
        assert (b.arrays["instance"][0] == k).sum() > 10, k


def test_warp_episode_validates_and_is_deterministic():
    scene = _test_scene(0)
    a = observe(scene, _config(), np.random.default_rng(9), shading="warp")
    b = observe(scene, _config(), np.random.default_rng(9), shading="warp")
    assert a.arrays.keys() == b.arrays.keys()
    for key in a.arrays:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    assert a.stats == b.stats
    meta = {"episode_id": "e", "category": "rigid", "subtype": "t", "split": "train",
            "seed": 0, "fps": 10.0, "generator": "g", "generator_version": "1", "config": {},
            "versions": {}, "physics": {}, "stats": a.stats}
    assert check_episode(Episode.from_arrays(meta, **a.arrays)) == []


def test_ray_random_numbers_are_the_numpy_shaders():
    from pz_dataset.observe.render import SceneMesh
    from pz_dataset.observe.warp_shading import draw_ray_randoms

    scene = _test_scene(0)
    mesh = SceneMesh(scene)
    light_cfg = LightingConfig(num_lights_probs=(0.0, 1.0), ao_rays=3)
    light = Lighting.sample(light_cfg, np.random.default_rng(0))
    n = len(scene.objects)
    shader = Shader(mesh, light, np.full(n, 0.5), np.zeros(n), light_cfg,
                    np.random.default_rng(4))
    own = np.random.default_rng(int(np.random.default_rng(4).integers(2 ** 63)))
    for batch in (1, 2):
        jit, ao = draw_ray_randoms(own, 20, 2, 3)
        cache = shader._cache(batch, 20)
        np.testing.assert_array_equal(jit, cache.light_jitter)
        np.testing.assert_array_equal(ao, cache.ao_u)


def test_unknown_shading_is_an_error():
    with pytest.raises(ValueError, match="shading must be one of numpy, warp"):
        observe(_test_scene(0), _config(), np.random.default_rng(0), shading="opengl")


def _device_randoms(config):
    config.lighting = dataclasses.replace(config.lighting, ray_randoms="device")
    return config


@pytest.mark.parametrize("supersample", [1, 2])
def test_device_ray_randoms_keep_the_geometry_and_the_image_statistics(supersample):
    """Warp's own random numbers (issue 30: no host draws on a GPU): the same hits, so
    the same tracks and visibility; other soft-shadow and AO noise of the same
    distribution, so the image is close to the numpy shader's but not equal to it."""
    scene = _test_scene(0)
    a = observe(scene, _config(supersample), np.random.default_rng(10))
    b = observe(scene, _device_randoms(_config(supersample)), np.random.default_rng(10),
                shading="warp")
    for key in ("depth", "instance"):
        assert np.mean(a.arrays[key] != b.arrays[key]) <= 0.002, key
    if all(np.array_equal(a.arrays[k], b.arrays[k]) for k in ("depth", "instance")):
        for key in EXACT:
            np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    assert a.stats == b.stats
    diff = b.arrays["rgb"].astype(np.int16) - a.arrays["rgb"].astype(np.int16)
    assert np.abs(diff).mean() < 2.5, np.abs(diff).mean()  # noise, not another image
    assert abs(diff.mean()) < 0.5, diff.mean()  # and no bias (lighter or darker)
    assert not np.array_equal(a.arrays["rgb"], b.arrays["rgb"])  # other numbers
    again = observe(scene, _device_randoms(_config(supersample)), np.random.default_rng(10),
                    shading="warp")
    np.testing.assert_array_equal(again.arrays["rgb"], b.arrays["rgb"])  # deterministic
    other = observe(scene, _device_randoms(_config(supersample)), np.random.default_rng(11),
                    shading="warp")
    assert not np.array_equal(other.arrays["rgb"], b.arrays["rgb"])


def test_ray_randoms_setting_is_checked_and_resolved():
    from pz_dataset.observe.warp_shading import ray_randoms_on_device

    assert not ray_randoms_on_device(LightingConfig(), "cpu")  # auto: numpy's on the CPU
    assert ray_randoms_on_device(LightingConfig(ray_randoms="device"), "cpu")
    assert not ray_randoms_on_device(LightingConfig(ray_randoms="host"), "cpu")
    with pytest.raises(ValueError, match="lighting.ray_randoms must be one of auto, host"):
        LightingConfig(ray_randoms="gpu").validate()
    with pytest.raises(ValueError, match="needs the Warp shader"):
        observe(_test_scene(0), _device_randoms(_config()), np.random.default_rng(0))
