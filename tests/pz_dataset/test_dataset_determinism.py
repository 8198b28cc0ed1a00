"""The same command gives the same dataset (issue 28, item 7): episode order, info.json,
stats.json and the card, byte for byte, whatever the workers, shards and interruptions;
the fingerprint names the episodes."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pz_dataset
from generators.runner import generate_dataset
from generators.test_scene import GENERATOR
from pz_dataset.cli import main as pz
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.metadata import fingerprint
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.validate import validate_dataset
from tests.factories import SMALL, small_config

N = 8
#: a gate that rejects about a third of the first attempts (so rejections are counted)
GATES = {"gates": {"min_points": 300}}
DERIVED = ("info.json", "stats.json", "README.md")


def _config():
    return small_config(observer={**SMALL["observer"], **GATES,
                                  "gates": {**SMALL["observer"]["gates"], **GATES["gates"]}})


@pytest.fixture(scope="module")
def one_process(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("one") / "data"
    generate_dataset(GENERATOR, _config(), str(out), num_episodes=N, seed=5,
                     episodes_per_shard=3, progress=False)
    return out


def _cli(out: Path, workers: int) -> subprocess.Popen:
    observer = json.loads(json.dumps(SMALL["observer"]))
    observer["gates"].update(GATES["gates"])
    cmd = [sys.executable, "-m", "pz_dataset.cli", "generate", "test-scene", "--out", str(out),
           "--num-episodes", str(N), "--seed", "5", "--episodes-per-shard", "1",
           "--set", f"num_frames={SMALL['num_frames']}", "--set",
           f"observer={json.dumps(observer)}", "--no-progress", "--workers", str(workers)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _manifest_ids(out: Path) -> list[str]:
    lines = (out / "manifest.jsonl").read_text().splitlines()[1:]
    return [json.loads(ln)["episode_id"] for ln in lines]


def _assert_same_dataset(a: Path, b: Path) -> None:
    assert a.name == b.name  # the card names the folder
    assert _manifest_ids(a) == _manifest_ids(b) == sorted(_manifest_ids(a))
    index = sorted(p.relative_to(a) for p in (a / "index").glob("*.jsonl"))
    assert index and index == sorted(p.relative_to(b) for p in (b / "index").glob("*.jsonl"))
    for name in (*DERIVED, *index):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    da, db = pz_dataset.open(a), pz_dataset.open(b)
    assert [e.checksum for e in da.entries] == [e.checksum for e in db.entries]
    assert da.info.fingerprint == db.info.fingerprint == fingerprint(da.entries)


def test_rejections_are_counted_per_episode(one_process):
    info = json.loads((one_process / "info.json").read_text())
    assert info["rejections"][GENERATOR.name]["too_few_points"] > 0
    assert "time" not in info["created"] and "updated" not in info


def test_two_workers_and_other_shards_give_the_same_files(one_process, tmp_path):
    out = tmp_path / "data"
    generate_dataset(GENERATOR, _config(), str(out), num_episodes=N, seed=5,
                     episodes_per_shard=2, progress=False, workers=2)
    assert {e.shard for e in pz_dataset.open(out).entries} != \
        {e.shard for e in pz_dataset.open(one_process).entries}
    _assert_same_dataset(one_process, out)


def test_an_interrupted_and_resumed_run_gives_the_same_files(one_process, tmp_path):
    out = tmp_path / "data"
    proc = _cli(out, workers=1)
    deadline = time.monotonic() + 180
    while (not (out / "manifest.jsonl").exists() or len(_manifest_ids(out)) < 2) \
            and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    assert 0 < len(_manifest_ids(out)) < N
    proc = _cli(out, workers=2)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    _assert_same_dataset(one_process, out)


def test_pz_info_prints_and_validate_checks_the_fingerprint(one_process, tmp_path, capsys):
    capsys.readouterr()
    assert pz(["info", str(one_process), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    ds = pz_dataset.open(one_process)
    assert shown["fingerprint"] == ds.info.fingerprint == fingerprint(ds.entries)
    assert pz(["info", str(one_process)]) == 0
    assert ds.info.fingerprint in capsys.readouterr().out
    copy = tmp_path / "data"
    shutil.copytree(one_process, copy)
    info = json.loads((copy / "info.json").read_text())
    info["fingerprint"] = "sha256:" + "0" * 64
    (copy / "info.json").write_text(json.dumps(info))
    report = validate_dataset(str(copy), check_arrays=False)
    assert any(p.field == "info" and "fingerprint" in p.message for p in report.problems)


def test_an_older_unsorted_manifest_is_sorted_when_reopened(one_process, tmp_path):
    copy = tmp_path / "data"
    shutil.copytree(one_process, copy)
    lines = (copy / "manifest.jsonl").read_text().splitlines()
    (copy / "manifest.jsonl").write_text("\n".join([lines[0], *reversed(lines[1:])]) + "\n")
    assert any("episode-id order" in p.message
               for p in validate_dataset(str(copy), check_arrays=False).warnings)
    DatasetWriter(copy).close()
    _assert_same_dataset(one_process, copy)


def test_stats_totals_do_not_depend_on_the_order_of_episodes():
    """Exact sums: any order of the same per-episode statistics gives the same bits,
    which the pairwise (Chan) merge does not."""
    rng = np.random.default_rng(7)
    eps, values = [], []
    for _ in range(40):
        v = rng.normal(size=(int(rng.integers(1, 200)), 3)) * rng.uniform(1e-3, 10) \
            + rng.uniform(-5, 5)
        values.append(v)
        eps.append({"tracks": feature_stats.Moments.of(v).to_dict()})
    ref = feature_stats.to_json(feature_stats.aggregate(eps))
    chan = set()
    for seed in range(5):
        order = eps[:]
        random.Random(seed).shuffle(order)
        assert feature_stats.to_json(feature_stats.aggregate(order)) == ref
        total = None
        for e in order:
            m = feature_stats.Moments.from_dict(e["tracks"], 3, "x")
            total = m if total is None else total.merged(m)
        chan.add(json.dumps(total.to_dict()))
    assert len(chan) > 1  # what the old merge gave: order-dependent last bits
    everything = np.concatenate(values)
    got = json.loads(ref)["tracks"]
    assert got["count"] == [len(everything)]
    np.testing.assert_allclose(got["mean"], everything.mean(0), rtol=1e-12)
    np.testing.assert_allclose(got["std"], everything.std(0), rtol=1e-9)
    np.testing.assert_array_equal(got["min"], everything.min(0))
