"""tools/perf/loader.py: the bytes a sample moves and the split of its CPU time."""

from __future__ import annotations

import pytest

from tools.perf.loader import SETTINGS, dataloader_rate, sample_bytes


def test_sample_bytes_are_the_keys_sizes(loader_dir):
    got = sample_bytes(str(loader_dir))
    # 2048 points, 10 frames, a 224 x 224 uint8 image, by hand
    assert got == {"points": 2048 * 3 * 4, "point_idx": 2048 * 8, "tracks": 10 * 2048 * 3 * 4,
                   "visible": 10 * 2048, "cond_tracks": 10 * 3 * 3 * 4, "cond_mask": 3,
                   "center": 12, "scale": 4, "rotation": 36, "to_world": 64, "category": 8,
                   "index": 8, "image": 3 * 224 * 224}
    assert sum(got.values()) == 458_223


def test_the_last_setting_is_the_plain_dataloader():
    assert SETTINGS[-1] == (False, 2, True, 32, "shuffle")


@pytest.mark.parametrize("kind", ["shuffle", "shuffle-collate"])
def test_dataloader_rate_splits_main_process_time(loader_dir, kind):
    rate, peak, cpu_ms, main_ms = dataloader_rate(str(loader_dir), 2, True, 3, False, 8, kind)
    assert rate > 0 and peak > 0
    assert 0 < main_ms < cpu_ms  # the workers do the sampling
