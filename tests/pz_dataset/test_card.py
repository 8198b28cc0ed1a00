"""The dataset card (README.md) and stats.json: written by the writer, kept by
``pz repair``, checked by ``pz validate``; a dataset read over an fsspec URL
(memory://, standing in for hf://)."""

from __future__ import annotations

import json
import re
import shutil

import fsspec
import numpy as np
import pytest

import pz_dataset
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.card import CITATION, card_fingerprint
from pz_dataset.io.folder import repair_folder
from pz_dataset.io.layout import CARD_FILE, STATS_FILE, Location
from pz_dataset.io.metadata import fingerprint
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.schema import DIMENSIONS as SCHEMA_DIMENSIONS
from pz_dataset.schema import EPISODE_FIELDS
from pz_dataset.validate import validate_dataset


def _stats(path) -> dict:
    return json.loads((path / STATS_FILE).read_text())


def _findings(path, kinds=("stats", "card")) -> list:
    return [p for p in validate_dataset(str(path), check_arrays=False).problems
            if p.field in kinds]


def _naive(values: np.ndarray) -> dict:
    return {"min": values.min(0), "max": values.max(0), "mean": values.mean(0, dtype=np.float64),
            "std": values.astype(np.float64).std(0), "count": len(values)}


def _assert_close(got: dict, want: dict, what: str) -> None:
    assert got["count"] == [want["count"]], what
    for k in ("min", "max", "mean", "std"):
        np.testing.assert_allclose(got[k], np.atleast_1d(want[k]), rtol=1e-6, atol=1e-7,
                                   err_msg=f"{what}.{k}")


def test_stats_are_those_of_the_arrays(dataset_dir):
    stats = _stats(dataset_dir)
    assert list(stats) == [k for k in feature_stats.STATS_FEATURES if k in stats]
    assert {"tracks", "cond_tracks", "depth", "rgb", "visible", "T", "N", "H", "W"} <= set(stats)
    for d in stats.values():  # LeRobot's layout
        assert list(d) == ["min", "max", "mean", "std", "count"]
    eps = list(pz_dataset.open(dataset_dir))
    tracks = np.concatenate([e.tracks.reshape(-1, 3) for e in eps])
    _assert_close(stats["tracks"], _naive(tracks), "tracks")
    assert len(stats["tracks"]["mean"]) == 3
    depth = np.concatenate([e.depth[e.depth > 0] for e in eps])
    _assert_close(stats["depth"], _naive(depth[:, None]), "depth")
    assert stats["depth"]["min"][0] > 0  # foreground only
    rgb = np.concatenate([e.rgb.reshape(-1, 3) for e in eps]).astype(np.float64) / 255
    _assert_close(stats["rgb"], _naive(rgb), "rgb")
    vis = np.concatenate([e.visible.reshape(-1) for e in eps]).astype(np.float64)
    _assert_close(stats["visible"], _naive(vis[:, None]), "visible")
    for d in ("T", "N", "H", "W"):
        _assert_close(stats[d], _naive(np.array([[e.dims[d]] for e in eps])), d)


def test_card_describes_the_dataset(dataset_dir):
    text = (dataset_dir / CARD_FILE).read_text()
    ds = pz_dataset.open(dataset_dir)
    assert text.startswith("---\nlicense: apache-2.0\n")
    assert card_fingerprint(text) == ds.info.fingerprint == fingerprint(ds.entries)
    for split in {e.split for e in ds.entries}:
        n = sum(e.split == split for e in ds.entries)
        frames = sum(e.T for e in ds.entries if e.split == split)
        assert f"| {split} | {n} | {frames} |" in text
    for cat, subs in ds.info.counts.items():
        for sub, n in subs.items():
            assert f"| {cat} | {sub} | {n} |" in text
    for f in EPISODE_FIELDS:
        assert f"| `{f.name}` | {f.dtype} |" in text
    assert "| `tracks` | float32 | (T, N, 3) | m | world |" in text
    for key, rec in ds.info.generator_configs.items():
        assert f"| `{key}` | {rec['generator']} | {rec['generator_version']} |" in text
    assert CITATION in text and "Duisterhof" in CITATION
    assert 'pz_dataset.open("' in text


