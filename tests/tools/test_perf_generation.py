"""tools/perf/generation.py runs on the generators' contract (no timings asserted)."""

from __future__ import annotations


def test_timed_episodes_reports_every_part(tmp_path):
    from generators.registry import get_generator
    from pz_dataset.config import from_dict
    from tools.perf.generation import timed_episodes

    gen = get_generator("test-scene")
    config = from_dict(gen.config_cls, {"num_frames": 3, "observer": {
        "camera": {"height": 32, "width": 32}, "gates": {"min_points": 10}}})
    mean, metas, rejected = timed_episodes(gen, config, 2, str(tmp_path / "d"))
    assert len(metas) == 2 and all(m["generator"] == "test-scene" for m in metas)
    assert {"simulate_s", "render_s", "track_s", "write_s", "total_s", "cpu_s"} <= set(mean)
    assert all(v >= 0 for v in mean.values())
    assert mean["total_s"] >= mean["write_s"]
    assert sum(rejected.values()) >= 0
