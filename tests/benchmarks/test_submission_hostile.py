"""Hostile predictions files: each attack of issue 16 is refused before it costs
memory or time, and nothing outside the submission's folder is read."""

from __future__ import annotations

import gzip
import json
import os
import shutil
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import zarr

from benchmarks.protocol import get_model
from benchmarks.submission import (
    PredictionsWriter,
    SubmissionError,
    predictions_sha256,
    write_model_predictions,
)
from benchmarks.untrusted import StoreError, decode_chunk
from tests.benchmarks.test_submission import CARD, NPTS, _score, bad, ds, good  # noqa: F401 (fixtures)


def _arrays(path: Path) -> list[Path]:
    return sorted(p for p in (path / "tracks").iterdir() if p.is_dir())


def _meta(arr: Path) -> dict:
    return json.loads((arr / "zarr.json").read_text())


def _set_meta(arr: Path, meta: dict) -> None:
    (arr / "zarr.json").write_text(json.dumps(meta))


def _chunk(arr: Path) -> Path:
    return arr / "c" / "0" / "0" / "0" / "0"


def _raw_chunk(arr: Path) -> bytes:
    """The decoded float32 bytes of a one-chunk array."""
    return zarr.open_array(str(arr), mode="r")[...].astype("<f4").tobytes()


def _problems(path, ds, **kw) -> str:  # noqa: F811 (ds is the fixture's value)
    with pytest.raises(SubmissionError) as err:
        _score(path, ds, **kw)
    return "\n".join(err.value.problems)


def test_symlinked_chunk_to_ground_truth_is_refused(ds, good, bad, tmp_path):  # noqa: F811
    """Chunks linking to another store's chunks scored as that store; now refused."""
    perfect = tmp_path / "perfect.zarr"
    shutil.copytree(good, perfect)
    for arr in _arrays(bad):
        chunk = _chunk(arr)
        chunk.unlink()
        chunk.symlink_to(_chunk(perfect / "tracks" / arr.name))
    text = _problems(bad, ds)
    assert "a symbolic link (links are not followed)" in text
    assert text.count("symbolic link") == len(_arrays(bad))
    with pytest.raises(SubmissionError, match="symbolic link"):
        predictions_sha256(bad)


def test_links_to_folders_devices_and_the_root_are_refused(ds, good, bad, tmp_path):  # noqa: F811
    arrs = _arrays(bad)
    shutil.rmtree(arrs[0] / "c")
    (arrs[0] / "c").symlink_to(good / "tracks" / arrs[0].name / "c", target_is_directory=True)
    chunk = _chunk(arrs[1])
    chunk.unlink()
    chunk.symlink_to("/dev/zero")
    text = _problems(bad, ds)
    assert f"tracks/{arrs[0].name}/c: a symbolic link" in text
    assert f"tracks/{arrs[1].name}/c/0/0/0/0: a symbolic link" in text
    link = tmp_path / "link.zarr"
    link.symlink_to(good, target_is_directory=True)
    assert "root is a symbolic link" in _problems(link, ds)


def test_fifo_is_not_opened(ds, bad):  # noqa: F811
    chunk = _chunk(_arrays(bad)[0])
    chunk.unlink()
    os.mkfifo(chunk)  # opening it for reading would block forever
    assert "c/0/0/0/0: not a regular file" in _problems(bad, ds)


@pytest.mark.filterwarnings("ignore:Numcodecs codecs:UserWarning")
def test_codecs_outside_the_allow_list_are_refused(ds, bad):  # noqa: F811
    import bz2

    arr = _arrays(bad)[0]
    raw = _raw_chunk(arr)
    meta = _meta(arr)
    meta["codecs"] = [meta["codecs"][0], {"name": "numcodecs.bz2", "configuration": {"level": 9}}]
    _set_meta(arr, meta)
    _chunk(arr).write_bytes(bz2.compress(raw))
    assert zarr.open_array(str(arr), mode="r").shape  # zarr itself would read it
    text = _problems(bad, ds)
    assert f"episode {arr.name}: codecs ['bytes', 'numcodecs.bz2']" in text
    assert "accepted are 'bytes', then at most one of blosc, zstd, gzip" in text


def test_decompression_bombs_cost_no_memory(ds, bad):  # noqa: F811
    """A gzip chunk that inflates to 16 MiB (stored in fewer bytes than a valid chunk),
    and a Blosc header declaring 4 GiB: both are refused, and reading them allocates
    about one chunk, not the bomb."""
    arrs = _arrays(bad)
    meta = _meta(arrs[0])
    meta["codecs"] = [meta["codecs"][0], {"name": "gzip", "configuration": {"level": 9}}]
    _set_meta(arrs[0], meta)
    bomb = gzip.compress(bytes(16 << 20), compresslevel=9)
    assert len(bomb) < _chunk(arrs[0]).stat().st_size * 4
    _chunk(arrs[0]).write_bytes(bomb)
    blosc = bytearray(_chunk(arrs[1]).read_bytes())
    struct.pack_into("<I", blosc, 4, 0xFFFFFFF0)  # nbytes in the Blosc header
    _chunk(arrs[1]).write_bytes(bytes(blosc))
    tracemalloc.start()
    try:
        text = _problems(bad, ds)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert f"episode {arrs[0].name}: unreadable" in text and "gzip stream" in text
    assert f"episode {arrs[1].name}: unreadable" in text and "Blosc header declares" in text
    assert peak < 4 << 20, f"peak {peak / 2**20:.1f} MiB while refusing bombs"


