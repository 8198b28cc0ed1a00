"""The analytic test-scene generator: determinism, invariants, config handling."""

import json

import numpy as np
import pytest

from generators.registry import Rejected, get_generator
from generators.runner import derive_seed
from generators.test_scene import GENERATOR, TestSceneConfig
from pz_dataset.config import ConfigError, load_config
from pz_dataset.geometry import project, unproject
from tests.factories import small_config


@pytest.fixture(scope="module")
def episode():
    return GENERATOR.generate(small_config(num_objects=[2, 2],
                                           observer={"camera": {"height": 72, "width": 96}}),
                              seed=derive_seed(4, 0), episode_id="e0")


def test_same_seed_same_episode():
    a = GENERATOR.generate(small_config(), seed=123, episode_id="a")
    b = GENERATOR.generate(small_config(), seed=123, episode_id="a")
    assert a.equals(b) and a.checksum() == b.checksum()
    for name, arr in a.arrays().items():
        np.testing.assert_array_equal(arr, getattr(b, name), err_msg=name)
    c = GENERATOR.generate(small_config(), seed=124, episode_id="a")
    assert not np.array_equal(a.rgb, c.rgb) or a.dims != c.dims


def test_frame0_tracks_are_unprojected_depth(episode):
    uv = episode.track_uv
    r, c = uv[:, 1].astype(int), uv[:, 0].astype(int)
    p = unproject(uv, episode.depth[0, r, c], episode.K, episode.cam_to_world[0])
    assert np.abs(p - episode.tracks[0]).max() < 1e-3
    assert episode.dims["N"] == int((episode.instance[0] > 0).sum())


def test_visible_points_land_on_their_instance(episode):
    H, W = episode.dims["H"], episode.dims["W"]
    for t in range(episode.dims["T"]):
        vis = episode.visible[t]
        uv, z = project(episode.tracks[t, vis], episode.K, episode.cam_to_world[t])
        col, row = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        assert ((col >= 0) & (col < W) & (row >= 0) & (row < H) & (z > 0)).all()
        np.testing.assert_array_equal(episode.instance[t, row, col],
                                      episode.point_instance[vis])
    assert episode.visible[0].all()


def test_rigid_points_keep_pairwise_distances(episode):
    for k in np.unique(episode.point_instance):
        sel = np.nonzero(episode.point_instance == k)[0][:200]
        p = episode.tracks[:, sel].astype(np.float64)
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        assert np.abs(d - d[0]).max() < 1e-5


def test_conditioning_tracks_have_largest_displacement(episode):
    disp = np.linalg.norm(episode.tracks - episode.tracks[:1], axis=-1).max(axis=0)
    assert 1 <= episode.dims["Na"] <= 3
    assert disp[episode.cond_idx[0]] == disp.max()
    np.testing.assert_array_equal(episode.cond_tracks, episode.tracks[:, episode.cond_idx])


def test_meta_is_complete(episode):
    m = episode.meta
    assert m["generator"] == "test-scene" and m["category"] == "rigid"
    assert m["config"]["observer"]["camera"]["height"] == 72 and "warp" in m["versions"]
    json.dumps(m, allow_nan=False)


def test_rejects_empty_views():
    with pytest.raises(Rejected) as info:
        GENERATOR.generate(small_config(observer={"gates": {"min_points": 10**6}}), seed=1,
                           episode_id="x")
    assert info.value.reason == "too_few_points"


def test_registry():
    assert get_generator("test-scene") is GENERATOR
    with pytest.raises(KeyError, match="known"):
        get_generator("fluids")


def test_config_from_file_and_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('size_m = [0.1, 0.2]\n[observer.camera]\nheight = 40\nwidth = 50\n')
    cfg = load_config(TestSceneConfig, file=f,
                      overrides=["observer.camera.width=60", 'shapes=["box"]'])
    cam = cfg.observer.camera
    assert (cam.height, cam.width, cfg.size_m, cfg.shapes) == (40, 60, (0.1, 0.2), ("box",))
    j = tmp_path / "c.json"
    j.write_text(json.dumps({"num_frames": 4}))
    assert load_config(TestSceneConfig, file=j).num_frames == 4


@pytest.mark.parametrize("override, message", [
    ("heigth=3", "unknown config key 'heigth'"),
    ("observer.camera.heigth=3", "unknown config key 'observer.camera.heigth'"),
    ("observer.camera.height=tall", "observer.camera.height: expected an integer"),
    ("size_m=[0.3]", "size_m: expected 2 values"),
    ("observer.num_cond_probs=[1, 0]", "observer.num_cond_probs: expected 3 values"),
    ("speed_mps=[2, 1]", "speed_mps: low 2.0 > high 1.0"),
    ("shapes=[\"torus\"]", "shapes must be"),
    ("height", "expected key=value"),
    ("observer.camera.fov_deg=[10, 200]", "fov_deg must lie in"),
])
def test_config_errors_say_what_is_wrong(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        load_config(TestSceneConfig, overrides=[override])


def test_bad_config_file(tmp_path):
    f = tmp_path / "c.json"
    f.write_text("{nope")
    with pytest.raises(ConfigError, match="(?i)not valid json"):
        load_config(TestSceneConfig, file=f)


def test_resume_refuses_a_different_config(tmp_path):
    from generators.runner import ConfigMismatchError, generate_dataset

    out = str(tmp_path / "d")
    generate_dataset(GENERATOR, small_config(), out, num_episodes=2, seed=0, progress=False)
    with pytest.raises(ConfigMismatchError, match="different config"):
        generate_dataset(GENERATOR, small_config(fps=5.0), out, num_episodes=3, seed=0,
                         progress=False)
    # another seed is another run: fine in the same folder
    r = generate_dataset(GENERATOR, small_config(fps=5.0), out, num_episodes=1, seed=1,
                         progress=False)
    assert r.written == 1
