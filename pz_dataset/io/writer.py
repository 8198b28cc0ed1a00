"""Crash-safe, resumable, reproducible writer of zarr v3 shards and the dataset manifest."""

from __future__ import annotations

import errno
import logging
import os
import re
import stat
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import zarr

from pz_dataset.episode import Episode
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.card import card_fingerprint, render_card
from pz_dataset.io.errors import DatasetFormatError as _FormatError
from pz_dataset.io.layout import (
    CARD_FILE,
    EPISODES_GROUP,
    INFO_FILE,
    MANIFEST_FILE,
    SHARD_SUFFIX,
    SHARDS_DIR,
    STATS_FILE,
    TMP_PREFIX,
    Location,
    episode_path,
    shard_name,
    tmp_shard_name,
)
from pz_dataset.io.manifest import DIMENSIONS, ManifestEntry
from pz_dataset.io.metadata import (
    DatasetFormatError,
    DatasetInfo,
    FormatVersionError,
    creation_facts,
    fingerprint,
    manifest_text,
    read_info,
    read_manifest,
    summarize,
)
from pz_dataset.io.recovery import (
    SHARD_ATTR,
    config_record,
    episode_meta,
    generator_configs,
    remove_orphan_groups,
    shard_entries,
    shard_pz_attributes,
    unique_entries,
)
from pz_dataset.io.zarr_store import checksum_codec, compressor_for, store_for
from pz_dataset.schema import EPISODE_FIELDS, FORMAT_VERSION

log = logging.getLogger(__name__)


class ChecksumMismatchError(RuntimeError):
    """An episode's content is not the content its checksum says (nothing was committed)."""


class UnsafeFolderError(DatasetFormatError):
    """A dataset folder holds a symbolic link (or a special file) where a writer would
    follow it: the lock file, ``shards/``, a shard or an episode group."""


