"""The loader's sensor option: noisy observation, exact targets."""

from __future__ import annotations

import numpy as np
import pytest

from pz_dataset.loader import SampleReader
from pz_dataset.observe.sensor import SensorConfig

KW = dict(num_points=256, num_frames=10, image_size=64, frame="world", normalize=False)


def test_sensor_noise_changes_the_inputs_and_keeps_the_targets(loader_dir):
    exact = SampleReader(str(loader_dir), **KW)
    noisy = SampleReader(str(loader_dir), sensor=SensorConfig(), **KW)
    a, b = exact.sample(0), noisy.sample(0)
    # targets are the exact tracks of the sample's points, whichever points those are
    ep = exact.ds[0]
    tracks = ep.tracks[:10]
    np.testing.assert_allclose(b["tracks"], tracks[:, b["point_idx"]], atol=1e-6)
    np.testing.assert_array_equal(b["visible"], ep.visible[:10][:, b["point_idx"]])
    np.testing.assert_allclose(a["points"], a["tracks"][0], atol=1e-6)
    # the observed points come from noisy depth: off the exact surface, by millimetres
    err = np.linalg.norm(b["points"] - b["tracks"][0], axis=-1)
    assert err.max() > 1e-4 and np.median(err) < 0.02
    # the image is not the exact one
    assert (a["image"] != b["image"]).mean() > 0.05
    # conditioning tracks stay exact
    np.testing.assert_array_equal(a["cond_tracks"], b["cond_tracks"])


def test_lost_depth_points_are_replaced_by_measured_ones(loader_dir):
    lossy = SensorConfig(speckle_fraction=(0.5, 0.5))
    r = SampleReader(str(loader_dir), sensor=lossy, **KW)
    s = r.sample(1)
    idx = s["point_idx"]
    assert len(np.unique(idx)) < len(idx)  # repeats of measured points stand in
    # each point still pairs with its own exact track
    ep = r.ds[1]
    np.testing.assert_allclose(s["tracks"][0], ep.tracks[0][idx], atol=1e-6)
    err = np.linalg.norm(s["points"] - s["tracks"][0], axis=-1)
    assert np.median(err) < 0.02


def test_sensor_samples_are_deterministic(loader_dir):
    r1 = SampleReader(str(loader_dir), sensor=SensorConfig(), **KW)
    r2 = SampleReader(str(loader_dir), sensor=SensorConfig(), **KW)
    for key in ("points", "image", "point_idx", "tracks"):
        np.testing.assert_array_equal(r1.sample(2, epoch=1)[key], r2.sample(2, epoch=1)[key])
    assert not np.array_equal(r1.sample(2, epoch=1)["points"], r1.sample(2, epoch=2)["points"])


def test_a_bad_sensor_config_is_refused(loader_dir):
    with pytest.raises(ValueError, match="sensor"):
        SampleReader(str(loader_dir), sensor=SensorConfig(dark_dropout=2.0), **KW)
