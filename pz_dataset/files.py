"""Writing local files so that nobody ever sees half of one.

Every file the toolkit writes on a local disk (docs tables, images, videos, USD
stages, checkpoints' JSON, reports) goes through this module: the content is
written to a hidden temporary name in the same folder, flushed, and renamed over
the final name with ``os.replace`` (atomic on POSIX and Windows). A failure at any
point removes the temporary file and leaves the old file, if any, untouched.

Shards and object stores go through :class:`pz_dataset.io.layout.Location`, whose
``write_text_atomic`` uses :func:`write_bytes_atomic` for local folders.
"""
from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: the prefix of every temporary name (readers, validators and ``pz repair`` skip
#: names that start with it)
TMP_PREFIX = ".tmp-"

__all__ = ["TMP_PREFIX", "atomic_path", "write_bytes_atomic", "write_text_atomic"]


def _temp_name(final: Path) -> Path:
    # the suffix is kept so that writers that pick a format by extension still do
    return final.with_name(f"{TMP_PREFIX}{secrets.token_hex(4)}-{final.stem}{final.suffix}")


@contextmanager
def atomic_path(final: str | os.PathLike[str], *, fsync: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``final`` (same extension) to write to.

    When the block ends normally the temporary file is renamed to ``final``; when
    it raises (or is interrupted) the temporary file is removed and ``final`` is
    left as it was. The parent folder is created if needed. ``fsync`` flushes the
    file to disk before the rename (use it for data, not for reports).
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_name(final)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{final}: the writer produced no file at {tmp}")
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(final: str | os.PathLike[str], data: bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` to ``final`` atomically; return the final path."""
    final = Path(final)
    with atomic_path(final, fsync=fsync) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return final


def write_text_atomic(final: str | os.PathLike[str], text: str, *, fsync: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``final`` atomically; return the final path."""
    return write_bytes_atomic(final, text.encode("utf-8"), fsync=fsync)
