"""Reading a dataset folder: ``pz_dataset.open(path_or_url)``.

On-disk tree (see :mod:`pz_dataset.io.layout` and docs/format.md)::

    DATASET/
      info.json
      manifest.jsonl
      shards/<writer>-<index>.zarr/episodes/<episode_id>/<array>
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import numpy as np
import zarr

from pz_dataset.episode import Episode
from pz_dataset.io.layout import SHARDS_DIR, Location, episode_path
from pz_dataset.io.metadata import DatasetInfo, read_info, read_manifest
from pz_dataset.io.zarr_store import store_for
from pz_dataset.schema import FIELDS


class ShardError(RuntimeError):
    """A shard or one of its episodes cannot be read."""

    def __init__(self, shard: str, episode_id: str | None, reason: str):
        self.shard = shard
        self.episode_id = episode_id
        where = f"shard {shard}" + (f", episode {episode_id}" if episode_id else "")
        super().__init__(f"{where}: {reason}")


class Dataset:
    """A read-only view of a dataset folder (or a filtered part of it).

    ``len(ds)``, ``for ep in ds``, ``ds[i]`` and ``ds["episode-id"]`` give
    :class:`~pz_dataset.episode.Episode` objects whose arrays load on first use.
    :meth:`filter` narrows the view by category, subtype or split.
    """

    def __init__(self, loc: Location, info: DatasetInfo, entries: list[dict[str, Any]]):
        self.loc = loc
        self.info = info
        self.entries = entries
        self._by_id = {e["episode_id"]: i for i, e in enumerate(entries)}
        self._shards: dict[str, zarr.Group] = {}

    @property
    def url(self) -> str:
        return self.loc.url

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[Episode]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, key: int | str) -> Episode:
        if isinstance(key, str):
            if key not in self._by_id:
                raise KeyError(f"no episode {key!r} in {self.url}")
            index = self._by_id[key]
        else:
            index = int(key)
            if index < 0:
                index += len(self)
            if not 0 <= index < len(self):
                raise IndexError(f"episode index {key} out of range for {len(self)} episodes")
        return self._episode(self.entries[index])

    def __contains__(self, episode_id: object) -> bool:
        return episode_id in self._by_id

    @property
    def episode_ids(self) -> list[str]:
        return [e["episode_id"] for e in self.entries]

    def filter(self, *, category: str | list[str] | None = None,
               subtype: str | list[str] | None = None,
               split: str | list[str] | None = None) -> Dataset:
        """A view holding only the episodes that match every given filter."""
        keep = [e for e in self.entries if _match(e["category"], category)
                and _match(e["subtype"], subtype) and _match(e["split"], split)]
        view = type(self)(self.loc, self.info, keep)
        view._shards = self._shards
        return view

    def shard_group(self, shard: str) -> zarr.Group:
        """The zarr group of a shard (opened once, then cached)."""
        if shard not in self._shards:
            try:
                store = store_for(self.loc, SHARDS_DIR, shard, read_only=True)
                self._shards[shard] = zarr.open_group(store, mode="r", zarr_format=3)
            except Exception as exc:  # zarr raises many types for a broken store
                raise ShardError(shard, None, f"cannot open ({type(exc).__name__}: {exc})") from exc
        return self._shards[shard]

    def _episode(self, entry: dict[str, Any]) -> Episode:
        shard, eid = entry["shard"], entry["episode_id"]
        try:
            group = self.shard_group(shard)[episode_path(eid)]
            meta = dict(group.attrs["meta"])
        except ShardError as exc:
            raise ShardError(shard, eid, str(exc).split(": ", 1)[-1]) from exc
        except Exception as exc:
            reason = f"cannot open episode ({type(exc).__name__}: {exc})"
            raise ShardError(shard, eid, reason) from exc

        def load(name: str) -> np.ndarray:
            spec = FIELDS[name]
            try:
                data = group[name][...]
            except Exception as exc:
                raise ShardError(shard, eid, f"array {name!r} unreadable "
                                 f"({type(exc).__name__}: {exc})") from exc
            data = np.asarray(data)
            if data.dtype != spec.np_dtype:
                raise ShardError(shard, eid, f"array {name!r} has dtype {data.dtype}, "
                                 f"expected {spec.dtype}")
            return data

        dims = {k: int(entry[k]) for k in ("T", "H", "W", "N", "Na", "G")}
        return Episode(meta, load=load, dims=dims)


class McapDataset(Dataset):
    """A folder of MCAP episodes (``pz convert --to mcap``), read like a zarr dataset.

    Entries come from each file's ``pz.episode`` metadata record; ``shard`` is
    the file name. Arrays load on first use from the file's ``/pz/arrays/*``
    channels (:mod:`pz_dataset.io.mcap_episodes`). The zarr-only fast paths (the
    training loader's direct chunk reads) need a zarr dataset: convert back with
    ``pz convert DIR --to zarr``."""

    container = "mcap"

    def shard_group(self, shard: str) -> zarr.Group:
        raise ShardError(shard, None, "an MCAP dataset has no zarr shards; convert it with "
                         "pz convert DIR --to zarr --out DATASET")

    def _episode(self, entry: dict[str, Any]) -> Episode:
        from pz_dataset.io.mcap_episodes import read_episode_mcap

        return read_episode_mcap(self.loc, entry)


def open_dataset(path_or_url: str | os.PathLike[str], *,
                 category: str | list[str] | None = None,
                 subtype: str | list[str] | None = None,
                 split: str | list[str] | None = None) -> Dataset:
    """Open a dataset folder (local path or fsspec URL such as ``memory://``, ``s3://``).

    A folder of MCAP episodes (no ``info.json``, ``*.mcap`` files) opens as a
    :class:`McapDataset` with the same interface.

    Raises:
        FormatVersionError: the dataset has another format major version.
        DatasetFormatError: the folder has no valid info file or manifest.
    """
    loc = Location(path_or_url)
    if _is_mcap_folder(loc):
        from pz_dataset.io.mcap_episodes import mcap_entries, mcap_info

        entries = mcap_entries(loc)
        ds: Dataset = McapDataset(loc, mcap_info(entries), entries)
    else:
        info = read_info(loc)
        _, entries = read_manifest(loc)
        ds = Dataset(loc, info, entries)
    if category is None and subtype is None and split is None:
        return ds
    return ds.filter(category=category, subtype=subtype, split=split)


def _is_mcap_folder(loc: Location) -> bool:
    """No zarr info file, and MCAP files: a folder of MCAP episodes."""
    from pz_dataset.io.layout import INFO_FILE, TMP_PREFIX

    if loc.exists(INFO_FILE):
        return False
    return any(n.endswith(".mcap") and not n.startswith(TMP_PREFIX) for n in loc.listdir())


def _match(value: str, wanted: str | list[str] | None) -> bool:
    if wanted is None:
        return True
    return value == wanted if isinstance(wanted, str) else value in wanted
