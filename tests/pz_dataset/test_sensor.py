"""Sensor noise on the observation a model sees; the exact arrays stay exact."""

import dataclasses

import numpy as np
import pytest

from pz_dataset.observe.sensor import SensorConfig, apply_sensor_noise, depth_edges

H = W = 64
K = np.array([[300.0, 0, 32], [0, 300.0, 32], [0, 0, 1]])
#: noise without dropout, to look at the depth error alone
NO_DROP = SensorConfig(edge_width_px=(0, 0), dark_dropout=0.0, bright_dropout=0.0,
                       speckle_fraction=(0.0, 0.0), disparity_step_px=0.0,
                       edge_jump=10.0)


def _frames(z=1.0, gray=120):
    return np.full((H, W, 3), gray, dtype=np.uint8), np.full((H, W), z, dtype=np.float32)


def test_inputs_untouched_and_seeded():
    rgb, depth = _frames()
    rgb0, depth0 = rgb.copy(), depth.copy()
    a = apply_sensor_noise(rgb, depth, K, np.random.default_rng(1))
    b = apply_sensor_noise(rgb, depth, K, np.random.default_rng(1))
    c = apply_sensor_noise(rgb, depth, K, np.random.default_rng(2))
    np.testing.assert_array_equal(rgb, rgb0)
    np.testing.assert_array_equal(depth, depth0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])
    assert a[0].dtype == np.uint8 and a[1].dtype == np.float32
    assert a[0].shape == rgb.shape and a[1].shape == depth.shape


def test_depth_noise_grows_with_disparity_law():
    cfg = dataclasses.replace(NO_DROP, baseline_m=(0.05, 0.05), disparity_noise_px=(0.1, 0.1))
    errs = {}
    for z in (1.0, 3.0):
        rgb, depth = _frames(z)
        _, d = apply_sensor_noise(rgb, depth, K, np.random.default_rng(0), cfg)
        assert (d > 0).all()
        errs[z] = float(np.std(d - z))
        # sigma_z = z^2 sigma_d / (f b)
        assert errs[z] == pytest.approx(z * z * 0.1 / (300 * 0.05), rel=0.1)
    assert errs[3.0] / errs[1.0] == pytest.approx(9.0, rel=0.15)


def test_depth_dropout_at_edges_dark_and_bright_pixels():
    rgb, depth = _frames(1.0)
    depth[:, W // 2:] = 2.0  # a depth edge down the middle
    depth[:4, :4] = 0.0  # nothing seen there
    rgb[40:, :8] = 0  # dark
    rgb[40:, 12:20] = 255  # saturated
    cfg = SensorConfig(edge_width_px=(2, 2), dark_dropout=1.0, bright_dropout=1.0,
                       speckle_fraction=(0.0, 0.0))
    _, d = apply_sensor_noise(rgb, depth, K, np.random.default_rng(0), cfg)
    assert (d[:, W // 2 - 2:W // 2 + 2] == 0).all()  # a band around the edge
    assert (d[:4, :4] == 0).all()  # missing stays missing
    assert (d[40:, :8] == 0).all() and (d[40:, 12:20] == 0).all()
    assert (d[10:30, 10:20] > 0).all()  # plain surface keeps its depth
    edges = depth_edges(depth, 0.04)
    assert edges[:, W // 2 - 1:W // 2 + 1].all() and not edges[10:30, 10:20].any()


def test_rgb_noise_and_blur():
    rgb, depth = _frames(1.0)
    rgb[:, W // 2:] = 200
    cfg = SensorConfig(blur_px=(1.0, 1.0), read_noise=(0.0, 0.0), shot_noise=(0.0, 0.0))
    out, _ = apply_sensor_noise(rgb, depth, K, np.random.default_rng(0), cfg)
    row = out[10, :, 0].astype(int)
    assert row[0] == 120 and row[-1] == 200  # far from the step: unchanged
    assert 120 < row[W // 2 - 1] < 200 and 120 < row[W // 2] < 200  # the step is blurred
    noisy, _ = apply_sensor_noise(rgb, depth, K, np.random.default_rng(0),
                                  SensorConfig(blur_px=(0, 0), read_noise=(0.01, 0.01)))
    diff = noisy.astype(int) - rgb
    assert diff.std() > 0.5 and abs(diff.mean()) < 0.5


def test_stacks_of_frames_and_bad_input():
    rgb, depth = _frames()
    rgb_t, depth_t = np.stack([rgb] * 3), np.stack([depth] * 3)
    out, d = apply_sensor_noise(rgb_t, depth_t, K, np.random.default_rng(0))
    assert out.shape == rgb_t.shape and d.shape == depth_t.shape
    with pytest.raises(ValueError, match="rgb must be uint8"):
        apply_sensor_noise(rgb.astype(float), depth, K, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dark_dropout"):
        apply_sensor_noise(rgb, depth, K, np.random.default_rng(0),
                           SensorConfig(dark_dropout=2.0))