def test_decode_chunk_bounds_every_codec():
    import numcodecs.blosc
    import numcodecs.zstd

    data = np.arange(1000, dtype="<f4").tobytes()
    blosc = numcodecs.blosc.compress(data, b"zstd", 3, 1, 4)
    assert decode_chunk(blosc, ["blosc"], len(data), "x") == data
    assert decode_chunk(numcodecs.zstd.compress(data, 3), ["zstd"], len(data), "x") == data
    assert decode_chunk(gzip.compress(data), ["gzip"], len(data), "x") == data
    for codec, blob in (("blosc", blosc), ("zstd", numcodecs.zstd.compress(data, 3)),
                        ("gzip", gzip.compress(data))):
        with pytest.raises(StoreError):  # a chunk of another size is refused, not padded
            decode_chunk(blob, [codec], len(data) + 4, "x")
    import zstandard  # a frame without a content size: its size is unknown beforehand

    with pytest.raises(StoreError, match="no content size"):
        decode_chunk(zstandard.ZstdCompressor(write_content_size=False).compress(data),
                     ["zstd"], len(data), "x")


def test_declared_samples_are_not_trusted(ds, good, tmp_path):  # noqa: F811
    """S comes from the split (or the scorer), never from the file: a file declaring
    100000 samples without chunks asks for nothing."""
    out = tmp_path / "huge.zarr"
    shutil.copytree(good, out)
    g = zarr.open_group(str(out), mode="r+")
    g.attrs["samples"] = 100000
    for arr in _arrays(out):
        meta = _meta(arr)
        meta["shape"][0] = meta["chunk_grid"]["configuration"]["chunk_shape"][0] = 100000
        _set_meta(arr, meta)
        shutil.rmtree(arr / "c")
    tracemalloc.start()
    try:
        text = _problems(out, ds, samples=2)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "samples is 100000; the benchmark pins 2 samples per scene" in text
    assert "shape (100000," in text
    assert peak < 16 << 20
    # a consistent file with another S than the pinned one is refused too
    three = tmp_path / "three.zarr"
    write_model_predictions(get_model("static"), ds, three, split="all", samples=3,
                            num_points=NPTS, progress=False)
    assert "samples is 3; the benchmark pins 2" in _problems(three, ds, samples=2)
    _score(three, ds, samples=3)


def test_missing_chunk_is_an_error_not_zeros(ds, good, tmp_path):  # noqa: F811
    """One chunk per frame, the last frame's deleted: it once scored as zeros."""
    out = tmp_path / "per-frame.zarr"
    src = zarr.open_group(str(good), mode="r")
    with PredictionsWriter(out, CARD, samples=2, num_points=NPTS, split="all") as w:
        for eid in src.attrs["episode_ids"]:
            w.add(eid, src["tracks"][eid][...])
    g = zarr.open_group(str(out), mode="r+")
    arr = _arrays(out)[0]
    data = g["tracks"][arr.name][...]
    del g["tracks"][arr.name]
    a = g["tracks"].create_array(arr.name, shape=data.shape, dtype="float32",
                                 chunks=(2, 1, data.shape[2], 3))
    a[...] = data
    _score(out, ds, samples=2)  # valid as written
    last = data.shape[1] - 1
    (arr / "c" / "0" / str(last) / "0" / "0").unlink()
    assert f"c/0/{last}/0/0: missing" in _problems(out, ds, samples=2)


def test_tiny_chunk_grids_are_refused_before_reading(ds, bad):  # noqa: F811
    arr = _arrays(bad)[0]
    meta = _meta(arr)
    meta["chunk_grid"]["configuration"]["chunk_shape"] = [1, 1, 1, 1]
    _set_meta(arr, meta)
    text = _problems(bad, ds)
    assert f"episode {arr.name}:" in text and "chunks, at most 64 accepted" in text


def test_oversized_chunk_and_files_are_bounded_by_the_split(ds, bad):  # noqa: F811
    arr = _arrays(bad)[0]
    (arr / "c" / "0" / "0" / "0" / "1").write_bytes(bytes(4 << 20))  # junk beside the chunk
    assert "oversized" in _problems(bad, ds)


def test_card_given_as_a_string_is_named(ds, tmp_path):  # noqa: F811
    with pytest.raises(ValueError, match="card: must be a JSON object with the fields name, "
                       "parameters, training_data, code; got str 'team-x'"):
        PredictionsWriter(tmp_path / "p.zarr", "team-x", samples=2, num_points=8)
    with pytest.raises(ValueError, match="card: must be a JSON object"):
        write_model_predictions(get_model("static"), ds, tmp_path / "q.zarr", split="all",
                                samples=2, num_points=NPTS, card="team-x", progress=False)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("text", ["[" * 20_000 + "]" * 20_000,
                                  '{"zarr_format": 3, "shape": ' + "9" * 5000 + "}"])
def test_hostile_json_is_a_problem_not_a_crash(ds, bad, text):  # noqa: F811
    """JSON nested past the parser's stack, or an integer past Python's digit limit,
    once escaped the checks as RecursionError / ValueError."""
    arr = _arrays(bad)[0]
    (arr / "zarr.json").write_text(text)
    found = _problems(bad, ds)
    assert f"episode {arr.name}:" in found
    assert "nested too deeply" in found or "out of range" in found
