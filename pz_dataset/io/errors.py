"""The errors of reading a dataset, below every module that raises them.

The zarr reader (:mod:`pz_dataset.io.reader`), the MCAP episodes
(:mod:`pz_dataset.io.mcap_episodes`), the metadata (:mod:`pz_dataset.io.metadata`)
and the manifest entries (:mod:`pz_dataset.io.manifest`) raise these; none of
those modules needs another one for its errors.
"""

from __future__ import annotations

__all__ = ["DatasetFormatError", "FormatVersionError", "ShardError"]


class FormatVersionError(RuntimeError):
    """The dataset was written in a format major version this package cannot read."""


class DatasetFormatError(RuntimeError):
    """The info file or the manifest is missing or malformed."""


class ShardError(RuntimeError):
    """A shard (or an MCAP episode file) or one of its episodes cannot be read."""

    def __init__(self, shard: str, episode_id: str | None, reason: str):
        self.shard = shard
        self.episode_id = episode_id
        where = f"shard {shard}" + (f", episode {episode_id}" if episode_id else "")
        super().__init__(f"{where}: {reason}")
