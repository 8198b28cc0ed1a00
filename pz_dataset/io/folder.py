"""Opening a dataset folder for writing, and recovering what interrupted writers left.

:func:`open_folder` takes the folder's lock, loads ``info.json`` and the manifest,
recovers the folder (below) and brings ``info.json``, ``stats.json`` and the card
up to date with the manifest; it returns the :class:`DatasetFolder` a
:class:`~pz_dataset.io.writer.DatasetWriter` appends to, whose
:attr:`~DatasetFolder.report` (a frozen :class:`RecoveryReport`) says what was
done. :func:`repair_folder` (``pz repair``) runs the same recovery with the
:attr:`Recovery.REPAIR` policy, writes the files and releases the lock;
:func:`inspect_folder` reports what that would do and changes nothing.

Recovery, whatever the policy (a resuming writer):

- half-written ``.tmp-`` manifest or info files and unfinished ``.tmp-`` shards
  are deleted (a ``.tmp-`` entry that is a link: only the link);
- complete shards that a killed writer renamed but did not list are adopted
  (on a local file system; elsewhere they are deleted and made again), and a
  retried parallel task's second copy of listed episodes is deleted;
- an ``info.json`` older than the manifest is rebuilt from it (its
  ``generator_configs`` from the listed episodes' meta, its rejections from the
  shards), a ``stats.json`` that disagrees with the manifest is recomputed from
  the shards' per-episode statistics, and a card naming another fingerprint is
  rewritten.

:attr:`Recovery.REPAIR` also mends what no writer leaves: an unreadable or
missing ``info.json`` (rebuilt from the manifest and the shards), repeated
manifest lines, unlisted episode groups inside listed shards, any generator
config missing from ``info.json``; ``stats.json`` and ``README.md`` are always
recomputed from the shards.

No link is followed: the lock file, ``shards/``, ``index/`` and the shards and episode
groups a writer would enter or delete must not be symbolic links
(:class:`~pz_dataset.errors.UnsafeFolderError`).
"""

from __future__ import annotations

import enum
import errno
import logging
import os
import stat
from dataclasses import dataclass
from typing import IO, Any

from pz_dataset.errors import (
    DatasetFormatError,
    FormatVersionError,
    UnsafeFolderError,
    WriterLockedError,
)
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.card import card_fingerprint, index_files, index_problems, render_card
from pz_dataset.io.layout import (
    CARD_FILE,
    INDEX_DIR,
    INFO_FILE,
    LOCK_FILE,
    MANIFEST_FILE,
    SHARD_SUFFIX,
    SHARDS_DIR,
    STATS_FILE,
    TMP_PREFIX,
    Location,
)
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.metadata import (
    DatasetInfo,
    creation_facts,
    fingerprint,
    manifest_text,
    read_info,
    read_manifest,
    summarize,
)
from pz_dataset.io.recovery import (
    config_record,
    count_orphan_groups,
    episode_meta,
    generator_configs,
    remove_orphan_groups,
    shard_entries,
    shard_pz_attributes,
    unique_entries,
)
from pz_dataset.schema import FORMAT_VERSION

log = logging.getLogger(__name__)

#: generator -> quality-gate reason -> count (``info.json``'s ``rejections``)
Rejections = dict[str, dict[str, int]]


class Recovery(enum.Enum):
    """How much opening a folder mends (the module docstring lists each)."""

    RESUME = "resume"  # what interrupted writers leave: a writer opening the folder
    REPAIR = "repair"  # that, and damage no writer leaves: ``pz repair``
    INSPECT = "inspect"  # count what REPAIR would mend; write, delete and lock nothing


