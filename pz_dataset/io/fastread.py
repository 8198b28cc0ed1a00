"""Direct chunk reads of the zarr v3 arrays this package writes, for the loader.

zarr-python 3 answers every synchronous read through its event-loop thread,
about 2 ms per call on this project's 2-core reference machine whatever the
size (benchmarks/perf/loader.py measures it). A training sample reads four
arrays, so that alone caps a worker near 125 samples/s. The loader therefore
reads chunk files itself for the layout the writer produces and that
docs/format.md specifies: a regular chunk grid, the default ``/`` chunk key
encoding, little-endian ``bytes`` and one Blosc or Zstd compressor. Each
array's ``zarr.json`` is parsed and checked; an array outside that subset
falls back to zarr-python, so the result is always what zarr would return
(tests compare the two).
"""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from typing import Any

import numcodecs
import numcodecs.blosc
import numcodecs.zstd
import numpy as np
import zarr

from pz_dataset.io.layout import Location
from pz_dataset.io.zarr_store import store_for

#: Arrays up to this size in one chunk stay decoded in the reader cache [bytes].
SMALL_ARRAY_BYTES = 4096

_DTYPES = {"bool": "|b1", "uint8": "|u1", "uint16": "<u2", "int32": "<i4", "float32": "<f4",
           "int64": "<i8", "float64": "<f8", "uint32": "<u4", "int16": "<i2", "int8": "|i1"}


class UnsupportedLayout(Exception):
    """The array uses a zarr feature the direct reader does not implement."""


