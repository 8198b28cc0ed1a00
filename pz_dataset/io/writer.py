"""Crash-safe, resumable, reproducible writer of zarr v3 shards and the dataset manifest."""

from __future__ import annotations

import logging
import os
import re
import time
from collections.abc import Mapping
from typing import Any

import fsspec
import numpy as np
import zarr
from zarr.core.sync import sync

from pz_dataset.episode import Episode
from pz_dataset.errors import ChecksumMismatchError
from pz_dataset.io import fastwrite
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.folder import (
    DatasetFolder,
    RecoveryReport,
    Rejections,
    open_folder,
    refuse_links,
)
from pz_dataset.io.layout import (
    EPISODES_GROUP,
    SHARD_SUFFIX,
    SHARDS_DIR,
    Location,
    episode_path,
    shard_name,
    tmp_shard_name,
)
from pz_dataset.io.manifest import DIMENSIONS, ManifestEntry
from pz_dataset.io.metadata import DatasetInfo
from pz_dataset.io.recovery import SHARD_ATTR
from pz_dataset.io.zarr_store import checksum_codec, compressor_for, store_for
from pz_dataset.schema import EPISODE_FIELDS, FIELDS, FORMAT_VERSION

log = logging.getLogger(__name__)


class DatasetWriter:
    """Append episodes to a dataset folder, many episodes per zarr shard.

    Guarantees:

    - a shard becomes visible only complete: it is written under a ``.tmp-``
      name and renamed when it holds ``episodes_per_shard`` episodes (or
      ``max_shard_bytes``), or when the writer closes;
    - ``manifest.jsonl`` and ``info.json`` are replaced whole after each shard,
      then ``stats.json`` and the ``README.md`` card: each episode's statistics
      are computed once, while it is in memory, kept in its shard's attributes
      and added to the totals (:mod:`pz_dataset.io.stats`), so no array is
      read back;
    - the same episodes give the same dataset: the manifest lists them in
      episode-id order, and ``info.json``, ``stats.json`` and the card depend on
      the listed episodes only (exact statistics, no times, no revision counters,
      rejections counted per episode and kept in the shards), whatever the number
      of worker processes, shards and interruptions; ``info.json``'s
      ``fingerprint`` (:func:`~pz_dataset.io.metadata.fingerprint`) names them;
    - opening a writer on an existing folder resumes it
      (:func:`~pz_dataset.io.folder.open_folder`, which takes the folder's lock
      and recovers what interrupted writers left; :attr:`recovery` reports it),
      and :meth:`has` reports the committed episode ids so callers skip them;
    - no link is followed (:class:`~pz_dataset.errors.UnsafeFolderError`).

    An episode's files are encoded and written directly by a few threads
    (:func:`write_episode_group`, :mod:`pz_dataset.io.fastwrite`): the same bytes as
    zarr-python's own path, and its manifest ``nbytes`` (what ``max_shard_bytes``
    adds up) is the size of the files written, counted as they are written. Its
    statistics and checksum are computed by the same threads meanwhile.

    Leaving the ``with`` block by an exception (Ctrl-C included) commits the
    episodes already written, then re-raises.

    Args:
        path: dataset folder, a local path or an fsspec URL.
        episodes_per_shard: episodes per shard before it is committed.
        max_shard_bytes: commit a shard early once it stores this many bytes.
        writer_tag: prefix of this writer's shard names.

    One writer at a time per folder: on a local file system a lock file
    (``.pz-writer.lock``, released when the process ends however it ends)
    makes a second writer, or ``pz repair`` during a run, fail at once.
    """

    def __init__(self, path: str | os.PathLike[str], *, episodes_per_shard: int = 64,
                 max_shard_bytes: int = 1 << 30, writer_tag: str = "w0"):
        if episodes_per_shard < 1:
            raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
        if not writer_tag or not all(c.isalnum() or c in "_" for c in writer_tag):
            raise ValueError(f"writer_tag {writer_tag!r} must be letters, digits or '_'")
        self.episodes_per_shard = episodes_per_shard
        self.max_shard_bytes = max_shard_bytes
        self.writer_tag = writer_tag
        self._folder: DatasetFolder = open_folder(path)
        self.loc = self._folder.loc
        self._shard_tmp: str | None = None
        self._shard_final: str | None = None
        self._shard_root: zarr.Group | None = None
        self._shard_entries: list[ManifestEntry] = []
        self._shard_stats: dict[str, dict[str, Any]] = {}
        self._shard_rejections: dict[str, Rejections] = {}
        self._shard_bytes = 0
        self._next_index = self._next_shard_index()
        self._closed = False

    # -- public API ---------------------------------------------------------------

    def has(self, episode_id: str) -> bool:
        """Whether the episode is committed or already written to the open shard."""
        return episode_id in self._folder.ids

    @property
    def num_committed(self) -> int:
        return len(self._folder.entries)

    @property
    def entries(self) -> list[ManifestEntry]:
        """Manifest entries committed so far (read-only view)."""
        return list(self._folder.entries)

    @property
    def info(self) -> DatasetInfo:
        return self._folder.info

    @property
    def recovery(self) -> RecoveryReport:
        """What opening the folder found and mended."""
        return self._folder.report

    def write(self, episode: Episode, *, checksum: str | None = None,
              verify: bool = False, rejections: Mapping[str, int] | None = None
              ) -> ManifestEntry:
        """Write one episode into the open shard; returns its manifest entry.

        Args:
            checksum: the content checksum the episode must have (a copy's
                source's); checked before anything is written.
            verify: read the written group back and compare its checksum
                before the episode is recorded (copies do).
            rejections: the quality-gate rejections (reason -> count) of the
                attempts that preceded this episode's accepted one; kept in the
                shard and summed into ``info.json``'s ``rejections``.

        Raises:
            ValueError: the episode id is already in the dataset.
            SchemaError: the episode does not match the schema.
            ChecksumMismatchError: the episode, or what was written of it, does
                not have the expected checksum; nothing of it stays.
        """
        if self._closed:
            raise RuntimeError("writer is closed")
        episode.check_structure()
        eid = episode.episode_id
        if eid in self._folder.ids:
            raise ValueError(f"episode {eid!r} is already in {self.loc.url}")
        if self._shard_root is None:
            self._open_shard()
        assert self._shard_root is not None and self._shard_final is not None
        dims = episode.dims
        sums = None
        if checksum is not None:
            actual = episode.checksum()
            if actual != checksum:
                raise ChecksumMismatchError(f"episode {eid}: content checksum "
                                            f"{actual[:19]}... is not the expected "
                                            f"{checksum[:19]}...; not written")
        else:  # computed by the writing threads while the chunks are encoded
            sums = fastwrite.submit(episode.checksum)
        stats_job = fastwrite.submit(feature_stats.episode_stats, episode)
        group_path = self.loc.join(SHARDS_DIR, self._shard_tmp, episode_path(eid))
        try:  # until the entry is recorded, an interruption removes the episode's group
            nbytes = self._write_group(episode, dims)
            if sums is not None:
                checksum = sums.result()
            assert checksum is not None
            if verify:
                self._verify_group(eid, dims, checksum)
            entry = manifest_entry(episode, dims, self._shard_final, checksum, nbytes)
            stats = stats_job.result()
            self._shard_entries.append(entry)
            self._shard_stats[eid] = stats
            if rejections:
                self._shard_rejections[eid] = _episode_rejections(episode, rejections)
        except BaseException:
            remove_partial_group(self.loc, group_path)
            raise
        self._folder.ids.add(eid)
        self._shard_bytes += entry.nbytes
        self._folder.note_config(episode.meta)
        if (len(self._shard_entries) >= self.episodes_per_shard
                or self._shard_bytes >= self.max_shard_bytes):
            self.commit()
        return entry

    def _verify_group(self, eid: str, dims: dict[str, int], checksum: str) -> None:
        """Read an episode just written to the open shard back; raise unless its
        checksum is ``checksum``."""
        from pz_dataset.io.reader import read_group_episode

        assert self._shard_tmp is not None
        back = read_group_episode(self.loc, self._shard_tmp, eid, dims).checksum()
        if back != checksum:
            raise ChecksumMismatchError(f"episode {eid}: read back from shard "
                                        f"{self._shard_final} with checksum {back[:19]}..., "
                                        f"written as {checksum[:19]}...; not committed")

    def commit(self) -> None:
        """Make the open shard and its episodes visible (no-op if none is open)."""
        if self._shard_root is None:
            return
        assert self._shard_tmp is not None and self._shard_final is not None
        if not self._shard_entries:  # nothing complete in it: drop it
            self.loc.fs.rm(self.loc.join(SHARDS_DIR, self._shard_tmp), recursive=True)
            self._next_index -= 1
            self._shard_root = None
            self._shard_tmp = self._shard_final = None
            self._shard_stats = {}
            self._shard_rejections = {}
            return
        self._shard_root.attrs[SHARD_ATTR] = shard_attributes(
            self._shard_final, self._shard_entries, self._shard_stats, self._shard_rejections)
        self.loc.rename_dir(self.loc.join(SHARDS_DIR, self._shard_tmp),
                            self.loc.join(SHARDS_DIR, self._shard_final))
        log.info("committed shard %s (%d episodes)", self._shard_final, len(self._shard_entries))
        self._folder.list_shard(self._shard_entries, self._shard_stats, self._shard_rejections)
        self._shard_root = None
        self._shard_tmp = self._shard_final = None
        self._shard_entries = []
        self._shard_stats = {}
        self._shard_rejections = {}
        self._shard_bytes = 0
        self._folder.write_manifest_and_info()

    def close(self) -> None:
        """Commit the open shard, refresh the manifest and info, release the lock."""
        if self._closed:
            return
        try:
            self.commit()
            self._folder.write_manifest_and_info()
        finally:
            self._closed = True
            self._folder.release()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------

    def _write_group(self, episode: Episode, dims: dict[str, int]) -> int:
        assert self._shard_root is not None
        return write_episode_group(self._shard_root, episode, dims)

    def adopt_shard(self, name: str) -> int:
        """List a complete shard that another process wrote into ``shards/`` (a
        :class:`ShardWriter` of a parallel worker); returns its episode count.

        Its entries are read from the shard itself. Raises
        :class:`DatasetFormatError` if it holds an episode already listed."""
        if self._closed:
            raise RuntimeError("writer is closed")
        n = self._folder.adopt_shard(name)
        log.info("adopted shard %s (%d episodes)", name, n)
        return n

    def _next_shard_index(self) -> int:
        pattern = re.compile(re.escape(self.writer_tag) + r"-(\d{6})" + re.escape(SHARD_SUFFIX))
        used = [int(m.group(1)) for n in self.loc.listdir(SHARDS_DIR)
                if (m := pattern.fullmatch(n))]
        return max(used, default=-1) + 1

    def _open_shard(self) -> None:
        self._shard_final = shard_name(self.writer_tag, self._next_index)
        self._shard_tmp = tmp_shard_name(self.writer_tag, self._next_index)
        self._next_index += 1
        store = store_for(self.loc, SHARDS_DIR, self._shard_tmp, read_only=False)
        self._shard_root = zarr.open_group(store, mode="w", zarr_format=3)


