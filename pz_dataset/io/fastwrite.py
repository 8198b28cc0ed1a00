"""Direct chunk writes of an episode's group: the writer's counterpart of :mod:`fastread`.

zarr-python 3 writes an array through its event-loop thread: per array a few
existence checks and a metadata write, per chunk an encode and a file write, each
handed to a thread and back. For the 13 arrays of an episode (about 40 chunks)
that costs more CPU time than the compression itself on this project's 2-core
reference machine (tools/perf/writer.py measures it). :func:`write_group`
therefore writes the files of the layout docs/format.md specifies itself:

- every ``zarr.json`` is made by zarr-python: an array's from the metadata of the
  field's array created in memory with the writer's arguments (once per field),
  given the episode's shape and chunk shape; a group's from
  :class:`zarr.core.group.GroupMetadata`;
- every chunk is encoded with the array's own codec chain as its ``zarr.json``
  states it, and refused by name if it is any other: ``bytes`` (little-endian),
  ``blosc`` (numcodecs, the configuration's cname, clevel, shuffle, blocksize and
  typesize), ``crc32c`` (Castagnoli, appended little-endian); a chunk at the
  array's edge is padded with the fill value to the full chunk shape; every
  chunk is written (``write_empty_chunks``), none for an empty array;
- the chunks are encoded and written by a thread pool (Blosc releases the GIL);
  on a local disk each file is written as ``<key>.<hex>.partial`` and renamed
  onto its key, as zarr's local store does; on other file systems the files go
  through the zarr store's ``set``;
- the group's ``zarr.json`` (with the meta) is written last, after every array.

The result is the same files, byte for byte, as zarr's own path
(:func:`pz_dataset.io.writer.write_episode_group_serial`;
tests/pz_dataset/test_writer_bytes.py compares whole dataset folders). When a
write fails, every other write of the episode is awaited before the first error
is raised, so none lands after the caller removed the group.
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import json
import math
import os
import struct
import threading
import uuid
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from typing import Any

import google_crc32c
import numcodecs
import numpy as np
import zarr
from zarr.core.buffer import default_buffer_prototype
from zarr.core.chunk_grids import RegularChunkGrid
from zarr.core.group import GroupMetadata
from zarr.core.metadata.v3 import ArrayV3Metadata
from zarr.core.sync import sync

from pz_dataset.errors import FormatError

#: zarr v3's names of Blosc's shuffle modes -> numcodecs' numbers
_SHUFFLES = {"noshuffle": 0, "shuffle": 1, "bitshuffle": 2}
#: at most this many encoding threads per process
MAX_THREADS = 8

ArrayKwargs = Callable[[str, tuple[int, ...], tuple[int, ...]], dict[str, Any]]


class UnsupportedCodecs(FormatError, ValueError):
    """An array's ``zarr.json`` names a codec chain :func:`write_group` does not encode."""


class _ArrayLayout:
    """What writing one array needs: its ``zarr.json`` bytes, chunk shape, dtype,
    fill value and chunk encoder (from the ``zarr.json``)."""

    __slots__ = ("blosc", "chunks", "dtype", "fill", "meta_bytes")

    def __init__(self, meta_bytes: bytes, where: str):
        self.meta_bytes = meta_bytes
        meta = json.loads(meta_bytes)
        self.dtype = np.dtype(meta["data_type"]).newbyteorder("<")
        grid = meta["chunk_grid"]
        key_encoding = meta["chunk_key_encoding"]
        if grid.get("name") != "regular" or key_encoding != {
                "name": "default", "configuration": {"separator": "/"}}:
            raise UnsupportedCodecs(f"{where}: chunk grid {grid.get('name')!r} and key "
                                    f"encoding {key_encoding}: regular and default '/' expected")
        self.chunks = tuple(int(c) for c in grid["configuration"]["chunk_shape"])
        self.fill = meta["fill_value"]
        names = [c.get("name") for c in meta["codecs"]]
        if names != ["bytes", "blosc", "crc32c"] or (
                meta["codecs"][0].get("configuration", {}).get("endian", "little") != "little"):
            raise UnsupportedCodecs(f"{where}: codecs {names}: bytes (little-endian), blosc, "
                                    "crc32c expected")
        conf = dict(meta["codecs"][1]["configuration"])
        conf["shuffle"] = _SHUFFLES[conf["shuffle"]]
        self.blosc = numcodecs.Blosc(cname=conf["cname"], clevel=conf["clevel"],
                                     shuffle=conf["shuffle"], blocksize=conf["blocksize"],
                                     typesize=conf["typesize"])

    def encode(self, block: np.ndarray) -> bytes:
        """One chunk's stored bytes: ``block`` (at most the chunk shape) padded with
        the fill value, little-endian C-order bytes, Blosc, then its CRC-32C."""
        if block.shape != self.chunks:
            full = np.full(self.chunks, self.fill, dtype=self.dtype)
            full[tuple(slice(0, n) for n in block.shape)] = block
            block = full
        raw = np.ascontiguousarray(block, dtype=self.dtype).reshape(-1).view(np.uint8)
        packed = self.blosc.encode(raw)
        return packed + struct.pack("<I", google_crc32c.value(packed))


