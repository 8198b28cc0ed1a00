"""Damaged datasets are never read as data: missing chunks, damaged bytes and
damaged array metadata raise in the reader and the loader, and a conversion
never copies damage under a fresh checksum (issue 16, items 2, 5 and 6)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import pz_dataset
from pz_dataset.cli import main as pz
from pz_dataset.convert import ConversionError, convert
from pz_dataset.errors import ShardError
from pz_dataset.io.mcap_episodes import write_episode_mcap
from pz_dataset.loader import SampleReader
from pz_dataset.validate import validate_dataset


def _array_dir(root: Path, entry: dict, name: str) -> Path:
    return root / "shards" / entry["shard"] / "episodes" / entry["episode_id"] / name


def _chunks(root: Path, entry: dict, name: str) -> list[Path]:
    return sorted(p for p in (_array_dir(root, entry, name) / "c").rglob("*") if p.is_file())


def _flip_last_payload_byte(chunk: Path) -> None:
    """Change one stored value: an LZ4 stream ends in literals, so the last data byte
    (before the 4-byte crc32c the writer appends) decodes to one changed byte."""
    raw = bytearray(chunk.read_bytes())
    raw[-5 if _has_crc(chunk) else -1] ^= 0x5A
    chunk.write_bytes(bytes(raw))


def _has_crc(chunk: Path) -> bool:
    node = chunk
    while not (node / "zarr.json").exists():
        node = node.parent
    codecs = json.loads((node / "zarr.json").read_text())["codecs"]
    return codecs[-1]["name"] == "crc32c"


def _swap_frames(root: Path, entry: dict, name: str = "rgb") -> None:
    """Exchange the chunk files of frames 0 and 1: each is a valid chunk."""
    c = _array_dir(root, entry, name) / "c"
    a, b = c / "0", c / "1"
    a.rename(c / "tmp")
    b.rename(a)
    (c / "tmp").rename(b)


# -- the reader -----------------------------------------------------------------------


def test_missing_chunk_raises_instead_of_zeros(dataset_copy):
    e = pz_dataset.open(dataset_copy).entries[0]
    _chunks(dataset_copy, e, "rgb")[-1].unlink()
    ep = pz_dataset.open(dataset_copy)[0]
    with pytest.raises(ShardError, match=r"array 'rgb' unreadable .*missing"):
        ep.rgb  # noqa: B018
    assert ep.tracks.shape == (e["T"], e["N"], 3)  # the other arrays stay readable


def test_damaged_bytes_raise_in_reader_and_loader(loader_dir, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(loader_dir, root)
    e = pz_dataset.open(root).entries[0]
    clean = pz_dataset.open(root)[0].tracks.copy()
    _flip_last_payload_byte(_chunks(root, e, "tracks")[0])
    with pytest.raises(ShardError, match="crc32c checksum mismatch"):
        pz_dataset.open(root)[0].tracks  # noqa: B018
    reader = SampleReader(str(root), num_points=64, num_frames=4, image_size=None)
    with pytest.raises(ShardError, match="crc32c checksum mismatch"):
        reader.sample(0)
    assert clean.shape == (e["T"], e["N"], 3)


def test_swapped_chunks_are_found_by_verify_full(dataset_copy):
    """Chunks exchanged whole keep valid CRCs; the episode checksum finds them."""
    e = pz_dataset.open(dataset_copy).entries[0]
    _swap_frames(dataset_copy, e)
    assert pz_dataset.open(dataset_copy)[0].rgb.shape[0] == e["T"]  # default: chunk checks
    with pytest.raises(ShardError, match="content checksum differs"):
        pz_dataset.open(dataset_copy, verify="full")[0]
    other = pz_dataset.open(dataset_copy, verify="full")[1]
    assert other.rgb.shape == (e["T"], e["H"], e["W"], 3)
    with pytest.raises(ValueError, match="verify must be one of"):
        pz_dataset.open(dataset_copy, verify="some")


@pytest.mark.parametrize("change", ["dtype", "shape"])
def test_array_metadata_is_checked_against_the_manifest(loader_dir, tmp_path, change):
    root = tmp_path / "data"
    shutil.copytree(loader_dir, root)
    e = pz_dataset.open(root).entries[0]
    meta_path = _array_dir(root, e, "tracks") / "zarr.json"
    meta = json.loads(meta_path.read_text())
    if change == "dtype":
        meta["data_type"] = "int32"
    else:
        meta["shape"][1] -= 5
    meta_path.write_text(json.dumps(meta))
    want = "the manifest and schema say float32 " + str((e["T"], e["N"], 3))
    with pytest.raises(ShardError) as err:
        pz_dataset.open(root)[0].tracks  # noqa: B018
    assert want in str(err.value) and e["episode_id"] in str(err.value)
    reader = SampleReader(str(root), num_points=64, num_frames=4, image_size=None)
    with pytest.raises(ShardError) as err:
        reader.sample(0)
    assert want in str(err.value)
    assert np.isfinite(reader.sample(1)["tracks"]).all()  # other episodes are fine


def _as_format_1_0(root: Path) -> None:
    """Turn a 1.1 dataset into what the 1.0 writer wrote: the same compressed chunks
    without their 4-byte crc32c, no ``crc32c`` codec, version 1.0 everywhere."""
    for meta_path in (root / "shards").rglob("zarr.json"):
        node = json.loads(meta_path.read_text())
        if node.get("node_type") == "array":
            assert node["codecs"][-1]["name"] == "crc32c"
            node["codecs"] = node["codecs"][:-1]
            for chunk in (meta_path.parent / "c").rglob("*"):
                if chunk.is_file():
                    chunk.write_bytes(chunk.read_bytes()[:-4])
        elif "pz" in node.get("attributes", {}):
            node["attributes"]["pz"]["format_version"] = "1.0"
        meta_path.write_text(json.dumps(node))
    info = json.loads((root / "info.json").read_text())
    (root / "info.json").write_text(json.dumps({**info, "format_version": "1.0"}))
    header, *lines = (root / "manifest.jsonl").read_text().splitlines()
    header = json.dumps({**json.loads(header), "format_version": "1.0"})
    (root / "manifest.jsonl").write_text("\n".join([header, *lines]) + "\n")


def test_format_1_0_datasets_open_and_are_verified_by_checksum(dataset_copy):
    """1.0 chunks carry no CRC: they read as before, with the dtype, shape and
    missing-chunk checks; damaged bytes are found by the episode checksum
    (verify="full", pz validate), not by the default chunk reads."""
    source = {e["episode_id"]: e["checksum"] for e in pz_dataset.open(dataset_copy).entries}
    _as_format_1_0(dataset_copy)
    ds = pz_dataset.open(dataset_copy, verify="full")
    assert ds.info.format_version == "1.0"
    assert {e["episode_id"]: ds[e["episode_id"]].checksum() for e in ds.entries} == source
    assert validate_dataset(str(dataset_copy)).problems == []
    reader = SampleReader(str(dataset_copy), num_points=32, num_frames=4, image_size=None)
    assert np.isfinite(reader.sample(0)["tracks"]).all()

    e = pz_dataset.open(dataset_copy).entries[0]
    chunk = _chunks(dataset_copy, e, "tracks")[0]
    assert not _has_crc(chunk)
    clean = pz_dataset.open(dataset_copy)[0].tracks.copy()
    _flip_last_payload_byte(chunk)
    damaged = pz_dataset.open(dataset_copy)[0].tracks  # default: no CRC to check
    assert damaged.shape == clean.shape and not np.array_equal(damaged, clean)
    with pytest.raises(ShardError, match="content checksum differs"):
        pz_dataset.open(dataset_copy, verify="full")[0]
    report = validate_dataset(str(dataset_copy))
    assert any(p.episode == e["episode_id"] for p in report.errors), report.format()
    _chunks(dataset_copy, e, "rgb")[0].unlink()  # a missing 1.0 chunk is still an error
    with pytest.raises(ShardError, match="missing"):
        pz_dataset.open(dataset_copy)[0].rgb  # noqa: B018


# -- conversions never launder damage ------------------------------------------------------


def test_convert_to_zarr_refuses_damaged_source_on_every_run(dataset_copy, tmp_path):
    e = pz_dataset.open(dataset_copy).entries[2]
    _swap_frames(dataset_copy, e)  # valid chunks, wrong content
    out = tmp_path / "copy"
    args = ["convert", str(dataset_copy), "--to", "zarr", "--out", str(out), "--no-progress"]
    assert pz(args) == 1
    assert pz(args) == 1  # once reported "written 3, skipped 2" and exited 0
    copied = pz_dataset.open(out)
    assert e["episode_id"] not in copied and len(copied) == 2
    assert validate_dataset(str(out)).problems == []
    with pytest.raises(ConversionError, match="source arrays do not match"):
        convert(dataset_copy, out, to="zarr", progress=False)


def test_convert_refuses_a_source_with_a_missing_chunk(dataset_copy, tmp_path):
    e = pz_dataset.open(dataset_copy).entries[0]
    _chunks(dataset_copy, e, "depth")[0].unlink()
    for to in ("zarr", "mcap"):
        out = tmp_path / to
        with pytest.raises(ShardError, match="missing"):
            convert(dataset_copy, out, to=to, progress=False)
        # (a zarr target that would hold no converted episode is not created at all)
        assert not list(out.glob("*.mcap")) and (to == "mcap" or not out.exists())


def test_mcap_to_zarr_checks_the_record_before_writing(dataset_dir, tmp_path):
    src = tmp_path / "mcap"
    ep = pz_dataset.open(dataset_dir)[0]
    write_episode_mcap(ep, str(src / f"{ep.episode_id}.mcap"), viewing=False,
                       checksum="sha256:" + "0" * 64)  # record disagrees with the arrays
    out = tmp_path / "zarr"
    with pytest.raises(ConversionError, match="source arrays do not match"):
        convert(src, out, to="zarr", progress=False)
    assert not out.exists()


def test_copies_are_read_back_before_commit(dataset_dir, tmp_path, monkeypatch):
    """A copy that does not read back as written is never committed (zarr and MCAP)."""
    from pz_dataset.io import mcap_episodes, writer

    real = writer.write_episode_group

    def damaging(root, episode, dims):  # writes, then damages one array's chunk
        real(root, episode, dims)
        arr = root["episodes"][episode.episode_id]["K"]
        arr[0, 0] = arr[0, 0] + 1
    monkeypatch.setattr(writer, "write_episode_group", damaging)
    out = tmp_path / "zarr"
    with pytest.raises(ConversionError, match="read back from shard"):
        convert(dataset_dir, out, to="zarr", progress=False)
    assert not out.exists()  # nothing was committed, so the new dataset is gone whole

    real_write = mcap_episodes._write_local

    def wrong_record(ep, path, viewing, checksum):
        real_write(ep, path, viewing, "sha256:" + "1" * 64)
    monkeypatch.setattr(mcap_episodes, "_write_local", wrong_record)
    with pytest.raises(mcap_episodes.McapEpisodeError, match="not renamed into place"):
        convert(dataset_dir, tmp_path / "mcap", to="mcap", progress=False)
    assert list((tmp_path / "mcap").iterdir()) == []