@dataclass(frozen=True)
class RecoveryReport:
    """What opening a dataset folder found and mended (counts of episodes, files,
    shards or groups; flags for whole files)."""

    #: episodes listed once the folder was recovered
    episodes: int
    #: ``.tmp-`` manifest or info files a writer stopped while replacing
    leftover_files_removed: int = 0
    #: ``.tmp-`` shards a writer never committed
    unfinished_shards_removed: int = 0
    #: complete shards that were missing from the manifest and are now listed
    shards_adopted: int = 0
    #: unlisted shards deleted: copies of listed episodes, or not renamed atomically
    unlisted_shards_removed: int = 0
    #: ``info.json`` unreadable or missing, rebuilt from the manifest and the shards
    info_rebuilt: bool = False
    #: ``info.json`` did not describe the manifest (its fingerprint) and was refreshed
    info_refreshed: bool = False
    #: repeated manifest lines dropped (:attr:`Recovery.REPAIR`)
    duplicate_manifest_lines: int = 0
    #: generator configs of listed episodes missing from ``info.json``, restored
    generator_configs_restored: int = 0
    #: unlisted episode groups in listed shards deleted (:attr:`Recovery.REPAIR`)
    unlisted_episode_groups_removed: int = 0
    #: ``stats.json`` disagreed with the manifest (or was missing) and was recomputed
    stats_rebuilt: bool = False
    #: ``README.md`` was rewritten because it was stale (or ``stats.json`` was)
    card_rewritten: bool = False

    def repaired(self) -> dict[str, int]:
        """What ``pz repair`` prints under ``"repaired"``: the mended kinds that are
        not zero, by their names in docs/cli.md."""
        kinds = {"info.json rebuilt": int(self.info_rebuilt),
                 "duplicate manifest lines": self.duplicate_manifest_lines,
                 "generator configs restored": self.generator_configs_restored,
                 "unlisted episode groups removed": self.unlisted_episode_groups_removed,
                 "shards adopted": self.shards_adopted,
                 "stats.json rebuilt": int(self.stats_rebuilt),
                 "README.md rewritten": int(self.card_rewritten)}
        return {k: n for k, n in kinds.items() if n}


