"""``pz convert``: zarr datasets to folders of MCAP episodes and back, losslessly.

Both directions resume: an MCAP file that already holds the episode with the
same content checksum is kept, and a zarr dataset skips the episodes it has.
Every converted episode's checksum is compared with its source's, so a
conversion that is not bit for bit fails instead of writing.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from tqdm import tqdm

from pz_dataset.io.layout import Location
from pz_dataset.io.reader import McapDataset, open_dataset

log = logging.getLogger(__name__)

__all__ = ["CONTAINERS", "ConversionError", "convert"]

CONTAINERS = ("mcap", "zarr")


class ConversionError(RuntimeError):
    """A converted episode differs from its source."""


def _select(ds, episodes: list[str] | None) -> list[dict[str, Any]]:
    if not episodes:
        return list(ds.entries)
    missing = [e for e in episodes if e not in ds]
    if missing:
        raise KeyError(f"{ds.url}: no episode {missing[0]!r}")
    wanted = set(episodes)
    return [e for e in ds.entries if e["episode_id"] in wanted]


def convert(src: str | os.PathLike[str], out: str | os.PathLike[str], *, to: str,
            episodes: list[str] | None = None, viewing: bool = True,
            episodes_per_shard: int = 64, progress: bool = True) -> dict[str, int]:
    """Convert the dataset at ``src`` into container ``to`` at ``out``.

    Args:
        to: ``mcap`` (one ``<episode_id>.mcap`` per episode in folder ``out``) or
            ``zarr`` (a dataset folder, created or extended).
        episodes: convert only these episode ids.
        viewing: with ``mcap``, also write the Foxglove viewing topics.
    Returns:
        counts of ``written`` and ``skipped`` (already there) episodes.
    """
    if to not in CONTAINERS:
        raise ValueError(f"unknown container {to!r}; choose one of {', '.join(CONTAINERS)}")
    ds = open_dataset(src)
    entries = _select(ds, episodes)
    counts = {"written": 0, "skipped": 0}
    bar = tqdm(entries, desc=f"convert to {to}", unit="ep", disable=not progress)
    if to == "mcap":
        from pz_dataset.io.mcap_episodes import (
            MCAP_SUFFIX,
            McapEpisodeError,
            read_entry,
            write_episode_mcap,
        )

        loc = Location(out)
        loc.fs.makedirs(loc.root, exist_ok=True)
        for entry in bar:
            name = entry["episode_id"] + MCAP_SUFFIX
            if loc.exists(name):
                try:
                    if read_entry(loc, name)["checksum"] == entry["checksum"]:
                        counts["skipped"] += 1
                        continue
                except McapEpisodeError:
                    log.warning("%s: unreadable, writing it again", loc.join(name))
            ep = ds[entry["episode_id"]]
            write_episode_mcap(ep, loc.url_of(name) if loc.is_local else loc.join(name),
                               viewing=viewing, checksum=_check(ep, entry))
            counts["written"] += 1
        return counts
    from pz_dataset.io.writer import DatasetWriter

    with DatasetWriter(out, episodes_per_shard=episodes_per_shard) as writer:
        for entry in bar:
            if writer.has(entry["episode_id"]):
                counts["skipped"] += 1
                continue
            ep = _load(ds, entry)
            written = writer.write(ep)
            if entry.get("checksum") and written["checksum"] != entry["checksum"]:
                raise ConversionError(f"{entry['episode_id']}: checksum changed in conversion "
                                      f"({entry['checksum']} -> {written['checksum']})")
            counts["written"] += 1
    return counts


def _load(ds, entry: dict[str, Any]):
    if isinstance(ds, McapDataset):
        from pz_dataset.io.mcap_episodes import load_all

        return load_all(ds.loc, entry)
    return ds[entry["episode_id"]]


def _check(ep, entry: dict[str, Any]) -> str:
    """The episode's checksum, which must be the manifest's."""
    checksum = ep.checksum()
    if entry.get("checksum") and checksum != entry["checksum"]:
        raise ConversionError(f"{entry['episode_id']}: source arrays do not match the "
                              f"manifest's checksum (run pz validate)")
    return checksum
