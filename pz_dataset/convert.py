"""``pz convert``: zarr datasets to folders of MCAP episodes and back, losslessly,
episodes to TAPVid-3D ``.npz`` clips (:mod:`pz_dataset.tapvid3d`; one way:
JPEG frames, camera-frame tracks, no depth; in one folder, or in tapnet's layout of
source folders and split lists, :mod:`pz_dataset.tapvid3d_layout`), to Rerun ``.rrd``
recordings (:mod:`pz_dataset.export.rrd`; one way, for viewing) and to the RGB-D
recording layout that ``pz import rgbd`` reads (:mod:`pz_dataset.rgbd`: 2D tracks,
RGB-D frames).

Both directions resume: an MCAP file that already holds the episode with the
same content checksum is kept, and a zarr dataset skips the episodes it has.
Every episode is checked twice before it becomes visible: the source's arrays
against the source's checksum (the manifest's, or the MCAP file's record)
before anything is written, and the written copy, read back, before it is
committed (the zarr shard's entry is recorded, the MCAP file renamed into
place). A damaged source therefore stops the conversion on every run instead
of being copied with a checksum recomputed from the damage.

The source is untrusted (a downloaded dataset can hold anything): its readers
refuse an episode id that could be a path, and every file written into ``out``
(``<episode_id>.npz``, ``.rrd``, ``.mcap``) is checked to stay inside ``out``
and not to be a symbolic link before the first one is written
(:func:`output_paths`). A zarr target appears only once it holds a converted
episode: a conversion that fails before the first one leaves no new folder.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable

from pz_dataset.episode import Episode
from pz_dataset.errors import ChecksumMismatchError, FormatError
from pz_dataset.export.rrd import SUFFIX as RRD_SUFFIX
from pz_dataset.io.layout import INFO_FILE, Location, first_missing_folder, remove_created
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.mcap_episodes import (
    MCAP_SUFFIX,
    McapEpisodeError,
    read_entry,
    write_episode_mcap,
)
from pz_dataset.io.metadata import read_manifest
from pz_dataset.io.reader import open_dataset
from pz_dataset.io.view import DatasetView
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.progress import progress_bar
from pz_dataset.tapvid3d import NPZ_SUFFIX
from pz_dataset.untrusted import check_id, path_inside

log = logging.getLogger(__name__)

__all__ = ["CONTAINERS", "EPISODE_FILE_SUFFIXES", "TARGET_OPTIONS", "ConversionError",
           "check_options", "convert", "output_paths"]

CONTAINERS = ("mcap", "rerun", "rgbd", "tapvid3d", "zarr")


class ConversionError(FormatError, RuntimeError):
    """A converted episode differs from its source."""


def _select(ds, episodes: list[str] | None) -> list[ManifestEntry]:
    if not episodes:
        return list(ds.entries)
    missing = [e for e in episodes if e not in ds]
    if missing:
        raise KeyError(f"{ds.url}: no episode {missing[0]!r}")
    wanted = set(episodes)
    return [e for e in ds.entries if e.episode_id in wanted]


#: the options of :func:`convert` that apply to some targets only: keyword -> (the
#: ``pz convert`` flag, the targets it applies to)
TARGET_OPTIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "viewing": ("--no-viewing", ("mcap",)),
    "episodes_per_shard": ("--episodes-per-shard", ("zarr",)),
    "max_points": ("--max-points", ("tapvid3d", "rerun")),
    "max_tracks": ("--max-tracks", ("rerun",)),
    "color_by": ("--color-by", ("rerun",)),
    "depth_mm": ("--depth-mm", ("rgbd",)),
}

#: the file suffixes of the episode files the targets write into ``out``: an ``out``
#: named like one of them is a file name where every target writes a folder
EPISODE_FILE_SUFFIXES = (MCAP_SUFFIX, NPZ_SUFFIX, RRD_SUFFIX)

DEFAULT_EPISODES_PER_SHARD = 64


def check_options(to: str, out: str | os.PathLike[str], **options: object) -> None:
    """Refuse what does not fit target ``to`` before anything is read or written.

    ``options`` are :func:`convert`'s keywords of :data:`TARGET_OPTIONS`; one that is
    not None (given) for a target it does not apply to is refused. Every target
    writes a folder: an ``out`` whose name ends in an episode file's suffix
    (``c1.npz``, ``a.rrd``, ``x.mcap``) is refused too, since it would become a
    folder of that name.

    Raises:
        ValueError: an unknown target, or an option of another target (naming the
            flag and the targets it applies to).
        OutPathError: ``out`` named like a file (a :class:`UsageError` and a ValueError).
    """
    from pz_dataset.cli_common import OutPathError

    if to not in CONTAINERS:
        raise ValueError(f"unknown container {to!r}; choose one of {', '.join(CONTAINERS)}")
    for name, value in options.items():
        flag, targets = TARGET_OPTIONS[name]
        if value is not None and to not in targets:
            where = " and ".join(targets)
            raise ValueError(f"{name} applies to --to {where} only, not {to!r} ({flag} "
                             f"does nothing for --to {to}: leave it out, or choose --to "
                             f"{targets[0]})")
    name = os.fspath(out).rstrip("/").rsplit("/", 1)[-1]
    suffix = next((x for x in EPISODE_FILE_SUFFIXES if name.lower().endswith(x)), None)
    if suffix is not None:
        raise OutPathError(
            f"--out {os.fspath(out)}: names a {suffix} file, but --to {to} writes a folder "
            f"there ({'one file per episode' if to != 'zarr' else 'a zarr dataset'}, even "
            f"for one episode); give a folder name, e.g. {name[:-len(suffix)] or 'out'}/")


def convert(src: str | os.PathLike[str], out: str | os.PathLike[str], *, to: str,
            episodes: list[str] | None = None, viewing: bool | None = None,
            episodes_per_shard: int | None = None, progress: bool = True,
            max_points: int | None = None, max_tracks: int | None = None,
            color_by: str | None = None, layout: str | None = None,
            minival_size: int | None = None, depth_mm: bool | None = None) -> dict[str, int]:
    """Convert the dataset at ``src`` into container ``to`` at ``out``.

    Args:
        to: ``mcap`` (one ``<episode_id>.mcap`` per episode in folder ``out``) or
            ``zarr`` (a dataset folder, created or extended) or ``tapvid3d`` (one
            ``<episode_id>.npz`` TAPVid-3D clip per episode in folder ``out``,
            written again on every run) or ``rerun`` (one ``<episode_id>.rrd``
            Rerun recording per episode in folder ``out``, written again on every
            run; needs the ``rerun`` extra).
        out: the folder written, for every target (:func:`check_options`).
        episodes: convert only these episode ids.
        viewing: with ``mcap``, also write the Foxglove viewing topics (default True).
        episodes_per_shard: with ``zarr``, the shard size (default 64).
        max_points: with ``tapvid3d`` and ``rerun``, keep at most this many points
            per episode (the first ones, a uniform random subset).
        max_tracks: with ``rerun``, the points drawn as trails (line strips), the
            first ones (default 300).
        color_by: with ``rerun``, ``instance`` (default) or ``rgb`` point colors.
        layout: with ``tapvid3d``, ``flat`` (default: every clip in ``out``) or
            ``tapnet`` (tapnet's own layout: ``out/<category>/<episode_id>.npz`` and
            the split lists ``out/splits.json``; :mod:`pz_dataset.tapvid3d_layout`).
        minival_size: with ``layout="tapnet"``, the clips per source in tapnet's
            ``minival`` list (default 50, tapnet's); the rest go to ``full_eval``.
        depth_mm: with ``rgbd`` (one ``<episode_id>/`` recording folder per episode,
            :func:`pz_dataset.rgbd.write_recording`), depth as uint16 millimetres
            instead of float32 metres.

    An option given (not None) for a target it does not apply to is refused
    (:func:`check_options`), before anything is read.

    Returns:
        counts of ``written`` and ``skipped`` (already there) episodes; with
        ``layout="tapnet"`` also the clips listed in ``minival`` and ``full_eval``.
    """
    check_options(to, out, viewing=viewing, episodes_per_shard=episodes_per_shard,
                  max_points=max_points, max_tracks=max_tracks, color_by=color_by,
                  depth_mm=depth_mm)
    if layout is not None and to != "tapvid3d":
        raise ValueError(f"layout applies to --to tapvid3d only, not {to!r}")
    if minival_size is not None and layout != "tapnet":
        raise ValueError("minival_size applies to --layout tapnet only")
    viewing = True if viewing is None else viewing
    episodes_per_shard = (DEFAULT_EPISODES_PER_SHARD if episodes_per_shard is None
                          else episodes_per_shard)
    if episodes_per_shard < 1:
        raise ValueError(f"episodes_per_shard must be >= 1, got {episodes_per_shard}")
    ds = open_dataset(src)
    entries = _select(ds, episodes)
    counts = {"written": 0, "skipped": 0}
    bar = progress_bar(entries, desc=f"convert to {to}", unit="ep", enabled=progress)
    if to == "rgbd":
        from pz_dataset.rgbd import write_recording

        loc = Location(out)
        if not loc.is_local:
            raise ValueError(f"{out}: --to rgbd writes to a local folder only")
        targets = output_paths(loc, entries, "")
        for entry in bar:
            ep = ds.read_whole(entry.episode_id)
            _check(ep, entry)
            write_recording(ep, os.path.dirname(targets[entry.episode_id]),
                            depth_dtype="uint16" if depth_mm else "float32")
            counts["written"] += 1
        return counts
    if to == "tapvid3d":
        from pz_dataset.tapvid3d import episode_to_npz, write_npz

        loc = Location(out)
        if not loc.is_local:
            raise ValueError(f"{out}: --to tapvid3d writes to a local folder only")
        if layout == "tapnet":
            return _to_tapnet(ds, entries, bar, loc.root, max_points, minival_size, counts)
        if layout not in (None, "flat"):
            raise ValueError(f"unknown layout {layout!r}; choose flat or tapnet")
        targets = output_paths(loc, entries, NPZ_SUFFIX)
        for entry in bar:
            ep = ds.read_whole(entry.episode_id)
            _check(ep, entry)
            write_npz(episode_to_npz(ep, max_points=max_points), targets[entry.episode_id])
            counts["written"] += 1
        return counts
    if to == "rerun":
        from pz_dataset.export import rrd

        rrd.import_rerun()  # a missing extra is said before an episode is read
        loc = Location(out)
        if not loc.is_local:
            raise ValueError(f"{out}: --to rerun writes to a local folder only")
        opts = {"max_points": max_points,
                "max_tracks": rrd.DEFAULT_MAX_TRACKS if max_tracks is None else max_tracks,
                "color_by": color_by or rrd.ColorBy.INSTANCE}
        rrd.check_options(**opts)
        targets = output_paths(loc, entries, RRD_SUFFIX)
        for entry in bar:
            ep = ds.read_whole(entry.episode_id)
            rrd.export_rerun(ep, targets[entry.episode_id], checksum=_check(ep, entry),
                             **opts)
            counts["written"] += 1
        return counts
    if to == "mcap":
        loc = Location(out)
        targets = output_paths(loc, entries, MCAP_SUFFIX)
        loc.fs.makedirs(loc.root, exist_ok=True)
        for entry in bar:
            name = entry.episode_id + MCAP_SUFFIX
            if loc.exists(name):
                try:
                    if read_entry(loc, name).checksum == entry.checksum:
                        counts["skipped"] += 1
                        continue
                except McapEpisodeError:
                    log.warning("%s: unreadable, writing it again", loc.join(name))
            ep = ds.read_whole(entry.episode_id)
            write_episode_mcap(ep, targets[entry.episode_id], viewing=viewing,
                               checksum=_check(ep, entry), verify=True)
            counts["written"] += 1
        return counts
    _to_zarr(ds, bar, out, episodes_per_shard, counts)
    return counts


def _to_tapnet(ds: DatasetView, entries: list[ManifestEntry], bar: Iterable[ManifestEntry],
               root: str, max_points: int | None, minival_size: int | None,
               counts: dict[str, int]) -> dict[str, int]:
    """Clips in tapnet's layout (:mod:`pz_dataset.tapvid3d_layout`): every path checked
    first, each clip written atomically, the split lists last."""
    from pz_dataset.tapvid3d import episode_to_npz, write_npz
    from pz_dataset.tapvid3d_layout import (
        MINIVAL_SIZE,
        SPLITS_FILE,
        assign_splits,
        clip_paths,
        write_splits,
    )

    if minival_size is None:
        minival_size = MINIVAL_SIZE
    assign_splits({}, minival_size=minival_size)  # a bad size is refused before any write
    targets = clip_paths(root, {e.episode_id: e.category for e in entries})
    path_inside(root, SPLITS_FILE)  # a link there is refused before any clip is written
    by_source: dict[str, list[str]] = {}
    for entry in bar:
        ep = ds.read_whole(entry.episode_id)
        _check(ep, entry)
        if ep.meta.get("category") != entry.category:  # the folder was named by the manifest
            raise ConversionError(f"{entry.episode_id}: the manifest says category "
                                  f"{entry.category!r}, the episode "
                                  f"{ep.meta.get('category')!r}; not converted")
        path = write_npz(episode_to_npz(ep, max_points=max_points), targets[entry.episode_id])
        by_source.setdefault(entry.category, []).append(path.name)
        counts["written"] += 1
    lists = assign_splits(by_source, minival_size=minival_size)
    write_splits(root, lists)
    counts["minival"] = sum(len(v) for v in lists.lists["minival"].values())
    counts["full_eval"] = sum(len(v) for v in lists.lists["full_eval"].values())
    return counts


def _to_zarr(ds: DatasetView, entries: Iterable[ManifestEntry], out: str | os.PathLike[str],
             episodes_per_shard: int, counts: dict[str, int]) -> None:
    """Copy ``entries`` of ``ds`` into the zarr dataset at ``out``, created or extended.

    The target appears only holding at least one converted episode: its writer is
    opened once the first episode to copy has been read and checked (a damaged or
    malformed source touches nothing), and when the conversion fails before any
    episode was committed, a target that did not exist before is removed whole,
    with the parent folders the writer made (an existing one keeps its episodes).
    Episodes the target lists already are skipped.
    """
    loc = Location(out)
    new_top = first_missing_folder(loc)  # what to remove if nothing gets converted
    have = {e.episode_id for e in read_manifest(loc)[1]} if new_top is None \
        and loc.exists(INFO_FILE) else set()
    writer: DatasetWriter | None = None
    try:
        for entry in entries:
            if entry.episode_id in have or (writer is not None and writer.has(entry.episode_id)):
                counts["skipped"] += 1
                continue
            ep = ds.read_whole(entry.episode_id)
            checksum = _check(ep, entry)
            if writer is None:
                ep.check_structure()  # a malformed source episode creates nothing
                writer = DatasetWriter(out, episodes_per_shard=episodes_per_shard)
                if writer.has(entry.episode_id):  # in a shard it adopted on opening
                    counts["skipped"] += 1
                    continue
            try:
                writer.write(ep, checksum=checksum, verify=True)
            except ChecksumMismatchError as exc:
                raise ConversionError(f"{entry.episode_id}: {exc}") from exc
            counts["written"] += 1
        if writer is not None:
            writer.close()
    except BaseException:
        try:
            if writer is not None:  # commits the episodes already written (if not closed)
                writer.close()
        finally:
            if new_top is not None and (writer is None or writer.num_committed == 0):
                remove_created(loc, new_top)
        raise


def output_paths(loc: Location, entries: list[ManifestEntry], suffix: str
                 ) -> dict[str, str]:
    """Where each episode's file goes in the output folder ``loc`` (episode id ->
    path of ``<episode_id><suffix>``), every one checked before anything is written.

    Ids come from the source dataset, which is untrusted: each must follow the id
    rule (no separator, no ``..``, not absolute), and on a local disk each path must
    resolve into the folder and an existing file there must not be a symbolic link
    (:func:`pz_dataset.untrusted.path_inside`).

    Raises:
        InvalidName: an id that could be a path, or an output that is a link (one
            line naming ``--out`` and the id).
    """
    out = {}
    for e in entries:
        name = check_id(e.episode_id, f"--out {loc.url}") + suffix
        # an object store has no links, and a valid id is a plain key there
        out[e.episode_id] = str(path_inside(loc.root, name)) if loc.is_local \
            else loc.join(name)
    return out


def _check(ep: Episode, entry: ManifestEntry) -> str:
    """The source episode's checksum, which must be its manifest's (or record's).

    Raises:
        ConversionError: the source's content is not what its checksum says.
    """
    checksum = ep.checksum()
    if not entry.checksum:
        raise ConversionError(f"{entry.episode_id}: the source records no content "
                              "checksum to check it against")
    if checksum != entry.checksum:
        raise ConversionError(f"{entry.episode_id}: source arrays do not match the "
                              f"source's checksum (damaged; run pz validate); not converted")
    return checksum
