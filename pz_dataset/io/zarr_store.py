"""zarr v3 stores and codecs for the dataset's shards."""

from __future__ import annotations

from typing import Any

import zarr
from zarr.codecs import BloscCodec, Crc32cCodec

from pz_dataset.io.layout import Location
from pz_dataset.schema import Codec

#: zarr compressor for each schema codec. Chosen by tools/perf/compression.py
#: (figures in docs/performance.md).
CODEC_SETTINGS: dict[Codec, dict[str, Any]] = {
    Codec.LZ4HC: {"cname": "lz4hc", "clevel": 9, "shuffle": "shuffle"},
    Codec.LZ4HC_BIT: {"cname": "lz4hc", "clevel": 9, "shuffle": "bitshuffle"},
    Codec.ZSTD: {"cname": "zstd", "clevel": 3, "shuffle": "shuffle"},
}


def compressor_for(codec: Codec, dtype_size: int) -> BloscCodec:
    """The zarr Blosc codec for a schema codec and an item size [bytes]."""
    return BloscCodec(typesize=dtype_size, **CODEC_SETTINGS[codec])


def store_for(loc: Location, *parts: str, read_only: bool) -> zarr.abc.store.Store:
    """A zarr store for a folder under the dataset root."""
    if loc.is_local:
        return zarr.storage.LocalStore(loc.url_of(*parts), read_only=read_only)
    return zarr.storage.FsspecStore.from_url(loc.url_of(*parts), read_only=read_only)


def checksum_codec() -> Crc32cCodec:
    """The codec that appends a CRC-32C checksum to every chunk (zarr v3's ``crc32c``);
    zarr-python and :mod:`pz_dataset.io.fastread` check it on every read."""
    return Crc32cCodec()
