"""tools/perf/render.py: both renderers on a small test scene, without zarr (no timings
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
    warp = rows[1]
    assert warp["depth_diff"] <= 0.002 and warp["instance_diff"] <= 0.002
    assert warp["rgb_mad"] < 0.5 and "rgb_mad" not in rows[0]


def test_it_runs_without_importing_zarr(tmp_path):
    code = (f"import json, sys; from tools.perf.render import measure; "
            f"rows = measure('test-scene', 1, 'cpu', {_SMALL!r}); "
            f"print(json.dumps(['zarr' in sys.modules, 'numcodecs' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"})
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [False, False]
