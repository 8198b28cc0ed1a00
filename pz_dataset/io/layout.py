"""Names and paths of a dataset folder, and the file-system plumbing under them.

A dataset folder (a local path or any fsspec URL)::

    DATASET/
      info.json                 format version, counts, generator configs, creation facts
      manifest.jsonl            header line, then one JSON line per committed episode
      stats.json                per-feature min, max, mean, std, count (LeRobot's layout)
      README.md                 the dataset card (license, features, splits, configs, citation)
      index/<split>.jsonl       one JSON line per episode of the split (the manifest's
                                columns but shard): the card's ``configs`` block names them
      shards/
        w0-000000.zarr/         a zarr v3 group holding many episodes
          zarr.json             attributes["pz"]: format version, shard name, entries,
                                episode_stats (each episode's statistics)
          episodes/
            <episode_id>/       one group per episode; attributes["meta"] = episode meta
              rgb/  depth/  instance/  K/  cam_to_world/  track_uv/  tracks/
              visible/  point_instance/  point_part/  cond_tracks/  cond_idx/  actuators/
        .tmp-w0-000001-<hex>.zarr/   a shard being written: never read

The manifest is authoritative: an episode exists when its line is in
``manifest.jsonl``. Shards appear only complete (written under a ``.tmp-`` name,
then renamed), and the manifest and info files are replaced whole. Every rename
of a local folder goes through ``os.replace`` (tests/pz_dataset/test_faults.py stops a
writer at each one).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import uuid
from typing import Any

import fsspec
from fsspec.implementations.local import LocalFileSystem

from pz_dataset.errors import DatasetFormatError, UntrustedInputError
from pz_dataset.files import TMP_PREFIX, write_bytes_atomic
from pz_dataset.untrusted import read_no_follow

log = logging.getLogger(__name__)

INFO_FILE = "info.json"
MANIFEST_FILE = "manifest.jsonl"
STATS_FILE = "stats.json"
CARD_FILE = "README.md"
#: the per-split episode index beside the card (pz_dataset.io.card.index_files)
INDEX_DIR = "index"
SHARDS_DIR = "shards"
SHARD_SUFFIX = ".zarr"
EPISODES_GROUP = "episodes"
#: the writers' lock file (pz_dataset.io.folder.acquire_lock)
LOCK_FILE = ".pz-writer.lock"
#: the largest metadata file read whole (manifest, info, stats, a shard's zarr.json)
MAX_METADATA_BYTES = 1 << 30

def shard_name(writer_tag: str, index: int) -> str:
    """Final name of a shard, e.g. ``w0-000003.zarr``."""
    return f"{writer_tag}-{index:06d}{SHARD_SUFFIX}"


def tmp_shard_name(writer_tag: str, index: int) -> str:
    return f"{TMP_PREFIX}{writer_tag}-{index:06d}-{uuid.uuid4().hex[:8]}{SHARD_SUFFIX}"


def episode_path(episode_id: str) -> str:
    """Path of an episode's group inside its shard."""
    return f"{EPISODES_GROUP}/{episode_id}"


