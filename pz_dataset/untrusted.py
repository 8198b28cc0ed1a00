"""Rules for reading files that may come from strangers, shared by every reader.

A downloaded dataset, a TAPVid-3D clip, a predictions file and the folder a writer is
pointed at are untrusted (docs/format.md, "Datasets from strangers"). Everything the
toolkit reads from them goes through one of these rules before it becomes a path,
Markdown, an allocation or a number:

- **JSON** (:func:`load_json`): nesting at most :data:`MAX_JSON_DEPTH` deep, whatever
  the parser's own limit; integers within 64 bits; no ``NaN`` or ``Infinity`` and no
  float that overflows; the result is data, never code. A violation is a
  :class:`MalformedJSON` naming the file.
- **Names** (:func:`check_id`, :func:`check_shard_name`): episode ids and shard names
  are ASCII letters, digits, ``-``, ``_`` and ``.``, never starting with ``.``, at
  most :data:`MAX_ID_LENGTH` characters, so they cannot be paths (``/abs``, ``..``),
  hidden files or control characters. :func:`path_inside` resolves an output path
  and refuses one that leaves its folder or is a link.
- **Files** (:func:`read_no_follow`, :func:`regular_file`): a symbolic link, a FIFO,
  a socket or a device is refused, never opened; every path component below the
  root is opened with ``O_NOFOLLOW`` relative to its parent, and a file is read only
  up to a size the caller derives from what it expects.
- **Chunks** (:func:`decode_chunk`): the codecs the toolkit writes and accepts
  (``blosc``, ``zstd``, ``gzip``, ``crc32c``); the decoded size is known before
  anything is decompressed (the Blosc header, the Zstandard frame header's content
  size, zlib's ``max_length``) and must equal what the caller's shape and dtype give,
  so a compression bomb is refused after reading its header, with no allocation
  beyond the chunk's expected size.

Everything here raises subclasses of :class:`UntrustedInputError` (a ``ValueError``).
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
import struct
import zlib
from pathlib import Path
from typing import Any

from pz_dataset.errors import UntrustedInputError

__all__ = [
    "ALLOWED_COMPRESSORS", "MAX_ID_LENGTH", "MAX_JSON_DEPTH", "ChunkDecodeError",
    "InvalidName", "LinkRefused", "MalformedJSON", "UntrustedInputError", "check_codecs",
    "check_id",
    "check_shard_name", "decode_chunk", "is_valid_id", "json_depth_ok", "load_json",
    "path_inside", "read_no_follow", "regular_file",
]

#: deepest JSON nesting accepted anywhere (the toolkit's own files nest at most 8)
MAX_JSON_DEPTH = 64
#: largest magnitude of a JSON integer accepted (64-bit signed)
MAX_JSON_INT = (1 << 63) - 1
#: longest episode id or shard name accepted [characters] (file names stay < 255 bytes)
MAX_ID_LENGTH = 200
#: bytes-to-bytes compressors accepted in chunks (at most one, after ``bytes``)
ALLOWED_COMPRESSORS = ("blosc", "zstd", "gzip")

_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_.")
_ZSTD_MAGIC = 0xFD2FB528
_BLOSC_HEADER = 16


class MalformedJSON(UntrustedInputError):
    """A JSON file or value is not valid, too deep, or holds a number out of range."""


class InvalidName(UntrustedInputError):
    """An id or name read from a file could be a path, or holds characters a name must not."""


class LinkRefused(UntrustedInputError):
    """A path is a symbolic link (or not a regular file) where the toolkit follows none."""


class ChunkDecodeError(UntrustedInputError):
    """A chunk's codecs, declared size or compressed stream is not what is expected."""


# -- JSON ---------------------------------------------------------------------------------

def _parse_int(text: str) -> int:
    digits = len(text) - (text[0] == "-")
    if digits > 19 or abs(value := int(text)) > MAX_JSON_INT:
        raise MalformedJSON(f"integer of {digits} digits is out of range (64-bit at most)")
    return value


def _parse_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise MalformedJSON(f"number {text[:40]} is out of range for a float")
    return value


def _parse_constant(text: str) -> Any:
    raise MalformedJSON(f"{text} is not a JSON number (NaN and Infinity are refused)")


