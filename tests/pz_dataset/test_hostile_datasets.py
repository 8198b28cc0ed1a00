"""Datasets and folders built by hand as a hostile user would (issue 28, items 2, 5, 6):
writers follow no link, chunk decoding is bounded by the schema, malformed metadata is
a listed problem that `pz repair` mends, never a traceback."""

from __future__ import annotations

import json
import logging
import os
import struct
import subprocess
import sys
import textwrap

import google_crc32c
import pytest

import pz_dataset
from pz_dataset.cli import main as pz
from pz_dataset.errors import DatasetFormatError, ShardError, UnsafeFolderError
from pz_dataset.io.layout import LOCK_FILE, SHARDS_DIR
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.validate import validate_dataset


def _one_line_error(caplog, capsys, code: int, rc: int, *needles: str) -> str:
    """The command exited ``code`` with one error logged, on one line, no traceback."""
    assert rc == code
    assert "Traceback" not in capsys.readouterr().err
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and not errors[0].exc_info, [r.getMessage() for r in errors]
    line = errors[0].getMessage()
    assert "\n" not in line
    for n in needles:
        assert n in line, line
    return line


def _first_shard(path) -> str:
    return sorted(n for n in os.listdir(path / SHARDS_DIR) if n.endswith(".zarr"))[0]


# -- item 2: no link followed by writers or repair -----------------------------------------

@pytest.mark.parametrize("command", [["repair"], ["generate"]])
def test_a_lock_that_is_a_link_is_refused_and_its_target_kept(dataset_copy, tmp_path, capsys,
                                                               caplog, command):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    (dataset_copy / LOCK_FILE).unlink(missing_ok=True)
    (dataset_copy / LOCK_FILE).symlink_to(victim)
    with pytest.raises(UnsafeFolderError, match="symbolic link"):
        DatasetWriter(dataset_copy)
    if command == ["repair"]:
        rc = pz(["repair", str(dataset_copy)])
    else:  # the same folder as a generator's --out
        rc = pz(["generate", "test-scene", "--out", str(dataset_copy), "--num-episodes", "1",
                 "--seed", "9", "--set", "num_frames=6", "--no-progress"])
    _one_line_error(caplog, capsys, 1, rc, LOCK_FILE, "symbolic link")
    assert victim.read_text() == "precious\n"


def test_a_lock_that_is_a_fifo_is_refused(dataset_copy):
    (dataset_copy / LOCK_FILE).unlink(missing_ok=True)
    os.mkfifo(dataset_copy / LOCK_FILE)
    with pytest.raises(UnsafeFolderError, match="not a regular file"):
        DatasetWriter(dataset_copy)


def test_shards_that_is_a_link_is_refused_and_its_target_untouched(dataset_copy, tmp_path,
                                                                   capsys, caplog):
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / ".tmp-keep-me").mkdir(parents=True)
    (elsewhere / ".tmp-keep-me" / "f").write_text("x")
    (elsewhere / ".tmp-file").write_text("y")
    real = dataset_copy / "shards-real"
    os.rename(dataset_copy / SHARDS_DIR, real)
    (dataset_copy / SHARDS_DIR).symlink_to(elsewhere)
    with pytest.raises(UnsafeFolderError, match="shards is a symbolic link"):
        DatasetWriter(dataset_copy)
    _one_line_error(caplog, capsys, 1, pz(["repair", str(dataset_copy)]), "symbolic link")
    assert sorted(os.listdir(elsewhere)) == [".tmp-file", ".tmp-keep-me"]
    assert (elsewhere / ".tmp-keep-me" / "f").read_text() == "x"


def test_tmp_entries_that_are_links_lose_only_the_link(dataset_copy, tmp_path):
    victim_dir = tmp_path / "victim-dir"
    victim_dir.mkdir()
    (victim_dir / "data.bin").write_text("keep")
    victim_file = tmp_path / "victim.txt"
    victim_file.write_text("keep")
    (dataset_copy / SHARDS_DIR / ".tmp-w0-000009-abcd.zarr").symlink_to(victim_dir)
    (dataset_copy / ".tmp-1234-manifest.jsonl").symlink_to(victim_file)
    DatasetWriter(dataset_copy).close()
    assert not os.path.lexists(dataset_copy / SHARDS_DIR / ".tmp-w0-000009-abcd.zarr")
    assert not os.path.lexists(dataset_copy / ".tmp-1234-manifest.jsonl")
    assert (victim_dir / "data.bin").read_text() == "keep"
    assert victim_file.read_text() == "keep"


