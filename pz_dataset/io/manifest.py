"""One manifest entry, typed: :class:`ManifestEntry`.

A dataset's ``manifest.jsonl`` holds one JSON line per committed episode, with the
columns :data:`MANIFEST_COLUMNS` in that order (docs/format.md, "manifest.jsonl").
Readers turn each line into a :class:`ManifestEntry` (:meth:`ManifestEntry.from_dict`
checks every field and names the bad one) and writers turn it back
(:meth:`ManifestEntry.to_dict`), so the bytes on disk are those of the line read.
Every layer above (reader, loader, harness, splits, submissions) passes entries
of this type.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from pz_dataset.io.errors import DatasetFormatError

__all__ = ["DIMENSIONS", "MANIFEST_COLUMNS", "ManifestEntry"]

#: the dimension sizes an entry records (the schema's symbolic dimensions)
DIMENSIONS = ("T", "H", "W", "N", "Na", "G")


@dataclass(frozen=True)
class ManifestEntry:
    """One committed episode as the manifest lists it.

    Attributes:
        episode_id: the episode's id (unique in a dataset).
        shard: the shard folder under ``shards/`` holding it (for a folder of MCAP
            episodes: the file name).
        category, subtype, split: as in the episode's meta.
        seed: the episode's seed.
        T, H, W, N, Na, G: its dimension sizes (frames, image height and width,
            tracked points, conditioning tracks, actuators).
        nbytes: bytes its arrays occupy in the shard.
        checksum: its content checksum (``sha256:...``; empty where unknown).
    """

    episode_id: str
    shard: str
    category: str
    subtype: str
    split: str
    seed: int
    T: int
    H: int
    W: int
    N: int
    Na: int
    G: int
    nbytes: int
    checksum: str

    @classmethod
    def from_dict(cls, row: Any, where: str = "manifest entry") -> ManifestEntry:
        """The entry of a manifest line (a JSON object); unknown keys are ignored.

        Raises:
            DatasetFormatError: ``row`` is not an object, or a column is missing or
                has the wrong type (``where`` and the column are named).
        """
        if not isinstance(row, Mapping):
            raise DatasetFormatError(f"{where}: not a JSON object ({type(row).__name__})")
        values = {}
        for f in fields(cls):
            if f.name not in row:
                raise DatasetFormatError(f"{where}: missing field {f.name!r}")
            value = row[f.name]
            if f.type == "int":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise DatasetFormatError(f"{where}: field {f.name!r} must be a "
                                             f"non-negative integer, got {value!r}")
            elif not isinstance(value, str) or (not value and f.name != "checksum"):
                raise DatasetFormatError(f"{where}: field {f.name!r} must be a non-empty "
                                         f"string, got {value!r}")
            values[f.name] = value
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """The manifest line's object, columns in :data:`MANIFEST_COLUMNS` order."""
        return {c: getattr(self, c) for c in MANIFEST_COLUMNS}

    @property
    def dims(self) -> dict[str, int]:
        """The dimension sizes, ``{"T": ..., "H": ..., ...}``."""
        return {k: getattr(self, k) for k in DIMENSIONS}

    def __getitem__(self, column: str) -> Any:
        """A column by its name on disk (``entry["episode_id"]``), for code that reads
        entries as the manifest's JSON rows; new code uses the attributes."""
        if column not in MANIFEST_COLUMNS:
            raise KeyError(f"{column!r} is not a manifest column; columns: "
                           f"{', '.join(MANIFEST_COLUMNS)}")
        return getattr(self, column)


#: Columns of every manifest line, in order: the fields of :class:`ManifestEntry`.
MANIFEST_COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(ManifestEntry))