def json_depth_ok(value: Any, max_depth: int = MAX_JSON_DEPTH) -> bool:
    """Whether ``value`` (parsed JSON) nests at most ``max_depth`` containers deep."""
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, dict):
            children: Any = v.values()
        elif isinstance(v, list):
            children = v
        else:
            continue
        if depth > max_depth:
            return False
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return True


def load_json(data: bytes | bytearray | str, where: str, *,
              max_depth: int = MAX_JSON_DEPTH) -> Any:
    """Parse untrusted JSON.

    Args:
        data: the text, or its UTF-8 bytes.
        where: what the text is (a file name), put at the start of every error.
        max_depth: containers nested deeper than this are refused.

    Raises:
        MalformedJSON: not UTF-8, not JSON, nested too deeply, an integer beyond 64
            bits, ``NaN``/``Infinity`` or a float that overflows; ``where`` is named.
    """
    try:
        text = data.decode("utf-8") if isinstance(data, bytes | bytearray) else data
        value = json.loads(text, parse_int=_parse_int, parse_float=_parse_float,
                           parse_constant=_parse_constant)
    except MalformedJSON as exc:
        raise MalformedJSON(f"{where}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise MalformedJSON(f"{where}: not UTF-8 text ({exc.reason} at byte {exc.start})"
                            ) from None
    except RecursionError:  # nesting deeper than the parser's own stack
        raise MalformedJSON(f"{where}: JSON nested too deeply (more than {max_depth} "
                            "levels)") from None
    except ValueError as exc:  # JSONDecodeError and int()'s digit limit
        raise MalformedJSON(f"{where}: not valid JSON ({exc})") from None
    if not json_depth_ok(value, max_depth):
        raise MalformedJSON(f"{where}: JSON nested too deeply (more than {max_depth} levels)")
    return value


# -- names and output paths ---------------------------------------------------------------

def is_valid_id(name: object) -> bool:
    """Whether ``name`` is a valid episode id: 1..:data:`MAX_ID_LENGTH` ASCII letters,
    digits, ``-``, ``_`` and ``.``, not starting with ``.``."""
    return (isinstance(name, str) and 0 < len(name) <= MAX_ID_LENGTH and name[0] != "."
            and _ID_CHARS.issuperset(name))


def _shown(name: object) -> str:
    text = repr(name)
    return text if len(text) <= 80 else text[:77] + "..."


def check_id(name: object, where: str, what: str = "episode id") -> str:
    """Return ``name`` if :func:`is_valid_id`, else raise :class:`InvalidName`."""
    if not is_valid_id(name):
        raise InvalidName(f"{where}: {what} {_shown(name)} must be 1 to {MAX_ID_LENGTH} "
                          "ASCII letters, digits, '-', '_' and '.', not starting with '.'")
    return name  # type: ignore[return-value]


def check_shard_name(name: object, where: str, suffixes: tuple[str, ...]) -> str:
    """Return a shard (or MCAP episode file) name that is a valid id ending in one of
    ``suffixes``, else raise :class:`InvalidName`."""
    check_id(name, where, "shard name")
    if not str(name).endswith(suffixes):
        raise InvalidName(f"{where}: shard name {_shown(name)} must end with "
                          f"{' or '.join(suffixes)}")
    return name  # type: ignore[return-value]


def path_inside(folder: str | os.PathLike[str], name: str) -> Path:
    """The path of ``name`` in ``folder``, refused unless it stays inside it.

    ``name`` is a file name made from untrusted data (``<episode_id>.npz``). The
    result's parent must resolve to ``folder`` itself, and an existing entry of that
    name must not be a symbolic link (it would be written through).

    Raises:
        InvalidName: ``name`` has a separator, is ``.``/``..``, is absolute, or
            resolves elsewhere; or the entry is a link.
    """
    base = Path(folder)
    if (not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name
            or os.path.isabs(name)):
        raise InvalidName(f"{base}: output name {_shown(name)} is not a plain file name")
    target = base / name
    if os.path.realpath(target.parent) != os.path.realpath(base):
        raise InvalidName(f"{base}: output {_shown(name)} would leave the folder")
    if os.path.islink(target):
        raise InvalidName(f"{target}: is a symbolic link; refusing to write through it")
    return target


# -- files ---------------------------------------------------------------------------------

