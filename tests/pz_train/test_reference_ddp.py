"""``torchrun`` with two CPU processes (gloo): DDP training writes one checkpoint."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None,
                    reason="torchrun is not installed beside this Python")
def test_torchrun_two_processes(loader_dir, tmp_path):
    cfg = tmp_path / "ddp.toml"
    cfg.write_text('steps = 2\nbatch_size = 2\nlog_every = 1\ntensorboard = false\n'
                   '[model]\nsize = "tiny"\nimage_size = 28\n[objective]\nkind = "jit"\n'
                   '[data]\nsplit = "all"\nnum_points = 32\nnum_workers = 0\n'
                   '[optim]\nwarmup_steps = 1\n')
    torchrun = str(Path(sys.executable).parent / "torchrun")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([torchrun, "--standalone", "--nproc_per_node", "2", "-m",
                           "pz_train.cli", "--config", str(cfg), "--data",
                           str(loader_dir), "--out", str(tmp_path / "run"), "--no-progress"],
                          capture_output=True, text=True, env=env, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["step"] == 2
    info = json.loads((Path(summary["checkpoint"]) / "config.json").read_text())
    assert info["world_size"] == 2 and info["step"] == 2
