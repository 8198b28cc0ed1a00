"""Progress of long commands without a terminal (pz_dataset/progress.py): a log line at a
steady interval with what is done of what, the rate and the time left; the ``pz`` command
shows them on a stderr that is not a terminal."""

from __future__ import annotations

import json
import logging
import os
import re
import subprocess
import sys
import time

import pytest

from pz_dataset.progress import (
    DEFAULT_INTERVAL_S,
    INTERVAL_ENV,
    PROGRESS_LOGGER,
    ProgressLog,
    format_duration,
    interval_s,
    progress_bar,
)
from tests.factories import SMALL


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_the_line_says_what_is_done_of_what_the_rate_and_the_time_left():
    clock = _Clock()
    p = ProgressLog(range(10), desc="generate test_scene", unit="ep", interval=1e6, clock=clock)
    assert p.total == 10
    p.update(4)
    clock.now += 8  # 4 episodes in 8 s: 2 s an episode, 6 left: 12 s
    p.set_postfix(rejected={"too_few_points": 2, "nan": 1}, refresh=False)
    assert p.line() == ("generate test_scene: 4/10 ep (40%), 2 s/ep, elapsed 8.0 s, ETA 12 s, "
                        "rejected: too_few_points 2, nan 1")
    p.update(6)
    clock.now += 1  # 10 in 9 s
    p.set_postfix(rejected={})
    assert p.line() == "generate test_scene: 10/10 ep (100%), 1.11 ep/s, elapsed 9.0 s, ETA 0.0 s"
    p.close()


def test_the_line_without_a_total_or_progress():
    clock = _Clock()
    p = ProgressLog(iter(range(3)), desc="x", unit="scene", interval=1e6, clock=clock)
    assert p.total is None
    clock.now += 75
    assert p.line() == "x: 0 scene, elapsed 1m15s"
    q = ProgressLog(total=5, unit="ep", interval=1e6, clock=clock)
    clock.now += 3
    assert q.line() == "0/5 ep (0%), elapsed 3.0 s, ETA unknown"


@pytest.mark.parametrize(("seconds", "text"), [(4.24, "4.2 s"), (12.4, "12 s"),
                                              (65, "1m05s"), (3599.6, "1h00m"),
                                              (7620, "2h07m")])
def test_durations(seconds, text):
    assert format_duration(seconds) == text


def test_interval_from_the_environment(monkeypatch, caplog):
    monkeypatch.delenv(INTERVAL_ENV, raising=False)
    assert interval_s() == DEFAULT_INTERVAL_S == 30
    monkeypatch.setenv(INTERVAL_ENV, "0.5")
    assert interval_s() == 0.5
    for bad in ("soon", "-1", "0", "nan"):
        monkeypatch.setenv(INTERVAL_ENV, bad)
        with caplog.at_level(logging.WARNING, logger=PROGRESS_LOGGER):
            caplog.clear()
            assert interval_s() == 30
        assert f"{INTERVAL_ENV}={bad!r} is not a positive number" in caplog.text


def test_lines_come_at_the_interval_while_the_work_runs_and_stop_after(caplog):
    with caplog.at_level(logging.INFO, logger=PROGRESS_LOGGER):
        for _ in ProgressLog(range(4), desc="slow", unit="ep", interval=0.05):
            time.sleep(0.12)  # at least one line during each item
        lines = [r.getMessage() for r in caplog.records if r.name == PROGRESS_LOGGER]
        time.sleep(0.2)
        after = [r.getMessage() for r in caplog.records if r.name == PROGRESS_LOGGER]
    assert len(lines) >= 4 and after == lines  # none once the loop is done
    assert all(re.fullmatch(r"slow: [0-4]/4 ep \(\d+%\), .*elapsed .*, ETA .*", t)
               for t in lines), lines
    assert any(t.startswith("slow: 3/4 ep (75%), ") for t in lines), lines


def test_a_bar_on_request_a_log_otherwise():
    from tqdm import tqdm

    bar = progress_bar(range(2), desc="d", unit="ep", enabled=True)
    assert isinstance(bar, tqdm)
    bar.close()
    assert isinstance(progress_bar(range(2), desc="d", unit="ep", enabled=False), ProgressLog)


def _pz(*args: str, interval: str = "0.001") -> subprocess.CompletedProcess:
    """``pz ...`` with stderr a pipe (not a terminal)."""
    env = {**os.environ, INTERVAL_ENV: interval, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pz_dataset.cli", *args], capture_output=True,
                          text=True, env=env, timeout=600)


def _progress_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith(f"INFO {PROGRESS_LOGGER}: ")]


def test_validate_without_a_terminal_logs_progress_lines(dataset_dir):
    done = _pz("validate", str(dataset_dir))
    assert done.returncode == 0, done.stderr
    lines = _progress_lines(done.stderr)
    assert lines, done.stderr
    assert all(re.match(rf"INFO {PROGRESS_LOGGER}: validate: [0-6]/6 ep \(\d+%\)", ln)
               for ln in lines), lines
    assert done.stdout == "checked 6 episodes: 0 errors, 0 warnings\n"  # stdout: the result only
    quiet = _pz("validate", str(dataset_dir), "--quiet")
    assert quiet.returncode == 0 and _progress_lines(quiet.stderr) == []
    slow = _pz("validate", str(dataset_dir), interval="600")  # shorter than one interval
    assert slow.returncode == 0 and _progress_lines(slow.stderr) == []


def test_generate_without_a_terminal_logs_progress_lines(tmp_path):
    done = _pz("generate", "test-scene", "--out", str(tmp_path / "d"), "--num-episodes", "2",
               "--workers", "1", "--set", f"num_frames={SMALL['num_frames']}",
               "--set", f"observer={json.dumps(SMALL['observer'])}", interval="0.05")
    assert done.returncode == 0, done.stderr
    lines = _progress_lines(done.stderr)
    assert lines, done.stderr
    pattern = rf"INFO {PROGRESS_LOGGER}: generate test-scene: [0-2]/2 ep \(\d+%\)"
    assert all(re.match(pattern, ln) for ln in lines), lines
    assert any(" ep/s" in ln or " s/ep" in ln for ln in lines), lines