def shard_attributes(name: str, entries: list[ManifestEntry], stats: dict[str, Any],
                     rejections: dict[str, Rejections]) -> dict[str, Any]:
    """A shard's ``attrs["pz"]``: its entries, and each episode's statistics and
    rejections (docs/format.md, "Shards")."""
    return {"format_version": FORMAT_VERSION, "shard": name,
            "entries": [e.to_dict() for e in entries], "episode_stats": stats,
            "episode_rejections": rejections}


def _episode_rejections(episode: Episode, rejections: Mapping[str, int]) -> Rejections:
    """One episode's rejections as kept in its shard: generator -> reason -> count."""
    return {str(episode.meta["generator"]): {str(r): int(n) for r, n in
                                              sorted(rejections.items()) if n}}


def manifest_entry(episode: Episode, dims: dict[str, int], shard: str, checksum: str,
                   nbytes: int) -> ManifestEntry:
    """The manifest entry of an episode stored in ``shard``."""
    meta = episode.meta
    return ManifestEntry(episode_id=episode.episode_id, shard=shard, category=meta["category"],
                         subtype=meta["subtype"], split=meta["split"], seed=int(meta["seed"]),
                         **{k: int(dims[k]) for k in DIMENSIONS}, nbytes=int(nbytes),
                         checksum=checksum)


