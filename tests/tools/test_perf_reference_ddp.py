"""tools.perf.reference_ddp: data-parallel throughput jobs through torchrun on the CPU
(gloo), and the steady state it takes from the trainer's timeline."""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path

import pytest

from tools.perf import reference_ddp

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None,
                    reason="torchrun is not installed beside this Python")
def test_measures_one_and_two_processes(loader_dir, tmp_path, monkeypatch):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text('batch_size = 2\n[model]\nsize = "tiny"\nvisual = "none"\n'
                   '[objective]\nkind = "reg"\n'
                   '[data]\nsplit = "all"\nnum_points = 32\nnum_workers = 0\n'
                   '[optim]\nwarmup_steps = 1\n')
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]))
    out = tmp_path / "ddp.json"
    rc = reference_ddp.main(["run", "--data", str(loader_dir), "--config", str(cfg),
                        "--device", "cpu", "--gpus", "1", "2", "--seconds", "8",
                        "--skip-s", "2", "--log-every", "2", "--out", str(out)])
    data = json.loads(out.read_text())
    assert rc == 0, data
    one, two = data["jobs"]
    assert (one["processes"], two["processes"]) == (1, 2)
    for job in (one, two):
        assert job["samples_per_s"] > 0 and job["steady_steps"] >= 2
        assert 0 <= job["data_wait_fraction"] < 1
        assert job["model_flops_per_sample"] > 0
        assert job["peak_memory_gib"] is None and job["mfu"] is None  # CPU: no peak, no MFU
        assert job["samples_per_s_per_process"] * job["processes"] == pytest.approx(
            job["samples_per_s"])
    rows = reference_ddp.scaling_rows(data["jobs"])
    assert rows[0]["efficiency"] == pytest.approx(1.0)
    assert rows[1]["efficiency"] == pytest.approx(
        two["samples_per_s"] / (2 * one["samples_per_s"]))
    table = reference_ddp.render(data)
    assert table.splitlines()[0].startswith("| processes | samples/s")


def test_steady_state_needs_two_points_after_the_warm_up():
    timeline = [(2, 1.0, 0.1), (4, 2.0, 0.3), (6, 3.0, 0.4), (8, 4.5, 0.9)]
    assert reference_ddp.steady_state(timeline, 2.0) == (4, 2.5, pytest.approx(0.6))
    assert reference_ddp.steady_state(timeline, 4.0) is None
