"""The typed manifest entry, the dataset views and the version: pz_dataset's seams."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

import pz_dataset
from pz_dataset.errors import DatasetFormatError, ShardError
from pz_dataset.io.layout import Location, dumps_line
from pz_dataset.io.manifest import MANIFEST_COLUMNS, ManifestEntry
from pz_dataset.io.mcap_episodes import McapDataset, McapEpisodeError
from pz_dataset.io.metadata import creation_facts, manifest_text, read_manifest
from pz_dataset.io.reader import Dataset
from pz_dataset.io.recovery import shard_entries
from pz_dataset.io.view import DatasetView
from pz_dataset.loader import SampleReader

ROOT = Path(__file__).resolve().parents[2]


def test_entries_round_trip_every_manifest_line_byte_for_byte(dataset_dir):
    lines = (dataset_dir / "manifest.jsonl").read_text().splitlines()
    assert len(lines) == 7  # header + the fixture's six episodes
    for line in lines[1:]:
        entry = ManifestEntry.from_dict(json.loads(line))
        assert dumps_line(entry.to_dict()) == line
        assert list(entry.to_dict()) == list(MANIFEST_COLUMNS)
    header, entries = read_manifest(Location(str(dataset_dir)))
    assert all(isinstance(e, ManifestEntry) for e in entries)
    assert manifest_text(header["revision"], entries) == \
        (dataset_dir / "manifest.jsonl").read_text()


def test_shard_attributes_hold_the_same_entries(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    loc = Location(str(dataset_dir))
    from_shards = [e for shard in sorted({e.shard for e in ds.entries})
                   for e in shard_entries(loc, shard)]
    assert sorted(from_shards, key=lambda e: e.episode_id) == \
        sorted(ds.entries, key=lambda e: e.episode_id)
    e = ds.entries[0]
    assert e.dims == {k: getattr(e, k) for k in ("T", "H", "W", "N", "Na", "G")}
    assert e["episode_id"] == e.episode_id  # the on-disk column names still read
    with pytest.raises(KeyError, match="not a manifest column"):
        e["_meta"]


def _row(dataset_dir) -> dict:
    return json.loads((dataset_dir / "manifest.jsonl").read_text().splitlines()[1])


@pytest.mark.parametrize(("change", "message"), [
    ({"N": None}, "field 'N' must be a non-negative integer"),
    ({"seed": True}, "field 'seed' must be a non-negative integer"),
    ({"T": -1}, "field 'T' must be a non-negative integer"),
    ({"T": 6.0}, "field 'T' must be a non-negative integer"),
    ({"category": 3}, "field 'category' must be a non-empty string"),
    ({"shard": ""}, "field 'shard' must be a non-empty string"),
])
def test_a_bad_entry_is_refused_naming_its_field(dataset_dir, change, message):
    row = {**_row(dataset_dir), **change}
    with pytest.raises(DatasetFormatError, match=message):
        ManifestEntry.from_dict(row, "line 2")


def test_a_missing_field_and_a_non_object_are_refused(dataset_dir):
    row = _row(dataset_dir)
    del row["checksum"]
    with pytest.raises(DatasetFormatError, match="line 2: missing field 'checksum'"):
        ManifestEntry.from_dict(row, "line 2")
    with pytest.raises(DatasetFormatError, match="not a JSON object"):
        ManifestEntry.from_dict([1, 2])
    extra = {**_row(dataset_dir), "future_column": 1}  # unknown keys are ignored
    assert ManifestEntry.from_dict(extra).to_dict() == _row(dataset_dir)


def test_opening_a_manifest_with_a_bad_line_names_line_and_field(dataset_copy):
    path = dataset_copy / "manifest.jsonl"
    lines = path.read_text().splitlines()
    row = json.loads(lines[3])
    row["nbytes"] = "many"
    lines[3] = json.dumps(row)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetFormatError, match=r"manifest.jsonl: line 4: field 'nbytes'"):
        pz_dataset.open(dataset_copy)


def test_zarr_and_mcap_views_share_a_base_not_a_refusing_method(dataset_dir, tmp_path):
    from pz_dataset.convert import convert

    ds = pz_dataset.open(dataset_dir)
    assert isinstance(ds, Dataset) and isinstance(ds, DatasetView) and ds.container == "zarr"
    eid = ds.episode_ids[1]
    convert(dataset_dir, tmp_path / "mcap", to="mcap", episodes=[eid], viewing=False,
            progress=False)
    mc = pz_dataset.open(tmp_path / "mcap")
    assert isinstance(mc, McapDataset) and isinstance(mc, DatasetView)
    assert not isinstance(mc, Dataset) and not hasattr(mc, "shard_group")
    assert mc.container == "mcap" and mc.episode_ids == [eid]
    assert mc.entries[0].checksum == ds.entries[1].checksum
    assert mc.read_whole(eid).checksum() == ds.read_whole(eid).checksum()
    assert isinstance(mc.filter(split=mc.entries[0].split), McapDataset)
    assert issubclass(McapEpisodeError, ShardError)
    with pytest.raises(ValueError, match="mcap dataset has no zarr shards.*pz convert"):
        SampleReader(str(tmp_path / "mcap"), num_points=8, num_frames=2, image_size=None)


def test_one_version_from_the_distribution():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert pz_dataset.__version__ == version("pointzero-toolkit") == pyproject["version"]
    assert creation_facts()["pz_version"] == pz_dataset.__version__


def test_io_metadata_and_mcap_episodes_import_without_the_reader():
    """The io modules below the reader import neither it nor the package facade."""
    package = str(ROOT / "pz_dataset")
    code = ("import json, sys, types; stub = types.ModuleType('pz_dataset'); "
            f"stub.__path__ = [{package!r}]; sys.modules['pz_dataset'] = stub; "
            "import pz_dataset.io.metadata, pz_dataset.io.mcap_episodes; "
            "print(json.dumps([m for m in sys.modules if m.startswith('pz_dataset')]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    loaded = set(json.loads(out))
    assert "pz_dataset.io.mcap_episodes" in loaded
    assert "pz_dataset.io.reader" not in loaded and "pz_dataset.io.writer" not in loaded
