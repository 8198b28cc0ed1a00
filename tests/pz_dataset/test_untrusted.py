"""The shared rules for untrusted files (pz_dataset/untrusted.py)."""

from __future__ import annotations

import gzip
import os

import numcodecs.blosc
import numcodecs.zstd
import numpy as np
import pytest

from pz_dataset.untrusted import (
    ChunkDecodeError,
    InvalidName,
    LinkRefused,
    MalformedJSON,
    UntrustedInputError,
    check_id,
    check_shard_name,
    decode_chunk,
    is_valid_id,
    load_json,
    path_inside,
    read_no_follow,
    regular_file,
)


def test_load_json_accepts_the_toolkits_own_files():
    assert load_json(b'{"a": [1, 2.5, "x", null, true], "b": {"c": -3}}', "f") == {
        "a": [1, 2.5, "x", None, True], "b": {"c": -3}}
    assert load_json('{"n": 9223372036854775807}', "f") == {"n": (1 << 63) - 1}


@pytest.mark.parametrize("text, message", [
    ("[" * 50_000 + "]" * 50_000, "nested too deeply"),
    ("[" * 65 + "]" * 65, "nested too deeply"),
    ('{"a": ' + "1" + "0" * 400 + "}", "out of range"),
    ('{"a": 9223372036854775808}', "out of range"),
    ('{"a": NaN}', "NaN and Infinity"),
    ('{"a": -Infinity}', "NaN and Infinity"),
    ('{"a": 1e400}', "out of range for a float"),
    ('{"a": ', "not valid JSON"),
    (b'{"a": "\xff"}', "not UTF-8"),
])
def test_load_json_refuses_hostile_text_naming_the_file(text, message):
    with pytest.raises(MalformedJSON, match=message) as info:
        load_json(text, "some/info.json")
    assert str(info.value).startswith("some/info.json: ")
    assert isinstance(info.value, ValueError)


def test_load_json_depth_limit_is_exact():
    assert load_json("[" * 64 + "]" * 64, "f", max_depth=64) is not None
    with pytest.raises(MalformedJSON):
        load_json('{"a": ' * 4 + "1" + "}" * 4, "f", max_depth=3)


@pytest.mark.parametrize("name", ["cloth-s0-000000", "a.b_c-D9", "x" * 200])
def test_valid_ids(name):
    assert is_valid_id(name)
    assert check_id(name, "w") == name


@pytest.mark.parametrize("name", ["", ".hidden", "..", "../../x", "/abs/target", "a/b", "a\\b",
                                  "a|b", "a\nb", "é", "ａ", "x" * 201, 7, None, "a b"])
def test_invalid_ids_are_refused(name):
    assert not is_valid_id(name)
    with pytest.raises(InvalidName, match="manifest.jsonl: line 3: episode id"):
        check_id(name, "manifest.jsonl: line 3")


def test_shard_names_need_their_suffix():
    assert check_shard_name("w0-000000.zarr", "m", (".zarr",)) == "w0-000000.zarr"
    for bad in ("../w0.zarr", "w0-000000", ".tmp-w0.zarr"):
        with pytest.raises(InvalidName):
            check_shard_name(bad, "m", (".zarr",))


def test_path_inside_refuses_escapes_and_links(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    assert path_inside(out, "a.npz") == out / "a.npz"
    for bad in ("../a.npz", "/etc/passwd", "..", ".", "a/b.npz", ""):
        with pytest.raises(InvalidName):
            path_inside(out, bad)
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (out / "b.npz").symlink_to(victim)
    with pytest.raises(InvalidName, match="symbolic link"):
        path_inside(out, "b.npz")
    assert victim.read_text() == "keep"


def test_read_no_follow_refuses_links_on_the_way(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "f.json").write_bytes(b"12345")
    assert read_no_follow(tmp_path, "real/f.json", 5) == b"12345"
    with pytest.raises(UntrustedInputError, match="at most 4"):
        read_no_follow(tmp_path, "real/f.json", 4)
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(LinkRefused):
        read_no_follow(tmp_path, "link/f.json", 5)
    (tmp_path / "real" / "g.json").symlink_to(tmp_path / "real" / "f.json")
    with pytest.raises(LinkRefused):
        read_no_follow(tmp_path, "real/g.json", 5)
    with pytest.raises(FileNotFoundError):
        read_no_follow(tmp_path, "real/none.json", 5)


def test_regular_file_refuses_links_and_fifos(tmp_path):
    f = tmp_path / "f"
    f.write_bytes(b"x")
    assert regular_file(f).st_size == 1
    (tmp_path / "l").symlink_to(f)
    with pytest.raises(LinkRefused, match="symbolic link"):
        regular_file(tmp_path / "l")
    os.mkfifo(tmp_path / "p")
    with pytest.raises(LinkRefused, match="not a regular file"):
        regular_file(tmp_path / "p")


def test_decode_chunk_round_trips_and_bounds_each_codec():
    data = np.arange(1000, dtype=np.float32).tobytes()
    blosc = numcodecs.blosc.compress(data, b"zstd", 3, numcodecs.blosc.SHUFFLE, 4)
    for blob, codec in ((blosc, "blosc"), (numcodecs.zstd.compress(data, 3), "zstd"),
                        (gzip.compress(data), "gzip")):
        assert decode_chunk(blob, [codec], len(data), "x") == data
        with pytest.raises(ChunkDecodeError):  # another size is refused, not padded
            decode_chunk(blob, [codec], len(data) - 4, "x")
    with pytest.raises(ChunkDecodeError, match="codec 'bz2' is not accepted"):
        decode_chunk(data, ["bz2"], len(data), "x")


def test_a_zstd_bomb_is_refused_from_its_header():
    """64 kB of zeros compressed are a few bytes; a 256 MB declared frame of RLE blocks
    would decode to 256 MB: the header says so and nothing is decompressed."""
    bomb = numcodecs.zstd.compress(bytes(256 << 20), 19)
    assert len(bomb) < 64 << 10
    with pytest.raises(ChunkDecodeError, match="declares 268,435,456 content size"):
        decode_chunk(bomb, ["zstd"], 4096, "shards/s/episodes/e/rgb/c/0")
