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

from pz_dataset.errors import DatasetFormatError
from pz_dataset.untrusted import InvalidName, check_id, check_shard_name

__all__ = ["DIMENSIONS", "MANIFEST_COLUMNS", "MAX_INT", "SHARD_SUFFIXES", "ManifestEntry"]

#: the dimension sizes an entry records (the schema's symbolic dimensions)
DIMENSIONS = ("T", "H", "W", "N", "Na", "G")
#: what a shard name ends with: a zarr shard folder, or a file of a folder of MCAP episodes
SHARD_SUFFIXES = (".zarr", ".mcap")
#: the largest integer a column holds (64-bit signed, what numpy and JSON readers take)
MAX_INT = (1 << 63) - 1


def _shown(value: Any) -> str:
    """``value`` for an error message: one line, at most about 80 characters (an integer
    too long to print is described by its size)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
        digits = int(abs(value).bit_length() * 0.30103) + 1
        return f"an integer of about {digits} digits"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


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

        The line is untrusted (a downloaded dataset can hold anything): ``episode_id``
        must follow the id rule (:func:`pz_dataset.untrusted.check_id`: ASCII
        letters, digits, ``-``, ``_``, ``.``, not starting with ``.``, so never a
        path), ``shard`` too and end with one of :data:`SHARD_SUFFIXES`, and every
        integer column must be at most :data:`MAX_INT`.

        Raises:
            DatasetFormatError: ``row`` is not an object, or a column is missing,
                has the wrong type, is out of range or is an id that could be a
                path (``where`` and the column are named; one line).
        """
        if not isinstance(row, Mapping):
            raise DatasetFormatError(f"{where}: not a JSON object ({type(row).__name__})")
        values = {}
        for f in fields(cls):
            if f.name not in row:
                raise DatasetFormatError(f"{where}: missing field {f.name!r}")
            value = row[f.name]
            if f.type == "int":
                if (isinstance(value, bool) or not isinstance(value, int) or value < 0
                        or value > MAX_INT):
                    raise DatasetFormatError(f"{where}: field {f.name!r} must be a "
                                             f"non-negative integer of at most 2**63-1, "
                                             f"got {_shown(value)}")
            elif not isinstance(value, str) or (not value and f.name != "checksum"):
                raise DatasetFormatError(f"{where}: field {f.name!r} must be a non-empty "
                                         f"string, got {_shown(value)}")
            values[f.name] = value
        try:
            check_id(values["episode_id"], f"{where}: field 'episode_id'")
            check_shard_name(values["shard"], f"{where}: field 'shard'", SHARD_SUFFIXES)
        except InvalidName as exc:
            raise DatasetFormatError(str(exc)) from None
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
