"""Fault injection at every rename of the writer, and at a full disk (tests/pz_dataset/faults.py).

A clean run of the writing scenario records its points: every rename the writer
makes (shards, ``manifest.jsonl``, ``info.json``) and every file it puts in
place. Then, for each rename point, the scenario runs in a forked child that is
killed there (before and after the rename), interrupted there by an exception,
or finds the disk full from there on; and at write points on either side of
every rename and spread over the run, one that finds the disk full or is killed
inside zarr's write of a file. After each fault:

- what a reader sees is whole: ``pz validate`` finds no error (it reads every
  listed array and compares each episode's checksum with the manifest's), and
  the listed checksums are the source's;
- ``pz repair`` on a copy leaves a dataset with no finding at all, its episodes
  a subset of the source's with the same checksums;
- resuming gives the complete dataset with no finding at all: every episode
  once with the source's checksum, every generator config in ``info.json``,
  no temporary or ``.partial`` file anywhere.

The points are enumerated from the clean run, so a rename or write added to the
writer is covered without changing this file.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

import pz_dataset
from pz_dataset.io.folder import repair_folder
from pz_dataset.io.layout import TMP_PREFIX
from pz_dataset.io.metadata import config_key
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.validate import validate_dataset
from tests.pz_dataset.faults import KILLED, run_forked, scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def source(dataset_dir) -> list:
    """The episodes to write, loaded once (forked children inherit them)."""
    eps = list(pz_dataset.open(dataset_dir))
    for ep in eps:
        ep.arrays()
    return eps


@pytest.fixture(scope="module")
def points(source, tmp_path_factory) -> dict:
    """The points of a clean run, and the dataset it writes."""
    out = tmp_path_factory.mktemp("clean") / "data"
    outcome = run_forked(lambda: scenario(source, str(out)), "none:0")
    assert outcome.status == 0, outcome.error
    ds = pz_dataset.open(out)
    return {**outcome.trace,
            "reference": {e["episode_id"]: e["checksum"] for e in ds.entries},
            "configs": sorted(ds.info.generator_configs)}


def _leftovers(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if p.name.startswith(TMP_PREFIX) or p.name.endswith(".partial"))


def _listed(path: Path) -> dict[str, str]:
    return {e["episode_id"]: e["checksum"] for e in pz_dataset.open(path).entries}


def _check_after_fault(out: Path, source: list, points: dict, what: str) -> None:
    reference = points["reference"]
    if (out / "info.json").exists():  # what a reader sees now
        # every array read and its checksum compared with the manifest's, which
        # must be the source's
        report = validate_dataset(str(out))
        assert report.ok, f"{what}: {report.format()}"
        got = _listed(out)
        assert got == {k: reference[k] for k in got}, f"{what}: listed episodes differ"
        for shard in {e["shard"] for e in pz_dataset.open(out).entries}:
            assert _leftovers(out / "shards" / shard) == [], f"{what}: half-written files"
    repaired = out.parent / f"{out.name}-repaired"
    shutil.copytree(out, repaired)
    repair_folder(repaired)
    # repair moves no array data: the listing, the shards and the info suffice
    report = validate_dataset(str(repaired), check_arrays=False)
    assert report.problems == [], f"{what}: after repair\n{report.format()}"
    got = _listed(repaired)
    assert got == {k: reference[k] for k in got}, f"{what}: repair changed episodes"
    configs = set(pz_dataset.open(repaired).info.generator_configs)
    needed = {config_key(ep.meta["generator"], ep.meta["config"]) for ep in source
              if ep.episode_id in got}
    assert needed <= configs <= set(points["configs"]), f"{what}: configs after repair"
    assert _leftovers(repaired) == [], what
    scenario(source, str(out))  # resume, no fault
    report = validate_dataset(str(out))
    assert report.problems == [], f"{what}: after resume\n{report.format()}"
    assert _listed(out) == reference, what
    assert sorted(pz_dataset.open(out).info.generator_configs) == points["configs"], what
    assert _leftovers(out) == [], what


def test_points_cover_every_kind_of_rename(points, dataset_dir):
    renames = points["renames"]
    assert sum(r.endswith("-> info.json") for r in renames) >= 4
    assert sum(r.endswith("-> manifest.jsonl") for r in renames) >= 3
    assert any(r.startswith(f"{TMP_PREFIX}w0-") and r.endswith(".zarr") for r in renames)
    assert any(r.startswith(f"{TMP_PREFIX}t") and r.endswith(".zarr") for r in renames)
    # the manifest -> info window: an info.json rename right after a manifest one
    assert any(a.endswith("-> manifest.jsonl") and b.endswith("-> info.json")
               for a, b in zip(renames, renames[1:], strict=False))
    assert len(points["writes"]) > 100  # every chunk and zarr.json
    assert points["reference"] == _listed(dataset_dir)


@pytest.mark.parametrize("mode", ["kill", "kill-after", "interrupt", "enospc"])
def test_fault_at_every_rename(mode, source, points, tmp_path):
    """kill -9 before and after each rename, an exception instead of it, ENOSPC from it on."""
    for k, label in enumerate(points["renames"], start=1):
        out = tmp_path / f"{mode}-{k}"
        outcome = run_forked(lambda out=out: scenario(source, str(out)), f"{mode}:{k}")
        what = f"{mode} at rename {k} ({label})"
        if mode.startswith("kill"):
            assert outcome.status == KILLED, f"{what}: the writer was not stopped"
        else:
            assert outcome.status == 1, f"{what}: the writer did not fail"
            want = "KeyboardInterrupt" if mode == "interrupt" else "No space left on device"
            assert want in outcome.error, f"{what}: {outcome.error}"
        _check_after_fault(out, source, points, what)


def test_disk_full_at_write_points(source, points, tmp_path):
    """ENOSPC from a write on: the writes on either side of every rename (the first
    chunk of the next shard, the shard's own attributes before its rename, the
    temporary manifest and info files) and writes spread over the run."""
    n = len(points["writes"])
    near = {w + d for w in points["writes_at_rename"] for d in (0, 1)}
    spread = set(range(1, n + 1, max(1, n // 6)))
    for k in sorted(p for p in near | spread if 1 <= p <= n):
        out = tmp_path / f"full-{k}"
        outcome = run_forked(lambda out=out: scenario(source, str(out)), f"full:{k}")
        what = f"disk full from write {k} ({points['writes'][k - 1]})"
        assert outcome.status == 1 and "No space left on device" in outcome.error, \
            f"{what}: {outcome.error or 'the writer did not fail'}"
        _check_after_fault(out, source, points, what)


def test_kill_inside_zarr_writes(source, points, tmp_path):
    """kill -9 between a chunk's ``.partial`` file and its rename, at writes spread
    over the run: the ``.partial`` file is left inside an unfinished shard."""
    n = len(points["writes"])
    for k in range(1, n + 1, max(1, n // 6)):
        out = tmp_path / f"kill-write-{k}"
        outcome = run_forked(lambda out=out: scenario(source, str(out)), f"kill-write:{k}")
        what = f"kill at write {k} ({points['writes'][k - 1]})"
        assert outcome.status == KILLED, f"{what}: the writer was not stopped"
        _check_after_fault(out, source, points, what)


# -- parallel generation: a full disk in the worker processes ----------------------

SITECUSTOMIZE = f"""
import os, sys
if os.environ.get("PZ_TEST_FAULTS"):  # a worker process of the test: arm its faults
    sys.path.insert(0, {str(ROOT)!r})
    from tests.pz_dataset.faults import install
    install(os.environ["PZ_TEST_FAULTS"], under=os.environ.get("PZ_TEST_FAULTS_UNDER"))