def test_repair_removes_an_unlisted_group_link_not_its_target(dataset_copy, tmp_path, capsys):
    victim = tmp_path / "victim-group"
    victim.mkdir()
    (victim / "zarr.json").write_text("{}")
    shard = _first_shard(dataset_copy)
    (dataset_copy / SHARDS_DIR / shard / "episodes" / "not-listed").symlink_to(victim)
    assert pz(["repair", str(dataset_copy)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["repaired"]["unlisted episode groups removed"] == 1
    assert not os.path.lexists(dataset_copy / SHARDS_DIR / shard / "episodes" / "not-listed")
    assert (victim / "zarr.json").read_text() == "{}"


def test_an_unlisted_shard_link_is_never_adopted(dataset_copy, tmp_path):
    outside = tmp_path / "outside.zarr"
    import shutil

    shutil.copytree(dataset_copy / SHARDS_DIR / _first_shard(dataset_copy), outside)
    (dataset_copy / SHARDS_DIR / "w9-000000.zarr").symlink_to(outside)
    with DatasetWriter(dataset_copy) as w:
        assert "w9-000000.zarr" not in {e.shard for e in w.entries}
    assert os.path.isdir(outside)


def test_readers_refuse_chunks_and_metadata_through_links(dataset_copy, tmp_path):
    shard = _first_shard(dataset_copy)
    ds = pz_dataset.open(dataset_copy)
    eid = next(e.episode_id for e in ds.entries if e.shard == shard)
    array = dataset_copy / SHARDS_DIR / shard / "episodes" / eid / "tracks"
    moved = tmp_path / "tracks-real"
    os.rename(array, moved)
    array.symlink_to(moved)
    with pytest.raises(ShardError, match=f"episode {eid}.*symbolic link"):
        _ = pz_dataset.open(dataset_copy)[eid].tracks
    (dataset_copy / "info.json").rename(tmp_path / "info.json")
    (dataset_copy / "info.json").symlink_to(tmp_path / "info.json")
    with pytest.raises(DatasetFormatError, match="info.json: a symbolic link"):
        pz_dataset.open(dataset_copy)


# -- item 5: chunk decoding bounded by the schema ------------------------------------------

def _rle_zstd_frame(content_size: int | None, produced: int) -> bytes:
    """A Zstandard frame of RLE blocks (4 bytes per 128 KiB) that decodes to ``produced``
    zero bytes and declares ``content_size`` (None: no size in the header)."""
    if content_size is None:
        head = struct.pack("<IB", 0xFD2FB528, 0x00) + bytes([0x58])  # window 128 MiB
    else:
        head = struct.pack("<IBQ", 0xFD2FB528, 0xE0, content_size)  # single segment, 8-byte FCS
    blocks, left = [], produced
    while left:
        n = min(left, 1 << 17)
        left -= n
        blocks.append(struct.pack("<I", (int(left == 0) | (1 << 1) | (n << 3)))[:3] + b"\0")
    return head + b"".join(blocks)


def _plant_bomb(path, frame: bytes) -> tuple[str, str]:
    """Turn the first chunk of an episode's rgb into ``frame`` (+ a valid crc32c) and its
    zarr.json codecs into [bytes, zstd, crc32c]; returns (shard, episode id)."""
    ds = pz_dataset.open(path)
    entry = ds.entries[0]
    array = path / SHARDS_DIR / entry.shard / "episodes" / entry.episode_id / "rgb"
    meta = json.loads((array / "zarr.json").read_text())
    meta["codecs"] = [{"name": "bytes"}, {"name": "zstd", "configuration": {"level": 3}},
                      {"name": "crc32c"}]
    (array / "zarr.json").write_text(json.dumps(meta))
    chunk = array / "c" / "0" / "0" / "0" / "0"
    chunk.write_bytes(frame + struct.pack("<I", google_crc32c.value(frame)))
    return entry.shard, entry.episode_id


#: 2,400 RLE blocks: 9.6 kB that decode to 300 MiB, small enough to pass for a 9 kB chunk
BOMB_BYTES = 2400 << 17


@pytest.mark.parametrize("declared", [1 << 30, None])
def test_a_zstd_bomb_in_a_dataset_is_an_error_naming_shard_episode_array(dataset_copy,
                                                                        declared):
    frame = _rle_zstd_frame(declared, BOMB_BYTES)
    assert len(frame) < 10_000
    shard, eid = _plant_bomb(dataset_copy, frame)
    with pytest.raises(ShardError) as info:
        _ = pz_dataset.open(dataset_copy)[eid].rgb
    text = str(info.value)
    assert f"shard {shard}, episode {eid}" in text and "'rgb'" in text
    assert "content size" in text
    report = validate_dataset(str(dataset_copy))
    assert any(p.episode == eid and p.field == "rgb" and "content size" in p.message
               for p in report.errors), report.format()


def test_a_bomb_costs_validate_and_the_loader_no_memory(dataset_copy):
    """Peak memory of `pz validate` and of the loader's reads stays that of a clean run
    (the reader decoded 1 GiB before checking its size)."""
    _plant_bomb(dataset_copy, _rle_zstd_frame(None, BOMB_BYTES))
    script = textwrap.dedent(f"""
        import resource, sys
        from pz_dataset.validate import validate_dataset
        from pz_dataset.torch import PointTrackDataset
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        report = validate_dataset({str(dataset_copy)!r})
        assert any(p.field == "rgb" for p in report.errors)
        ds = PointTrackDataset({str(dataset_copy)!r}, num_points=32, num_frames=4,
                               image_size=32, split=None)
        try:
            ds[0]
        except Exception as exc:
            assert "content size" in str(exc), exc
        after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print((after - before) // 1024)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "PYTHONPATH": os.getcwd()})
    assert out.returncode == 0, out.stderr
    grew_mib = int(out.stdout.strip().splitlines()[-1])
    assert grew_mib < 256, f"peak memory grew by {grew_mib} MiB"


def test_a_chunk_storing_more_than_its_size_is_refused_before_decoding(dataset_copy):
    _, eid = _plant_bomb(dataset_copy, _rle_zstd_frame(1 << 30, 1 << 30))  # 32 kB stored
    with pytest.raises(ShardError, match="more than 10,384 bytes stored for a chunk of 9,216"):
        _ = pz_dataset.open(dataset_copy)[eid].rgb


def test_a_chunk_grid_larger_than_the_array_is_refused(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    entry = ds.entries[0]
    array = dataset_copy / SHARDS_DIR / entry.shard / "episodes" / entry.episode_id / "depth"
    meta = json.loads((array / "zarr.json").read_text())
    meta["chunk_grid"]["configuration"]["chunk_shape"] = [1 << 20, 1 << 20, 1 << 20]
    (array / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(ShardError, match="chunk shape .* is not 1..the array's extent"):
        _ = pz_dataset.open(dataset_copy)[entry.episode_id].depth


def test_codecs_outside_the_allow_list_are_refused_by_name(dataset_copy):
    ds = pz_dataset.open(dataset_copy)
    entry = ds.entries[0]
    array = dataset_copy / SHARDS_DIR / entry.shard / "episodes" / entry.episode_id / "depth"
    meta = json.loads((array / "zarr.json").read_text())
    meta["codecs"].insert(1, {"name": "bz2", "configuration": {"level": 1}})
    (array / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(ShardError, match="'bz2'"):
        _ = pz_dataset.open(dataset_copy)[entry.episode_id].depth


# -- item 6: malformed metadata is a listed problem; repair mends it -----------------------

DEEP = "[" * 50_000 + "]" * 50_000
HOSTILE_JSON = {
    "info.json": {"deep": DEEP, "huge int": '{"format_version": "1.2", "num_episodes": 1'
                  + "0" * 400 + "}", "nan": '{"format_version": "1.2", "num_frames": NaN}',
                  "wrong types": '{"format_version": "1.2", "counts": [1, 2]}',
                  "not utf-8": b'{"format_version": "\xff"}'},
    "stats.json": {"deep": DEEP, "huge int": '{"T": {"min": [1' + "0" * 400 + "]}}",
                   "nan": '{"T": {"min": [NaN], "max": [1], "mean": [1], "std": [0], '
                   '"count": [6]}}', "wrong types": '{"tracks": {"min": "a"}}',
                   "not utf-8": b'{"\xff": 1}'},
}


@pytest.mark.parametrize("kind", sorted(HOSTILE_JSON["info.json"]))
@pytest.mark.parametrize("name", sorted(HOSTILE_JSON))
def test_hostile_info_or_stats_is_listed_and_repaired(dataset_copy, capsys, name, kind):
    text = HOSTILE_JSON[name][kind]
    before = [e.checksum for e in pz_dataset.open(dataset_copy).entries] \
        if name == "stats.json" else None
    good = (dataset_copy / name).read_bytes()
    (dataset_copy / name).write_bytes(text if isinstance(text, bytes) else text.encode())
    report = validate_dataset(str(dataset_copy), check_arrays=False)
    field = "info" if name == "info.json" else "stats"
    assert any(p.field == field and name in p.message for p in report.errors), report.format()
    capsys.readouterr()
    assert pz(["repair", str(dataset_copy)]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert not validate_dataset(str(dataset_copy)).errors
    if name == "stats.json":
        assert (dataset_copy / name).read_bytes() == good
        assert [e.checksum for e in pz_dataset.open(dataset_copy).entries] == before


def test_hostile_shard_zarr_json_is_a_listed_problem(dataset_copy, capsys):
    shard = _first_shard(dataset_copy)
    (dataset_copy / SHARDS_DIR / shard / "zarr.json").write_text(DEEP)
    report = validate_dataset(str(dataset_copy))
    assert any(f"shard {shard}" in p.message and "nested too deeply" in p.message
               for p in report.errors), report.format()
    rc = pz(["validate", str(dataset_copy)])
    assert rc == 1 and "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("command", [["info"], ["validate"]])
def test_a_manifest_integer_of_400_digits_is_a_one_line_error(dataset_copy, capsys, caplog,
                                                               command):
    lines = (dataset_copy / "manifest.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    lines[1] = json.dumps(row).replace(f'"N": {row["N"]}', '"N": 1' + "0" * 400)
    (dataset_copy / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    rc = pz([*command, str(dataset_copy)])
    captured = capsys.readouterr()
    said = captured.out + " ".join(r.getMessage() for r in caplog.records)
    assert rc == 1 and "Traceback" not in captured.err
    assert "manifest.jsonl: line 2" in said and "out of range" in said
