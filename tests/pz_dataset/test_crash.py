"""A writer process killed at arbitrary moments leaves a valid dataset and resumes."""

import os
import signal
import subprocess
import sys
import time

import pz_dataset
from pz_dataset.validate import validate_dataset
from tests.factories import make_dataset

ARGS = ["--set", "observer.camera.height=64", "--set", "observer.camera.width=64",
        "--set", "num_frames=6", "--set", "observer.gates.min_points=50",
        "--episodes-per-shard", "2", "--seed", "11", "--num-episodes", "16", "--no-progress"]


def _committed(path) -> int:
    m = path / "manifest.jsonl"
    try:
        return max(0, len(m.read_text().splitlines()) - 1)
    except OSError:
        return 0


def _start(out):
    cmd = [sys.executable, "-m", "pz_dataset.cli", "generate", "test-scene", "--out",
           str(out), *ARGS]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_kill_mid_run_then_resume(tmp_path):
    out = tmp_path / "killed"
    seen = []
    for target in (2, 6, 10):  # kill once at least `target` episodes are committed
        proc = _start(out)
        deadline = time.time() + 120
        while _committed(out) < target and proc.poll() is None and time.time() < deadline:
            time.sleep(0.005)
        time.sleep(0.03)  # land somewhere inside the next episode or shard
        killed = proc.poll() is None
        if killed:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert killed or target == 10, "the writer finished before it could be killed"
        report = validate_dataset(str(out))
        assert report.ok, report.format()
        n = len(pz_dataset.open(out))
        seen.append(n)
        assert n >= target or not killed
    assert seen == sorted(seen)
    proc = _start(out)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    ds = pz_dataset.open(out)
    assert len(ds) == 16 and len(set(ds.episode_ids)) == 16
    assert validate_dataset(str(out)).problems == []
    ref = pz_dataset.open(make_dataset(
        tmp_path / "ref", num_episodes=16, seed=11, num_frames=6,
        observer={"camera": {"height": 64, "width": 64}, "gates": {"min_points": 50}}))
    got = {e["episode_id"]: e["checksum"] for e in ds.entries}
    assert got == {e["episode_id"]: e["checksum"] for e in ref.entries}