def test_validate_finds_nothing_on_a_fresh_dataset(dataset_dir):
    assert _findings(dataset_dir) == []


def test_stats_are_kept_while_writing_and_equal_a_rebuild(dataset_dir, tmp_path):
    """Incremental totals (shard by shard, then resumed) equal a rebuild by repair."""
    eps = list(pz_dataset.open(dataset_dir))
    out = tmp_path / "ds"
    with DatasetWriter(out, episodes_per_shard=2) as w:
        for ep in eps[:3]:
            w.write(ep)
    first = _stats(out)
    assert first["T"]["count"] == [3]
    with DatasetWriter(out, episodes_per_shard=2) as w:  # resumed: totals from stats.json
        for ep in eps[3:]:
            w.write(ep)
    incremental = _stats(out)
    assert incremental["T"]["count"] == [len(eps)]
    repair_folder(out)
    rebuilt = _stats(out)
    for name, d in rebuilt.items():
        _assert_close(incremental[name], {**d, "count": d["count"][0]}, name)
    assert _findings(out) == []


def test_same_episodes_give_the_same_stats_file(dataset_dir, tmp_path):
    eps = list(pz_dataset.open(dataset_dir))
    for name in ("a", "b"):
        with DatasetWriter(tmp_path / name, episodes_per_shard=3) as w:
            for ep in eps:
                w.write(ep)
    assert (tmp_path / "a" / STATS_FILE).read_bytes() == (tmp_path / "b" / STATS_FILE).read_bytes()


