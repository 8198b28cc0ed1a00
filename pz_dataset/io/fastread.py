"""Direct chunk reads of the zarr v3 arrays this package writes, for the loader.

zarr-python 3 answers every synchronous read through its event-loop thread,
about 2 ms per call on this project's 2-core reference machine whatever the
size (benchmarks/perf/loader.py measures it). A training sample reads four
arrays, so that alone caps a worker near 125 samples/s. The loader therefore
reads chunk files itself for the layout the writer produces and that
docs/format.md specifies: a regular chunk grid, the default ``/`` chunk key
encoding, little-endian ``bytes``, one Blosc or Zstd compressor and the
``crc32c`` checksum codec (format 1.1). Each array's ``zarr.json`` is parsed
and checked; an array outside that subset falls back to zarr-python, so the
result is always what zarr would return (tests compare the two).

Every read is checked, in both paths: an array whose dtype or shape is not the
one the caller expects (the schema's, at the manifest's dimensions) raises
:class:`ArrayMismatch` when it is opened; a chunk file that is missing raises
instead of reading as the fill value; a chunk whose CRC-32C does not match, or
whose decoded size is not the chunk's, raises. The checksum costs one pass of
``google_crc32c`` (hardware CRC) over the compressed bytes.
"""

from __future__ import annotations

import json
import math
import struct
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import google_crc32c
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


class ArrayMismatch(ValueError):
    """An array's dtype or shape on disk is not the expected one (damaged metadata)."""


class ChunkError(ValueError):
    """A chunk file is missing, fails its checksum or decodes to the wrong size."""


#: what a caller expects of an array: (dtype, shape)
Expect = tuple[np.dtype, tuple[int, ...]]


def check_array(path: str, dtype: np.dtype, shape: tuple[int, ...],
                expect: Expect | None) -> None:
    """Raise :class:`ArrayMismatch` unless ``dtype`` and ``shape`` are ``expect``'s."""
    if expect is None:
        return
    want_dtype, want_shape = expect
    if dtype != want_dtype or tuple(shape) != tuple(want_shape):
        raise ArrayMismatch(f"{path}: stored as {dtype} {tuple(shape)}, the manifest and "
                            f"schema say {np.dtype(want_dtype)} {tuple(want_shape)}")


def _strip_crc32c(raw: Any) -> memoryview:
    """The payload of a chunk that ends with its CRC-32C (little-endian), checked."""
    view = memoryview(raw)
    if len(view) < 4:
        raise ChunkError("chunk shorter than its crc32c checksum")
    body = view[:-4]
    if google_crc32c.value(body) != struct.unpack("<I", view[-4:])[0]:
        raise ChunkError("crc32c checksum mismatch (the chunk's bytes are damaged)")
    return body


