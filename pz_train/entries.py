"""How the trained benchmark entries (PointZero's, the baselines') find their checkpoint.

An entry factory takes no argument (the ``pointzero.models`` contract of
:mod:`benchmarks.protocol`), so its options come from the environment:

- a variable of its own (``PZ_CHECKPOINT_REG``, ``PZ_CHECKPOINT_PARTICLEFORMER``, ...);
- ``POINTZERO_ENTRY_CONFIG``: a JSON or TOML file whose table named after the
  entry (or whose top level) holds ``checkpoint`` and the entry's options
  (``device``, ``ema``, ...), each type-checked (:data:`ENTRY_OPTIONS`); the file
  is read without following a link, bounded, JSON without NaN or deep nesting;
- ``PZ_DEVICE``: the device (default cuda when available).
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from benchmarks.jsonfile import read_file_bytes, read_json_file, shown
from pz_dataset.errors import UntrustedInputError
from pz_dataset.untrusted import MAX_JSON_INT

__all__ = ["DEVICE_ENV", "ENTRY_CONFIG_ENV", "ENTRY_OPTIONS", "MAX_ENTRY_CONFIG_BYTES",
           "checkpoint_env", "entry_config"]

ENTRY_CONFIG_ENV = "POINTZERO_ENTRY_CONFIG"
DEVICE_ENV = "PZ_DEVICE"
#: the options an entry's table may set, and the type of each (others are left alone)
ENTRY_OPTIONS: dict[str, type] = {"checkpoint": str, "device": str, "ema": bool,
                                  "frame": str, "precision": str, "batch_samples": int}
#: largest entries file read [bytes]
MAX_ENTRY_CONFIG_BYTES = 1 << 20


def checkpoint_env(name: str) -> str:
    """The checkpoint variable of entry ``name``: ``PZ_CHECKPOINT_`` + the name in upper case,
    dashes as underscores (``particleformer`` -> ``PZ_CHECKPOINT_PARTICLEFORMER``)."""
    return "PZ_CHECKPOINT_" + name.upper().replace("-", "_")


def _read(path: str) -> Any:
    """The parsed file: TOML (``.toml``) or JSON, from a file that is not a link, at
    most :data:`MAX_ENTRY_CONFIG_BYTES`; JSON through
    :func:`benchmarks.jsonfile.read_json_file`."""
    if Path(path).suffix != ".toml":
        return read_json_file(path, MAX_ENTRY_CONFIG_BYTES, "entries file")
    raw = read_file_bytes(path, MAX_ENTRY_CONFIG_BYTES, "entries file")
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise UntrustedInputError(f"not UTF-8 text ({exc.reason} at byte {exc.start})"
                                  ) from None
    except tomllib.TOMLDecodeError as exc:
        raise UntrustedInputError(f"not valid TOML ({exc})") from None
    except RecursionError:
        raise UntrustedInputError("TOML nested too deeply") from None


def _check_options(section: dict[str, Any], where: str) -> None:
    """Every option of :data:`ENTRY_OPTIONS` that ``section`` sets has its type:
    non-empty strings, a boolean ``ema``, an integer ``batch_samples`` >= 1 (64-bit;
    TOML, unlike the toolkit's JSON reader, allows larger ones)."""
    for key, kind in ENTRY_OPTIONS.items():
        if key not in section:
            continue
        value = section[key]
        ok = isinstance(value, kind) and (kind is bool or not isinstance(value, bool))
        if ok and kind is str:
            ok = bool(value)
        if ok and kind is int:
            ok = 1 <= value <= MAX_JSON_INT
        if not ok:
            expected = {str: "a non-empty string", bool: "true or false",
                        int: "an integer >= 1"}[kind]
            raise ValueError(f"{where}: {key} must be {expected}, not {shown(value)}")


def entry_config(name: str) -> dict[str, Any]:
    """Entry ``name``'s table of the ``POINTZERO_ENTRY_CONFIG`` file ({} when unset).

    The file is a user's and may come from anyone: it is read as
    :func:`_read` says, and every option of :data:`ENTRY_OPTIONS` in the table is
    type-checked before an entry uses it.

    Raises:
        ValueError: the file cannot be read or parsed (a link, too large, not JSON or
            TOML, nested too deeply, NaN or an integer beyond 64 bits in JSON), the
            entry's value is no table, or an option has the wrong type; one line
            naming the variable, the file and the key.
    """
    path = os.environ.get(ENTRY_CONFIG_ENV)
    if not path:
        return {}
    try:
        data = _read(path)
    except UntrustedInputError as exc:
        problem = str(exc).removeprefix(f"{path}: ")
        raise ValueError(f"{ENTRY_CONFIG_ENV}={path}: cannot read ({problem})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{ENTRY_CONFIG_ENV}={path}: the top level must be a table")
    section = data.get(name, data)
    if not isinstance(section, dict):
        raise ValueError(f"{ENTRY_CONFIG_ENV}={path}: [{name}] must be a table")
    _check_options(section, f"{ENTRY_CONFIG_ENV}={path}: [{name}]")
    return section
