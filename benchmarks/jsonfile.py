"""Reading JSON files from strangers: bounded, no link followed, the bad key named.

:func:`read_json_file` is how the benchmark side (results files, split files) and
checkpoints read a local JSON file that may come from anyone: the file must be a
regular file (a link, a FIFO or a device is refused, never opened) no larger than
the caller's bound, and its text goes through :func:`pz_dataset.untrusted.load_json`
(bounded nesting, 64-bit integers, no ``NaN`` or ``Infinity``). Where the refusal is
one number out of range, the message names its key (:func:`load_json_naming_key`).
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

from pz_dataset.untrusted import (
    MAX_JSON_INT,
    MalformedJSON,
    UntrustedInputError,
    json_depth_ok,
    load_json,
    read_no_follow,
)

__all__ = ["key_path", "load_json_naming_key", "read_file_bytes", "read_json_file", "shown"]


def shown(value: Any) -> str:
    """``repr(value)``, cut to 42 characters."""
    text = repr(value)
    return text if len(text) <= 42 else text[:39] + "..."


def key_path(path: tuple[str | int, ...]) -> str:
    """``summary['mean']['mde']``: a key path as it is written in Python."""
    if not path:
        return "the top level"
    head, *rest = path
    return str(head) + "".join(f"[{shown(k)}]" for k in rest)


def read_file_bytes(path: str | os.PathLike[str], max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a local file from a stranger: it must be a regular file (a link,
    a FIFO or a device is refused, never opened) of at most ``max_bytes``.

    Args:
        path: the file; the folders above it are taken as given (only the file
            itself must not be a link).
        max_bytes: larger files are refused before they are read.
        what: what the file is, for the message ("results file", "split file").

    Raises:
        UntrustedInputError: missing, a link or special file, too large or
            unreadable; the message starts with ``path``.
    """
    where = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(where))
    try:
        return read_no_follow(os.path.realpath(folder), name, max_bytes)
    except FileNotFoundError:
        raise UntrustedInputError(f"{where}: no such {what}") from None
    except UntrustedInputError as exc:
        # read_no_follow names the file by its last component; name the whole path
        problem = str(exc).split(": ", 1)[-1]
        raise type(exc)(f"{where}: {problem}") from None
    except OSError as exc:  # the folder above it is missing or unreadable
        raise UntrustedInputError(f"{where}: cannot read {what} ({exc.strerror})") from None


def read_json_file(path: str | os.PathLike[str], max_bytes: int, what: str = "file") -> Any:
    """The parsed JSON of a local file from a stranger: :func:`read_file_bytes`, then
    :func:`load_json_naming_key`.

    Raises:
        UntrustedInputError: see :func:`read_file_bytes`; or not valid JSON, nested
            too deeply, a number out of range
            (:class:`pz_dataset.untrusted.MalformedJSON`, naming ``path``).
    """
    return load_json_naming_key(read_file_bytes(path, max_bytes, what), os.fspath(path))


def load_json_naming_key(data: bytes | str, where: str) -> Any:
    """:func:`pz_dataset.untrusted.load_json`, whose refusal of a number out of range
    (``NaN``, ``Infinity``, a float that overflows, an integer beyond 64 bits) also
    names the key that holds it: ``where: summary['mean']['mde'] is not a finite
    number (nan)``.

    Raises:
        MalformedJSON: as :func:`pz_dataset.untrusted.load_json`.
    """
    try:
        return load_json(data, where)
    except MalformedJSON:
        found = _bad_number_key(data)  # name the key where one number is the problem
        if found is None:
            raise
        raise MalformedJSON(f"{where}: {key_path(found[0])} {found[1]}") from None


class _HugeInt(str):
    """The text of a JSON integer beyond 64 bits (in a lenient second parse only)."""


def _lenient_int(text: str) -> int | _HugeInt:
    if len(text) > 20:  # int() of a long text is slow; this one is out of range anyway
        return _HugeInt(text)
    value = int(text)
    return value if abs(value) <= MAX_JSON_INT else _HugeInt(text)


def _bad_number_key(raw: bytes | str) -> tuple[tuple[str | int, ...], str] | None:
    """Where JSON that :func:`load_json` refused holds its first number out of range
    (``NaN``, ``Infinity``, a float that overflows, an integer beyond 64 bits), and
    what is wrong with it; None when the refusal was for something else (not JSON,
    nested too deeply). Parsed a second time, leniently, only after a refusal."""
    try:
        obj = json.loads(raw, parse_int=_lenient_int)
    except (ValueError, RecursionError):
        return None
    if not json_depth_ok(obj):
        return None
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(obj, ())]
    while stack:
        value, path = stack.pop()
        if isinstance(value, dict):
            stack.extend((v, (*path, k)) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((v, (*path, i)) for i, v in reversed(list(enumerate(value))))
        elif isinstance(value, float) and not math.isfinite(value):
            return path, f"is not a finite number ({value!r})"
        elif isinstance(value, _HugeInt):
            return path, (f"is an integer of {len(value.lstrip('-'))} digits, out of range "
                          "(64-bit at most)")
    return None
