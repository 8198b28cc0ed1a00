"""tools/perf/render.py: every renderer on a small test scene, without zarr (no timings
asserted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_SMALL = {"num_frames": 3, "observer": {"camera": {"height": 32, "width": 40}}}


def test_measure_gives_a_row_per_renderer_and_the_differences():
    from tools.perf.render import SHADINGS, measure

    rows = measure("test-scene", 1, "cpu", _SMALL)
    assert [r["shading"] for r in rows] == list(SHADINGS)
    for r in rows:
        assert r["episodes"] == 1 and r["frames"] == 3 and r["size"] == "32x40"
        assert r["ms_episode"] >= r["ms_frames"] > 0
        assert r["ms_scene"] > 0 and r["ms_mesh"] > 0
        assert r["ms_scene"] + r["ms_mesh"] + r["ms_frames"] <= r["ms_episode"] * 1.001
    warp, device = rows[1], rows[2]
    assert warp["depth_diff"] <= 0.002 and warp["instance_diff"] <= 0.002
    assert warp["rgb_mad"] < 0.5 and "rgb_mad" not in rows[0]
    # Warp's own random numbers: the same geometry, other shading noise
    assert device["depth_diff"] <= 0.002 and device["instance_diff"] <= 0.002
    assert 0.0 < device["rgb_mad"] < 3.0


def test_it_runs_without_importing_zarr(tmp_path):
    code = (f"import json, sys; from tools.perf.render import measure; "
            f"rows = measure('test-scene', 1, 'cpu', {_SMALL!r}); "
            f"print(json.dumps(['zarr' in sys.modules, 'numcodecs' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, False]


def test_rows_of_other_devices_are_kept_when_one_device_is_written(tmp_path, monkeypatch):
    from tools.perf import render, report

    monkeypatch.setattr(report, "DOC", tmp_path / "performance.md")

    def row(device, gpu, ms):
        return {"generator": "rigid", "device": device, "gpu": gpu, "shading": "warp",
                "ms_episode": ms}

    assert render.stored_rows([row("cpu", "-", 4000.0)]) == [row("cpu", "-", 4000.0)]
    both = render.stored_rows([row("cuda:0", "NVIDIA H200", 30.0)])
    assert [r["ms_episode"] for r in both] == [4000.0, 30.0]  # the CPU rows kept, first
    again = render.stored_rows([row("cuda:0", "NVIDIA H200", 25.0)])
    assert [r["ms_episode"] for r in again] == [4000.0, 25.0]  # the GPU's rows replaced
    assert (tmp_path / "performance-rows" / "render.json").exists()


def test_speed_ups_compare_rows_of_the_same_card_on_alike_hosts():
    """Two cards whose hosts have the same description each compare with their own numpy
    row."""
    from tools.perf.render import vs_numpy

    def row(gpu, shading, ms, generator="rigid"):
        return {"generator": generator, "device": "cuda:0", "machine": "Xeon, 16 cores",
                "gpu": gpu, "shading": shading, "ms_episode": ms}

    rows = [row("H200", "numpy", 1000.0), row("H200", "warp", 50.0),
            row("H100", "numpy", 1500.0), row("H100", "warp", 60.0),
            row("H100", "warp", 30.0, generator="articulated")]
    assert vs_numpy(rows) == ["1.0x", "20.0x", "1.0x", "25.0x", "-"]
