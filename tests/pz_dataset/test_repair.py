"""`pz repair` and resume mend what interrupted writers and damage leave, and
`pz validate` says when a dataset needs it (issue 16, items 4, 7 and 8)."""

from __future__ import annotations

import json
import shutil

import pytest

import pz_dataset
from generators.runner import generate_dataset
from generators.test_scene import GENERATOR
from pz_dataset.cli import main as pz
from pz_dataset.io import writer as writer_mod
from pz_dataset.io.metadata import fingerprint
from pz_dataset.io.writer import ShardWriter
from pz_dataset.validate import validate_dataset
from tests.factories import make_dataset, small_config


def _ids(path) -> list[str]:
    return sorted(pz_dataset.open(path).episode_ids)


def _info(path) -> dict:
    return json.loads((path / "info.json").read_text())


def _repair(path, capsys) -> dict:
    capsys.readouterr()
    assert pz(["repair", str(path)]) == 0
    return json.loads(capsys.readouterr().out)


def test_missing_manifest_fails_validation_and_repair_recovers_it(dataset_copy, capsys):
    before = _ids(dataset_copy)
    (dataset_copy / "manifest.jsonl").unlink()
    report = validate_dataset(str(dataset_copy))
    assert not report.ok
    assert any("no manifest.jsonl, but 2 shards are on disk" in p.message
               for p in report.errors)
    assert pz(["validate", str(dataset_copy)]) == 1
    done = _repair(dataset_copy, capsys)
    assert done["episodes"] == len(before) and done["repaired"]["shards adopted"] == 6
    assert _ids(dataset_copy) == before
    assert validate_dataset(str(dataset_copy)).problems == []


def test_manifest_to_info_window_resumes(tmp_path):
    """Killed after the first manifest rename, before the info rename: info.json is the
    empty one of a new folder. Resuming once failed with 'made with a different config'."""
    out = make_dataset(tmp_path / "d", num_episodes=2, seed=5, episodes_per_shard=2)
    info = _info(out)
    assert info["generator_configs"]
    info.update(generator_configs={}, fingerprint=fingerprint([]), num_episodes=0, counts={},
                num_frames=0)
    (out / "info.json").write_text(json.dumps(info))
    report = validate_dataset(str(out))
    assert report.ok  # listed content is intact; the stale info is a warning
    assert any("fingerprint" in p.message and "is not the manifest's" in p.message
               for p in report.warnings)
    assert any("lacks the generator config of 2 listed episodes" in p.message
               for p in report.warnings)
    generate_dataset(GENERATOR, small_config(), str(out), num_episodes=3, seed=5,
                     episodes_per_shard=2, progress=False)
    assert len(_ids(out)) == 3 and _info(out)["generator_configs"]
    assert validate_dataset(str(out)).problems == []


def test_lost_configs_are_an_error_that_repair_fixes(tmp_path, capsys):
    """What the old `pz repair` left after that window: fingerprints agree, configs empty."""
    out = make_dataset(tmp_path / "d", num_episodes=2, seed=5, episodes_per_shard=2)
    keys = set(_info(out)["generator_configs"])
    info = _info(out)
    info["generator_configs"] = {}
    (out / "info.json").write_text(json.dumps(info))
    report = validate_dataset(str(out))
    assert [p.field for p in report.errors] == ["info"]
    assert "lacks the generator config of 2 listed episodes" in report.errors[0].message
    done = _repair(out, capsys)
    assert done["repaired"] == {"generator configs restored": 1}
    assert set(_info(out)["generator_configs"]) == keys
    generate_dataset(GENERATOR, small_config(), str(out), num_episodes=3, seed=5,
                     episodes_per_shard=2, progress=False)
    assert len(_ids(out)) == 3


def test_repair_refuses_a_path_that_is_not_a_dataset(tmp_path, caplog):
    missing = tmp_path / "nonexistent"
    assert pz(["repair", str(missing)]) == 2
    assert not missing.exists()
    assert "not a dataset folder" in caplog.text
    (tmp_path / "empty").mkdir()
    assert pz(["repair", str(tmp_path / "empty")]) == 2
    assert list((tmp_path / "empty").iterdir()) == []


@pytest.mark.parametrize("damage", ["garbage", "deleted"])
def test_repair_rebuilds_a_damaged_info_file(dataset_copy, capsys, damage):
    before = _ids(dataset_copy)
    keys = set(_info(dataset_copy)["generator_configs"])
    if damage == "garbage":
        (dataset_copy / "info.json").write_text('{"format_version": "1.1", "counts": ')
    else:
        (dataset_copy / "info.json").unlink()
    with pytest.raises(pz_dataset.DatasetFormatError):
        pz_dataset.open(dataset_copy)
    done = _repair(dataset_copy, capsys)
    assert done["repaired"]["info.json rebuilt"] == 1
    assert _ids(dataset_copy) == before
    info = _info(dataset_copy)
    assert set(info["generator_configs"]) == keys and info["num_episodes"] == len(before)
    assert validate_dataset(str(dataset_copy)).problems == []


def test_repair_drops_repeated_manifest_lines(dataset_copy, capsys):
    lines = (dataset_copy / "manifest.jsonl").read_text().splitlines()
    (dataset_copy / "manifest.jsonl").write_text("\n".join([*lines, lines[1], lines[3]]) + "\n")
    assert any("duplicate episode ids" in p.message
               for p in validate_dataset(str(dataset_copy)).errors)
    done = _repair(dataset_copy, capsys)
    assert done["repaired"]["duplicate manifest lines"] == 2
    assert len((dataset_copy / "manifest.jsonl").read_text().splitlines()) == len(lines)
    assert validate_dataset(str(dataset_copy)).problems == []


def test_repair_removes_half_written_episode_groups(dataset_copy, capsys):
    e = pz_dataset.open(dataset_copy).entries[0]
    groups = dataset_copy / "shards" / e["shard"] / "episodes"
    shutil.copytree(groups / e["episode_id"], groups / "half-written")
    assert any("unlisted episode groups" in p.message
               for p in validate_dataset(str(dataset_copy)).warnings)
    done = _repair(dataset_copy, capsys)
    assert done["repaired"]["unlisted episode groups removed"] == 1
    assert not (groups / "half-written").exists()
    assert validate_dataset(str(dataset_copy)).problems == []


def test_interrupted_task_episode_leaves_no_group(dataset_dir, tmp_path, monkeypatch):
    """A parallel task interrupted inside an episode commits its shard (the episodes
    made); the interrupted episode's group must not be committed with it."""
    eps = list(pz_dataset.open(dataset_dir))[:2]
    out = tmp_path / "d"
    with writer_mod.DatasetWriter(out):
        pass
    shard = ShardWriter(out, "t1")
    shard.write(eps[0])
    real = writer_mod.write_episode_group

    def half(root, episode, dims):
        group = root.require_group("episodes").create_group(episode.episode_id)
        group.create_array("rgb", shape=(1,), dtype="uint8")
        raise KeyboardInterrupt
    monkeypatch.setattr(writer_mod, "write_episode_group", half)
    with pytest.raises(KeyboardInterrupt):
        shard.write(eps[1])
    monkeypatch.setattr(writer_mod, "write_episode_group", real)
    name = shard.commit()
    assert sorted(p.name for p in (out / "shards" / name / "episodes").iterdir()
                  if p.is_dir()) == [eps[0].episode_id]
