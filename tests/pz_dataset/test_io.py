import json
import shutil

import numpy as np
import pytest
import zarr

import pz_dataset
from pz_dataset import DatasetWriter, FormatVersionError, ShardError
from pz_dataset.schema import FIELD_NAMES
from tests.factories import make_dataset


def test_round_trip_equals_generated(dataset_dir):
    from generators.runner import derive_seed
    from generators.test_scene import GENERATOR
    from tests.factories import small_config

    ds = pz_dataset.open(dataset_dir)
    assert len(ds) == 6
    ep = ds["test-scene-s0-000002"]
    again = GENERATOR.generate(small_config(), seed=derive_seed(0, 2, generator="test-scene"),
                               episode_id="test-scene-s0-000002")
    assert ep.equals(again)
    assert ep.checksum() == ds.entries[2]["checksum"]


def test_reader_api(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    ids = ds.episode_ids
    assert [ep.episode_id for ep in ds] == ids
    assert ds[-1].episode_id == ids[-1]
    assert ids[3] in ds and "nope" not in ds
    with pytest.raises(KeyError, match="nope"):
        ds["nope"]
    with pytest.raises(IndexError):
        ds[6]
    ep = ds[1]
    for key in ("episode_id", "category", "subtype", "seed", "generator",
                "generator_version", "config", "versions"):
        assert key in ep.meta
    assert ep.tracks.shape == (ep.dims["T"], ep.dims["N"], 3)
    assert ep.tracks.dtype == np.float32 and ep.depth.dtype == np.float32
    assert set(dir(ep)) >= set(FIELD_NAMES)


def test_filters(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    splits = {e["split"] for e in ds.entries}
    for s in splits:
        sub = pz_dataset.open(dataset_dir, split=s)
        assert len(sub) == sum(e["split"] == s for e in ds.entries)
        assert all(ep.meta["split"] == s for ep in sub)
    assert len(ds.filter(category="rigid")) == 6
    assert len(ds.filter(category="deformable")) == 0
    assert len(ds.filter(subtype=["test_scene", "towel"])) == 6


def test_info_and_manifest(dataset_dir):
    info = json.loads((dataset_dir / "info.json").read_text())
    assert info["format_version"] == pz_dataset.FORMAT_VERSION
    assert info["counts"] == {"rigid": {"test_scene": 6}}
    assert info["num_episodes"] == 6 and info["num_frames"] == 36
    assert len(info["generator_configs"]) == 1
    cfg = next(iter(info["generator_configs"].values()))
    assert cfg["generator"] == "test-scene"
    assert cfg["config"]["observer"]["camera"]["height"] == 48
    lines = (dataset_dir / "manifest.jsonl").read_text().splitlines()
    assert len(lines) == 7
    entry = json.loads(lines[1])
    assert set(entry) == {"episode_id", "shard", "category", "subtype", "split", "seed", "T",
                          "H", "W", "N", "Na", "G", "nbytes", "checksum"}
    assert len({json.loads(x)["shard"] for x in lines[1:]}) == 2


def test_plain_zarr_read(dataset_dir):
    """The recipe in docs/format.md, with zarr-python alone."""
    manifest = [json.loads(x) for x in (dataset_dir / "manifest.jsonl").read_text().splitlines()]
    entry = manifest[1]
    shard = zarr.open_group(str(dataset_dir / "shards" / entry["shard"]), mode="r")
    group = shard["episodes"][entry["episode_id"]]
    tracks = group["tracks"][:]
    assert tracks.shape == (entry["T"], entry["N"], 3)
    assert group.attrs["meta"]["episode_id"] == entry["episode_id"]
    assert set(group.array_keys()) == set(FIELD_NAMES)
    assert shard.attrs["pz"]["shard"] == entry["shard"]
    ep = pz_dataset.open(dataset_dir)[entry["episode_id"]]
    for name in FIELD_NAMES:
        np.testing.assert_array_equal(group[name][:], getattr(ep, name))


def test_fsspec_urls(dataset_dir):
    ds = pz_dataset.open(f"file://{dataset_dir}")
    assert len(ds) == 6
    ref = pz_dataset.open(dataset_dir)[4]
    np.testing.assert_array_equal(ds[4].tracks, ref.tracks)

    url = "memory://pz-test/data"
    with DatasetWriter(url, episodes_per_shard=2) as w:
        for ep in pz_dataset.open(dataset_dir):
            w.write(ep)
    mem = pz_dataset.open(url)
    assert mem.episode_ids == pz_dataset.open(dataset_dir).episode_ids
    assert mem[3].equals(pz_dataset.open(dataset_dir)[3])


def test_version_mismatch(dataset_copy):
    info = json.loads((dataset_copy / "info.json").read_text())
    info["format_version"] = "2.0"
    (dataset_copy / "info.json").write_text(json.dumps(info))
    with pytest.raises(FormatVersionError, match=r"2\.0.*reads format 1\.x.*upgrade"):
        pz_dataset.open(dataset_copy)
    info["format_version"] = "0.3"
    (dataset_copy / "info.json").write_text(json.dumps(info))
    with pytest.raises(FormatVersionError, match=r"0\.3.*regenerate"):
        pz_dataset.open(dataset_copy)


def test_minor_version_is_read(dataset_copy):
    info = json.loads((dataset_copy / "info.json").read_text())
    info["format_version"] = "1.7"
    info["something_new"] = {"x": 1}
    (dataset_copy / "info.json").write_text(json.dumps(info))
    ds = pz_dataset.open(dataset_copy)
    assert len(ds) == 6 and ds.info.extra["something_new"] == {"x": 1}


def _chunk_files(shard_dir, episode_id, name):
    return sorted(p for p in (shard_dir / "episodes" / episode_id / name / "c").rglob("*")
                  if p.is_file())


def test_corrupt_chunk_names_shard_and_episode(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    e = ds.entries[0]
    chunk = _chunk_files(dataset_copy / "shards" / e["shard"], e["episode_id"], "tracks")[0]
    raw = bytearray(chunk.read_bytes())
    raw[20:60] = b"\xff" * 40
    chunk.write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(ShardError) as info:
        _ = pz_dataset.open(dataset_copy)[0].tracks
    msg = str(info.value)
    assert e["shard"] in msg and e["episode_id"] in msg and "tracks" in msg
    # the other shard stays readable
    other = next(x for x in ds.entries if x["shard"] != e["shard"])
    assert pz_dataset.open(dataset_copy)[other["episode_id"]].tracks.shape[1] == other["N"]


def test_missing_shard_metadata(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    e = ds.entries[-1]
    (dataset_copy / "shards" / e["shard"] / "zarr.json").unlink()
    with pytest.raises(ShardError, match=e["shard"]):
        _ = pz_dataset.open(dataset_copy)[e["episode_id"]].meta
    assert pz_dataset.open(dataset_copy)[0].rgb.ndim == 4


def test_writer_rejects_duplicates_and_bad_args(dataset_copy, tmp_path):
    ep = pz_dataset.open(dataset_copy)[0]
    with DatasetWriter(dataset_copy) as w:
        assert w.has(ep.episode_id)
        with pytest.raises(ValueError, match="already"):
            w.write(ep)
    with pytest.raises(ValueError, match="writer_tag"):
        DatasetWriter(tmp_path / "x", writer_tag="a/b")
    with pytest.raises(ValueError, match="episodes_per_shard"):
        DatasetWriter(tmp_path / "x", episodes_per_shard=0)


def test_interrupt_inside_with_commits_written_episodes(dataset_dir, tmp_path):
    src = pz_dataset.open(dataset_dir)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        with DatasetWriter(out, episodes_per_shard=100) as w:
            w.write(src[0])
            w.write(src[1])
            raise KeyboardInterrupt
    ds = pz_dataset.open(out)
    assert ds.episode_ids == src.episode_ids[:2]
    assert not [p for p in (out / "shards").iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.parametrize("where", ["file write", "main thread"])
def test_interrupt_mid_episode_leaves_no_partial_group(dataset_dir, tmp_path, monkeypatch,
                                                       where):
    """Ctrl-C while the second episode's files are written: raised by the 5th file
    write of that episode (on a writing thread), or in the main thread while it
    waits for the writing threads."""
    from pz_dataset.io import fastwrite

    src = pz_dataset.open(dataset_dir)
    out = tmp_path / "out"
    calls = {"armed": False, "n": 0}
    real_put, real_wait = fastwrite._put_local, fastwrite.wait_futures

    def put(path, data):
        if calls["armed"] and where == "file write":
            calls["n"] += 1
            if calls["n"] == 5:
                raise KeyboardInterrupt
        return real_put(path, data)

    def wait(futures):
        if calls["armed"] and where == "main thread" and calls["n"] == 0:
            calls["n"] += 1
            real_wait(futures[:5])  # some files written, others not
            raise KeyboardInterrupt
        return real_wait(futures)

    monkeypatch.setattr(fastwrite, "_put_local", put)
    monkeypatch.setattr(fastwrite, "wait_futures", wait)
    with pytest.raises(KeyboardInterrupt):
        with DatasetWriter(out, episodes_per_shard=100) as w:
            w.write(src[0])
            calls["armed"] = True
            w.write(src[1])
    monkeypatch.undo()
    ds = pz_dataset.open(out)
    assert ds.episode_ids == [src.episode_ids[0]]
    shard = zarr.open_group(str(out / "shards" / ds.entries[0]["shard"]), mode="r")
    assert list(shard["episodes"].group_keys()) == [src.episode_ids[0]]
    assert not [p for p in out.rglob("*") if p.name.endswith(".partial")]
    from pz_dataset.validate import validate_dataset

    assert validate_dataset(str(out)).problems == []


def test_one_writer_at_a_time(dataset_copy):
    from pz_dataset.errors import WriterLockedError

    w = DatasetWriter(dataset_copy)
    with pytest.raises(WriterLockedError, match="being written by pid"):
        DatasetWriter(dataset_copy)
    w.close()
    DatasetWriter(dataset_copy).close()  # free again


def test_writer_refuses_newer_minor_version(dataset_copy):
    info = json.loads((dataset_copy / "info.json").read_text())
    info["format_version"] = "1.9"
    (dataset_copy / "info.json").write_text(json.dumps(info))
    with pytest.raises(FormatVersionError, match="newer"):
        DatasetWriter(dataset_copy)
    assert len(pz_dataset.open(dataset_copy)) == 6  # still readable


def test_leftover_temporary_files_are_removed(dataset_copy):
    stray = dataset_copy / ".tmp-0badc0de-manifest.jsonl"
    stray.write_text("half")
    DatasetWriter(dataset_copy).close()
    assert not stray.exists()


def test_object_store_does_not_adopt_unlisted_shards(dataset_dir):
    url = "memory://pz-test/unlisted"
    src = pz_dataset.open(dataset_dir)
    with DatasetWriter(url, episodes_per_shard=3) as w:
        for ep in src:
            w.write(ep)
    import fsspec

    fs = fsspec.filesystem("memory")
    lines = fs.cat_file("/pz-test/unlisted/manifest.jsonl").decode().splitlines()
    fs.pipe_file("/pz-test/unlisted/manifest.jsonl", ("\n".join(lines[:4]) + "\n").encode())
    DatasetWriter(url).close()
    assert len(pz_dataset.open(url)) == 3
    shards = fs.ls("/pz-test/unlisted/shards", detail=False)
    assert shards == ["/pz-test/unlisted/shards/w0-000000.zarr"]


def test_adopts_shard_missing_from_manifest(dataset_copy):
    """A writer killed between the shard rename and the manifest update."""
    manifest = dataset_copy / "manifest.jsonl"
    lines = manifest.read_text().splitlines()
    last_shard = json.loads(lines[-1])["shard"]
    kept = [ln for ln in lines[1:] if json.loads(ln)["shard"] != last_shard]
    manifest.write_text("\n".join([lines[0], *kept]) + "\n")
    # info.json as it stood before that commit
    from pz_dataset.io.manifest import ManifestEntry
    from pz_dataset.io.metadata import summarize

    info = json.loads((dataset_copy / "info.json").read_text())
    entries = [ManifestEntry.from_dict(json.loads(ln)) for ln in kept]
    info["counts"], info["num_frames"] = summarize(entries)
    info["num_episodes"] = len(entries)
    (dataset_copy / "info.json").write_text(json.dumps(info))
    from pz_dataset.validate import validate_dataset

    report = validate_dataset(str(dataset_copy))
    assert report.ok and any("not in the manifest" in p.message for p in report.warnings)
    assert len(pz_dataset.open(dataset_copy)) == len(kept)
    DatasetWriter(dataset_copy).close()
    assert len(pz_dataset.open(dataset_copy)) == 6
    assert validate_dataset(str(dataset_copy)).problems == []


def test_abandoned_tmp_shard_is_removed(dataset_copy):
    tmp = dataset_copy / "shards" / ".tmp-w0-000009-deadbeef.zarr"
    shutil.copytree(dataset_copy / "shards" / "w0-000000.zarr", tmp)
    DatasetWriter(dataset_copy).close()
    assert not tmp.exists()
    assert len(pz_dataset.open(dataset_copy)) == 6


def test_resume_appends_without_duplicates(tmp_path):
    out = tmp_path / "d"
    make_dataset(out, num_episodes=3, seed=5)
    make_dataset(out, num_episodes=5, seed=5)
    ds = pz_dataset.open(out)
    assert ds.episode_ids == [f"test-scene-s5-{i:06d}" for i in range(5)]
    ref = make_dataset(tmp_path / "ref", num_episodes=5, seed=5)
    assert [e["checksum"] for e in ds.entries] == [
        e["checksum"] for e in pz_dataset.open(ref).entries]


def test_filters_fail_loudly_on_values_that_do_not_exist(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    with pytest.raises(ValueError,
                       match=r"unknown split 'tset'.*train \(\d+\).*did you mean 'test'"):
        ds.filter(split="tset")
    with pytest.raises(ValueError, match=r"unknown category 'cloth'.*deformable \(0\)"):
        ds.filter(category="cloth")
    with pytest.raises(ValueError, match=r"unknown subtype 'towel'.*test_scene \(6\)"):
        pz_dataset.open(dataset_dir, subtype="towel")
    with pytest.raises(ValueError, match="unknown split"):
        ds.filter(split=["train", "training"])
    assert len(ds.filter(split="test")) == sum(e.split == "test" for e in ds.entries)


def test_split_all_keeps_every_split_as_the_cli_does(tmp_path):
    path = make_dataset(tmp_path / "d", num_episodes=4, split_fractions={"train": 0.5, "test": 0.5})
    ds = pz_dataset.open(path)
    assert len({e.split for e in ds.entries}) > 1
    assert pz_dataset.open(path, split="all").episode_ids == ds.episode_ids
    assert ds.filter(split=["all"]).episode_ids == ds.episode_ids
    test = ds.filter(split="test")
    assert 0 < len(test) < len(ds)
    assert test.filter(split="all").episode_ids == test.episode_ids  # the view's, not more
    assert ds.filter(split="all", subtype="test_scene").episode_ids == ds.episode_ids


def test_slices_and_repr(dataset_dir):
    ds = pz_dataset.open(dataset_dir)
    part = ds[1:4]
    assert type(part) is type(ds) and len(part) == 3
    assert part.episode_ids == ds.episode_ids[1:4]
    assert part[0].episode_id == ds[1].episode_id
    assert len(ds[::2]) == (len(ds) + 1) // 2 and len(ds[10:]) == 0
    text = repr(ds)
    assert text.startswith("Dataset(") and f"{len(ds)} episodes" in text
    assert "rigid: 6" in text and "splits={" in text
