"""How the trained benchmark entries (PointZero's, the baselines') find their checkpoint.

An entry factory takes no argument (the ``pointzero.models`` contract of
:mod:`benchmarks.protocol`), so its options come from the environment:

- a variable of its own (``PZ_CHECKPOINT_REG``, ``PZ_CHECKPOINT_PARTICLEFORMER``, ...);
- ``POINTZERO_ENTRY_CONFIG``: a JSON or TOML file whose table named after the
  entry (or whose top level) holds ``checkpoint`` and the entry's options
  (``device``, ``ema``, ...);
- ``PZ_DEVICE``: the device (default cuda when available).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pz_dataset.config import read_config_file

__all__ = ["DEVICE_ENV", "ENTRY_CONFIG_ENV", "checkpoint_env", "entry_config"]

ENTRY_CONFIG_ENV = "POINTZERO_ENTRY_CONFIG"
DEVICE_ENV = "PZ_DEVICE"


def checkpoint_env(name: str) -> str:
    """The checkpoint variable of entry ``name``: ``PZ_CHECKPOINT_`` + the name in upper case,
    dashes as underscores (``particleformer`` -> ``PZ_CHECKPOINT_PARTICLEFORMER``)."""
    return "PZ_CHECKPOINT_" + name.upper().replace("-", "_")


def entry_config(name: str) -> dict[str, Any]:
    """Entry ``name``'s table of the ``POINTZERO_ENTRY_CONFIG`` file ({} when unset).

    Raises:
        ValueError: the file cannot be read or parsed, or the entry's value is no table.
    """
    path = os.environ.get(ENTRY_CONFIG_ENV)
    if not path:
        return {}
    p = Path(path)
    try:
        data = read_config_file(p)
    except ValueError as exc:
        raise ValueError(f"{ENTRY_CONFIG_ENV}={path}: cannot read ({exc})") from exc
    section = data.get(name, data)
    if not isinstance(section, dict):
        raise ValueError(f"{ENTRY_CONFIG_ENV}={path}: [{name}] must be a table")
    return section
