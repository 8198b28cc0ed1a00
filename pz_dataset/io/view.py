"""What every read-only dataset shares, whatever holds its episodes.

:class:`DatasetView` is the common base of :class:`pz_dataset.io.reader.Dataset`
(zarr shards) and :class:`pz_dataset.io.mcap_episodes.McapDataset` (a folder of
MCAP episode files): the manifest entries (:class:`~pz_dataset.io.manifest.ManifestEntry`),
the info, indexing by position or id, iteration, :meth:`DatasetView.filter`, and
:meth:`DatasetView.read_whole`. How an episode is read is each container's own
``_episode``; only the zarr reader has shard groups and direct chunk reads.
"""

from __future__ import annotations

import difflib
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Iterator
from typing import Literal, Self, overload

from pz_dataset.episode import Episode
from pz_dataset.io.layout import Location
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.metadata import DatasetInfo
from pz_dataset.schema import Category, Split

__all__ = ["VERIFY_LEVELS", "DatasetView"]

#: ``verify`` levels of :func:`pz_dataset.open`
VERIFY_LEVELS = ("chunks", "full")
#: the split filter that keeps every split (``--split all`` of the commands)
ALL_SPLITS = "all"


class DatasetView(ABC):
    """A read-only view of a dataset (or a filtered part of it).

    ``len(ds)``, ``for ep in ds``, ``ds[i]`` and ``ds["episode-id"]`` give
    :class:`~pz_dataset.episode.Episode` objects whose arrays load on first use;
    ``ds[2:10]`` is a view of those episodes. :meth:`filter` narrows the view by
    category, subtype or split (an unknown value raises ``ValueError`` listing
    what there is); ``repr(ds)`` summarizes it.

    Attributes:
        container: ``"zarr"`` or ``"mcap"``.
        loc: where the dataset is.
        info: its info (counts, generator configs, creation facts).
        entries: the manifest entries of the view, in order.
        verify: ``"chunks"`` or ``"full"`` (see :func:`pz_dataset.open`).
    """

    container: str

    def __init__(self, loc: Location, info: DatasetInfo, entries: list[ManifestEntry], *,
                 verify: Literal["chunks", "full"] = "chunks"):
        if verify not in VERIFY_LEVELS:
            raise ValueError(f"verify must be one of {VERIFY_LEVELS}, got {verify!r}")
        self.loc = loc
        self.info = info
        self.entries = entries
        self.verify = verify
        self._by_id = {e.episode_id: i for i, e in enumerate(entries)}

    @property
    def url(self) -> str:
        return self.loc.url

    def __len__(self) -> int:
        return len(self.entries)

    def __iter__(self) -> Iterator[Episode]:
        for i in range(len(self)):
            yield self[i]

    @overload
    def __getitem__(self, key: int | str) -> Episode: ...

    @overload
    def __getitem__(self, key: slice) -> Self: ...

    def __getitem__(self, key: int | str | slice) -> Episode | Self:
        if isinstance(key, slice):
            return self._subset(self.entries[key])
        return self._episode(self.entries[self.index(key)])

    def __repr__(self) -> str:
        def counts(attr: str) -> str:
            c = Counter(getattr(e, attr) for e in self.entries)
            return "{" + ", ".join(f"{k}: {v}" for k, v in sorted(c.items())) + "}"

        return (f"{type(self).__name__}({self.url!r}, {self.container}, {len(self)} episodes, "
                f"categories={counts('category')}, splits={counts('split')})")

    def __contains__(self, episode_id: object) -> bool:
        return episode_id in self._by_id

    def index(self, key: int | str) -> int:
        """The position of an episode id, or a position (negative from the end) checked.

        Raises:
            KeyError: no episode of that id; IndexError: a position out of range.
        """
        if isinstance(key, str):
            if key not in self._by_id:
                raise KeyError(f"no episode {key!r} in {self.url}")
            return self._by_id[key]
        index = int(key)
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(f"episode index {key} out of range for {len(self)} episodes")
        return index

    @property
    def episode_ids(self) -> list[str]:
        return [e.episode_id for e in self.entries]

    def filter(self, *, category: str | list[str] | None = None,
               subtype: str | list[str] | None = None,
               split: str | list[str] | None = None) -> Self:
        """A view holding only the episodes that match every given filter.

        ``split="all"`` (or a list holding ``"all"``) keeps every split, as ``--split
        all`` does on the command line.

        Raises:
            ValueError: a category or split that does not exist, or subtypes none
                of which an episode of this view has; the message lists the valid
                values with their episode counts.
        """
        if split == ALL_SPLITS or (not isinstance(split, str | None) and ALL_SPLITS in split):
            split = None
        self._check_filter("category", category, [c.value for c in Category])
        self._check_filter("split", split, [s.value for s in Split])
        self._check_filter("subtype", subtype, None)
        return self._subset([e for e in self.entries if _match(e.category, category)
                             and _match(e.subtype, subtype) and _match(e.split, split)])

    def _check_filter(self, field: str, wanted: str | list[str] | None,
                      valid: list[str] | None) -> None:
        """Refuse a filter value outside ``valid`` (None: the values this view holds)."""
        if wanted is None:
            return
        values = [wanted] if isinstance(wanted, str) else list(wanted)
        have = Counter(getattr(e, field) for e in self.entries)
        allowed = set(valid) if valid is not None else set(have)
        bad = [v for v in values if v not in allowed]
        if valid is None and len(bad) < len(values):
            bad = []  # an open set (subtypes): a list is fine while one of its values occurs
        if bad:
            listed = ", ".join(f"{k} ({have.get(k, 0)})" for k in sorted(allowed | set(have)))
            what = "exist" if valid is not None else f"occur in {self.url}"
            close = difflib.get_close_matches(bad[0], sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown {field} {bad[0]!r}: the {field} values that {what} "
                             f"are {listed or 'none (the view is empty)'} (episodes in "
                             f"parentheses){hint}")

    def read_whole(self, key: int | str) -> Episode:
        """An episode with every array read now (a damaged array raises here)."""
        ep = self[key]
        ep.arrays()
        return ep

    def _subset(self, entries: list[ManifestEntry]) -> Self:
        """A view of the same dataset holding ``entries`` (subclasses share caches)."""
        return type(self)(self.loc, self.info, entries, verify=self.verify)

    @abstractmethod
    def _episode(self, entry: ManifestEntry) -> Episode:
        """The episode of one of this view's entries."""


def _match(value: str, wanted: str | list[str] | None) -> bool:
    if wanted is None:
        return True
    return value == wanted if isinstance(wanted, str) else value in wanted