@pytest.mark.parametrize("damage", ["delete", "stale", "malformed"])
def test_damaged_stats_are_reported_and_repaired(dataset_copy, damage, capsys):
    path = dataset_copy / STATS_FILE
    good = json.loads(path.read_text())
    if damage == "delete":
        path.unlink()
    elif damage == "stale":
        bad = json.loads(path.read_text())
        bad["T"]["count"] = [1]
        path.write_text(json.dumps(bad))
    else:
        bad = json.loads(path.read_text())
        bad["tracks"]["mean"] = [0.0]
        path.write_text(json.dumps(bad))
    found = _findings(dataset_copy)
    assert len(found) == 1 and found[0].field == "stats"
    assert found[0].severity == ("error" if damage == "malformed" else "warning")
    assert "pz repair" in found[0].message
    from pz_dataset.cli import main

    assert main(["repair", str(dataset_copy)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["repaired"]["stats.json rebuilt"] == 1
    assert _findings(dataset_copy) == []
    assert json.loads(path.read_text())["tracks"] == good["tracks"]


def test_stale_or_missing_card_is_a_warning_that_reopening_fixes(dataset_copy):
    card = dataset_copy / CARD_FILE
    card.write_text(re.sub(r"pz_fingerprint: 'sha256:[0-9a-f]+'",
                           "pz_fingerprint: 'sha256:" + "0" * 64 + "'", card.read_text()))
    assert [p.field for p in _findings(dataset_copy)] == ["card"]
    card.unlink()
    found = _findings(dataset_copy)
    assert [(p.field, p.severity) for p in found] == [("card", "warning")]
    DatasetWriter(dataset_copy).close()
    assert _findings(dataset_copy) == []


def test_shards_without_episode_stats_are_recomputed_from_arrays(dataset_copy):
    """A dataset written before stats were kept: the writer computes them from
    the arrays, and gets what the writer had kept."""
    good = _stats(dataset_copy)
    for zj in (dataset_copy / "shards").glob("*.zarr/zarr.json"):
        node = json.loads(zj.read_text())
        del node["attributes"]["pz"]["episode_stats"]
        zj.write_text(json.dumps(node))
    (dataset_copy / STATS_FILE).unlink()
    (dataset_copy / CARD_FILE).unlink()
    DatasetWriter(dataset_copy).close()
    again = _stats(dataset_copy)
    assert list(again) == list(good)
    for name, d in good.items():
        _assert_close(again[name], {**d, "count": d["count"][0]}, name)


def test_dataset_stats_without_a_file_say_how_to_get_one(dataset_copy):
    (dataset_copy / STATS_FILE).unlink()
    with pytest.raises(pz_dataset.DatasetFormatError, match="pz repair"):
        _ = pz_dataset.open(dataset_copy).stats


def test_malformed_stats_objects_name_the_problem():
    with pytest.raises(pz_dataset.DatasetFormatError, match="not valid JSON"):
        feature_stats.from_json("{", "x/stats.json")
    with pytest.raises(pz_dataset.DatasetFormatError, match="'depth': missing std"):
        feature_stats.from_json(json.dumps({"depth": {"min": [0], "max": [1], "mean": [0.5],
                                                      "count": [3]}}), "x")
    with pytest.raises(pz_dataset.DatasetFormatError, match="count must be"):
        feature_stats.from_json(json.dumps({"T": {"min": [2], "max": [2], "mean": [2],
                                                  "std": [0], "count": [0]}}), "x")
    with pytest.raises(pz_dataset.DatasetFormatError, match="min <= mean <= max"):
        feature_stats.from_json(json.dumps({"T": {"min": [3], "max": [2], "mean": [2],
                                                  "std": [0], "count": [1]}}), "x")


def test_a_dataset_on_an_fsspec_filesystem(dataset_dir):
    """Written to memory:// (as an hf:// dataset is read: through fsspec), then
    opened, validated and loaded, card and stats included."""
    url = "memory://pz-card-test/ds"
    fs = fsspec.filesystem("memory")
    if fs.exists("/pz-card-test"):
        fs.rm("/pz-card-test", recursive=True)
    try:
        local = pz_dataset.open(dataset_dir)
        with DatasetWriter(url, episodes_per_shard=3) as w:
            for ep in local:
                w.write(ep)
        ds = pz_dataset.open(url)
        assert [e.checksum for e in ds.entries] == [e.checksum for e in local.entries]
        np.testing.assert_array_equal(ds[0].tracks, local[0].tracks)
        report = validate_dataset(url)
        assert report.problems == [], report.format()
        loc = Location(url)
        assert json.loads(loc.read_text(STATS_FILE)) == _stats(dataset_dir)
        card = loc.read_text(CARD_FILE)
        assert card_fingerprint(card) == ds.info.fingerprint and "## Splits" in card
        assert ds.card == card
        assert ds.stats["tracks"]["mean"].shape == (3,)
        assert ds.stats["rgb"]["std"].shape == (3,)
        assert ds.stats["T"]["count"].tolist() == [len(local)]
        # a copy of a local folder (as `huggingface-cli upload` makes) reads the same
        fs.put(str(dataset_dir), "/pz-card-test/copy", recursive=True)
        copy = pz_dataset.open("memory://pz-card-test/copy")
        assert len(copy) == len(local)
        assert validate_dataset("memory://pz-card-test/copy", check_arrays=False).problems == []
    finally:
        fs.rm("/pz-card-test", recursive=True)


def test_reopening_keeps_the_card_of_the_same_episodes(dataset_dir, tmp_path):
    """The card names the dataset's fingerprint, not a revision: reopening a writer
    (which refreshes the manifest) gives the same card, byte for byte."""
    dst = tmp_path / dataset_dir.name  # the card names the folder
    shutil.copytree(dataset_dir, dst)
    before = (dst / CARD_FILE).read_bytes()
    DatasetWriter(dst).close()  # close refreshes the manifest: one revision more
    assert (dst / CARD_FILE).read_bytes() == before
    assert card_fingerprint(before.decode()) == pz_dataset.open(dst).info.fingerprint
    assert _findings(dst) == []


def _front_matter(text: str) -> dict:
    import yaml  # the dev extra's PyYAML: the card's YAML as any YAML reader parses it

    assert text.startswith("---\n")
    return yaml.safe_load(text[4:].split("\n---\n", 1)[0])


def test_card_front_matter_is_hub_yaml_with_a_configs_block(dataset_dir):
    """The front matter parses as YAML; its ``configs`` block (the Hub's card spec) names
    one file per split, and each lists that split's episodes, the manifest's columns but
    the shard (which follows the worker count: the index does not)."""
    text = (dataset_dir / CARD_FILE).read_text()
    meta = _front_matter(text)
    ds = pz_dataset.open(dataset_dir)
    assert meta["license"] == "apache-2.0" and meta["task_categories"] == ["robotics"]
    assert meta["pz_fingerprint"] == ds.info.fingerprint
    assert meta["size_categories"] == "n<1K"
    splits = sorted({e.split for e in ds.entries})
    (config,) = meta["configs"]
    assert config["config_name"] == "default"
    assert sorted(f["split"] for f in config["data_files"]) == splits
    for f in config["data_files"]:
        assert f["path"] == f"index/{f['split']}.jsonl"
        rows = [json.loads(line) for line in (dataset_dir / f["path"]).read_text().splitlines()]
        want = sorted((e for e in ds.entries if e.split == f["split"]),
                      key=lambda e: e.episode_id)
        assert rows == [{k: v for k, v in e.to_dict().items() if k != "shard"} for e in want]


def test_card_is_short_and_links_the_full_configs(dataset_dir):
    """No config dumps: the generator table and a link to info.json, which holds them."""
    text = (dataset_dir / CARD_FILE).read_text()
    info = json.loads((dataset_dir / "info.json").read_text())
    assert len(text.splitlines()) < 150
    assert "```json" not in text and "<details>" not in text
    assert "[`info.json`](info.json), key `generator_configs`" in text
    assert info["generator_configs"]  # the link's target holds every config in full
    for rec in info["generator_configs"].values():
        assert isinstance(rec["config"], dict) and rec["config"]
    ds = pz_dataset.open(dataset_dir)
    t = [e.T for e in ds.entries]
    assert f"| `T` | {SCHEMA_DIMENSIONS['T']} | {min(t)} | {max(t)} |" in text


def test_depth_statistics_over_objects_and_over_all_pixels(dataset_dir):
    """``depth``: every pixel with a surface; ``depth_object``: instance > 0 only; both
    named in the card, and both the arrays' statistics."""
    stats = _stats(dataset_dir)
    eps = list(pz_dataset.open(dataset_dir))
    every = np.concatenate([e.depth[e.depth > 0] for e in eps])
    on_object = np.concatenate([e.depth[(e.instance > 0) & (e.depth > 0)] for e in eps])
    assert 0 < len(on_object) < len(every)
    _assert_close(stats["depth"], _naive(every[:, None]), "depth")
    _assert_close(stats["depth_object"], _naive(on_object[:, None]), "depth_object")
    text = (dataset_dir / CARD_FILE).read_text()
    assert "| `depth` | m | every pixel with a surface (depth > 0)" in text
    assert "| `depth_object` | m | object pixels only (instance > 0, depth > 0)" in text
    assert "foreground pixels only" not in text


def test_depth_statistics_of_a_toy_episode_by_hand(dataset_dir):
    """2 frames of 2 x 2 pixels: a wall at 3 m, an object pixel at 1 m in frame 0 and
    at 2 m in frame 1, one pixel without a surface."""
    ep = pz_dataset.open(dataset_dir)[0]
    arrays = {f.name: getattr(ep, f.name) for f in EPISODE_FIELDS}
    depth = np.array([[[1.0, 3.0], [3.0, 0.0]], [[2.0, 3.0], [3.0, 0.0]]], np.float32)
    instance = np.array([[[1, 0], [0, 0]], [[1, 0], [0, 0]]], np.uint16)
    arrays.update(depth=depth, instance=instance, rgb=np.zeros((2, 2, 2, 3), np.uint8))
    from pz_dataset.episode import Episode

    toy = Episode(ep.meta, arrays, dims={**ep.dims, "T": 2, "H": 2, "W": 2})
    got = feature_stats.episode_stats(toy)
    # all pixels with a surface: 1, 3, 3, 2, 3, 3 -> mean 15/6 = 2.5, squared deviations
    # 2.25 + 5 x 0.25 = 3.5, population variance 3.5 / 6
    assert got["depth"]["count"] == [6] and got["depth"]["min"] == [1.0]
    assert got["depth"]["mean"][0] == pytest.approx(2.5)
    assert got["depth"]["std"][0] == pytest.approx((3.5 / 6) ** 0.5)
    # object pixels: 1 and 2
    assert got["depth_object"] == {"min": [1.0], "max": [2.0], "mean": [1.5], "std": [0.5],
                                   "count": [2]}


def test_statistics_kept_before_depth_object_are_recomputed(dataset_copy):
    """Shards whose kept statistics predate ``depth_object``: validate says so, and
    ``pz repair`` computes it from the arrays, as a fresh writer keeps it."""
    good = _stats(dataset_copy)
    for zj in (dataset_copy / "shards").glob("*.zarr/zarr.json"):
        node = json.loads(zj.read_text())
        for stats in node["attributes"]["pz"]["episode_stats"].values():
            del stats["depth_object"]
        zj.write_text(json.dumps(node))
    old = dict(good)
    del old["depth_object"]
    (dataset_copy / STATS_FILE).write_text(json.dumps(old))
    found = _findings(dataset_copy)
    assert [(p.field, p.severity) for p in found] == [("stats", "warning")]
    assert "no 'depth_object'" in found[0].message and "pz repair" in found[0].message
    repair_folder(dataset_copy)
    again = _stats(dataset_copy)
    assert list(again) == list(good)
    _assert_close(again["depth_object"], {**good["depth_object"],
                                          "count": good["depth_object"]["count"][0]}, "d")
    assert _findings(dataset_copy) == []


def test_missing_or_stale_index_is_a_warning_that_reopening_fixes(dataset_copy):
    index = sorted((dataset_copy / "index").glob("*.jsonl"))
    assert index
    index[0].unlink()
    (dataset_copy / "index" / "old.jsonl").write_text("{}\n")  # a split no longer there
    found = _findings(dataset_copy)
    assert [(p.field, p.severity) for p in found] == [("card", "warning")]
    assert f"no index/{index[0].name}" in found[0].message
    DatasetWriter(dataset_copy).close()
    assert _findings(dataset_copy) == []
    assert sorted((dataset_copy / "index").glob("*.jsonl")) == index


def test_only_hub_split_names_get_an_index_file(dataset_dir):
    import dataclasses

    from pz_dataset.io.card import hub_splits, index_files

    e = pz_dataset.open(dataset_dir).entries[0]
    entries = [dataclasses.replace(e, split=s, episode_id=f"{e.episode_id}-{i}")
               for i, s in enumerate(["test", "extra_1", "all", "a b", "../x", "train"])]
    assert hub_splits(entries) == ["train", "test", "extra_1"]
    assert sorted(index_files(entries)) == ["index/extra_1.jsonl", "index/test.jsonl",
                                            "index/train.jsonl"]


def test_a_card_of_two_splits_names_both_index_files(tmp_path):
    from tests.factories import make_dataset

    path = make_dataset(tmp_path / "two", num_episodes=4,
                        split_fractions={"train": 0.5, "test": 0.5})
    ds = pz_dataset.open(path)
    meta = _front_matter((path / CARD_FILE).read_text())
    files = {f["split"]: f["path"] for f in meta["configs"][0]["data_files"]}
    assert list(files) == ["train", "test"]  # the schema's order
    for split, rel in files.items():
        ids = [json.loads(line)["episode_id"] for line in (path / rel).read_text().splitlines()]
        assert ids == [e.episode_id for e in ds.entries if e.split == split] and ids