class ShardWriter:
    """One shard written by a worker process for a :class:`DatasetWriter` elsewhere.

    For parallel generation: it takes no lock and touches neither the manifest
    nor the info file. Episodes go into a ``.tmp-`` shard; :meth:`commit`
    renames it into ``shards/`` (``<tag>-000000.zarr``) and the process that
    holds the dataset's writer lists it with :meth:`DatasetWriter.adopt_shard`.
    A shard never committed is deleted by the next writer that opens the folder,
    and its episodes are made again.

    Args:
        path: the dataset folder (path or fsspec URL).
        tag: a name unique to this shard: letters, digits and '_'.
    """

    def __init__(self, path: str | os.PathLike[str], tag: str):
        if not tag or not all(c.isalnum() or c == "_" for c in tag):
            raise ValueError(f"shard tag {tag!r} must be letters, digits or '_'")
        self.loc = Location(path)
        self.name = shard_name(tag, 0)
        self._tmp = tmp_shard_name(tag, 0)
        refuse_links(self.loc, SHARDS_DIR)
        self.loc.fs.makedirs(self.loc.join(SHARDS_DIR), exist_ok=True)
        store = store_for(self.loc, SHARDS_DIR, self._tmp, read_only=False)
        self._root = zarr.open_group(store, mode="w", zarr_format=3)
        self.entries: list[ManifestEntry] = []
        self._stats: dict[str, dict[str, Any]] = {}
        self._rejections: dict[str, Rejections] = {}

    def write(self, episode: Episode, *, rejections: Mapping[str, int] | None = None
              ) -> ManifestEntry:
        """Write one episode into the shard; returns its manifest entry
        (``rejections``: as :meth:`DatasetWriter.write`'s)."""
        episode.check_structure()
        dims = episode.dims
        sums = fastwrite.submit(episode.checksum)  # while the chunks are encoded
        stats_job = fastwrite.submit(feature_stats.episode_stats, episode)
        group_path = self.loc.join(SHARDS_DIR, self._tmp, episode_path(episode.episode_id))
        try:  # an interrupted episode leaves no group for commit() to keep
            nbytes = write_episode_group(self._root, episode, dims)
            entry = manifest_entry(episode, dims, self.name, sums.result(), nbytes)
            self._stats[episode.episode_id] = stats_job.result()
            if rejections:
                self._rejections[episode.episode_id] = _episode_rejections(episode, rejections)
        except BaseException:
            remove_partial_group(self.loc, group_path)
            raise
        self.entries.append(entry)
        return entry

    def commit(self) -> str | None:
        """Rename the shard into place; returns its name (None, and nothing left
        behind, when it holds no episode)."""
        if not self.entries:
            self.abort()
            return None
        self._root.attrs[SHARD_ATTR] = shard_attributes(self.name, self.entries, self._stats,
                                                        self._rejections)
        self.loc.rename_dir(self.loc.join(SHARDS_DIR, self._tmp),
                            self.loc.join(SHARDS_DIR, self.name))
        return self.name

    def abort(self) -> None:
        """Delete the uncommitted shard."""
        path = self.loc.join(SHARDS_DIR, self._tmp)
        if self.loc.fs.exists(path):
            self.loc.fs.rm(path, recursive=True)