def regular_file(path: str | os.PathLike[str], where: str | None = None) -> os.stat_result:
    """``lstat`` of ``path``, refused unless it is a regular file (not a link, FIFO,
    socket or device).

    Raises:
        LinkRefused: a link or a special file. FileNotFoundError: nothing there.
    """
    st = os.lstat(path)
    label = where or os.fspath(path)
    if stat.S_ISLNK(st.st_mode):
        raise LinkRefused(f"{label}: a symbolic link (links are not followed)")
    if not stat.S_ISREG(st.st_mode):
        raise LinkRefused(f"{label}: not a regular file")
    return st


def read_no_follow(root: str | os.PathLike[str], rel: str, max_bytes: int) -> bytes:
    """The bytes of ``root/rel``, opening every component below ``root`` with
    ``O_NOFOLLOW`` relative to its parent, refused beyond ``max_bytes``.

    Raises:
        LinkRefused: a link on the way, or not a regular file.
        UntrustedInputError: larger than ``max_bytes``, or unreadable.
    """
    parts = rel.split("/")
    cloexec = getattr(os, "O_CLOEXEC", 0)
    flags_dir = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | cloexec
    fds: list[int] = []
    try:
        fds.append(os.open(root, flags_dir))
        for p in parts[:-1]:
            fds.append(os.open(p, flags_dir, dir_fd=fds[-1]))
        fd = os.open(parts[-1], os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | cloexec,
                     dir_fd=fds[-1])
        fds.append(fd)
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise LinkRefused(f"{rel}: not a regular file")
        if st.st_size > max_bytes:
            raise UntrustedInputError(f"{rel}: {st.st_size:,} bytes, at most {max_bytes:,} "
                                      "expected")
        pieces, left = [], max_bytes + 1
        while left > 0:
            b = os.read(fd, min(left, 1 << 20))
            if not b:
                break
            pieces.append(b)
            left -= len(b)
        data = b"".join(pieces)
        if len(data) > max_bytes:
            raise UntrustedInputError(f"{rel}: more than {max_bytes:,} bytes")
        return data
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):
            raise LinkRefused(f"{rel}: a symbolic link on the way (links are not "
                              "followed)") from None
        if exc.errno == errno.ENOENT:
            raise FileNotFoundError(errno.ENOENT, f"{rel}: missing") from None
        raise UntrustedInputError(f"{rel}: cannot read ({exc.strerror})") from None
    finally:
        for fd in reversed(fds):
            os.close(fd)


# -- chunks --------------------------------------------------------------------------------

def check_codecs(codecs: Any, itemsize: int) -> list[str]:
    """The names of the codecs after ``bytes`` in a zarr v3 array's ``codecs`` list, if
    the chain is one the toolkit reads: ``bytes`` (little-endian, or any order for
    one-byte items), then at most one of :data:`ALLOWED_COMPRESSORS`, then optionally
    ``crc32c``.

    Raises:
        ChunkDecodeError: any other chain, naming its codecs.
    """
    if not isinstance(codecs, list) or not codecs or not all(isinstance(c, dict)
                                                             for c in codecs):
        raise ChunkDecodeError("no codecs")
    first = codecs[0].get("configuration")
    endian = first.get("endian", "little") if isinstance(first, dict) else "little"
    if codecs[0].get("name") != "bytes" or (endian != "little" and itemsize > 1):
        raise ChunkDecodeError(f"first codec {codecs[0].get('name')!r} ({endian}): 'bytes' "
                               "(little-endian) expected")
    names = [c.get("name") for c in codecs[1:]]
    body = names[:-1] if names and names[-1] == "crc32c" else names
    if len(body) > 1 or any(n not in ALLOWED_COMPRESSORS for n in body):
        raise ChunkDecodeError(f"codecs {['bytes', *names]}: accepted are 'bytes', then at "
                               f"most one of {', '.join(ALLOWED_COMPRESSORS)}, then "
                               "optionally 'crc32c'")
    return names