class ArrayChunks:
    """One zarr v3 array read chunk by chunk through fsspec."""

    def __init__(self, loc: Location, path: str):
        self.loc = loc
        self.path = path  # relative to the dataset root
        meta = json.loads(loc.fs.cat_file(loc.join(path, "zarr.json")))
        if meta.get("zarr_format") != 3 or meta.get("node_type") != "array":
            raise UnsupportedLayout(f"{path}: not a zarr v3 array")
        grid = meta["chunk_grid"]
        if grid.get("name") != "regular":
            raise UnsupportedLayout(f"{path}: chunk grid {grid.get('name')}")
        enc = meta["chunk_key_encoding"]
        separator = enc.get("configuration", {}).get("separator", "/")
        if enc.get("name") != "default" or separator != "/":
            raise UnsupportedLayout(f"{path}: chunk key encoding {enc}")
        if meta["data_type"] not in _DTYPES:
            raise UnsupportedLayout(f"{path}: data type {meta['data_type']}")
        self.dtype = np.dtype(_DTYPES[meta["data_type"]])
        self.shape = tuple(meta["shape"])
        self.chunks = tuple(grid["configuration"]["chunk_shape"])
        codecs = meta["codecs"]
        if not codecs or codecs[0]["name"] != "bytes":
            raise UnsupportedLayout(f"{path}: first codec is not 'bytes'")
        endian = codecs[0].get("configuration", {}).get("endian", "little")
        if endian != "little" and self.dtype.itemsize > 1:
            raise UnsupportedLayout(f"{path}: big-endian data")
        self._decoders = []  # plain functions: the codec classes add per-call checks
        for c in codecs[1:]:
            if c["name"] == "blosc":
                self._decoders.append(numcodecs.blosc.decompress)
            elif c["name"] == "zstd":
                self._decoders.append(numcodecs.zstd.decompress)
            elif c["name"] == "gzip":
                self._decoders.append(numcodecs.GZip().decode)
            else:
                raise UnsupportedLayout(f"{path}: codec {c['name']}")
        self._decoders.reverse()
        self._nbytes = math.prod(self.chunks) * self.dtype.itemsize
        self._prefix = loc.join(path, "c") + "/"
        # a tiny single-chunk array (K, cond_tracks, ...) is kept once decoded
        self._keep = self._nbytes <= SMALL_ARRAY_BYTES and self.chunks == self.shape
        self._kept: np.ndarray | None = None

    def chunk(self, coords: tuple[int, ...]) -> np.ndarray:
        """Decoded chunk at grid ``coords`` (full chunk shape, edge padding included)."""
        if self._kept is not None:
            return self._kept
        key = self._prefix + "/".join(map(str, coords))
        try:
            if self.loc.is_local:  # plain open(): a tenth of fsspec's per-call cost
                with open(key, "rb") as f:
                    raw: Any = f.read()
            else:
                raw = self.loc.fs.cat_file(key)
        except FileNotFoundError:  # the writer writes every chunk: a missing one is damage
            raise FileNotFoundError(f"chunk {key} is missing") from None
        for decode in self._decoders:
            raw = decode(raw)
        if len(raw) != self._nbytes:
            raise ValueError(f"{key}: decoded {len(raw)} bytes, expected {self._nbytes}")
        out = np.frombuffer(raw, dtype=self.dtype).reshape(self.chunks)
        if self._keep:
            self._kept = out
        return out

    def read(self, selection: tuple[slice, ...]) -> np.ndarray:
        """Basic slicing (step 1, one slice per dimension, missing ones = all).

        The result may be a read-only view of decoded chunk memory.
        """
        sel = list(selection) + [slice(None)] * (len(self.shape) - len(selection))
        starts, stops = [], []
        for s, n in zip(sel, self.shape, strict=True):
            a, b, step = s.indices(n)
            if step != 1:
                raise ValueError("only step-1 slices")
            starts.append(a)
            stops.append(max(a, b))
        if any(b <= a for a, b in zip(starts, stops, strict=True)):
            return np.empty([b - a for a, b in zip(starts, stops, strict=True)], dtype=self.dtype)
        ranges = [range(a // c, (b - 1) // c + 1)
                  for a, b, c in zip(starts, stops, self.chunks, strict=True)]
        multi = [i for i, r in enumerate(ranges) if len(r) > 1]
        if len(multi) <= 1:  # the loader's case: chunks along one axis at most
            axis = multi[0] if multi else 0
            first = [r[0] for r in ranges]
            parts = []
            for ci in ranges[axis]:
                first[axis] = ci
                parts.append(self.chunk(tuple(first)))
            block = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=axis)
            return block[tuple(slice(a - r[0] * c, b - r[0] * c) for a, b, r, c
                               in zip(starts, stops, ranges, self.chunks, strict=True))]
        out = np.empty([b - a for a, b in zip(starts, stops, strict=True)], dtype=self.dtype)
        for coords in np.ndindex(*[len(r) for r in ranges]):
            cc = tuple(r[i] for r, i in zip(ranges, coords, strict=True))
            src, dst = [], []
            for ci, a, b, c in zip(cc, starts, stops, self.chunks, strict=True):
                lo, hi = max(a, ci * c), min(b, (ci + 1) * c)
                src.append(slice(lo - ci * c, hi - ci * c))
                dst.append(slice(lo - a, hi - a))
            out[tuple(dst)] = self.chunk(cc)[tuple(src)]
        return out


class _ZarrFallback:
    def __init__(self, loc: Location, path: str):
        shard, rest = path.split("/", 1)[1].split("/", 1)
        group = zarr.open_group(store_for(loc, "shards", shard, read_only=True), mode="r")
        self._arr = group[rest]
        self.shape = self._arr.shape

    def read(self, selection: tuple[slice, ...]) -> np.ndarray:
        return np.asarray(self._arr[selection])


class ChunkCache:
    """Bounded LRU of parsed array readers, keyed by array path.

    Holds at most ``max_arrays`` readers; each keeps at most one decoded chunk
    of :data:`SMALL_ARRAY_BYTES`, so the cache stays within a few tens of MB.
    """

    def __init__(self, loc: Location, max_arrays: int = 4096):
        self.loc = loc
        self.max_arrays = max_arrays
        self._readers: OrderedDict[str, ArrayChunks | _ZarrFallback] = OrderedDict()

    def array(self, path: str) -> ArrayChunks | _ZarrFallback:
        r = self._readers.get(path)
        if r is None:
            try:
                r = ArrayChunks(self.loc, path)
            except UnsupportedLayout:
                r = _ZarrFallback(self.loc, path)
            self._readers[path] = r
            if len(self._readers) > self.max_arrays:
                self._readers.popitem(last=False)
        else:
            self._readers.move_to_end(path)
        return r

    def read(self, path: str, *selection: slice) -> np.ndarray:
        return self.array(path).read(tuple(selection))
