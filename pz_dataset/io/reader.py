"""Reading a dataset folder: ``pz_dataset.open(path_or_url)``.

On-disk tree (see :mod:`pz_dataset.io.layout` and docs/format.md)::

    DATASET/
      info.json
      manifest.jsonl
      shards/<writer>-<index>.zarr/episodes/<episode_id>/<array>

Every array read is checked against the manifest: its dtype and shape must be
the schema's at the manifest's dimensions, every chunk file must be there (a
missing chunk is an error, never zeros) and each chunk's CRC-32C must match
(format 1.1; see :mod:`pz_dataset.io.fastread`). ``verify="full"`` also compares
each episode's content checksum with the manifest's when the episode is opened,
which reads all its arrays at once.
"""

from __future__ import annotations

import os
from typing import Literal

import numpy as np
import zarr

from pz_dataset.episode import Episode
from pz_dataset.errors import DatasetFormatError, ShardError
from pz_dataset.io.fastread import ChunkCache, Expect, check_array
from pz_dataset.io.layout import (
    CARD_FILE,
    EPISODES_GROUP,
    SHARDS_DIR,
    STATS_FILE,
    Location,
    episode_path,
)
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.mcap_episodes import McapDataset, is_mcap_folder
from pz_dataset.io.metadata import DatasetInfo, read_info, read_manifest
from pz_dataset.io.recovery import episode_meta, shard_entries
from pz_dataset.io.view import DatasetView
from pz_dataset.io.zarr_store import store_for
from pz_dataset.schema import FIELD_NAMES, FIELDS

__all__ = ["Dataset", "open_dataset", "read_field", "read_group_episode"]


class Dataset(DatasetView):
    """A read-only view of a zarr dataset folder (or a filtered part of it).

    Everything of :class:`~pz_dataset.io.view.DatasetView`, plus the zarr shards:
    :meth:`shard_group` and the direct chunk reads of the training loader
    (:meth:`chunk_cache`).

    Args:
        verify: ``"chunks"`` (default): every array read is checked against the
            manifest (dtype, shape, every chunk present, each chunk's CRC-32C);
            ``"full"``: also the episode's content checksum, reading all of its
            arrays when it is opened.
    """

    container = "zarr"

    def __init__(self, loc: Location, info: DatasetInfo, entries: list[ManifestEntry], *,
                 verify: Literal["chunks", "full"] = "chunks"):
        super().__init__(loc, info, entries, verify=verify)
        self._shards: dict[str, zarr.Group] = {}
        self._cache: ChunkCache | None = None
        self._checked_shards: set[str] = set()

    def _subset(self, entries: list[ManifestEntry]) -> Dataset:
        view = super()._subset(entries)
        view._shards = self._shards
        view._checked_shards = self._checked_shards
        return view

    @property
    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        """The folder's per-feature statistics, from ``stats.json`` (as LeRobot's
        ``meta.stats``): feature -> ``{"min", "max", "mean", "std", "count"}``
        float64 arrays (count: int64, shape (1,)); of the whole folder, also for a
        filtered view. See docs/format.md, "stats.json".

        Raises:
            DatasetFormatError: no ``stats.json`` (``pz repair`` writes it), or
                one that is not well formed.
        """
        from pz_dataset.io.stats import from_json

        where = f"{self.loc.url}/{STATS_FILE}"
        if not self.loc.exists(STATS_FILE):
            raise DatasetFormatError(f"{where}: missing; `pz repair` writes it")
        out = {}
        for name, m in from_json(self.loc.read_text(STATS_FILE), where).items():
            d = m.to_dict()
            out[name] = {k: np.asarray(v, dtype=np.int64 if k == "count" else np.float64)
                         for k, v in d.items()}
        return out

    @property
    def card(self) -> str:
        """The folder's ``README.md`` dataset card ("" if it has none)."""
        return self.loc.read_text(CARD_FILE) if self.loc.exists(CARD_FILE) else ""

    def chunk_cache(self) -> ChunkCache:
        """A direct chunk reader of this dataset that checks every array it opens
        against the manifest (dtype and shape at the episode's dimensions)."""
        entries = {e.episode_id: e for e in self.entries}

        def expect(path: str) -> Expect | None:
            parts = path.split("/")
            if len(parts) != 5 or parts[0] != SHARDS_DIR or parts[2] != EPISODES_GROUP:
                return None
            entry = entries.get(parts[3])
            spec = FIELDS.get(parts[4])
            if entry is None or spec is None:
                return None
            return spec.np_dtype, spec.resolve_shape(entry.dims)

        return ChunkCache(self.loc, expect=expect)

    def shard_group(self, shard: str) -> zarr.Group:
        """The zarr group of a shard (opened once, then cached)."""
        if shard not in self._shards:
            try:
                store = store_for(self.loc, SHARDS_DIR, shard, read_only=True)
                self._shards[shard] = zarr.open_group(store, mode="r", zarr_format=3)
            except Exception as exc:  # zarr raises many types for a broken store
                raise ShardError(shard, None, f"cannot open ({type(exc).__name__}: {exc})") from exc
        return self._shards[shard]

    def _episode(self, entry: ManifestEntry) -> Episode:
        shard, eid = entry.shard, entry.episode_id
        if self._cache is None:
            self._cache = ChunkCache(self.loc)
        try:
            if shard not in self._checked_shards:  # its own metadata, once per shard
                shard_entries(self.loc, shard)
                self._checked_shards.add(shard)
            meta = episode_meta(self.loc, shard, eid)
        except Exception as exc:  # noqa: BLE001 - missing group, damaged JSON
            raise ShardError(shard, eid, f"cannot open episode ({type(exc).__name__}: "
                             f"{exc})") from exc
        dims = entry.dims
        cache = self._cache

        def load(name: str) -> np.ndarray:
            return read_field(cache, shard, eid, name, dims)

        if self.verify == "full":
            ep = Episode(meta, {n: load(n) for n in FIELD_NAMES}, dims=dims)
            if ep.checksum() != entry.checksum:
                raise ShardError(shard, eid, "content checksum differs from the manifest's "
                                 "(damaged chunks or metadata; run pz validate)")
            return ep
        return Episode(meta, load=load, dims=dims)