class ArrayChunks:
    """One zarr v3 array read chunk by chunk through fsspec."""

    def __init__(self, loc: Location, path: str, expect: Expect | None = None):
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
        check_array(path, self.dtype, self.shape, expect)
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
            elif c["name"] == "crc32c" and c is codecs[-1]:
                self._decoders.append(_strip_crc32c)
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
            raise ChunkError(f"chunk {key} is missing") from None
        try:
            for decode in self._decoders:
                raw = decode(raw)
        except ChunkError as exc:
            raise ChunkError(f"{key}: {exc}") from None
        except Exception as exc:  # a damaged compressed stream, whatever the codec says
            raise ChunkError(f"{key}: cannot decode ({type(exc).__name__}: {exc})") from exc
        if len(raw) != self._nbytes:
            raise ChunkError(f"{key}: decoded {len(raw)} bytes, expected {self._nbytes}")
        out = np.frombuffer(raw, dtype=self.dtype).reshape(self.chunks)
        if self._keep:
            self._kept = out
        return out

    def read(self, selection: tuple[slice, ...], out: np.ndarray | None = None) -> np.ndarray:
        """Basic slicing (step 1, one slice per dimension, missing ones = all).

        Without ``out`` the result may be a read-only view of decoded chunk memory;
        with ``out`` (any writable array of the selection's shape) it is copied there
        piece by piece and ``out`` is returned.
        """
        nd = len(self.shape)
        starts, stops = [0] * nd, list(self.shape)
        for i, s in enumerate(selection):
            a, b, step = s.indices(self.shape[i])
            if step != 1:
                raise ValueError("only step-1 slices")
            starts[i], stops[i] = a, max(a, b)
        shape = [b - a for a, b in zip(starts, stops, strict=True)]
        if out is not None and tuple(out.shape) != tuple(shape):
            raise ValueError(f"{self.path}: out has shape {out.shape}, the selection {shape}")
        if 0 in shape:
            return np.empty(shape, dtype=self.dtype) if out is None else out
        first = [a // c for a, c in zip(starts, self.chunks, strict=True)]
        last = [(b - 1) // c for b, c in zip(stops, self.chunks, strict=True)]
        multi = [i for i in range(nd) if last[i] > first[i]]
        # the selection inside each chunk, for axes that stay in one chunk
        inner = [slice(a - f * c, b - f * c)
                 for a, b, f, c in zip(starts, stops, first, self.chunks, strict=True)]
        if not multi:  # one chunk: a view of it, or a copy into out
            view = self.chunk(tuple(first))[tuple(inner)]
            if out is None:
                return view
            out[...] = view
            return out
        if out is None:
            out = np.empty(shape, dtype=self.dtype)
        if len(multi) == 1:  # the loader's case: chunks along one axis, copied in turn
            ax, c = multi[0], self.chunks[multi[0]]
            coords, src, dst = list(first), list(inner), [slice(None)] * nd
            for ci in range(first[ax], last[ax] + 1):
                lo, hi = max(starts[ax], ci * c), min(stops[ax], (ci + 1) * c)
                coords[ax] = ci
                src[ax] = slice(lo - ci * c, hi - ci * c)
                dst[ax] = slice(lo - starts[ax], hi - starts[ax])
                out[tuple(dst)] = self.chunk(tuple(coords))[tuple(src)]
            return out
        for grid in np.ndindex(*[b - a + 1 for a, b in zip(first, last, strict=True)]):
            cc = tuple(f + i for f, i in zip(first, grid, strict=True))
            src, dst = [], []
            for ci, a, b, c in zip(cc, starts, stops, self.chunks, strict=True):
                lo, hi = max(a, ci * c), min(b, (ci + 1) * c)
                src.append(slice(lo - ci * c, hi - ci * c))
                dst.append(slice(lo - a, hi - a))
            out[tuple(dst)] = self.chunk(cc)[tuple(src)]
        return out


class _ZarrFallback:
    """zarr-python for a layout the direct reader does not implement, with the same
    checks: the expected dtype and shape, and every chunk file present."""

    def __init__(self, loc: Location, path: str, expect: Expect | None = None):
        shard, rest = path.split("/", 1)[1].split("/", 1)
        group = zarr.open_group(store_for(loc, "shards", shard, read_only=True), mode="r")
        self._arr = group[rest]
        self.shape = self._arr.shape
        self.dtype = self._arr.dtype
        check_array(path, self._arr.dtype, self.shape, expect)
        expected = self._arr.nchunks
        found = sum(1 for p in loc.fs.find(loc.join(path))
                    if not p.rstrip("/").endswith("zarr.json"))
        if found < expected:
            raise ChunkError(f"{path}: {expected - found} of {expected} chunk files missing")

    def read(self, selection: tuple[slice, ...], out: np.ndarray | None = None) -> np.ndarray:
        data = np.asarray(self._arr[selection])
        if out is None:
            return data
        out[...] = data
        return out


class ChunkCache:
    """Bounded LRU of parsed array readers, keyed by array path.

    Holds at most ``max_arrays`` readers; each keeps at most one decoded chunk
    of :data:`SMALL_ARRAY_BYTES`, so the cache stays within a few tens of MB.


    Args:
        loc: the dataset root.
        max_arrays: readers kept at most.
        expect: what the array at a path must be, ``(dtype, shape)`` (None: any),
            checked once when its reader is made.
    """

    def __init__(self, loc: Location, max_arrays: int = 4096, *,
                 expect: Callable[[str], Expect | None] | None = None):
        self.loc = loc
        self.max_arrays = max_arrays
        self._expect = expect
        self._readers: OrderedDict[str, ArrayChunks | _ZarrFallback] = OrderedDict()

    def array(self, path: str) -> ArrayChunks | _ZarrFallback:
        r = self._readers.get(path)
        if r is None:
            expect = self._expect(path) if self._expect is not None else None
            try:
                r = ArrayChunks(self.loc, path, expect)
            except UnsupportedLayout:
                r = _ZarrFallback(self.loc, path, expect)
            self._readers[path] = r
            if len(self._readers) > self.max_arrays:
                self._readers.popitem(last=False)
        else:
            self._readers.move_to_end(path)
        return r

    def read(self, path: str, *selection: slice, out: np.ndarray | None = None) -> np.ndarray:
        """The selection of the array at ``path``; see :meth:`ArrayChunks.read` for ``out``."""
        return self.array(path).read(tuple(selection), out)
