"""Parallel generation: local workers, Ray, interruption and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pz_dataset
from generators.parallel import plan_tasks, run_task
from generators.runner import generate_dataset
from generators.test_scene import GENERATOR
from pz_dataset.config import to_dict
from pz_dataset.io.metadata import DatasetFormatError, fingerprint
from pz_dataset.io.writer import DatasetWriter, ShardWriter
from pz_dataset.validate import validate_dataset
from tests.factories import SMALL, small_config

N = 8


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The run made in one process: what every parallel run must equal."""
    out = tmp_path_factory.mktemp("ref") / "data"
    generate_dataset(GENERATOR, small_config(), str(out), num_episodes=N, seed=5,
                     episodes_per_shard=3, progress=False)
    return pz_dataset.open(str(out))


#: the files that must be byte-identical between two runs of one command (issue 28 item 7)
DERIVED = ("info.json", "stats.json", "README.md")


def _same(a, b) -> None:
    """The same episodes, in the same (episode-id) order, and the same derived files
    byte for byte when both folders have the same name (the card names the folder)."""
    assert a.episode_ids == b.episode_ids == sorted(a.episode_ids)
    assert [e.checksum for e in a.entries] == [e.checksum for e in b.entries]
    ep_a, ep_b = a[a.episode_ids[-1]], b[a.episode_ids[-1]]
    assert ep_a.equals(ep_b)
    assert a.info.fingerprint == b.info.fingerprint == fingerprint(a.entries)
    dir_a, dir_b = Path(a.loc.url), Path(b.loc.url)
    if dir_a.name == dir_b.name:
        for name in DERIVED:
            assert (dir_a / name).read_bytes() == (dir_b / name).read_bytes(), name


def test_plan_tasks_balances_and_caps():
    assert plan_tasks([], 2, 8) == []
    tasks = plan_tasks(list(range(10)), 2, 64)
    assert [len(t) for t in tasks] == [3, 3, 3, 1]
    assert sum(tasks, []) == list(range(10))
    assert max(len(t) for t in plan_tasks(list(range(1000)), 2, 64)) == 64


def test_workers_give_the_same_episodes(reference, tmp_path):
    out = tmp_path / "data"
    report = generate_dataset(GENERATOR, small_config(), str(out), num_episodes=N, seed=5,
                              episodes_per_shard=3, progress=False, workers=2)
    assert report.written == N and report.failed == 0
    ds = pz_dataset.open(str(out))
    _same(reference, ds)
    assert len({e["shard"] for e in ds.entries}) >= 2  # several workers' shards
    assert not validate_dataset(str(out)).errors
    again = generate_dataset(GENERATOR, small_config(), str(out), num_episodes=N, seed=5,
                             progress=False, workers=2)
    assert again.skipped == N and again.written == 0


def _cli(out, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "pz_dataset.cli", "generate", "test-scene", "--out", str(out),
           "--num-episodes", str(N), "--seed", "5", "--episodes-per-shard", "1",
           "--set", f"num_frames={SMALL['num_frames']}",
           "--set", f"observer={json.dumps(SMALL['observer'])}", "--no-progress", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _listed(out) -> int:
    path = out / "manifest.jsonl"
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupted_parallel_run_resumes_without_loss_or_duplicates(reference, tmp_path, sig):
    out = tmp_path / "data"
    proc = _cli(out, "--workers", "2")
    deadline = time.monotonic() + 120
    while _listed(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, sig)  # the whole group, as Ctrl-C or a job scheduler would
    proc.communicate(timeout=60)
    assert 0 < _listed(out) < N or sig == signal.SIGINT
    proc = _cli(out, "--workers", "2")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["written"] + summary["skipped"] == N
    ds = pz_dataset.open(str(out))
    assert len(ds.entries) == len(set(ds.episode_ids)) == N
    _same(reference, ds)
    assert not [n for n in os.listdir(out / "shards") if n.startswith(".tmp-")]
    assert not validate_dataset(str(out)).errors


def test_ray_local_cluster(reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "data"
    report = generate_dataset(GENERATOR, small_config(), str(out), num_episodes=N, seed=5,
                              episodes_per_shard=3, progress=False, ray=True)
    assert report.written == N and report.failed == 0
    _same(reference, pz_dataset.open(str(out)))


def test_a_task_shard_is_adopted_once(reference, tmp_path):
    out = tmp_path / "data"
    cfg = to_dict(small_config())
    with DatasetWriter(str(out)) as writer:
        res = run_task(GENERATOR.name, cfg, str(out), 5, [0, 1], max_attempts=5)
        assert res["written"] == 2 and res["shard"].endswith("-000000.zarr")
        assert writer.adopt_shard(res["shard"]) == 2
        with pytest.raises(DatasetFormatError, match="already listed"):
            writer.adopt_shard(res["shard"])
    ds = pz_dataset.open(str(out))
    ref = {e["episode_id"]: e["checksum"] for e in reference.entries}
    assert {e["episode_id"]: e["checksum"] for e in ds.entries} == {
        k: ref[k] for k in ds.episode_ids}


def test_unlisted_duplicate_shards(reference, tmp_path):
    """A retried task's first, complete copy: removed when its episodes are listed with
    the same content; refused when the content differs."""
    out = tmp_path / "data"
    cfg = to_dict(small_config())
    with DatasetWriter(str(out)) as writer:
        first = run_task(GENERATOR.name, cfg, str(out), 5, [0, 1], max_attempts=5)
        writer.adopt_shard(first["shard"])
    dup = run_task(GENERATOR.name, cfg, str(out), 5, [0, 1], max_attempts=5)["shard"]
    with DatasetWriter(str(out)):
        pass
    assert not (out / "shards" / dup).exists()
    assert len(pz_dataset.open(str(out))) == 2
    # same ids, other content: an unlisted shard that cannot be trusted
    ep = reference[reference.episode_ids[0]]
    arrays = ep.arrays()
    arrays["tracks"] = arrays["tracks"] + np.float32(0.001)
    other = pz_dataset.Episode.from_arrays(dict(ep.meta), **arrays)
    sw = ShardWriter(str(out), "tbad")
    sw.write(other)
    sw.commit()
    with pytest.raises(DatasetFormatError, match="already listed"):
        DatasetWriter(str(out))


def test_url_outputs(reference, tmp_path):
    out = f"file://{tmp_path}/url"
    report = generate_dataset(GENERATOR, small_config(), out, num_episodes=3, seed=5,
                              progress=False, workers=2)
    assert report.written == 3
    ref = {e["episode_id"]: e["checksum"] for e in reference.entries}
    got = pz_dataset.open(out).entries
    assert {e["episode_id"]: e["checksum"] for e in got} == {e["episode_id"]: ref[e["episode_id"]]
                                                            for e in got}
    with pytest.raises(ValueError, match="memory://"):
        generate_dataset(GENERATOR, small_config(), "memory://pz-par", num_episodes=2, seed=5,
                         progress=False, workers=2)
