"""pz_dataset: the PointZero episode format, shards, validation and loaders.

The ground floor of the toolkit: it imports none of the other packages.

    >>> import pz_dataset
    >>> ds = pz_dataset.open("path/to/dataset")       # or "memory://...", "s3://..."
    >>> ep = ds[0]
    >>> ep.tracks.shape                                # (T, N, 3) float32, meters, world
"""

from importlib import import_module
from typing import TYPE_CHECKING

from pz_dataset.version import __version__

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time, _LAZY below
    from pz_dataset.episode import Episode
    from pz_dataset.errors import DatasetFormatError, FormatVersionError, PZError, ShardError
    from pz_dataset.io.manifest import ManifestEntry
    from pz_dataset.io.mcap_episodes import McapDataset
    from pz_dataset.io.reader import Dataset, open_dataset
    from pz_dataset.io.view import DatasetView
    from pz_dataset.io.writer import DatasetWriter
    from pz_dataset.schema import EPISODE_FIELDS, FORMAT_VERSION, Category, SchemaError, Split

    open = open_dataset  # noqa: A001

#: public name -> the module that defines it; imported on first use (PEP 562), so
#: that ``import pz_dataset.cli`` (the ``pz`` command) does not import zarr and numpy
_LAZY = {
    "Episode": "pz_dataset.episode",
    "DatasetFormatError": "pz_dataset.errors",
    "FormatVersionError": "pz_dataset.errors",
    "PZError": "pz_dataset.errors",
    "ShardError": "pz_dataset.errors",
    "ManifestEntry": "pz_dataset.io.manifest",
    "McapDataset": "pz_dataset.io.mcap_episodes",
    "Dataset": "pz_dataset.io.reader",
    "open_dataset": "pz_dataset.io.reader",
    "DatasetView": "pz_dataset.io.view",
    "DatasetWriter": "pz_dataset.io.writer",
    "EPISODE_FIELDS": "pz_dataset.schema",
    "FORMAT_VERSION": "pz_dataset.schema",
    "Category": "pz_dataset.schema",
    "SchemaError": "pz_dataset.schema",
    "Split": "pz_dataset.schema",
}


def __getattr__(name: str):
    if name == "open":  # pz_dataset.open is the documented entry point
        name_in, module = "open_dataset", _LAZY["open_dataset"]
    elif name in _LAZY:
        name_in, module = name, _LAZY[name]
    else:
        raise AttributeError(f"module 'pz_dataset' has no attribute {name!r}")
    value = getattr(import_module(module), name_in)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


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
    "PZError",
    "SchemaError",
    "ShardError",
    "Split",
    "__version__",
    "open",
    "open_dataset",
]
