"""Reading an untrusted ``.npz`` (a TAPVid-3D clip or prediction) with every size bounded.

``np.load`` on an ``.npz`` follows links, returns a plain array for a ``.npy`` saved
under an ``.npz`` name, and decompresses a member whole before anyone can look at its
shape: a 1 MB deflated member that declares a billion elements takes a gigabyte. This
reader, :func:`read_npz_bounded`, is the :mod:`pz_dataset.untrusted` rules applied to
the zip-of-``.npy`` layout that ``np.savez`` and ``np.savez_compressed`` write:

1. **File.** A path is opened with ``O_NOFOLLOW`` and must be a regular file (no link,
   FIFO, socket or device); it must be a zip archive (a ``.npy`` saved as ``.npz`` is
   named as such) of at most ``max_members`` entries, counted from the archive's end
   record before its directory is parsed.
2. **Members.** Only the members ``<key>.npy`` for the keys asked for are looked at;
   any other member is ignored, never decompressed. A key stored twice, an encrypted
   member or a compression other than stored or deflate is refused.
3. **Headers.** Each member's ``.npy`` header (format 1.0 or 2.0, at most
   :data:`MAX_NPY_HEADER` bytes, its length checked before it is read) gives its shape
   and dtype without decompressing more than the header. Refused: object dtypes (they
   would unpickle), structured and sub-array dtypes, dtypes other than booleans,
   integers, floats and fixed-width bytes, Fortran order, and a zip entry whose size is
   not the header's plus the array's bytes.
4. **Check, then read.** The caller's ``check`` sees every header and refuses shapes
   and dtypes that do not fit (a prediction's against its clip) before anything is
   decompressed; the arrays together may declare at most ``max_bytes``. Each array is
   then inflated into a buffer of exactly its declared size, in pieces, and the
   member's CRC-32 must match.

Every refusal is an :class:`NpzError` (an :class:`pz_dataset.errors.UntrustedInputError`)
naming the file and, where it is one, the key.
"""

from __future__ import annotations

import errno
import io
import math
import os
import stat
import struct
import zipfile
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np
from numpy.lib import format as npy_format

from pz_dataset.errors import UntrustedInputError
from pz_dataset.untrusted import LinkRefused

__all__ = ["ACCEPTED_KINDS", "MAX_NPY_HEADER", "MAX_NPZ_MEMBERS", "NpyHeader", "NpzError",
           "read_npz_bounded"]

#: entries an archive may hold at most (TAPVid-3D clips hold 6)
MAX_NPZ_MEMBERS = 64
#: bytes of one ``.npy`` header at most (numpy's own default limit)
MAX_NPY_HEADER = 10_000
#: dtype kinds accepted: booleans, signed and unsigned integers, floats, fixed-width bytes
ACCEPTED_KINDS = "biufS"
#: bytes of the archive's central directory at most, per member
_DIRECTORY_BYTES_PER_MEMBER = 1024
_EOCD = b"PK\x05\x06"
_EOCD_SIZE = 22
_NPY_MAGIC = b"\x93NUMPY"
_PIECE = 1 << 20


class NpzError(UntrustedInputError):
    """An ``.npz`` file, or one of its members, is not what the reader accepts."""


@dataclass(frozen=True)
class NpyHeader:
    """What a member's ``.npy`` header declares.

    Attributes:
        key: the member's name without ``.npy``.
        shape: the array's shape.
        dtype: its dtype (one of :data:`ACCEPTED_KINDS`, no fields).
        nbytes: the array's size [bytes], product of the shape times the item size.
        offset: bytes of the member before the array (magic, version and header).
    """

    key: str
    shape: tuple[int, ...]
    dtype: np.dtype
    nbytes: int
    offset: int


Check = Callable[[Mapping[str, NpyHeader]], None]


