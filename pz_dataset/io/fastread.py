"""Direct chunk reads of the zarr v3 arrays this package writes, for every reader.

zarr-python 3 answers every synchronous read through its event-loop thread,
about 2 ms per call on this project's 2-core reference machine whatever the
size (tools/perf/loader.py measures it). A training sample reads four
arrays, so that alone caps a worker near 125 samples/s. The readers therefore
read chunk files themselves for the layout the writer produces and that
docs/format.md specifies: a regular chunk grid, the default ``/`` chunk key
encoding, little-endian ``bytes``, at most one Blosc, Zstd or gzip compressor
and the ``crc32c`` checksum codec (format 1.1).

A dataset is untrusted input (docs/format.md, "Datasets from strangers"), so this
is also the only way the toolkit reads a dataset's arrays, and everything is
checked, never assumed:

- each array's ``zarr.json`` is read with a size bound and parsed by
  :func:`pz_dataset.untrusted.load_json`; a layout outside the subset above (another
  codec, grid, key encoding or data type) is refused by name
  (:class:`UnsupportedLayout`), never handed to zarr-python's codecs;
- an array whose dtype or shape is not the one the caller expects (the schema's,
  at the manifest's dimensions) raises :class:`ArrayMismatch` when it is opened,
  and no chunk may be larger than the array;
- a chunk's decoded size is the chunk shape times the item size, and it is
  enforced before anything is decompressed (:func:`pz_dataset.untrusted.decode_chunk`:
  the Blosc header, the Zstandard frame's content size, zlib's bound), so a
  compression bomb is an error after its header is read, and a read allocates at
  most one chunk of the expected size;
- a chunk file that is missing raises instead of reading as the fill value; one
  whose CRC-32C does not match raises; on a local disk a chunk that is a symbolic
  link, or sits in a folder reached through one, is refused (the array's folders
  are resolved once per reader, the chunk is opened with ``O_NOFOLLOW``).

The checksum costs one pass of ``google_crc32c`` (hardware CRC) over the
compressed bytes.
"""

from __future__ import annotations

import errno
import math
import os
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

from pz_dataset.errors import FormatError
from pz_dataset.io.layout import Location
from pz_dataset.untrusted import (
    UntrustedInputError,
    check_codecs,
    decode_chunk,
    load_json,
    read_no_follow,
)

#: Arrays up to this size in one chunk stay decoded in the reader cache [bytes].
SMALL_ARRAY_BYTES = 4096
#: the largest array ``zarr.json`` read [bytes] (the writer's are under 2 kB)
MAX_ARRAY_META_BYTES = 1 << 16

_DTYPES = {"bool": "|b1", "uint8": "|u1", "uint16": "<u2", "int32": "<i4", "float32": "<f4",
           "int64": "<i8", "float64": "<f8", "uint32": "<u4", "int16": "<i2", "int8": "|i1"}


class UnsupportedLayout(FormatError, ValueError):
    """The array's ``zarr.json`` is unreadable or uses a zarr feature outside the
    subset the toolkit writes and reads (another codec, grid or key encoding)."""


class ArrayMismatch(FormatError, ValueError):
    """An array's dtype or shape on disk is not the expected one (damaged metadata)."""


class ChunkError(FormatError, ValueError):
    """A chunk file is missing, fails its checksum or decodes to the wrong size."""


#: bytes a compressed chunk may hold beyond its decoded size and 1/64 of it (headers)
_MAX_OVERHEAD = 1024
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)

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


