"""Reading an untrusted zarr v3 store (a leaderboard submission) without trusting it.

zarr-python reads whatever a store declares: any numcodecs codec, any chunk
grid, symlinks wherever they point, missing chunks as the fill value. A
submission is untrusted input, so it is read here instead, by a reader that
implements only the subset the benchmark accepts and bounds everything by
sizes the caller derives from the split:

- files: only regular files and folders under the store's root; a symbolic link
  anywhere (the root included) or any other kind of file (a FIFO, a device) is
  reported and never opened. On a local file system every path component is
  opened relative to its parent's descriptor with ``O_NOFOLLOW``, so a link
  swapped in after the listing is refused too. At most ``max_files`` entries
  are listed and every file is read only up to the size the caller allows;
- arrays: ``float32``, a regular chunk grid with at most ``max_chunks`` chunks,
  each chunk no larger than the array, the default ``/`` chunk key encoding,
  no storage transformer; codecs ``bytes`` (little-endian), then at most one of
  ``blosc``, ``zstd``, ``gzip``, then optionally ``crc32c``;
- decoding: the decoded size of every chunk is known before it is decoded
  (the Blosc header, the Zstandard frame header's content size, zlib's
  bounded ``max_length``) and must equal the chunk's size exactly; every chunk
  of the grid must be present (a missing chunk is an error, never zeros).

Nothing in a store is executed: JSON and raw array bytes only.
"""

from __future__ import annotations

import hashlib
import math
import os
import stat
from collections.abc import Iterator
from typing import Any

import numpy as np

from pz_dataset.errors import UntrustedInputError
from pz_dataset.io.layout import Location
from pz_dataset.untrusted import ALLOWED_COMPRESSORS as ALLOWED_CODECS
from pz_dataset.untrusted import check_codecs, load_json, read_no_follow
from pz_dataset.untrusted import decode_chunk as _decode_chunk

__all__ = ["ALLOWED_CODECS", "StoreError", "UntrustedStore", "check_array_meta", "decode_chunk"]



class StoreError(UntrustedInputError):
    """Something in the store is outside what the reader accepts; the message says what."""


class UntrustedStore:
    """A store's files, listed without following links, read with size bounds.

    Args:
        path: the store's root (a local path or an fsspec URL).
        max_files: list at most this many entries (files and folders); more is
            an error (:attr:`problems`).
    """

    def __init__(self, path: str | os.PathLike[str], *, max_files: int):
        self.loc = Location(path)
        self.problems: list[str] = []
        #: path relative to the root -> size [bytes], regular files only
        self.files: dict[str, int] = {}
        self.found = self._list(max_files)

    # -- listing --------------------------------------------------------------------

    def _list(self, max_files: int) -> bool:
        """Fill :attr:`files`; False when the root is not a usable folder."""
        if not self.loc.is_local:
            return self._list_remote(max_files)
        root = self.loc.root
        try:
            st = os.lstat(root)
        except OSError:
            self.problems.append("not found, or not a folder (a zarr group is expected)")
            return False
        if stat.S_ISLNK(st.st_mode):
            self.problems.append("the store's root is a symbolic link (links are not followed)")
            return False
        if not stat.S_ISDIR(st.st_mode):
            self.problems.append("not found, or not a folder (a zarr group is expected)")
            return False
        count = 0
        stack = [""]
        while stack:
            rel = stack.pop()
            try:
                with os.scandir(os.path.join(root, rel) if rel else root) as it:
                    entries = sorted(it, key=lambda e: e.name)
            except OSError as exc:
                self.problems.append(f"{rel or '.'}: cannot list ({exc.strerror})")
                continue
            for e in entries:
                count += 1
                if count > max_files:
                    self.problems.append(f"more than {max_files:,} files and folders; a "
                                         "submission of this split needs far fewer")
                    return True
                name = f"{rel}/{e.name}" if rel else e.name
                st = e.stat(follow_symlinks=False)
                if stat.S_ISLNK(st.st_mode):
                    self.problems.append(f"{name}: a symbolic link (links are not followed)")
                elif stat.S_ISDIR(st.st_mode):
                    stack.append(name)
                elif stat.S_ISREG(st.st_mode):
                    self.files[name] = int(st.st_size)
                else:
                    self.problems.append(f"{name}: not a regular file")
        return True

    def _list_remote(self, max_files: int) -> bool:
        fs, root = self.loc.fs, self.loc.root
        try:
            if not fs.isdir(root):
                raise FileNotFoundError(root)
            found = fs.find(root, detail=True, maxdepth=None)
        except (OSError, ValueError):
            self.problems.append("not found, or not a folder (a zarr group is expected)")
            return False
        if len(found) > max_files:
            self.problems.append(f"more than {max_files:,} files; a submission of this "
                                 "split needs far fewer")
            return True
        n = len(root.rstrip("/")) + 1
        for p, info in found.items():
            if info.get("type") == "file":
                self.files[p[n:]] = int(info.get("size") or 0)
            elif info.get("type") not in ("directory", None):
                self.problems.append(f"{p[n:]}: not a regular file")
        return True

    @property
    def total_bytes(self) -> int:
        return sum(self.files.values())

    # -- reading --------------------------------------------------------------------

    def read(self, rel: str, max_bytes: int) -> bytes:
        """The bytes of a listed file of at most ``max_bytes``.

        Raises:
            StoreError: not listed, too large, a link or not a regular file now.
        """
        size = self.files.get(rel)
        if size is None:
            raise StoreError(f"{rel}: missing")
        if size > max_bytes:
            raise StoreError(f"{rel}: {size:,} bytes, at most {max_bytes:,} expected")
        if not self.loc.is_local:
            data = self.loc.fs.cat_file(self.loc.join(rel), start=0, end=max_bytes + 1)
        else:
            data = _read_no_follow(self.loc.root, rel, max_bytes)
        if len(data) > max_bytes:
            raise StoreError(f"{rel}: more than {max_bytes:,} bytes")
        return data

    def read_json(self, rel: str, max_bytes: int) -> dict[str, Any]:
        raw = self.read(rel, max_bytes)
        try:
            data = load_json(raw, rel)
        except UntrustedInputError as exc:
            raise StoreError(str(exc)) from None
        if not isinstance(data, dict):
            raise StoreError(f"{rel}: not a JSON object")
        return data

    def sha256(self, max_file_bytes: int) -> str:
        """sha256 over every file: its relative path, size and bytes, in path order."""
        h = hashlib.sha256()
        for rel in sorted(self.files):
            data = self.read(rel, max_file_bytes)
            h.update(f"{rel}\0{len(data)}\0".encode())
            h.update(data)
        return h.hexdigest()

    def read_array(self, rel: str, shape: tuple[int, ...], *, max_chunks: int,
                   max_meta_bytes: int = 1 << 16) -> np.ndarray:
        """A float32 array of exactly ``shape`` from the array folder ``rel``.

        Raises:
            StoreError: the array's metadata, codecs, chunk grid or a chunk is not
                what the reader accepts; the message says which.
        """
        meta = self.read_json(f"{rel}/zarr.json", max_meta_bytes)
        chunks, decoders = check_array_meta(meta, shape, max_chunks)
        grid = [math.ceil(s / c) for s, c in zip(shape, chunks, strict=True)]
        nbytes = math.prod(chunks) * 4
        out = np.empty(shape, np.float32)
        for coords in np.ndindex(*grid):
            key = f"{rel}/c/" + "/".join(map(str, coords))
            raw = self.read(key, nbytes + 1024)  # compression never adds more
            data = decode_chunk(raw, decoders, nbytes, key)
            block = np.frombuffer(data, "<f4").reshape(chunks)
            dst = tuple(slice(i * c, min((i + 1) * c, s))
                        for i, c, s in zip(coords, chunks, shape, strict=True))
            out[dst] = block[tuple(slice(0, d.stop - d.start) for d in dst)]
        return out

    def array_folders(self, prefix: str) -> Iterator[str]:
        """Names of the folders directly under ``prefix`` that hold a ``zarr.json``."""
        seen = set()
        for rel in self.files:
            if rel.startswith(prefix + "/"):
                parts = rel[len(prefix) + 1:].split("/")
                if len(parts) == 2 and parts[1] == "zarr.json" and parts[0] not in seen:
                    seen.add(parts[0])
                    yield parts[0]