@functools.lru_cache(maxsize=1024)
def _layout(name: str, shape: tuple[int, ...], chunks: tuple[int, ...],
            kwargs_of: ArrayKwargs) -> _ArrayLayout:
    """The layout of field ``name`` at ``shape``, from zarr-python's metadata of the
    field: the metadata of the array created in memory with the writer's arguments
    (once per field and rank), given this shape and chunk shape as zarr-python's
    own ``update_shape`` gives a resized array its shape."""
    template = _template(name, len(shape), kwargs_of)
    meta = dataclasses.replace(template, shape=shape,
                               chunk_grid=RegularChunkGrid(chunk_shape=chunks))
    meta_bytes = meta.to_buffer_dict(default_buffer_prototype())["zarr.json"].to_bytes()
    return _ArrayLayout(meta_bytes, name)


@functools.lru_cache(maxsize=64)
def _template(name: str, ndim: int, kwargs_of: ArrayKwargs) -> ArrayV3Metadata:
    ones = (1,) * ndim
    arr = zarr.create_array(zarr.storage.MemoryStore(), **kwargs_of(name, ones, ones))
    assert isinstance(arr.metadata, ArrayV3Metadata)
    return arr.metadata


def group_metadata(attributes: dict[str, Any]) -> bytes:
    """A zarr v3 group's ``zarr.json`` with ``attributes``, as zarr-python writes it."""
    meta = GroupMetadata(attributes=attributes, zarr_format=3)
    return meta.to_buffer_dict(default_buffer_prototype())["zarr.json"].to_bytes()


_pool_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None


def _executor() -> ThreadPoolExecutor:
    """This process's writing threads: as many as the cores it may use, at most
    :data:`MAX_THREADS`."""
    global _pool
    with _pool_lock:
        if _pool is None:
            try:
                cores = len(os.sched_getaffinity(0))
            except AttributeError:  # not on Linux
                cores = os.cpu_count() or 1
            _pool = ThreadPoolExecutor(max(1, min(MAX_THREADS, cores)),
                                       thread_name_prefix="pz-write")
        return _pool


def _forget_pool_after_fork() -> None:
    """A forked child has none of its parent's threads: it starts its own pool."""
    global _pool, _pool_lock
    _pool = None
    _pool_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool_after_fork)


def thread_count() -> int:
    """How many writing threads this process has."""
    return _executor()._max_workers


def submit(fn: Callable[..., Any], *args: Any) -> Future:
    """Run ``fn(*args)`` on this process's writing threads (numpy and hashlib work
    that can run beside the encoding: an episode's statistics and checksum)."""
    return _executor().submit(fn, *args)