class ArrayChunks:
    """One zarr v3 array read chunk by chunk through fsspec."""

    def __init__(self, loc: Location, path: str, expect: Expect | None = None):
        self.loc = loc
        self.path = path  # relative to the dataset root
        where = f"{path}/zarr.json"
        try:
            if loc.is_local:
                raw = read_no_follow(loc.root, where, MAX_ARRAY_META_BYTES)
            else:
                raw = loc.fs.cat_file(loc.join(where), start=0, end=MAX_ARRAY_META_BYTES + 1)
                if len(raw) > MAX_ARRAY_META_BYTES:
                    raise UnsupportedLayout(f"{where}: more than {MAX_ARRAY_META_BYTES:,} "
                                            "bytes")
            meta = load_json(raw, where)
        except FileNotFoundError:
            raise ChunkError(f"{where} is missing") from None
        except UntrustedInputError as exc:
            raise UnsupportedLayout(str(exc)) from None
        if not isinstance(meta, dict) or meta.get("zarr_format") != 3 \
                or meta.get("node_type") != "array":
            raise UnsupportedLayout(f"{path}: not a zarr v3 array")
        self.dtype, self.shape, self.chunks, names = _layout(path, meta)
        check_array(path, self.dtype, self.shape, expect)
        self._codecs = names
        self._nbytes = math.prod(self.chunks) * self.dtype.itemsize
        # what a compressed chunk may store at most: raw blocks plus headers
        self._max_stored = self._nbytes + self._nbytes // 64 + _MAX_OVERHEAD
        self._prefix = loc.join(path, "c") + "/"
        self._root_real = os.path.realpath(loc.root) if loc.is_local else ""
        self._checked_dirs: set[str] = set()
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
                self._check_dir(key.rsplit("/", 1)[0])
                raw: Any = _read_local(key, self._max_stored + 1)
            else:
                raw = self.loc.fs.cat_file(key, start=0, end=self._max_stored + 1)
        except FileNotFoundError:  # the writer writes every chunk: a missing one is damage
            raise ChunkError(f"chunk {key} is missing") from None
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise ChunkError(f"chunk {key} is a symbolic link (links are not "
                                 "followed)") from None
            raise
        if len(raw) > self._max_stored:
            raise ChunkError(f"{key}: more than {self._max_stored:,} bytes stored for a "
                             f"chunk of {self._nbytes:,}")
        try:
            data = decode_chunk(raw, self._codecs, self._nbytes, key)
        except UntrustedInputError as exc:
            raise ChunkError(str(exc)) from None
        out = np.frombuffer(data, dtype=self.dtype).reshape(self.chunks)
        out.flags.writeable = False  # may be the kept chunk: shared, never written
        if self._keep:
            self._kept = out
        return out

    def _check_dir(self, folder: str) -> None:
        """Refuse a chunk folder reached through a symbolic link (once per folder)."""
        if folder in self._checked_dirs:
            return
        rel = folder[len(self.loc.root):].lstrip("/")
        if os.path.realpath(folder) != os.path.join(self._root_real, rel):
            raise ChunkError(f"{rel}: reached through a symbolic link (links in a dataset "
                             "are not followed)")
        self._checked_dirs.add(folder)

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


def _read_local(path: str, limit: int) -> bytes:
    """At most ``limit`` bytes of a local file, opened with ``O_NOFOLLOW`` (raw
    ``os`` calls: a third of ``open()``'s cost for a small chunk)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | _CLOEXEC)
    try:
        data = os.read(fd, limit)
        while len(data) < limit and (more := os.read(fd, limit - len(data))):
            data += more
        return data
    finally:
        os.close(fd)


def _layout(path: str, meta: dict[str, Any]
            ) -> tuple[np.dtype, tuple[int, ...], tuple[int, ...], list[str]]:
    """dtype, shape, chunk shape and codec names of an array's ``zarr.json``, or
    :class:`UnsupportedLayout` naming what is outside the subset read."""
    dtype_name = meta.get("data_type")
    if not isinstance(dtype_name, str) or dtype_name not in _DTYPES:
        raise UnsupportedLayout(f"{path}: data type {dtype_name!r}")
    dtype = np.dtype(_DTYPES[dtype_name])
    shape, grid = meta.get("shape"), meta.get("chunk_grid")
    if not _ints(shape):
        raise UnsupportedLayout(f"{path}: shape {shape!r} is not a list of sizes")
    chunks = (grid.get("configuration") or {}).get("chunk_shape") \
        if isinstance(grid, dict) and isinstance(grid.get("configuration"), dict) else None
    if not isinstance(grid, dict) or grid.get("name") != "regular" or not _ints(chunks) \
            or len(chunks) != len(shape):
        raise UnsupportedLayout(f"{path}: chunk grid {grid!r} (a regular grid is read)")
    if not all(1 <= c <= max(s, 1) for c, s in zip(chunks, shape, strict=True)):
        raise UnsupportedLayout(f"{path}: chunk shape {chunks} is not 1..the array's "
                                f"extent {shape}")
    if meta.get("storage_transformers"):
        raise UnsupportedLayout(f"{path}: storage transformers")
    enc = meta.get("chunk_key_encoding")
    conf = enc.get("configuration") if isinstance(enc, dict) else None
    separator = conf.get("separator", "/") if isinstance(conf, dict) else "/"
    if not isinstance(enc, dict) or enc.get("name") != "default" or separator != "/":
        raise UnsupportedLayout(f"{path}: chunk key encoding {enc!r}")
    try:
        names = check_codecs(meta.get("codecs"), dtype.itemsize)
    except UntrustedInputError as exc:
        raise UnsupportedLayout(f"{path}: {exc}") from None
    return dtype, tuple(shape), tuple(chunks), names


def _ints(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(v, int) and not isinstance(v, bool) and 0 <= v < (1 << 40) for v in value)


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
        self._readers: OrderedDict[str, ArrayChunks] = OrderedDict()

    def array(self, path: str) -> ArrayChunks:
        r = self._readers.get(path)
        if r is None:
            expect = self._expect(path) if self._expect is not None else None
            r = ArrayChunks(self.loc, path, expect)
            self._readers[path] = r
            if len(self._readers) > self.max_arrays:
                self._readers.popitem(last=False)
        else:
            self._readers.move_to_end(path)
        return r

    def read(self, path: str, *selection: slice, out: np.ndarray | None = None) -> np.ndarray:
        """The selection of the array at ``path``; see :meth:`ArrayChunks.read` for ``out``."""
        return self.array(path).read(tuple(selection), out)