class Location:
    """A dataset root as an fsspec file system plus a path on it."""

    def __init__(self, path_or_url: str | os.PathLike[str]):
        text = os.fspath(path_or_url)
        self.url = text
        self.fs, self.root = fsspec.core.url_to_fs(text)
        self.root = self.root.rstrip("/") or "/"
        self.is_local = isinstance(self.fs, LocalFileSystem)

    def join(self, *parts: str) -> str:
        return "/".join([self.root, *parts])

    def url_of(self, *parts: str) -> str:
        """URL (or local path) of a path under the root, for zarr's stores."""
        if self.is_local:
            return os.path.join(self.root, *parts)
        protocol = self.fs.protocol[0] if isinstance(self.fs.protocol, tuple) else self.fs.protocol
        return f"{protocol}://" + self.join(*parts).lstrip("/")

    def exists(self, *parts: str) -> bool:
        return self.fs.exists(self.join(*parts))

    def read_bytes(self, *parts: str, max_bytes: int = MAX_METADATA_BYTES) -> bytes:
        """A metadata file's bytes, at most ``max_bytes``. On a local disk the file
        must be a regular file reached without a symbolic link below the root
        (:func:`pz_dataset.untrusted.read_no_follow`).

        Raises:
            FileNotFoundError: nothing there. DatasetFormatError: a link, not a
                regular file, or larger than ``max_bytes``.
        """
        rel = "/".join(parts)
        if self.is_local:
            try:
                return read_no_follow(self.root, rel, max_bytes)
            except UntrustedInputError as exc:
                raise DatasetFormatError(f"{self.url}/{exc}") from None
        with self.fs.open(self.join(*parts), "rb") as f:
            data = f.read(max_bytes + 1)
        if len(data) > max_bytes:
            raise DatasetFormatError(f"{self.url}/{rel}: more than {max_bytes:,} bytes")
        return data

    def read_text(self, *parts: str) -> str:
        """A metadata file as UTF-8 text (:meth:`read_bytes`'s rules)."""
        data = self.read_bytes(*parts)
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DatasetFormatError(f"{self.url}/{'/'.join(parts)}: not UTF-8 text "
                                     f"({exc.reason} at byte {exc.start})") from None

    def is_link(self, *parts: str) -> bool:
        """Whether a local path under the root is a symbolic link (never on object
        stores, which have none)."""
        return self.is_local and os.path.islink(self.join(*parts))

    def remove(self, *parts: str) -> None:
        """Delete a file or folder under the root; a symbolic link is removed itself,
        never what it points to."""
        path = self.join(*parts)
        if self.is_link(*parts):
            os.unlink(path)
        else:
            self.fs.rm(path, recursive=True)

    def write_text_atomic(self, text: str, *parts: str) -> None:
        """Write a file so that readers see the old or the new content, never half."""
        final = self.join(*parts)
        parent = final.rsplit("/", 1)[0]
        tmp = f"{parent}/{TMP_PREFIX}{uuid.uuid4().hex[:8]}-{final.rsplit('/', 1)[1]}"
        self.fs.makedirs(parent, exist_ok=True)
        data = text.encode("utf-8")
        if self.is_local:  # disk full, interrupted: no temporary file is left
            write_bytes_atomic(final, data, fsync=True)
        else:  # object stores: one PUT is atomic; rename where the fs has one
            self.fs.pipe_file(tmp, data)
            self.fs.mv(tmp, final)

    def rename_dir(self, src: str, dst: str) -> None:
        """Rename a directory (atomic on a local file system)."""
        if self.is_local:
            os.replace(src, dst)
        else:
            self.fs.mv(src, dst, recursive=True)

    def listdir(self, *parts: str) -> list[str]:
        """Base names of the entries of a directory ([] if it does not exist)."""
        path = self.join(*parts)
        if not self.fs.exists(path):
            return []
        names = self.fs.ls(path, detail=False)
        return sorted(n.rstrip("/").rsplit("/", 1)[-1] for n in names)

    def du(self, *parts: str) -> int:
        """Bytes stored under a path."""
        return int(self.fs.du(self.join(*parts), total=True))


def first_missing_folder(loc: Location) -> str | None:
    """The outermost folder of ``loc``'s root (the root, or a parent of it) that does
    not exist yet, which a writer would create; None if the root exists (a link
    counts as existing, even dangling)."""
    if not loc.is_local:
        return None if loc.fs.exists(loc.root) else loc.root
    path = os.path.abspath(loc.root)
    if os.path.lexists(path):
        return None
    while not os.path.lexists(os.path.dirname(path)):
        path = os.path.dirname(path)
    return path


def remove_created(loc: Location, top: str) -> None:
    """Remove ``top``, a folder this run created (:func:`first_missing_folder`), with what it
    holds."""
    log.info("nothing was written: removing %s, which this run created", top)
    try:
        if loc.is_local:
            shutil.rmtree(top)
        elif loc.fs.exists(top):
            loc.fs.rm(top, recursive=True)
    except FileNotFoundError:
        pass
    except OSError as exc:  # the run's own error is the one to report
        log.warning("cannot remove %s, which this run created: %s", top, exc)


def dumps_line(obj: dict[str, Any]) -> str:
    return json.dumps(obj, sort_keys=False, separators=(",", ":"), allow_nan=False)