def decode_chunk(raw: bytes | memoryview, decoders: list[str], nbytes: int,
                 where: str) -> bytes | bytearray | memoryview:
    """Undo the codecs ``decoders`` (names in encoding order, after ``bytes``) of one
    chunk whose decoded size must be ``nbytes``; the size is checked before anything
    is decompressed, so at most ``nbytes`` are ever allocated for the result. The
    result is a buffer (``bytes``, ``bytearray`` or a ``memoryview`` of ``raw``).

    Raises:
        ChunkDecodeError: an unknown codec, a declared size other than ``nbytes``, a
            corrupt stream or a checksum mismatch (``where`` named).
    """
    data: bytes | memoryview = raw
    for name in reversed(decoders):
        if name == "crc32c":
            data = _check_crc32c(data, where)
        elif name == "blosc":
            data = _blosc(data, nbytes, where)
        elif name == "zstd":
            data = _zstd(data, nbytes, where)
        elif name == "gzip":
            data = _gzip(data, nbytes, where)
        else:
            raise ChunkDecodeError(f"{where}: codec {name!r} is not accepted (accepted: "
                                   f"{', '.join(ALLOWED_COMPRESSORS)}, crc32c)")
    if len(data) != nbytes:
        raise ChunkDecodeError(f"{where}: decoded {len(data):,} bytes, expected {nbytes:,}")
    return data  # a fresh buffer (or a view of ``raw`` when nothing was compressed)


def _check_crc32c(data: bytes | memoryview, where: str) -> memoryview:
    import google_crc32c  # a dependency of zarr's crc32c codec

    view = memoryview(data)
    if len(view) < 4:
        raise ChunkDecodeError(f"{where}: chunk shorter than its crc32c checksum")
    body = view[:-4]
    if google_crc32c.value(body) != struct.unpack("<I", view[-4:])[0]:
        raise ChunkDecodeError(f"{where}: crc32c checksum mismatch (the chunk's bytes are "
                               "damaged)")
    return body


def _blosc(data: bytes | memoryview, nbytes: int, where: str) -> bytes:
    import numcodecs.blosc

    if len(data) < _BLOSC_HEADER:
        raise ChunkDecodeError(f"{where}: not a Blosc chunk (shorter than its header)")
    declared, _, cbytes = struct.unpack_from("<III", data, 4)
    if declared != nbytes or cbytes != len(data):
        raise ChunkDecodeError(f"{where}: Blosc header declares {declared:,} bytes "
                               f"({cbytes:,} compressed); the chunk holds {nbytes:,} "
                               f"({len(data):,} stored)")
    try:  # Blosc allocates the header's size, checked above, and writes no more
        return numcodecs.blosc.decompress(data)
    except Exception as exc:  # noqa: BLE001 - a corrupt stream, whatever the error type
        raise ChunkDecodeError(f"{where}: Blosc data corrupt ({exc})") from None


def zstd_content_size(data: bytes | memoryview) -> int | None:
    """Decoded size declared in a Zstandard frame header (RFC 8878 3.1.1.1), or None."""
    if len(data) < 6 or struct.unpack_from("<I", data)[0] != _ZSTD_MAGIC:
        return None
    fhd = data[4]
    fcs_flag, single, dict_flag = fhd >> 6, (fhd >> 5) & 1, fhd & 3
    pos = 5 + (0 if single else 1) + (0, 1, 2, 4)[dict_flag]
    size = (1 if single else 0, 2, 4, 8)[fcs_flag]
    if size == 0 or len(data) < pos + size:
        return None
    value = int.from_bytes(bytes(data[pos:pos + size]), "little")
    return value + 256 if size == 2 else value


def _zstd(data: bytes | memoryview, nbytes: int, where: str) -> bytearray:
    import numcodecs.zstd

    declared = zstd_content_size(data)
    if declared != nbytes:
        raise ChunkDecodeError(f"{where}: Zstandard frame declares "
                               f"{'no' if declared is None else f'{declared:,}'} content "
                               f"size; the chunk holds {nbytes:,} bytes")
    out = bytearray(nbytes)  # the destination bounds the output whatever the frames say
    try:
        numcodecs.zstd.decompress(data, out)
    except Exception as exc:  # noqa: BLE001
        raise ChunkDecodeError(f"{where}: Zstandard data corrupt ({exc})") from None
    return out


def _gzip(data: bytes | memoryview, nbytes: int, where: str) -> bytes:
    d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(data, nbytes + 1)
    except zlib.error as exc:
        raise ChunkDecodeError(f"{where}: gzip data corrupt ({exc})") from None
    if len(out) != nbytes or not d.eof:
        raise ChunkDecodeError(f"{where}: gzip stream does not hold exactly {nbytes:,} bytes")
    return out