def read_npz_bounded(source: bytes | str | os.PathLike[str], where: str,
                     keys: Collection[str], *, max_bytes: int,
                     required: Collection[str] = (), check: Check | None = None,
                     max_members: int = MAX_NPZ_MEMBERS) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of an untrusted ``.npz``, read with the rules of the module
    docstring.

    Args:
        source: the file's bytes, or its path (opened without following a link).
        where: what the file is (its path), at the start of every error.
        keys: the members to read (``<key>.npy``); those absent are left out of the
            result, others in the archive are ignored.
        max_bytes: the most bytes the arrays read may declare together.
        required: keys that must be present.
        check: called with the headers of the keys found, before any array is
            decompressed; it raises an :class:`UntrustedInputError` (or ``ValueError``)
            to refuse them.
        max_members: entries the archive may hold at most.

    Returns:
        key -> array (C order, writable), for each key of ``keys`` in the archive.

    Raises:
        NpzError: anything the rules refuse, with ``where`` (and the key) named.
        LinkRefused: ``source`` is a path to a link or a file that is not regular.
    """
    fp = _open(source, where)
    try:
        with fp:
            _count_members(fp, where, max_members)
            try:
                zf = zipfile.ZipFile(fp)
            except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
                raise NpzError(f"{where}: not a readable .npz file ({exc})") from None
            with zf:
                return _read_members(zf, where, keys, required, check, max_bytes,
                                     max_members)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:  # damaged after the checks
        raise NpzError(f"{where}: not a readable .npz file ({exc})") from None


def _open(source: bytes | str | os.PathLike[str], where: str) -> BinaryIO:
    if isinstance(source, bytes | bytearray | memoryview):
        fp: BinaryIO = io.BytesIO(bytes(source))
    else:
        flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
        try:
            fd = os.open(source, flags)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise LinkRefused(f"{where}: a symbolic link (links are not followed)"
                                  ) from None
            if exc.errno == errno.ENOENT:
                raise NpzError(f"{where}: missing") from None
            raise NpzError(f"{where}: cannot open ({exc.strerror})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise LinkRefused(f"{where}: not a regular file")
        os.set_blocking(fd, True)
        fp = os.fdopen(fd, "rb")
    head = fp.read(len(_NPY_MAGIC))
    if head == _NPY_MAGIC:
        fp.close()
        raise NpzError(f"{where}: a single .npy array saved under an .npz name, not an .npz "
                       "archive (np.save writes .npy; save the arrays with np.savez)")
    fp.seek(0)
    return fp


def _count_members(fp: BinaryIO, where: str, max_members: int) -> None:
    """Refuse an archive whose end record declares more entries, or a larger central
    directory, than ``max_members`` can need, before zipfile parses the directory."""
    size = fp.seek(0, os.SEEK_END)
    tail_len = min(size, _EOCD_SIZE + 0xFFFF)
    fp.seek(size - tail_len)
    tail = fp.read(tail_len)
    fp.seek(0)
    pos = tail.rfind(_EOCD)
    if pos < 0 or pos + _EOCD_SIZE > len(tail):
        raise NpzError(f"{where}: not a readable .npz file (no zip end record)")
    entries, directory = struct.unpack_from("<HI", tail, pos + 10)
    if entries > max_members or directory > max_members * _DIRECTORY_BYTES_PER_MEMBER:
        raise NpzError(f"{where}: the archive declares {entries:,} entries in "
                       f"{directory:,} bytes; at most {max_members} are accepted")


def _read_members(zf: zipfile.ZipFile, where: str, keys: Collection[str],
                  required: Collection[str], check: Check | None, max_bytes: int,
                  max_members: int) -> dict[str, np.ndarray]:
    infos = zf.infolist()
    if len(infos) > max_members:
        raise NpzError(f"{where}: the archive holds {len(infos):,} entries; at most "
                       f"{max_members} are accepted")
    names = [i.filename for i in infos]
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        key = info.filename[:-4] if info.filename.endswith(".npy") else None
        if key not in keys:
            continue
        if key in members:
            raise NpzError(f"{where}: {key} is stored twice in the archive")
        members[key] = info
    for key in required:
        if key not in members:
            has = ", ".join(sorted(n[:-4] if n.endswith(".npy") else n for n in names))
            raise NpzError(f"{where}: no key {key!r} (has {has or 'nothing'})")
    headers = {key: _header(zf, info, key, where) for key, info in members.items()}
    total = sum(h.nbytes for h in headers.values())
    if check is not None:
        try:
            check(headers)
        except UntrustedInputError:
            raise
        except ValueError as exc:
            raise NpzError(f"{where}: {exc}") from None
    if total > max_bytes:
        raise NpzError(f"{where}: the arrays declare {total:,} bytes, at most {max_bytes:,} "
                       "expected")
    return {key: _array(zf, members[key], h, where) for key, h in headers.items()}


def _header(zf: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, where: str) -> NpyHeader:
    label = f"{where}: {key}"
    if info.flag_bits & 0x1:
        raise NpzError(f"{label}: an encrypted member")
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise NpzError(f"{label}: zip compression method {info.compress_type} is not "
                       "accepted (stored or deflate, as np.savez and np.savez_compressed "
                       "write)")
    with zf.open(info) as f:
        magic = f.read(8)
        if len(magic) < 8 or magic[:6] != _NPY_MAGIC:
            raise NpzError(f"{label}: not a .npy array (no .npy magic)")
        version = (magic[6], magic[7])
        if version not in ((1, 0), (2, 0)):
            raise NpzError(f"{label}: .npy format version {version[0]}.{version[1]} is not "
                           "accepted (1.0 or 2.0)")
        size_fmt = "<H" if version == (1, 0) else "<I"
        raw_len = f.read(struct.calcsize(size_fmt))
        if len(raw_len) != struct.calcsize(size_fmt):
            raise NpzError(f"{label}: the .npy header is truncated")
        (hlen,) = struct.unpack(size_fmt, raw_len)
        if hlen > MAX_NPY_HEADER:
            raise NpzError(f"{label}: a .npy header of {hlen:,} bytes, at most "
                           f"{MAX_NPY_HEADER:,} accepted")
        text = f.read(hlen)
    if len(text) != hlen:
        raise NpzError(f"{label}: the .npy header is truncated")
    reader = (npy_format.read_array_header_1_0 if version == (1, 0)
              else npy_format.read_array_header_2_0)
    try:
        shape, fortran, dtype = reader(io.BytesIO(raw_len + text),
                                       max_header_size=MAX_NPY_HEADER)
    except (ValueError, SyntaxError, RecursionError, MemoryError, UnicodeDecodeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise NpzError(f"{label}: the .npy header is not valid ({first[:120]})") from None
    if dtype.hasobject:
        raise NpzError(f"{label}: holds pickled Python objects (dtype object), which are "
                       "not read (unpickling runs code); save it as a plain array")
    if dtype.fields is not None or dtype.subdtype is not None:
        raise NpzError(f"{label}: a structured dtype ({_dtype_text(dtype)}); a plain array "
                       "is expected")
    if dtype.kind not in ACCEPTED_KINDS:
        raise NpzError(f"{label}: dtype {_dtype_text(dtype)} is not accepted (booleans, "
                       "integers, floats or fixed-width bytes)")
    if dtype.itemsize == 0:
        raise NpzError(f"{label}: dtype {_dtype_text(dtype)} has items of no size")
    if fortran:
        raise NpzError(f"{label}: stored in Fortran order; save a C-ordered array "
                       "(np.ascontiguousarray)")
    if any(d < 0 for d in shape):
        raise NpzError(f"{label}: shape {shape} has a negative extent")
    offset = 8 + len(raw_len) + hlen
    nbytes = math.prod(shape) * dtype.itemsize
    if info.file_size != offset + nbytes:
        raise NpzError(f"{label}: the zip entry holds {info.file_size:,} bytes; its .npy "
                       f"header declares {offset + nbytes:,} (shape {shape}, "
                       f"{_dtype_text(dtype)})")
    return NpyHeader(key, tuple(shape), dtype, nbytes, offset)


def _array(zf: zipfile.ZipFile, info: zipfile.ZipInfo, h: NpyHeader, where: str
           ) -> np.ndarray:
    buf = bytearray(h.nbytes)
    view = memoryview(buf)
    with zf.open(info) as f:
        if len(f.read(h.offset)) != h.offset:
            raise NpzError(f"{where}: {h.key}: truncated")
        done = 0
        while done < h.nbytes:
            piece = f.read(min(_PIECE, h.nbytes - done))
            if not piece:
                raise NpzError(f"{where}: {h.key}: holds {done:,} bytes, its header "
                               f"declares {h.nbytes:,}")
            view[done:done + len(piece)] = piece
            done += len(piece)
        if f.read(1):  # also checks the CRC-32 at the end of the member
            raise NpzError(f"{where}: {h.key}: holds more bytes than its header declares")
    return np.frombuffer(buf, dtype=h.dtype).reshape(h.shape)


def _dtype_text(dtype: np.dtype) -> str:
    text = str(dtype)
    return text if len(text) <= 60 else text[:57] + "..."