def _put_local(path: str, data: bytes) -> int:
    """Write a file as zarr's local store does: a ``.partial`` file renamed onto it."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = f"{path}.{uuid.uuid4().hex}.partial"
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return len(data)


def _chunk_regions(shape: tuple[int, ...], chunks: tuple[int, ...]
                   ) -> list[tuple[tuple[int, ...], tuple[slice, ...]]]:
    """Grid coordinates and array region of every chunk of an array (C order)."""
    grid = [math.ceil(n / c) for n, c in zip(shape, chunks, strict=True)]
    return [(idx, tuple(slice(i * c, min((i + 1) * c, n))
                        for i, c, n in zip(idx, chunks, shape, strict=True)))
            for idx in np.ndindex(*grid)]


def _key(root: zarr.Group, *parts: str) -> str:
    """The store key of a path below ``root``."""
    return "/".join(p for p in (root.store_path.path, *parts) if p)


def ensure_group(root: zarr.Group, path: str) -> None:
    """Make the empty group ``path`` below ``root`` unless something is there (what
    ``root.require_group(path)`` leaves, without a trip into zarr's event loop when
    the group exists on a local disk)."""
    store = root.store
    key = _key(root, path, "zarr.json")
    if isinstance(store, zarr.storage.LocalStore):
        if not os.path.exists(os.path.join(str(store.root), key)):
            _put_local(os.path.join(str(store.root), key), group_metadata({}))
        return
    root.require_group(path)


def write_group(root: zarr.Group, group_path: str, attributes: dict[str, Any],
                arrays: dict[str, np.ndarray], chunks: dict[str, tuple[int, ...]],
                kwargs_of: ArrayKwargs) -> int:
    """Write the group ``group_path`` (below ``root``, a shard's root group) holding
    ``arrays`` (name -> data, chunked as ``chunks`` says) and ``attributes``;
    returns the bytes stored under it.

    ``kwargs_of(name, shape, chunks)`` gives ``zarr.create_array``'s arguments for
    an array (the group's parents must exist, as zarr's ``create_group`` requires).

    Raises:
        UnsupportedCodecs: an array's codecs are not the chain above.
        OSError: a write failed (after every other write of the group ended).
    """
    prefix = _key(root, group_path)
    files: list[tuple[str, Callable[[], bytes]]] = []
    for name, data in arrays.items():
        layout = _layout(name, tuple(data.shape), tuple(chunks[name]), kwargs_of)
        files.append((f"{prefix}/{name}/zarr.json", functools.partial(bytes, layout.meta_bytes)))
        if data.size:
            for idx, region in _chunk_regions(data.shape, layout.chunks):
                key = f"{prefix}/{name}/c/" + "/".join(map(str, idx))
                files.append((key, functools.partial(layout.encode, data[region])))
    group_bytes = group_metadata(attributes)
    store = root.store
    pool = _executor()
    if isinstance(store, zarr.storage.LocalStore):
        base = str(store.root)

        def task(key: str, make: Callable[[], bytes]) -> int:
            return _put_local(os.path.join(base, key), make())

        futures = [pool.submit(task, key, make) for key, make in files]
        total = _gather(futures)
        return total + _put_local(os.path.join(base, f"{prefix}/zarr.json"), group_bytes)
    encoded = _gather_values([pool.submit(make) for _, make in files])
    items = [(key, data) for (key, _), data in zip(files, encoded, strict=True)]
    items.append((f"{prefix}/zarr.json", group_bytes))
    sync(_set_all(store, items[:-1]))
    sync(_set_all(store, items[-1:]))
    return sum(len(d) for _, d in items)


async def _set_all(store: zarr.abc.store.Store, items: list[tuple[str, bytes]]) -> None:
    proto = default_buffer_prototype()
    results = await asyncio.gather(*(store.set(k, proto.buffer.from_bytes(d)) for k, d in items),
                                   return_exceptions=True)
    for r in results:
        if isinstance(r, BaseException):
            raise r


def _gather_values(futures: list[Future]) -> list[Any]:
    """The futures' results once all have ended; the first error re-raised. An
    interruption while waiting cancels those not started and waits for the rest."""
    try:
        wait_futures(futures)
    except BaseException:
        for f in futures:
            f.cancel()
        wait_futures(futures)
        raise
    for f in futures:
        if f.exception() is not None:
            raise f.exception()
    return [f.result() for f in futures]


def _gather(futures: list[Future]) -> int:
    return sum(_gather_values(futures))
