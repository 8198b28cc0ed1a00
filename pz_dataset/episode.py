"""The in-memory episode: the schema's arrays plus a JSON ``meta`` dict."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from pz_dataset.schema import (
    EPISODE_FIELDS,
    FIELD_NAMES,
    FIELDS,
    FORMAT_VERSION,
    META_KEYS,
    Category,
    SchemaError,
    Split,
    infer_dims,
)
from pz_dataset.untrusted import MAX_ID_LENGTH, is_valid_id

_REQUIRED_META = tuple(META_KEYS)


class Episode:
    """One episode: canonical arrays as numpy attributes and ``meta``.

    Arrays are attributes named as in the schema (``ep.rgb``, ``ep.tracks``, ...).
    An episode read from disk loads each array on first access, so reading
    ``ep.meta`` or ``ep.tracks`` does not read ``ep.rgb``.

    Build one with :meth:`from_arrays`, which checks dtypes and shapes.
    """

    __slots__ = ("meta", "_arrays", "_load", "_dims")

    def __init__(self, meta: dict[str, Any], arrays: Mapping[str, np.ndarray] | None = None,
                 *, load: Callable[[str], np.ndarray] | None = None,
                 dims: dict[str, int] | None = None):
        self.meta = meta
        self._arrays: dict[str, np.ndarray] = dict(arrays or {})
        self._load = load
        self._dims = dims

    @classmethod
    def from_arrays(cls, meta: dict[str, Any], **arrays: np.ndarray) -> Episode:
        """Build and structurally check an episode.

        Arrays are converted to the schema's dtype only when that is lossless
        for the values given (e.g. float64 -> float32 is accepted, float -> uint8
        is not).

        Raises:
            SchemaError: unknown, missing, wrongly shaped or typed field, or
                incomplete ``meta``.
        """
        unknown = set(arrays) - set(FIELD_NAMES)
        if unknown:
            raise SchemaError(sorted(unknown)[0], f"not a field of schema v{FORMAT_VERSION}")
        converted = {}
        for spec in EPISODE_FIELDS:
            if spec.name not in arrays:
                raise SchemaError(spec.name, "missing")
            converted[spec.name] = _convert(spec.name, arrays[spec.name])
        ep = cls(dict(meta), converted)
        ep.check_structure()
        return ep

    def __getattr__(self, name: str) -> np.ndarray:
        if name in FIELDS:
            arrays = object.__getattribute__(self, "_arrays")
            if name not in arrays:
                load = object.__getattribute__(self, "_load")
                if load is None:
                    raise AttributeError(f"episode has no array {name!r}")
                arrays[name] = load(name)
            return arrays[name]
        raise AttributeError(name)

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | set(FIELD_NAMES))

    def __repr__(self) -> str:
        d = self.dims
        return (f"Episode({self.episode_id!r}, {self.meta.get('category')}/"
                f"{self.meta.get('subtype')}, T={d['T']}, H={d['H']}, W={d['W']}, N={d['N']})")

    @property
    def episode_id(self) -> str:
        return self.meta["episode_id"]

    @property
    def dims(self) -> dict[str, int]:
        """Dimension sizes ``T, H, W, N, Na, G``."""
        if self._dims is None:
            self._dims = infer_dims({n: getattr(self, n).shape for n in FIELD_NAMES})
        return self._dims

    def arrays(self) -> dict[str, np.ndarray]:
        """All arrays, loading any not yet read."""
        return {n: getattr(self, n) for n in FIELD_NAMES}

    def check_structure(self) -> None:
        """Check dtypes, shapes and the required meta keys.

        Raises:
            SchemaError: naming the first offending field.
        """
        for spec in EPISODE_FIELDS:
            a = getattr(self, spec.name)
            if a.dtype != spec.np_dtype:
                raise SchemaError(spec.name, f"dtype {a.dtype}, expected {spec.dtype}")
        self._dims = infer_dims({n: getattr(self, n).shape for n in FIELD_NAMES})
        check_meta(self.meta)

    def checksum(self) -> str:
        """SHA-256 over every array (name, dtype, shape, bytes) and the meta JSON."""
        h = hashlib.sha256()
        for spec in EPISODE_FIELDS:
            a = np.ascontiguousarray(getattr(self, spec.name))
            h.update(f"{spec.name}|{a.dtype.str}|{a.shape}|".encode())
            h.update(a.tobytes())
        h.update(canonical_json(self.meta).encode())
        return "sha256:" + h.hexdigest()

    def equals(self, other: Episode) -> bool:
        """Exact equality of every array and of meta."""
        return self.meta == other.meta and all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in FIELD_NAMES)


def check_meta(meta: Mapping[str, Any]) -> None:
    """Raise :class:`SchemaError` when a required meta key is missing or invalid."""
    for key in _REQUIRED_META:
        if key not in meta:
            raise SchemaError("meta", f"missing key {key!r}")
    if meta["category"] not in {c.value for c in Category}:
        raise SchemaError("meta", f"category {meta['category']!r} is not one of "
                          f"{[c.value for c in Category]}")
    if meta["split"] not in {s.value for s in Split}:
        raise SchemaError("meta", f"split {meta['split']!r} is not one of "
                          f"{[s.value for s in Split]}")
    if not is_valid_id(meta["episode_id"]):  # the rule every reader checks again
        raise SchemaError("meta", f"episode_id {meta['episode_id']!r} must be 1 to "
                          f"{MAX_ID_LENGTH} ASCII letters, digits, '-', '_' and '.', not "
                          "starting with '.'")
    for key in ("config", "versions", "physics", "stats"):
        if not isinstance(meta[key], dict):
            raise SchemaError("meta", f"{key} must be a JSON object")
    if "device" in meta and meta["device"] != "cuda":  # (absent: the CPU)
        raise SchemaError("meta", f"device {meta['device']!r} must be 'cuda' or absent")
    try:
        canonical_json(meta)
    except (TypeError, ValueError) as exc:
        raise SchemaError("meta", f"not JSON-serializable: {exc}") from exc


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no NaN, the form checksums are taken over."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _convert(name: str, value: Any) -> np.ndarray:
    spec = FIELDS[name]
    a = np.asarray(value)
    if a.dtype == spec.np_dtype:
        return a
    target = spec.np_dtype
    if target.kind == "f" and a.dtype.kind in "fiu":
        return a.astype(target)
    if target.kind in "iub" and a.dtype.kind in "iub":
        out = a.astype(target)
        if np.array_equal(out.astype(a.dtype), a):
            return out
        raise SchemaError(name, f"values do not fit {spec.dtype}")
    raise SchemaError(name, f"dtype {a.dtype} cannot be stored as {spec.dtype}")