"""


def test_disk_full_in_two_workers_is_counted(tmp_path, monkeypatch):
    """Each worker process finds the disk full at one write inside its first task's
    second episode. That task commits the episode it made and fails; the report
    must count what the dataset holds: what it calls written is listed, what it
    calls failed is exactly what the next run makes."""
    from generators.runner import generate_dataset
    from generators.test_scene import GENERATOR
    from tests.factories import small_config

    n = 8
    ref = tmp_path / "ref"
    generate_dataset(GENERATOR, small_config(), str(ref), num_episodes=n, seed=5,
                     episodes_per_shard=2, progress=False)
    # the writes of one episode, from a clean single-process run of the same config
    per_episode = _writes_per_episode(pz_dataset.open(ref), tmp_path / "count")
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(site), str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    # a task shard: its root group, then episodes; fail one write in the second one
    monkeypatch.setenv("PZ_TEST_FAULTS", f"full:{per_episode + per_episode // 2}:1")
    out = tmp_path / "par"
    monkeypatch.setenv("PZ_TEST_FAULTS_UNDER", str(out))
    first = generate_dataset(GENERATOR, small_config(), str(out), num_episodes=n, seed=5,
                             episodes_per_shard=2, progress=False, workers=2)
    listed = _listed(out)
    assert first.failed >= 1, first.as_dict()
    assert first.written == len(listed) and first.written + first.failed == n, first.as_dict()
    monkeypatch.delenv("PZ_TEST_FAULTS")
    again = generate_dataset(GENERATOR, small_config(), str(out), num_episodes=n, seed=5,
                             episodes_per_shard=2, progress=False, workers=2)
    assert again.skipped == first.written and again.written == first.failed, \
        (first.as_dict(), again.as_dict())
    assert _listed(out) == _listed(ref)
    assert validate_dataset(str(out)).problems == []


def _writes_per_episode(ds, out: Path) -> int:
    """Files one episode puts in place (chunks and zarr.json), from a child that
    writes two episodes into one shard."""
    def write_two() -> None:
        with DatasetWriter(out, episodes_per_shard=8) as w:
            w.write(ds[0])
            w.write(ds[1])

    outcome = run_forked(write_two, "none:0")
    assert outcome.status == 0, outcome.error
    # renames: info.json, stats.json, README.md, then the shard (its two episodes'
    # writes come between the last of those files and the shard's rename), then the
    # files again; the largest gap between renames is the shard's writes
    at = outcome.trace["writes_at_rename"]
    return max(b - a for a, b in zip(at, at[1:], strict=False)) // 2


def test_a_failed_episode_group_that_a_late_write_recreates_is_removed(tmp_path, monkeypatch):
    """zarr's concurrent chunk writes can land after the failed episode's group was
    deleted once; the cleanup deletes again until the group stays gone."""
    from pz_dataset.io.layout import Location
    from pz_dataset.io.writer import remove_partial_group

    group = tmp_path / "shards" / ".tmp-x-000000.zarr" / "episodes" / "e1"
    (group / "tracks" / "c").mkdir(parents=True)
    (group / "tracks" / "c" / "0").write_bytes(b"x")
    loc = Location(str(tmp_path))
    real_rm = loc.fs.rm
    calls = []

    def rm_then_late_write(path, recursive=False):
        real_rm(path, recursive=recursive)
        calls.append(path)
        if len(calls) <= 2:  # a late chunk write recreates its folder right after
            (group / "rgb" / "c").mkdir(parents=True)
            (group / "rgb" / "c" / str(len(calls))).write_bytes(b"late")

    monkeypatch.setattr(loc.fs, "rm", rm_then_late_write)  # fsspec caches the instance
    remove_partial_group(loc, str(group), settle_s=0.0)
    assert not group.exists() and len(calls) == 3
    assert (tmp_path / "shards" / ".tmp-x-000000.zarr" / "episodes").is_dir()