def _read_no_follow(root: str, rel: str, max_bytes: int) -> bytes:
    """Read ``root/rel`` with :func:`pz_dataset.untrusted.read_no_follow`'s rules."""
    try:
        return read_no_follow(root, rel, max_bytes)
    except FileNotFoundError:
        raise StoreError(f"{rel}: missing") from None
    except UntrustedInputError as exc:
        raise StoreError(str(exc)) from None


def check_array_meta(meta: dict[str, Any], shape: tuple[int, ...], max_chunks: int
                      ) -> tuple[tuple[int, ...], list[str]]:
    """Chunk shape and compressor names of an accepted array, else :class:`StoreError`."""
    if meta.get("zarr_format") != 3 or meta.get("node_type") != "array":
        raise StoreError("not a zarr v3 array")
    if meta.get("data_type") != "float32":
        raise StoreError(f"dtype {meta.get('data_type')}, expected float32")
    found = meta.get("shape")
    if not isinstance(found, list) or tuple(found) != tuple(shape):
        raise StoreError(f"shape {tuple(found) if isinstance(found, list) else found}, "
                         f"expected {tuple(shape)} (samples, frames, points, xyz)")
    if meta.get("storage_transformers"):
        raise StoreError("storage transformers are not accepted")
    grid = meta.get("chunk_grid") or {}
    chunks = (grid.get("configuration") or {}).get("chunk_shape")
    if grid.get("name") != "regular" or not isinstance(chunks, list) or len(chunks) != len(shape):
        raise StoreError(f"chunk grid {grid.get('name')!r}: only a regular grid is accepted")
    if not all(isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= max(s, 1)
               for c, s in zip(chunks, shape, strict=True)):
        raise StoreError(f"chunk shape {chunks}: each entry must be 1..the array's extent")
    count = math.prod(math.ceil(s / c) for s, c in zip(shape, chunks, strict=True))
    if count > max_chunks:
        raise StoreError(f"{count:,} chunks, at most {max_chunks} accepted (write larger "
                         "chunks, e.g. one per array)")
    enc = meta.get("chunk_key_encoding") or {}
    if enc.get("name") != "default" or (enc.get("configuration") or {}).get(
            "separator", "/") != "/":
        raise StoreError(f"chunk key encoding {enc}: only 'default' with '/' is accepted")
    try:
        names = check_codecs(meta.get("codecs"), 4)
    except UntrustedInputError as exc:
        raise StoreError(str(exc)) from None
    return tuple(chunks), names


def decode_chunk(raw: bytes, decoders: list[str], nbytes: int, where: str) -> bytes:
    """Undo the codecs ``decoders`` (in encoding order) of one chunk whose decoded size
    must be ``nbytes``; the size is known before anything is decompressed
    (:func:`pz_dataset.untrusted.decode_chunk`)."""
    try:
        return bytes(_decode_chunk(raw, decoders, nbytes, where))
    except UntrustedInputError as exc:
        raise StoreError(str(exc)) from None