#: generator -> quality-gate reason -> count (``info.json``'s ``rejections``)
Rejections = dict[str, dict[str, int]]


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
    - no link is followed: the lock file, ``shards/`` and the shards and episode
      groups a writer would enter or delete must not be symbolic links
      (:class:`UnsafeFolderError`); a ``.tmp-`` entry that is a link is removed
      itself, never its target;
    - opening a writer on an existing folder resumes it: complete shards that
      a killed writer renamed but did not list are adopted, abandoned ``.tmp-``
      shards are deleted, an ``info.json`` older than the manifest is rebuilt
      from it (its ``generator_configs`` from the listed episodes' meta), a
      ``stats.json`` that disagrees with the manifest is recomputed from the
      shards' per-episode statistics, and :meth:`has` reports the committed
      episode ids so callers skip them.

    Leaving the ``with`` block by an exception (Ctrl-C included) commits the
    episodes already written, then re-raises.

    Args:
        path: dataset folder, a local path or an fsspec URL.
        episodes_per_shard: episodes per shard before it is committed.
        max_shard_bytes: commit a shard early once it stores this many bytes.
        writer_tag: prefix of this writer's shard names.
        repair: also mend what ``pz repair`` mends: an unreadable or missing
            ``info.json`` (rebuilt from the manifest and the shards), repeated
            manifest lines, unlisted episode groups inside listed shards, and
            any generator config missing from ``info.json``, and ``stats.json``
            and ``README.md`` (always recomputed from the shards);
            :attr:`repairs` counts what was done.

    One writer at a time per folder: on a local file system a lock file
    (``.pz-writer.lock``, released when the process ends however it ends)
    makes a second writer, or ``pz repair`` during a run, fail at once.
    """

    def __init__(self, path: str | os.PathLike[str], *, episodes_per_shard: int = 64,
                 max_shard_bytes: int = 1 << 30, writer_tag: str = "w0",
                 repair: bool = False):
        if episodes_per_shard < 1:
            raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
        if not writer_tag or not all(c.isalnum() or c in "_" for c in writer_tag):
            raise ValueError(f"writer_tag {writer_tag!r} must be letters, digits or '_'")
        self.loc = Location(path)
        self.episodes_per_shard = episodes_per_shard
        self.max_shard_bytes = max_shard_bytes
        self.writer_tag = writer_tag
        _refuse_links(self.loc, SHARDS_DIR, LOCK_FILE)
        self.loc.fs.makedirs(self.loc.join(SHARDS_DIR), exist_ok=True)
        self._lock = _acquire_lock(self.loc)
        #: what opening the folder mended, by kind (``repair=True``)
        self.repairs: dict[str, int] = {}
        #: exact totals of the listed episodes' statistics (stats.json), built from
        #: the shards when first needed (:meth:`_ensure_totals`)
        self._totals: feature_stats.Totals | None = None
        try:
            self._info = self._load_or_create_info(repair)
            header, entries = read_manifest(self.loc)
            revision = header.get("revision", 0)
            self._revision = revision if isinstance(revision, int) and revision >= 0 else 0
            if repair:
                entries, dropped = unique_entries(entries)
                self.repairs["duplicate manifest lines"] = dropped
            self._entries = sorted(entries, key=lambda e: e.episode_id)
            self._ids = {e.episode_id for e in self._entries}
            rewrite = self._recover(repair)
            derived_stale = self._derived_stale(repair)
            if rewrite or entries != self._entries:
                self._write_manifest_and_info()
            elif derived_stale:
                self._write_derived()
        except BaseException:
            if self._lock is not None:
                self._lock.close()
            raise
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
        return episode_id in self._ids

    @property
    def num_committed(self) -> int:
        return len(self._entries)

    @property
    def entries(self) -> list[ManifestEntry]:
        """Manifest entries committed so far (read-only view)."""
        return list(self._entries)

    @property
    def info(self) -> DatasetInfo:
        return self._info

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
        if eid in self._ids:
            raise ValueError(f"episode {eid!r} is already in {self.loc.url}")
        if self._shard_root is None:
            self._open_shard()
        assert self._shard_root is not None and self._shard_final is not None
        dims = episode.dims
        actual = episode.checksum()
        if checksum is not None and actual != checksum:
            raise ChecksumMismatchError(f"episode {eid}: content checksum {actual[:19]}... "
                                        f"is not the expected {checksum[:19]}...; not written")
        checksum = actual
        group_path = self.loc.join(SHARDS_DIR, self._shard_tmp, episode_path(eid))
        try:  # until the entry is recorded, an interruption removes the episode's group
            self._write_group(episode, dims)
            if verify:
                self._verify_group(eid, dims, checksum)
            entry = manifest_entry(episode, dims, self._shard_final, checksum,
                                   self.loc.du(SHARDS_DIR, self._shard_tmp, episode_path(eid)))
            stats = feature_stats.episode_stats(episode)
            self._shard_entries.append(entry)
            self._shard_stats[eid] = stats
            if rejections:
                self._shard_rejections[eid] = _episode_rejections(episode, rejections)
        except BaseException:
            remove_partial_group(self.loc, group_path)
            raise
        self._ids.add(eid)
        self._shard_bytes += entry.nbytes
        self._note_config(episode.meta)
        if (len(self._shard_entries) >= self.episodes_per_shard
                or self._shard_bytes >= self.max_shard_bytes):
            self.commit()
        return entry

    def _note_config(self, meta: dict[str, Any]) -> None:
        key, record = config_record(meta)
        self._info.generator_configs.setdefault(key, record)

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
        totals = self._ensure_totals()  # of the episodes listed before this shard
        self._entries.extend(self._shard_entries)
        for e in self._shard_entries:
            totals.add(self._shard_stats[e.episode_id], f"episode {e.episode_id}")
            _add_rejections(self._info.rejections, self._shard_rejections.get(e.episode_id, {}))
        self._shard_root = None
        self._shard_tmp = self._shard_final = None
        self._shard_entries = []
        self._shard_stats = {}
        self._shard_rejections = {}
        self._shard_bytes = 0
        self._write_manifest_and_info()

    def close(self) -> None:
        """Commit the open shard, refresh the manifest and info, release the lock."""
        if self._closed:
            return
        try:
            self.commit()
            self._write_manifest_and_info()
        finally:
            self._closed = True
            if self._lock is not None:
                self._lock.close()  # closing the file releases the flock

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------

    def _write_group(self, episode: Episode, dims: dict[str, int]) -> None:
        assert self._shard_root is not None
        write_episode_group(self._shard_root, episode, dims)

    def adopt_shard(self, name: str) -> int:
        """List a complete shard that another process wrote into ``shards/`` (a
        :class:`ShardWriter` of a parallel worker); returns its episode count.

        Its entries are read from the shard itself. Raises
        :class:`DatasetFormatError` if it holds an episode already listed."""
        if self._closed:
            raise RuntimeError("writer is closed")
        entries = self._shard_entries_on_disk(name)
        dup = [e.episode_id for e in entries if e.episode_id in self._ids]
        if dup:
            raise DatasetFormatError(f"{self.loc.url}/{SHARDS_DIR}/{name}: holds episodes "
                                     f"already listed ({dup[0]}, ...)")
        totals = self._ensure_totals()
        self._entries.extend(entries)
        self._ids.update(e.episode_id for e in entries)
        self._note_adopted_configs(name, entries)
        self._add_shard(name, entries, totals, self._info.rejections)
        self._write_manifest_and_info()
        log.info("adopted shard %s (%d episodes)", name, len(entries))
        return len(entries)

    def _load_or_create_info(self, repair: bool) -> DatasetInfo:
        if self.loc.exists(INFO_FILE):
            try:
                info = read_info(self.loc)
            except DatasetFormatError as exc:
                if not repair:
                    raise
                log.warning("%s; rebuilding it from the manifest and the shards", exc)
                self.repairs["info.json rebuilt"] = 1
                # its fingerprint matches no manifest: rebuilt in _recover
                info = DatasetInfo(created={**creation_facts(), "rebuilt_by_repair": True})
                self.loc.write_text_atomic(info.to_json(), INFO_FILE)
                return info
            if _minor(info.format_version) > _minor(FORMAT_VERSION):
                raise FormatVersionError(
                    f"{self.loc.url}: dataset has format version {info.format_version}, newer "
                    f"than the {FORMAT_VERSION} this writer writes; upgrade the toolkit to "
                    "add episodes to it")
            return info
        if self.loc.exists(MANIFEST_FILE) and not repair:
            raise DatasetFormatError(f"{self.loc.url}: has {MANIFEST_FILE} but no {INFO_FILE}; "
                                     "pz repair rebuilds it")
        info = DatasetInfo(created=creation_facts())
        if self.loc.exists(MANIFEST_FILE):
            self.repairs["info.json rebuilt"] = 1
        else:
            info.fingerprint = fingerprint([])
        self.loc.write_text_atomic(info.to_json(), INFO_FILE)
        return info

    def _recover(self, repair: bool = False) -> bool:
        """Adopt complete but unlisted shards; delete what interrupted writers left;
        rebuild an info file older than the manifest. Returns whether the manifest
        and the info file must be rewritten.

        Only a local file system renames a shard atomically, so only there can an
        unlisted shard be trusted whole; elsewhere (object stores copy file by
        file) an unlisted shard is deleted and its episodes are made again.
        """
        for name in self.loc.listdir():
            if name.startswith(TMP_PREFIX):  # half-written manifest or info file
                self.loc.remove(name)
        listed = {e.shard for e in self._entries}
        adopted = 0
        for name in self.loc.listdir(SHARDS_DIR):
            path = self.loc.join(SHARDS_DIR, name)
            if name.startswith(TMP_PREFIX):
                log.warning("removing unfinished shard %s%s", path,
                            " (a symbolic link: only the link)" if self.loc.is_link(
                                SHARDS_DIR, name) else "")
                self.loc.remove(SHARDS_DIR, name)
            elif name.endswith(SHARD_SUFFIX) and name not in listed and self.loc.is_link(
                    SHARDS_DIR, name):
                log.warning("ignoring unlisted shard %s: a symbolic link (links in a dataset "
                            "are not followed; pz validate names it)", path)
            elif name.endswith(SHARD_SUFFIX) and name not in listed and not self.loc.is_local:
                log.warning("removing unlisted shard %s (not renamed atomically here)", path)
                self.loc.fs.rm(path, recursive=True)
            elif name.endswith(SHARD_SUFFIX) and name not in listed:
                entries = self._shard_entries_on_disk(name)
                new = [e for e in entries if e.episode_id not in self._ids]
                if not new and self._all_listed_same(entries):
                    # a retried parallel task's first copy: the same episodes, listed
                    log.warning("removing unlisted shard %s: its %d episodes are listed in "
                                "other shards with the same checksums", path, len(entries))
                    self.loc.remove(SHARDS_DIR, name)
                    continue
                if len(new) != len(entries):
                    raise DatasetFormatError(
                        f"{path}: holds episodes already listed in another shard")
                self._entries.extend(new)  # their statistics: the rebuild below
                self._entries.sort(key=lambda e: e.episode_id)
                self._ids.update(e.episode_id for e in new)
                self._note_adopted_configs(name, new)
                adopted += len(new)
                log.warning("adopted shard %s (%d episodes) missing from the manifest",
                            name, len(new))
        stale = not self._info_current()
        if stale or repair or adopted:
            self._ensure_totals(rebuild=True)  # rejections too, from the shards (read once)
            # a writer stopped between the manifest and the info file (or the info
            # file was rebuilt): the configs of the episodes listed since are missing
            known = self._info.generator_configs
            found = generator_configs(self.loc, self._entries)
            missing = [k for k in found if k not in known]
            if missing:
                log.warning("%s: %d generator configs of listed episodes were missing from "
                            "%s; restored from the episodes' meta", self.loc.url,
                            len(missing), INFO_FILE)
                self.repairs["generator configs restored"] = len(missing)
            for k in missing:
                known[k] = found[k]
        if repair:
            self.repairs["unlisted episode groups removed"] = remove_orphan_groups(
                self.loc, sorted({e.shard for e in self._entries}))
            self.repairs["shards adopted"] = adopted
        return bool(adopted or stale or (repair and any(self.repairs.values())))

    def _info_current(self) -> bool:
        """Whether ``info.json`` describes the manifest as it is (its fingerprint)."""
        if not self._entries and not self._info.fingerprint:
            return True
        return self._info.fingerprint == fingerprint(self._entries)

    def _derived_stale(self, repair: bool) -> bool:
        """Whether stats.json or the card must be rewritten: stats.json is trusted
        when it agrees with the manifest (the size features and counts; see
        :func:`pz_dataset.io.stats.check_against_entries`), the card when it names
        the manifest's fingerprint; with ``repair`` both are always rewritten from
        the shards, whatever the files hold."""
        problem = None
        if self.loc.exists(STATS_FILE):
            try:
                loaded = feature_stats.from_json(self.loc.read_bytes(STATS_FILE),
                                                 f"{self.loc.url}/{STATS_FILE}")
                found = feature_stats.check_against_entries(loaded, self._entries)
                problem = found[0] if found else None
            except _FormatError as exc:
                problem = str(exc)
        elif self._entries:
            problem = "missing"
        try:
            card = card_fingerprint(self.loc.read_text(CARD_FILE)) \
                if self.loc.exists(CARD_FILE) else None
        except _FormatError:
            card = None
        card_stale = card != fingerprint(self._entries)
        if problem is not None:
            log.warning("%s/%s: %s; recomputing it from the shards", self.loc.url, STATS_FILE,
                        problem)
            self.repairs["stats.json rebuilt"] = 1
        if problem is not None or (repair and card_stale):
            self.repairs["README.md rewritten"] = 1
        return repair or problem is not None or card_stale

    def _ensure_totals(self, *, rebuild: bool = False) -> feature_stats.Totals:
        """The exact totals of the listed episodes' statistics, read from their shards
        once (and ``info.json``'s ``rejections`` recounted from the shards with them);
        ``rebuild`` reads them again."""
        if self._totals is not None and not rebuild:
            return self._totals
        totals = feature_stats.Totals()
        rejections: Rejections = {}
        by_shard: dict[str, list[ManifestEntry]] = {}
        for e in self._entries:
            by_shard.setdefault(e.shard, []).append(e)
        for name, listed in sorted(by_shard.items()):
            self._add_shard(name, listed, totals, rejections)
        if self._info.rejections and not rejections:
            log.warning("%s: info.json's rejection counts were summed over runs by an older "
                        "toolkit and cannot be recounted per episode; they are dropped",
                        self.loc.url)
        self._info.rejections = rejections
        self._totals = totals
        return totals

    def _add_shard(self, name: str, entries: list[ManifestEntry],
                   totals: feature_stats.Totals, rejections: Rejections) -> None:
        """Add the statistics and rejections of ``entries`` of shard ``name``: those the
        shard keeps, else the statistics computed from the episode's arrays (shards
        written before they were kept)."""
        from pz_dataset.io.reader import read_group_episode

        try:
            attrs = shard_pz_attributes(self.loc, name)
        except _FormatError as exc:  # validate names a damaged shard
            log.warning("%s", exc)
            attrs = {}
        kept = attrs.get("episode_stats") if isinstance(attrs.get("episode_stats"), dict) else {}
        rejected = attrs.get("episode_rejections")
        rejected = rejected if isinstance(rejected, dict) else {}
        for e in entries:
            where = f"{name}: episode {e.episode_id}"
            stats = kept.get(e.episode_id)
            if stats is None:
                try:
                    ep = read_group_episode(self.loc, name, e.episode_id, e.dims)
                    stats = feature_stats.episode_stats(ep)
                except Exception as exc:  # a damaged episode: validate names it
                    log.warning("cannot compute the statistics of episode %s: %s",
                                e.episode_id, exc)
                    continue
            try:
                totals.add(stats, where)
                _add_rejections(rejections, rejected.get(e.episode_id, {}), where)
            except _FormatError as exc:  # damaged attributes: validate names them
                log.warning("%s", exc)

    def _all_listed_same(self, entries: list[ManifestEntry]) -> bool:
        listed = {e.episode_id: e.checksum for e in self._entries}
        return all(listed.get(e.episode_id) == e.checksum for e in entries)

    def _note_adopted_configs(self, name: str, entries: list[ManifestEntry]) -> None:
        for e in entries:
            self._note_config(episode_meta(self.loc, e.shard, e.episode_id))

    def _shard_entries_on_disk(self, name: str) -> list[ManifestEntry]:
        return shard_entries(self.loc, name)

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

    def _write_manifest_and_info(self) -> None:
        self._revision += 1
        self._entries.sort(key=lambda e: e.episode_id)
        self.loc.write_text_atomic(manifest_text(self._revision, self._entries), MANIFEST_FILE)
        info = self._info
        info.format_version = FORMAT_VERSION  # new episodes are written in this version
        info.fingerprint = fingerprint(self._entries)
        info.counts, info.num_frames = summarize(self._entries)
        info.num_episodes = len(self._entries)
        self.loc.write_text_atomic(info.to_json(), INFO_FILE)
        self._write_derived()

    def _write_derived(self) -> None:
        """Replace ``stats.json`` and the ``README.md`` card (after the manifest and
        the info file, which they are derived from)."""
        stats = self._ensure_totals().moments()
        self.loc.write_text_atomic(feature_stats.to_json(stats), STATS_FILE)
        name = self.loc.root.rstrip("/").rsplit("/", 1)[-1] or "dataset"
        self.loc.write_text_atomic(
            render_card(self._info, self._entries, stats, name=name,
                        fingerprint=self._info.fingerprint or fingerprint(self._entries)),
            CARD_FILE)


LOCK_FILE = ".pz-writer.lock"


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


def _add_rejections(total: Rejections, more: Any, where: str = "rejections") -> None:
    """Add ``more`` (generator -> reason -> count, as read from a shard) to ``total``.

    Raises:
        DatasetFormatError: ``more`` is not of that shape (checked before adding).
    """
    if not isinstance(more, dict) or not all(
            isinstance(g, str) and isinstance(rs, dict) and all(
                isinstance(r, str) and isinstance(n, int) and not isinstance(n, bool)
                and 0 <= n < (1 << 62) for r, n in rs.items())
            for g, rs in more.items()):
        raise DatasetFormatError(f"{where}: episode_rejections must map generator -> reason "
                                 "-> count")
    for g, rs in more.items():
        counts = total.setdefault(g, {})
        for r, n in rs.items():
            counts[r] = counts.get(r, 0) + n


def _refuse_links(loc: Location, *names: str) -> None:
    """Raise :class:`UnsafeFolderError` if an entry of the dataset root a writer would
    open or enter is a symbolic link (local folders; object stores have none)."""
    for name in names:
        if loc.is_link(name):
            raise UnsafeFolderError(
                f"{loc.join(name)} is a symbolic link; a writer follows no link inside a "
                "dataset folder (remove the link, or give the real folder)")
    shards = loc.join(SHARDS_DIR)
    if loc.is_local and os.path.lexists(shards) and not os.path.isdir(shards):
        raise UnsafeFolderError(f"{shards} is not a folder")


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
        _refuse_links(self.loc, SHARDS_DIR)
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
        checksum = episode.checksum()
        group_path = self.loc.join(SHARDS_DIR, self._tmp, episode_path(episode.episode_id))
        try:  # an interrupted episode leaves no group for commit() to keep
            write_episode_group(self._root, episode, dims)
            entry = manifest_entry(episode, dims, self.name, checksum,
                                   self.loc.du(SHARDS_DIR, self._tmp,
                                               episode_path(episode.episode_id)))
            self._stats[episode.episode_id] = feature_stats.episode_stats(episode)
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

    zarr writes an array's chunks concurrently on its own event loop: when one chunk
    write fails, the error reaches the caller while the others may still be running,
    and a late one recreates its folder after a single delete (a shard then holds an
    unlisted episode group). Only the failure path pays the wait (about 0.15 s)."""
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


def write_episode_group(root: zarr.Group, episode: Episode, dims: dict[str, int]) -> None:
    """Write one episode's arrays and meta as ``episodes/<id>`` of a shard group."""
    group = root.require_group(EPISODES_GROUP).create_group(episode.episode_id)
    for spec in EPISODE_FIELDS:
        data = getattr(episode, spec.name)
        arr = group.create_array(
            spec.name, shape=data.shape, dtype=spec.np_dtype,
            chunks=spec.resolve_chunks(dims),
            # the crc32c codec appends a checksum to every chunk; readers verify it
            compressors=[compressor_for(spec.codec, spec.np_dtype.itemsize), checksum_codec()],
            fill_value=np.zeros((), dtype=spec.np_dtype).item(),
            attributes={"unit": spec.unit, "frame": spec.frame},
            # every chunk is written, so a missing chunk file means damage
            config={"write_empty_chunks": True},
        )
        if data.size:
            arr[...] = data
    group.attrs["meta"] = episode.meta


class WriterLockedError(RuntimeError):
    """Another writer holds the dataset folder."""


def _acquire_lock(loc: Location):
    """Exclusive advisory lock on a local dataset folder (released when the process dies).

    Object stores have no locks: there, one writer at a time is the user's job.
    """
    if not loc.is_local:
        return None
    import fcntl

    path = os.path.join(loc.root, LOCK_FILE)
    try:  # never through a link: O_NOFOLLOW, and it must be a regular file
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0),
                     0o644)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafeFolderError(f"{path} is a symbolic link; a writer follows no link "
                                    "inside a dataset folder (remove it)") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise UnsafeFolderError(f"{path} is not a regular file (remove it)")
    f = open(fd, "a+")  # noqa: SIM115 (held until close)
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise WriterLockedError(f"{loc.url} is being written by {holder}; one writer at a "
                                "time (wait for it, or stop it first)") from None
    f.seek(0)
    f.truncate()
    f.write(f"pid {os.getpid()}\n")
    f.flush()
    return f


def _minor(version: str) -> int:
    try:
        return int(str(version).split(".")[1])
    except (IndexError, ValueError):
        return 0
