"""pz_dataset: the PointZero episode format, shards, validation and loaders.

The ground floor of the toolkit: it imports none of the other packages.

    >>> import pz_dataset
    >>> ds = pz_dataset.open("path/to/dataset")       # or "memory://...", "s3://..."
    >>> ep = ds[0]
    >>> ep.tracks.shape                                # (T, N, 3) float32, meters, world
"""

from pz_dataset.episode import Episode
from pz_dataset.io.errors import DatasetFormatError, FormatVersionError, ShardError
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.mcap_episodes import McapDataset
from pz_dataset.io.reader import Dataset, open_dataset
from pz_dataset.io.view import DatasetView
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.schema import EPISODE_FIELDS, FORMAT_VERSION, Category, SchemaError, Split
from pz_dataset.version import __version__

open = open_dataset  # noqa: A001  (pz_dataset.open is the documented entry point)

__all__ = [
    "EPISODE_FIELDS",
    "FORMAT_VERSION",
    "Category",
    "Dataset",
    "DatasetFormatError",
    "DatasetView",
    "DatasetWriter",
    "Episode",
    "FormatVersionError",
    "ManifestEntry",
    "McapDataset",
    "SchemaError",
    "ShardError",
    "Split",
    "__version__",
    "open",
    "open_dataset",
]