def remove_partial_group(loc: Location, group_path: str, *, settle_s: float = 0.05,
                         quiet_checks: int = 3, max_checks: int = 100) -> None:
    """Delete the group of an episode whose write failed, and keep deleting it until it
    stays gone for ``quiet_checks`` checks ``settle_s`` apart.

    An episode's files are written concurrently. The direct writer
    (:mod:`pz_dataset.io.fastwrite`) waits for all of them before it raises, but
    zarr-python's path (:func:`write_episode_group_serial`) raises while its other
    chunk writes may still be running, and a late one recreates its folder after a
    single delete (a shard then holds an unlisted episode group); so does a file
    system that finishes a write late. Only the failure path pays the wait (about
    0.15 s)."""
    quiet = 0
    for _ in range(max_checks):
        try:
            if loc.fs.exists(group_path):
                loc.fs.rm(group_path, recursive=True)
                quiet = 0
            else:
                quiet += 1
        except FileNotFoundError:  # a late write's temporary file vanished under rm
            quiet = 0
        if quiet >= quiet_checks:
            return
        time.sleep(settle_s)
    log.warning("the failed episode's group %s kept reappearing; validate will name it",
                group_path)


def field_array_kwargs(name: str, shape: tuple[int, ...], chunks: tuple[int, ...]
                       ) -> dict[str, Any]:
    """``zarr.create_array``'s arguments for field ``name`` of an episode
    (docs/format.md, "Arrays")."""
    spec = FIELDS[name]
    return dict(
        name=name, shape=shape, dtype=spec.np_dtype, chunks=chunks,
        # the crc32c codec appends a checksum to every chunk; readers verify it
        compressors=[compressor_for(spec.codec, spec.np_dtype.itemsize), checksum_codec()],
        fill_value=np.zeros((), dtype=spec.np_dtype).item(),
        attributes={"unit": spec.unit, "frame": spec.frame},
        # every chunk is written, so a missing chunk file means damage
        config={"write_empty_chunks": True},
    )