def read_field(cache: ChunkCache, shard: str, eid: str, name: str,
               dims: dict[str, int]) -> np.ndarray:
    """One whole array of an episode, checked against the schema at ``dims``.

    Raises:
        ShardError: naming the shard, the episode and the array.
    """
    spec = FIELDS[name]
    path = f"{SHARDS_DIR}/{shard}/{episode_path(eid)}/{name}"
    try:
        reader = cache.array(path)
        check_array(path, reader.dtype, reader.shape, (spec.np_dtype, spec.resolve_shape(dims)))
        data = reader.read(())
    except Exception as exc:  # noqa: BLE001 - zarr and the codecs raise many types
        raise ShardError(shard, eid, f"array {name!r} unreadable "
                         f"({type(exc).__name__}: {exc})") from exc
    if data.dtype != spec.np_dtype:
        raise ShardError(shard, eid, f"array {name!r} has dtype {data.dtype}, "
                         f"expected {spec.dtype}")
    return data if data.flags.writeable else data.copy()


def read_group_episode(loc: Location, shard: str, eid: str, dims: dict[str, int]) -> Episode:
    """Every array and the meta of episode ``eid`` in the shard folder ``shard`` (any
    name under ``shards/``, an unfinished ``.tmp-`` one included), read at once."""
    cache = ChunkCache(loc)
    meta = episode_meta(loc, shard, eid)
    return Episode(meta, {n: read_field(cache, shard, eid, n, dims) for n in FIELD_NAMES},
                   dims=dims)


def open_dataset(path_or_url: str | os.PathLike[str], *,
                 category: str | list[str] | None = None,
                 subtype: str | list[str] | None = None,
                 split: str | list[str] | None = None,
                 verify: Literal["chunks", "full"] = "chunks") -> DatasetView:
    """Open a dataset folder (local path or fsspec URL such as ``memory://``, ``s3://``).

    A folder of MCAP episodes (no ``info.json``, ``*.mcap`` files) opens as a
    :class:`McapDataset` with the same interface.

    ``verify`` (see :class:`Dataset`): ``"chunks"``, the default, checks every
    array read against the manifest and every chunk's CRC-32C; ``"full"`` also
    each episode's content checksum, reading the whole episode when it is opened.

    Raises:
        FormatVersionError: the dataset has another format major version.
        DatasetFormatError: the folder has no valid info file or manifest.
    """
    loc = Location(path_or_url)
    ds: DatasetView
    if is_mcap_folder(loc):
        ds = McapDataset.open(loc, verify=verify)
    else:
        info = read_info(loc)
        _, entries = read_manifest(loc)
        ds = Dataset(loc, info, entries, verify=verify)
    if category is None and subtype is None and split is None:
        return ds
    return ds.filter(category=category, subtype=subtype, split=split)
