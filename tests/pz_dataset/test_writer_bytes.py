"""The writer's direct chunk writes (pz_dataset/io/fastwrite.py) against zarr-python's own path.

The same episodes written once through ``write_episode_group_serial`` (every array
created and filled through zarr-python's synchronous API, the group's size from the
files, as the writer did until 2026-12-24) and once through the writer's direct path
must give the same dataset folder, file for file and byte for byte: chunks, every
``zarr.json``, the manifest (its ``nbytes`` included), ``info.json``, ``stats.json``
and the card; so the shards close at the same episodes under ``max_shard_bytes``.
"""

from __future__ import annotations

import json

import fsspec
import numpy as np
import pytest

import pz_dataset
from pz_dataset.episode import Episode
from pz_dataset.io import fastwrite
from pz_dataset.io import writer as writer_mod
from pz_dataset.io.layout import episode_path
from pz_dataset.schema import EPISODE_FIELDS, POINT_CHUNK
from tests.pz_dataset.faults import scenario


def _synthetic(meta: dict, episode_id: str, *, T: int, N: int, Na: int, G: int,
               seed: int) -> Episode:
    """An episode of random arrays at the given sizes (H x W = 20 x 30): edge chunks
    (N not a multiple of the point chunk), empty arrays (G = 0)."""
    rng = np.random.default_rng(seed)
    dims = {"T": T, "H": 20, "W": 30, "N": N, "Na": Na, "G": G}
    arrays = {}
    for spec in EPISODE_FIELDS:
        shape = spec.resolve_shape(dims)
        dtype = spec.np_dtype
        if dtype == np.bool_:
            arrays[spec.name] = rng.random(shape) < 0.7
        elif dtype.kind in "iu":
            arrays[spec.name] = rng.integers(0, 5, shape).astype(dtype)
        else:
            arrays[spec.name] = rng.normal(size=shape).astype(dtype)
    return Episode.from_arrays({**meta, "episode_id": episode_id}, **arrays)


@pytest.fixture(scope="module")
def episodes(dataset_dir) -> list[Episode]:
    """The test-scene episodes, in memory, and synthetic ones with edge chunks."""
    eps = list(pz_dataset.open(dataset_dir))
    for ep in eps:
        ep.arrays()
    meta = dict(eps[0].meta)
    return [*eps,
            _synthetic(meta, "synthetic-a", T=3, N=POINT_CHUNK + 477, Na=3, G=2, seed=1),
            _synthetic(meta, "synthetic-b", T=2, N=2 * POINT_CHUNK, Na=1, G=0, seed=2),
            _synthetic(meta, "synthetic-c", T=2, N=5, Na=1, G=1, seed=3)]


def _files(fs, root: str) -> dict[str, bytes]:
    return {p[len(root):]: fs.cat_file(p) for p in fs.find(root)}


def _write(monkeypatch, episodes, url: str, serial: bool, **writer_kwargs) -> None:
    with monkeypatch.context() as m:
        if serial:
            m.setattr(writer_mod, "write_episode_group", writer_mod.write_episode_group_serial)
        if writer_kwargs:
            with writer_mod.DatasetWriter(url, **writer_kwargs) as w:
                for ep in episodes:
                    w.write(ep)
        else:  # the dataset writer, two shards, then a task's shard adopted
            scenario(episodes, url)


@pytest.mark.parametrize("writer_kwargs", [{}, {"max_shard_bytes": 40_000}],
                         ids=["scenario", "max_shard_bytes"])
def test_same_bytes_as_zarr_on_a_local_disk(episodes, tmp_path, monkeypatch, writer_kwargs):
    a, b = tmp_path / "a" / "data", tmp_path / "b" / "data"  # same name: same card
    _write(monkeypatch, episodes, str(a), serial=True, **writer_kwargs)
    _write(monkeypatch, episodes, str(b), serial=False, **writer_kwargs)
    fs = fsspec.filesystem("file")
    want, got = _files(fs, str(a)), _files(fs, str(b))
    assert sorted(got) == sorted(want)
    assert [k for k in want if got[k] != want[k]] == []
    entries = [json.loads(line) for line in (b / "manifest.jsonl").read_text().splitlines()[1:]]
    assert len(entries) == len(episodes)
    if writer_kwargs:  # shards closed early by size, at the same episodes both ways
        assert len({e["shard"] for e in entries}) > 2
    for e in entries:  # nbytes: what the files under the episode's group hold
        assert e["nbytes"] == fs.du(str(b / "shards" / e["shard"] / episode_path(
            e["episode_id"])))
    # read back (every chunk's crc32c checked): the episodes written
    back = {ep.episode_id: ep.checksum() for ep in pz_dataset.open(b)}
    assert back == {ep.episode_id: ep.checksum() for ep in episodes}


def test_same_bytes_as_zarr_on_an_object_store(episodes, monkeypatch):
    fs = fsspec.filesystem("memory")
    roots = ["/pz-test/bytes-a/data", "/pz-test/bytes-b/data"]
    try:
        for root, serial in zip(roots, (True, False), strict=True):
            _write(monkeypatch, episodes[:4], f"memory://{root}", serial,
                   episodes_per_shard=3)
        want, got = _files(fs, roots[0]), _files(fs, roots[1])
        assert sorted(got) == sorted(want) and len(got) > 100
        assert [k for k in want if got[k] != want[k]] == []
        back = pz_dataset.open(f"memory://{roots[1]}")
        assert [ep.checksum() for ep in back] == [ep.checksum() for ep in episodes[:4]]
    finally:
        for root in roots:
            if fs.exists(root):
                fs.rm(root, recursive=True)


def test_a_failed_file_write_ends_the_other_writes_first(episodes, tmp_path, monkeypatch):
    """The first error is raised once every write of the episode has ended: no file
    appears after it, and the episode's group is gone."""
    real = fastwrite._put_local
    calls = {"n": 0}

    def put(path, data):
        calls["n"] += 1
        if calls["n"] == 8:
            raise OSError(28, "No space left on device (injected)", path)
        return real(path, data)

    out = tmp_path / "out"
    with writer_mod.DatasetWriter(out) as w:
        monkeypatch.setattr(fastwrite, "_put_local", put)
        with pytest.raises(OSError, match="No space left"):
            w.write(episodes[0])
        monkeypatch.undo()
        listing = sorted(p for p in out.rglob("*"))
        assert not [p for p in listing if episodes[0].episode_id in str(p)]
        w.write(episodes[1])
    assert pz_dataset.open(out).episode_ids == [episodes[1].episode_id]


def test_other_codec_chains_are_refused_by_name():
    meta = json.loads(fastwrite._layout("depth", (2, 4, 5), (1, 4, 5),
                                        writer_mod.field_array_kwargs).meta_bytes)
    meta["codecs"][1] = {"name": "gzip", "configuration": {"level": 1}}
    with pytest.raises(fastwrite.UnsupportedCodecs, match="gzip"):
        fastwrite._ArrayLayout(json.dumps(meta).encode(), "depth")