def write_episode_group(root: zarr.Group, episode: Episode, dims: dict[str, int]) -> int:
    """Write one episode's arrays and meta as ``episodes/<id>`` of a shard group;
    returns the bytes stored under it (its manifest entry's ``nbytes``).

    The files are written directly (:func:`pz_dataset.io.fastwrite.write_group`):
    the same bytes as :func:`write_episode_group_serial` writes through zarr-python,
    in a fraction of its time."""
    fastwrite.ensure_group(root, EPISODES_GROUP)
    arrays = {spec.name: getattr(episode, spec.name) for spec in EPISODE_FIELDS}
    chunks = {spec.name: spec.resolve_chunks(dims) for spec in EPISODE_FIELDS}
    return fastwrite.write_group(root, episode_path(episode.episode_id), {"meta": episode.meta},
                                 arrays, chunks, field_array_kwargs)


def write_episode_group_serial(root: zarr.Group, episode: Episode, dims: dict[str, int]
                               ) -> int:
    """:func:`write_episode_group` through zarr-python's synchronous API, one call
    after another, and the group's size from the files (the writer's path until
    2026-12-24): the reference that the direct path is tested against
    (tests/pz_dataset/test_writer_bytes.py) and timed against (tools/perf/writer.py)."""
    group = root.require_group(EPISODES_GROUP).create_group(episode.episode_id)
    for spec in EPISODE_FIELDS:
        data = getattr(episode, spec.name)
        arr = group.create_array(**field_array_kwargs(spec.name, data.shape,
                                                      spec.resolve_chunks(dims)))
        if data.size:
            arr[...] = data
    group.attrs["meta"] = episode.meta
    path = episode_path(episode.episode_id)
    if isinstance(root.store, zarr.storage.LocalStore):
        return int(fsspec.filesystem("file").du(os.path.join(str(root.store.root), path)))
    return int(sync(root.store.getsize_prefix(path)))