class DatasetFolder:
    """A locked dataset folder: its info, its listed episodes and the totals of their
    statistics, and the files derived from them (made by :func:`open_folder`).

    :attr:`entries` stays in episode-id order after :meth:`write_manifest_and_info`;
    :attr:`ids` holds every listed id (a writer adds those of its open shard)."""

    def __init__(self, loc: Location, lock: IO[str] | None, info: DatasetInfo,
                 entries: list[ManifestEntry], revision: int):
        self.loc = loc
        self.info = info
        self.entries = sorted(entries, key=lambda e: e.episode_id)
        self.ids = {e.episode_id for e in self.entries}
        self.report = RecoveryReport(episodes=len(self.entries))
        self._lock = lock
        self._revision = revision
        #: exact totals of the listed episodes' statistics (stats.json), built from
        #: the shards when first needed (:meth:`totals`)
        self._totals: feature_stats.Totals | None = None

    def release(self) -> None:
        """Release the lock (closing the file releases the flock)."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    # -- listing episodes ---------------------------------------------------------

    def note_config(self, meta: dict[str, Any]) -> None:
        """Record the generator config of an episode's meta in ``info.json``'s."""
        key, record = config_record(meta)
        self.info.generator_configs.setdefault(key, record)

    def list_shard(self, entries: list[ManifestEntry], stats: dict[str, dict[str, Any]],
                   rejections: dict[str, Rejections]) -> None:
        """List the episodes of a shard just committed, with the statistics and the
        rejections kept in memory while they were written (the files are rewritten
        by :meth:`write_manifest_and_info`)."""
        totals = self.totals()  # of the episodes listed before this shard
        self.entries.extend(entries)
        for e in entries:
            totals.add(stats[e.episode_id], f"episode {e.episode_id}")
            add_rejections(self.info.rejections, rejections.get(e.episode_id, {}))

    def adopt_shard(self, name: str) -> int:
        """List a complete shard that another process wrote into ``shards/``; returns
        its episode count (its entries, statistics and rejections read from it).

        Raises:
            DatasetFormatError: it holds an episode already listed.
        """
        entries = shard_entries(self.loc, name)
        dup = [e.episode_id for e in entries if e.episode_id in self.ids]
        if dup:
            raise DatasetFormatError(f"{self.loc.url}/{SHARDS_DIR}/{name}: holds episodes "
                                     f"already listed ({dup[0]}, ...)")
        totals = self.totals()
        self.entries.extend(entries)
        self.ids.update(e.episode_id for e in entries)
        self._note_configs_of(entries)
        self._add_shard(name, entries, totals, self.info.rejections)
        self.write_manifest_and_info()
        return len(entries)

    def _note_configs_of(self, entries: list[ManifestEntry]) -> None:
        for e in entries:
            self.note_config(episode_meta(self.loc, e.shard, e.episode_id))

    # -- statistics ---------------------------------------------------------------

    def totals(self, *, rebuild: bool = False) -> feature_stats.Totals:
        """The exact totals of the listed episodes' statistics, read from their shards
        once (and ``info.json``'s ``rejections`` recounted from the shards with them);
        ``rebuild`` reads them again."""
        if self._totals is not None and not rebuild:
            return self._totals
        totals = feature_stats.Totals()
        rejections: Rejections = {}
        by_shard: dict[str, list[ManifestEntry]] = {}
        for e in self.entries:
            by_shard.setdefault(e.shard, []).append(e)
        for name, listed in sorted(by_shard.items()):
            self._add_shard(name, listed, totals, rejections)
        if self.info.rejections and not rejections:
            log.warning("%s: info.json's rejection counts were summed over runs by an older "
                        "toolkit and cannot be recounted per episode; they are dropped",
                        self.loc.url)
        self.info.rejections = rejections
        self._totals = totals
        return totals

    def _add_shard(self, name: str, entries: list[ManifestEntry],
                   totals: feature_stats.Totals, rejections: Rejections) -> None:
        """Add the statistics and rejections of ``entries`` of shard ``name``: those the
        shard keeps, else the statistics computed from the episode's arrays (shards
        written before they were kept, or before ``depth_object`` was)."""
        from pz_dataset.io.reader import read_group_episode

        try:
            attrs = shard_pz_attributes(self.loc, name)
        except DatasetFormatError as exc:  # validate names a damaged shard
            log.warning("%s", exc)
            attrs = {}
        kept = attrs.get("episode_stats") if isinstance(attrs.get("episode_stats"), dict) else {}
        rejected = attrs.get("episode_rejections")
        rejected = rejected if isinstance(rejected, dict) else {}
        for e in entries:
            where = f"{name}: episode {e.episode_id}"
            stats = kept.get(e.episode_id)
            if stats is None or feature_stats.predates_features(stats):
                try:
                    ep = read_group_episode(self.loc, name, e.episode_id, e.dims)
                    stats = feature_stats.episode_stats(ep)
                except Exception as exc:  # a damaged episode: validate names it
                    log.warning("cannot compute the statistics of episode %s: %s",
                                e.episode_id, exc)
                    continue
            try:
                totals.add(stats, where)
                add_rejections(rejections, rejected.get(e.episode_id, {}), where)
            except DatasetFormatError as exc:  # damaged attributes: validate names them
                log.warning("%s", exc)

    # -- the files ----------------------------------------------------------------

    def info_current(self) -> bool:
        """Whether ``info.json`` describes the manifest as it is (its fingerprint)."""
        if not self.entries and not self.info.fingerprint:
            return True
        return self.info.fingerprint == fingerprint(self.entries)

    def write_manifest_and_info(self) -> None:
        """Replace ``manifest.jsonl`` and ``info.json`` (then the derived files)."""
        self._revision += 1
        self.entries.sort(key=lambda e: e.episode_id)
        self.loc.write_text_atomic(manifest_text(self._revision, self.entries), MANIFEST_FILE)
        info = self.info
        info.format_version = FORMAT_VERSION  # new episodes are written in this version
        info.fingerprint = fingerprint(self.entries)
        info.counts, info.num_frames = summarize(self.entries)
        info.num_episodes = len(self.entries)
        self.loc.write_text_atomic(info.to_json(), INFO_FILE)
        self.write_derived()

    def write_derived(self) -> None:
        """Replace ``stats.json``, the ``index/`` files and the ``README.md`` card (after
        the manifest and the info file, which they are derived from)."""
        stats = self.totals().moments()
        self.loc.write_text_atomic(feature_stats.to_json(stats), STATS_FILE)
        name = self.loc.root.rstrip("/").rsplit("/", 1)[-1] or "dataset"
        index = index_files(self.entries)
        for path, text in index.items():
            self.loc.write_text_atomic(text, *path.split("/"))
        for old in self.loc.listdir(INDEX_DIR):  # a split no episode is in any more
            if old.endswith(".jsonl") and f"{INDEX_DIR}/{old}" not in index:
                self.loc.remove(INDEX_DIR, old)
        self.loc.write_text_atomic(
            render_card(self.info, self.entries, stats, name=name,
                        fingerprint=self.info.fingerprint or fingerprint(self.entries)),
            CARD_FILE)


def open_folder(path: str | os.PathLike[str] | Location, *,
                policy: Recovery = Recovery.RESUME) -> DatasetFolder:
    """Lock a dataset folder (creating it if needed), load and recover it, and bring
    its files up to date (the module docstring says what ``policy`` mends); the
    returned folder's :attr:`~DatasetFolder.report` says what was done.

    Raises:
        WriterLockedError: another writer holds the folder.
        UnsafeFolderError: a link where a writer would follow it.
        DatasetFormatError: ``info.json`` unreadable, or missing beside a manifest
            (:attr:`Recovery.RESUME`), or an unlisted shard holding listed episodes.
        FormatVersionError: the folder is in a newer format version.
    """
    loc = path if isinstance(path, Location) else Location(path)
    if policy is Recovery.INSPECT:
        return _recover(loc, None, policy)
    refuse_links(loc, SHARDS_DIR, LOCK_FILE, INDEX_DIR)
    loc.fs.makedirs(loc.join(SHARDS_DIR), exist_ok=True)
    lock = acquire_lock(loc)
    try:
        return _recover(loc, lock, policy)
    except BaseException:
        if lock is not None:
            lock.close()
        raise


def repair_folder(path: str | os.PathLike[str] | Location) -> RecoveryReport:
    """``pz repair``: open the folder with :attr:`Recovery.REPAIR`, rewrite the
    manifest, ``info.json`` and the derived files, and release the lock."""
    folder = open_folder(path, policy=Recovery.REPAIR)
    try:
        folder.write_manifest_and_info()
    finally:
        folder.release()
    return folder.report


def inspect_folder(path: str | os.PathLike[str] | Location) -> RecoveryReport:
    """What :func:`repair_folder` would find and mend, with nothing written, deleted or
    locked (a writer at work may change the folder meanwhile)."""
    return open_folder(path, policy=Recovery.INSPECT).report


def _recover(loc: Location, lock: IO[str] | None, policy: Recovery) -> DatasetFolder:
    """The steps of :func:`open_folder` after the lock."""
    repair = policy is not Recovery.RESUME  # INSPECT counts what REPAIR does
    dry = policy is Recovery.INSPECT
    info, info_rebuilt = _load_or_create_info(loc, repair, write=not dry)
    header, entries = read_manifest(loc)
    revision = header.get("revision", 0)
    revision = revision if isinstance(revision, int) and revision >= 0 else 0
    duplicates = 0
    if repair:
        entries, duplicates = unique_entries(entries)
    folder = DatasetFolder(loc, lock, info, entries, revision)
    cleaned = _clean_and_adopt(folder, delete=not dry)
    stale = not folder.info_current()
    restored = 0
    if stale or repair or cleaned["adopted"]:
        folder.totals(rebuild=True)  # rejections too, from the shards (read once)
        restored = _restore_configs(folder)
    shards = sorted({e.shard for e in folder.entries})
    orphans = 0 if not repair else count_orphan_groups(loc, shards) if dry \
        else remove_orphan_groups(loc, shards)
    rewrite = bool(cleaned["adopted"] or stale or (repair and any(
        (info_rebuilt, duplicates, restored, orphans))))
    stats_problem, card_stale = _derived_state(folder)
    if not dry and (rewrite or entries != folder.entries):
        folder.write_manifest_and_info()
    elif not dry and (repair or stats_problem is not None or card_stale):
        folder.write_derived()
    folder.report = RecoveryReport(
        episodes=len(folder.entries), leftover_files_removed=cleaned["files"],
        unfinished_shards_removed=cleaned["unfinished"], shards_adopted=cleaned["adopted"],
        unlisted_shards_removed=cleaned["unlisted"], info_rebuilt=info_rebuilt,
        info_refreshed=stale and not info_rebuilt, duplicate_manifest_lines=duplicates,
        generator_configs_restored=restored, unlisted_episode_groups_removed=orphans,
        stats_rebuilt=stats_problem is not None,
        card_rewritten=stats_problem is not None or card_stale)
    return folder


def _load_or_create_info(loc: Location, repair: bool, *, write: bool
                         ) -> tuple[DatasetInfo, bool]:
    """The folder's info (a new one for a new folder, written with ``write``); whether
    it was rebuilt."""
    if loc.exists(INFO_FILE):
        try:
            info = read_info(loc)
        except DatasetFormatError as exc:
            if not repair:
                raise
            log.warning("%s; rebuilding it from the manifest and the shards", exc)
            # its fingerprint matches no manifest: rebuilt by the recovery
            info = DatasetInfo(created={**creation_facts(), "rebuilt_by_repair": True})
            if write:
                loc.write_text_atomic(info.to_json(), INFO_FILE)
            return info, True
        if _minor(info.format_version) > _minor(FORMAT_VERSION):
            raise FormatVersionError(
                f"{loc.url}: dataset has format version {info.format_version}, newer "
                f"than the {FORMAT_VERSION} this writer writes; upgrade the toolkit to "
                "add episodes to it")
        return info, False
    if loc.exists(MANIFEST_FILE) and not repair:
        raise DatasetFormatError(f"{loc.url}: has {MANIFEST_FILE} but no {INFO_FILE}; "
                                 "pz repair rebuilds it")
    info = DatasetInfo(created=creation_facts())
    rebuilt = loc.exists(MANIFEST_FILE)
    if not rebuilt:
        info.fingerprint = fingerprint([])
    if write:
        loc.write_text_atomic(info.to_json(), INFO_FILE)
    return info, rebuilt


def _clean_and_adopt(folder: DatasetFolder, *, delete: bool = True) -> dict[str, int]:
    """Delete what interrupted writers left (only count it unless ``delete``) and adopt
    complete but unlisted shards (in memory); returns the counts of ``files``,
    ``unfinished`` and ``unlisted`` shards removed and of the episodes ``adopted``.

    Only a local file system renames a shard atomically, so only there can an
    unlisted shard be trusted whole; elsewhere (object stores copy file by file)
    an unlisted shard is deleted and its episodes are made again.
    """
    loc = folder.loc
    counts = {"files": 0, "unfinished": 0, "unlisted": 0, "adopted": 0}
    for name in loc.listdir():
        if name.startswith(TMP_PREFIX):  # half-written manifest or info file
            if delete:
                loc.remove(name)
            counts["files"] += 1
    listed = {e.shard for e in folder.entries}
    for name in loc.listdir(SHARDS_DIR):
        path = loc.join(SHARDS_DIR, name)
        unlisted = name.endswith(SHARD_SUFFIX) and name not in listed
        if name.startswith(TMP_PREFIX):
            if delete:
                log.warning("removing unfinished shard %s%s", path,
                            " (a symbolic link: only the link)" if loc.is_link(
                                SHARDS_DIR, name) else "")
                loc.remove(SHARDS_DIR, name)
            counts["unfinished"] += 1
        elif unlisted and loc.is_link(SHARDS_DIR, name):
            log.warning("ignoring unlisted shard %s: a symbolic link (links in a dataset "
                        "are not followed; pz validate names it)", path)
        elif unlisted and not loc.is_local:
            if delete:
                log.warning("removing unlisted shard %s (not renamed atomically here)", path)
                loc.fs.rm(path, recursive=True)
            counts["unlisted"] += 1
        elif unlisted:
            entries = shard_entries(loc, name)
            new = [e for e in entries if e.episode_id not in folder.ids]
            if not new and _all_listed_same(folder, entries):
                # a retried parallel task's first copy: the same episodes, listed
                if delete:
                    log.warning("removing unlisted shard %s: its %d episodes are listed in "
                                "other shards with the same checksums", path, len(entries))
                    loc.remove(SHARDS_DIR, name)
                counts["unlisted"] += 1
                continue
            if len(new) != len(entries):
                raise DatasetFormatError(
                    f"{path}: holds episodes already listed in another shard")
            folder.entries.extend(new)  # their statistics: the rebuild that follows
            folder.entries.sort(key=lambda e: e.episode_id)
            folder.ids.update(e.episode_id for e in new)
            folder._note_configs_of(new)
            counts["adopted"] += len(new)
            if delete:
                log.warning("adopted shard %s (%d episodes) missing from the manifest",
                            name, len(new))
    return counts


def _all_listed_same(folder: DatasetFolder, entries: list[ManifestEntry]) -> bool:
    listed = {e.episode_id: e.checksum for e in folder.entries}
    return all(listed.get(e.episode_id) == e.checksum for e in entries)


def _restore_configs(folder: DatasetFolder) -> int:
    """Add the generator configs of listed episodes that ``info.json`` lacks (a writer
    stopped between the manifest and the info file, or the info file was rebuilt);
    returns how many."""
    known = folder.info.generator_configs
    found = generator_configs(folder.loc, folder.entries)
    missing = [k for k in found if k not in known]
    if missing:
        log.warning("%s: %d generator configs of listed episodes were missing from "
                    "%s; restored from the episodes' meta", folder.loc.url,
                    len(missing), INFO_FILE)
    for k in missing:
        known[k] = found[k]
    return len(missing)


def _derived_state(folder: DatasetFolder) -> tuple[str | None, bool]:
    """What is wrong with ``stats.json`` (None: it agrees with the manifest, in the
    size features and counts; see :func:`pz_dataset.io.stats.check_against_entries`)
    and whether the card names another fingerprint than the manifest's (or an
    ``index/`` file is missing or behind the manifest)."""
    loc = folder.loc
    problem = None
    if loc.exists(STATS_FILE):
        try:
            loaded = feature_stats.from_json(loc.read_bytes(STATS_FILE),
                                             f"{loc.url}/{STATS_FILE}")
            found = feature_stats.check_against_entries(loaded, folder.entries)
            problem = found[0] if found else None
        except DatasetFormatError as exc:
            problem = str(exc)
    elif folder.entries:
        problem = "missing"
    try:
        card = card_fingerprint(loc.read_text(CARD_FILE)) if loc.exists(CARD_FILE) else None
    except DatasetFormatError:
        card = None
    if problem is not None:
        log.warning("%s/%s: %s; recomputing it from the shards", loc.url, STATS_FILE, problem)
    try:
        index_stale = bool(index_problems(loc, folder.entries))
    except DatasetFormatError:
        index_stale = True
    return problem, card != fingerprint(folder.entries) or index_stale


def add_rejections(total: Rejections, more: Any, where: str = "rejections") -> None:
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


def refuse_links(loc: Location, *names: str) -> None:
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


def acquire_lock(loc: Location) -> IO[str] | None:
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
