"""What a dataset holds, in a few words: split counts, categories and subtypes.

Error messages that find nothing (an empty split, an unknown episode) say what
exists with these, so that the user sees the fix. This module imports nothing
heavy (no numpy, no zarr); :func:`open_listing` reads a dataset's info and
manifest without opening a shard (``pz info``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

__all__ = ["DatasetListing", "category_counts", "contents", "empty_selection_message",
           "open_listing", "split_counts"]

#: the order splits are listed in; other split names follow, sorted
_SPLIT_ORDER = ("train", "val", "test")


def split_counts(entries: Iterable[Any]) -> dict[str, int]:
    """Episodes per split (``train``, ``val``, ``test`` first, then any other name).

    ``entries`` are manifest entries (anything with a ``split`` attribute)."""
    counts = Counter(e.split for e in entries)
    names = [s for s in _SPLIT_ORDER if s in counts] + sorted(set(counts) - set(_SPLIT_ORDER))
    return {s: counts[s] for s in names}


def category_counts(entries: Iterable[Any]) -> dict[str, dict[str, int]]:
    """Episodes per category and subtype: ``{category: {subtype: count}}``, sorted."""
    counts = Counter((e.category, e.subtype) for e in entries)
    out: dict[str, dict[str, int]] = {}
    for (cat, sub), n in sorted(counts.items()):
        out.setdefault(cat, {})[sub] = n
    return out


def contents(entries: Iterable[Any]) -> str:
    """One line: ``"12 episodes; splits: train 8, val 2, test 2; categories:
    deformable (towel 3, tshirt 1), rigid (drop 8)"``; ``"no episodes"`` when empty."""
    entries = list(entries)
    if not entries:
        return "no episodes"
    splits = ", ".join(f"{s} {n}" for s, n in split_counts(entries).items())
    cats = ", ".join(c + " (" + ", ".join(f"{s or '-'} {n}" for s, n in subs.items()) + ")"
                     for c, subs in category_counts(entries).items())
    return f"{len(entries)} episodes; splits: {splits}; categories: {cats}"


def empty_selection_message(where: str, what: str, entries: Iterable[Any], *,
                            fix: str = "") -> str:
    """The message of an error that selected no episode: ``where`` (the dataset's
    URL), ``what`` was asked for (``"split 'test'"``), what the dataset holds, and
    ``fix``, a suggestion (for example ``"pass --split all"``)."""
    entries = list(entries)
    msg = f"{where}: no episodes in {what}; the dataset has {contents(entries)}"
    if not fix and entries:
        present = list(split_counts(entries))
        fix = f"choose a split that has episodes ({', '.join(present)}) or 'all'"
    return f"{msg}; {fix}" if fix else msg


@dataclass(frozen=True)
class DatasetListing:
    """A dataset's info and manifest, without its arrays: what ``pz info`` needs.

    Attributes:
        url: the dataset's location.
        info: its :class:`pz_dataset.io.metadata.DatasetInfo`.
        entries: its manifest entries, in manifest order.
    """

    url: str
    info: Any
    entries: tuple[Any, ...]

    def __len__(self) -> int:
        return len(self.entries)


def open_listing(path_or_url: str) -> Any:
    """The info and manifest of the dataset at ``path_or_url`` (a
    :class:`DatasetListing`), read without opening a shard, so without importing
    zarr; a folder of MCAP episodes opens as its :class:`McapDataset`."""
    from pz_dataset.io.layout import Location
    from pz_dataset.io.mcap_episodes import McapDataset, is_mcap_folder
    from pz_dataset.io.metadata import read_info, read_manifest

    loc = Location(path_or_url)
    if is_mcap_folder(loc):
        return McapDataset.open(loc)
    info = read_info(loc)
    _, entries = read_manifest(loc)
    return DatasetListing(loc.url, info, tuple(entries))
