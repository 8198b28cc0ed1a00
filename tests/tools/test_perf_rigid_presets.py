"""tools/perf/rigid_presets.py: its per-episode figures, its interval and its table."""

from __future__ import annotations

import numpy as np

from tools.perf.rigid_presets import bootstrap_ci, episode_figures, render


def test_the_bootstrap_interval_holds_the_mean_and_shrinks_with_more_episodes():
    rng = np.random.default_rng(1)
    few, many = rng.normal(1.0, 0.5, 8), rng.normal(1.0, 0.5, 800)
    lo, hi = bootstrap_ci(few)
    assert lo < few.mean() < hi
    lo2, hi2 = bootstrap_ci(many)
    assert lo2 < many.mean() < hi2 and hi2 - lo2 < (hi - lo) / 3
    assert bootstrap_ci(np.full(5, 2.0)) == (2.0, 2.0)


class _Episode:
    """Two points: one moves 3 m along x by the last frame, one stays."""

    episode_id = "rigid-test-0"
    meta = {"physics": {"objects": [{}]}}

    def __init__(self):
        t = np.linspace(0, 1, 4)
        self.tracks = np.zeros((4, 2, 3), np.float32)
        self.tracks[:, 0, 0] = 3 * t
        self.cond_tracks = self.tracks[:, :1]


def test_episode_figures_are_the_static_entrys_mde():
    fig = episode_figures(_Episode())
    assert np.isclose(fig["mean_m"], 1.5) and np.isclose(fig["median_m"], 1.5)
    assert np.isclose(fig["static_mde_m"], 1.5)  # the final frame: (3 + 0) / 2
    assert np.isclose(fig["static_mde_frames_m"], (0.5 + 1.0 + 1.5) / 3)


def test_the_table_gives_each_preset_its_row_and_the_paper_ratio():
    rows = [{"mean_m": m, "median_m": m, "static_mde_m": m, "static_mde_frames_m": m / 2}
            for m in (1.4, 1.6)]
    figs = [{"preset": "kubric:fps=12", "episodes": rows, "tried": 3,
             "rejected": {"too_few_points": 1}, "num_frames": 10, "fps": 12.0}]
    text = render(figs, "2 accepted episodes")
    assert "| `kubric, fps=12` | 2 of 3 | too_few_points 1 | 10 at 12 fps | 150.0 [" in text
    assert text.rstrip().endswith("| 0.96 |")  # 150 / 155.7
