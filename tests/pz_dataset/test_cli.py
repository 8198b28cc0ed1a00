"""The `pz` command as a user runs it."""

import json
import subprocess
import sys

import pytest

SMALL_ARGS = ["--set", "observer.camera.height=40", "--set", "observer.camera.width=48",
              "--set", "num_frames=5", "--set", "observer.gates.min_points=30", "--no-progress"]


def pz(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "pz_dataset.cli", *map(str, args)],
                          capture_output=True, text=True)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_generate_info_validate_stats(tmp_path):
    out = tmp_path / "d"
    r = pz("generate", "test-scene", "--out", out, "--num-episodes", 3, "--seed", 2,
           *SMALL_ARGS)
    assert json.loads(r.stdout.strip().splitlines()[-1])["written"] == 3
    r = pz("generate", "test-scene", "--out", out, "--num-episodes", 3, "--seed", 2,
           *SMALL_ARGS)
    assert json.loads(r.stdout.strip().splitlines()[-1])["skipped"] == 3
    info = pz("info", out).stdout
    assert "rigid" in info and "test_scene" in info and " 3 " in info
    v = pz("validate", out)
    assert "0 errors" in v.stdout
    pz("stats", out, "--out", tmp_path / "plots")
    for name in ("motion.png", "points.png", "visibility.png"):
        data = (tmp_path / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_show_config_and_help():
    cfg = json.loads(pz("generate", "test-scene", "--show-config", "--set", "fps=5").stdout)
    assert cfg["fps"] == 5.0 and cfg["observer"]["camera"]["height"] == 224
    assert "num_frames" in pz("generate", "test-scene", "--help").stdout


@pytest.mark.parametrize("args, message", [
    (["generate", "test-scene", "--out", "x", "--set", "observer.camera.fov_deg=wide"],
     "fov_deg"),
    (["generate", "test-scene", "--set", "fps=5"], "--out is required"),
    (["info", "/nonexistent/pz"], "not a pz dataset folder"),
])
def test_errors_are_clear(args, message):
    r = pz(*args, check=False)
    assert r.returncode != 0
    assert message in r.stderr


def test_validate_missing_folder():
    r = pz("validate", "/nonexistent/pz", check=False)
    assert r.returncode == 1 and "not a pz dataset folder" in r.stdout
