"""Opening and recovering a dataset folder (pz_dataset.io.folder): the frozen report of
what was found and mended, resume vs. repair, and the lock (issue 29, item 2)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest

import pz_dataset
from pz_dataset.errors import DatasetFormatError, WriterLockedError
from pz_dataset.io.folder import (
    Recovery,
    RecoveryReport,
    inspect_folder,
    open_folder,
    repair_folder,
)
from pz_dataset.validate import validate_dataset


def _leave_leftovers(path) -> dict:
    """What interrupted writers leave, plus one thing only ``pz repair`` mends; returns
    the episode ids of the shard whose manifest lines are dropped and the orphan."""
    entries = pz_dataset.open(path).entries
    unlisted = entries[-1]["shard"]
    kept = [e for e in entries if e["shard"] != unlisted]
    lines = (path / "manifest.jsonl").read_text().splitlines()
    (path / "manifest.jsonl").write_text("\n".join(
        [lines[0]] + [ln for ln in lines[1:] if json.loads(ln)["shard"] != unlisted]) + "\n")
    (path / ".tmp-info-0001.json").write_text("{")  # a half-written info file
    shards = path / "shards"
    shutil.copytree(shards / kept[0]["shard"], shards / ".tmp-w0-000009-deadbeef.zarr")
    groups = shards / kept[0]["shard"] / "episodes"
    shutil.copytree(groups / kept[0]["episode_id"], groups / "half-written")
    return {"adopted": [e["episode_id"] for e in entries if e["shard"] == unlisted],
            "orphan": groups / "half-written", "all": sorted(e["episode_id"] for e in entries)}


def test_resume_reports_each_leftover_in_a_frozen_report(dataset_copy):
    left = _leave_leftovers(dataset_copy)
    folder = open_folder(dataset_copy)
    try:
        report = folder.report
        assert report == RecoveryReport(
            episodes=len(left["all"]), leftover_files_removed=1, unfinished_shards_removed=1,
            shards_adopted=len(left["adopted"]))
        with pytest.raises(dataclasses.FrozenInstanceError):
            report.shards_adopted = 0  # type: ignore[misc]
        assert sorted(e.episode_id for e in folder.entries) == left["all"]
    finally:
        folder.release()
    assert not list(dataset_copy.glob(".tmp-*"))
    assert not list((dataset_copy / "shards").glob(".tmp-*"))
    assert left["orphan"].exists()  # resuming leaves unlisted groups; validate warns
    assert report.repaired() == {"shards adopted": len(left["adopted"])}


def test_repair_mends_what_resume_leaves(dataset_copy):
    left = _leave_leftovers(dataset_copy)
    report = repair_folder(dataset_copy)
    assert report.unlisted_episode_groups_removed == 1 and not left["orphan"].exists()
    assert report.shards_adopted == len(left["adopted"])
    assert (report.leftover_files_removed, report.unfinished_shards_removed) == (1, 1)
    assert not report.info_rebuilt and report.duplicate_manifest_lines == 0
    assert report.repaired() == {"unlisted episode groups removed": 1,
                                 "shards adopted": len(left["adopted"])}
    assert validate_dataset(str(dataset_copy)).problems == []
    again = repair_folder(dataset_copy)  # nothing left to mend
    assert again == RecoveryReport(episodes=len(left["all"])) and again.repaired() == {}


def test_a_damaged_info_file_is_an_error_to_resume_and_rebuilt_by_repair(dataset_copy):
    (dataset_copy / "info.json").write_text("{not json")
    with pytest.raises(DatasetFormatError):
        open_folder(dataset_copy)
    report = repair_folder(dataset_copy)  # (the failed open released the lock)
    assert report.info_rebuilt and report.generator_configs_restored == 1
    assert report.stats_rebuilt is False and report.episodes == 6
    assert report.repaired() == {"info.json rebuilt": 1, "generator configs restored": 1}
    assert validate_dataset(str(dataset_copy)).problems == []


def test_repeated_manifest_lines_are_dropped_by_the_repair_policy(dataset_copy):
    lines = (dataset_copy / "manifest.jsonl").read_text().splitlines()
    (dataset_copy / "manifest.jsonl").write_text("\n".join(lines + lines[1:3]) + "\n")
    folder = open_folder(dataset_copy, policy=Recovery.REPAIR)
    try:
        assert folder.report.duplicate_manifest_lines == 2
        assert len(folder.entries) == len(lines) - 1
    finally:
        folder.release()


def test_an_open_folder_holds_the_lock_until_released(dataset_copy):
    folder = open_folder(dataset_copy)
    with pytest.raises(WriterLockedError, match="being written by pid"):
        repair_folder(dataset_copy)
    folder.release()
    assert repair_folder(dataset_copy).episodes == 6


def _tree(path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() if p.is_file() else b""
            for p in sorted(path.rglob("*"))}


def test_inspect_reports_what_repair_does_and_changes_nothing(dataset_copy):
    left = _leave_leftovers(dataset_copy)
    (dataset_copy / ".pz-writer.lock").unlink(missing_ok=True)
    before = _tree(dataset_copy)
    seen = inspect_folder(dataset_copy)
    assert _tree(dataset_copy) == before  # nothing written, deleted or locked
    assert seen == RecoveryReport(
        episodes=len(left["all"]), leftover_files_removed=1, unfinished_shards_removed=1,
        shards_adopted=len(left["adopted"]), unlisted_episode_groups_removed=1)
    assert repair_folder(dataset_copy) == seen


def test_inspect_counts_a_damaged_info_file_as_rebuilt(dataset_copy):
    (dataset_copy / "info.json").write_text("{not json")
    seen = inspect_folder(dataset_copy)
    assert (dataset_copy / "info.json").read_text() == "{not json"
    assert seen.info_rebuilt and seen.repaired() == repair_folder(dataset_copy).repaired()
