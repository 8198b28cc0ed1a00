"""pz_dataset: the PointZero episode format, shards, validation and loaders.

The ground floor of the toolkit: it imports none of the other packages.

    >>> import pz_dataset
    >>> ds = pz_dataset.open("path/to/dataset")       # or "memory://...", "s3://..."
    >>> ep = ds[0]
    >>> ep.tracks.shape                                # (T, N, 3) float32, meters, world
"""

from pz_dataset.episode import Episode
from pz_dataset.io.metadata import DatasetFormatError, FormatVersionError
from pz_dataset.io.reader import Dataset, ShardError, open_dataset
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.schema import EPISODE_FIELDS, FORMAT_VERSION, Category, SchemaError, Split

__version__ = "0.1.0"

open = open_dataset  # noqa: A001  (pz_dataset.open is the documented entry point)

__all__ = [
    "EPISODE_FIELDS",
    "FORMAT_VERSION",
    "Category",
    "Dataset",
    "DatasetFormatError",
    "DatasetWriter",
    "Episode",
    "FormatVersionError",
    "SchemaError",
    "ShardError",
    "Split",
    "open",
    "open_dataset",
]
