"""Per-feature statistics of a dataset: ``stats.json``, as LeRobot datasets carry.

``stats.json`` maps a feature name to ``{"min", "max", "mean", "std", "count"}``,
each a list (one value per component: per axis for positions, per channel for
color, one value for a scalar), ``count`` a one-element list: how many values
each component was computed over. This is the shape of LeRobot's
``meta/stats.json``; as there, color is scaled to [0, 1]. Channels are last in
our arrays, so ``rgb``'s lists have 3 entries (LeRobot's channel-first images have
shape (3, 1, 1)).

Features (:data:`STATS_FEATURES`): ``tracks``, ``cond_tracks`` (m, world frame, per
axis x, y, z), ``actuators`` (per component: x, y, z in m, quaternion w, x, y, z,
closure), ``depth`` (m, every pixel with a surface: depth > 0, so the room's walls
and floor and the support too), ``depth_object`` (m, object pixels only: instance > 0
and depth > 0), ``rgb`` (per channel R, G, B in [0, 1]), ``visible`` (the fraction
of visible point-frames) and the episode sizes ``T``, ``N``, ``H``, ``W``, ``Na``,
``G`` (one value per episode).

How it stays cheap: the writer reduces each episode to its own statistics while
the episode is in memory (:func:`episode_stats`), keeps them in the shard's
attributes (``attrs["pz"]["episode_stats"]``, next to the entries) and adds them
to the dataset's totals (:class:`Totals`), so ``stats.json`` is rewritten at every
commit without reading any array. ``pz repair`` recomputes it from the shards'
per-episode statistics (from the arrays, for episodes whose shard has none).

How it stays reproducible: :class:`Totals` adds the episodes' statistics in exact
arithmetic (every float is a dyadic rational; sums of them are kept as integers
scaled by 2**:data:`SCALE_BITS`), so the totals, and the bytes of ``stats.json``,
do not depend on the order in which episodes were committed: one process or many,
interrupted and resumed or not. Means and variances are rounded to float64 once,
when the file is written. (The pairwise formula of Chan et al., which LeRobot's
``aggregate_stats`` uses, rounds at every merge, so its last bits follow the order.)

The size features can be checked against the manifest without reading anything
else (:func:`check_against_entries`): that is what ``pz validate`` does.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from fractions import Fraction
from typing import Any

import numpy as np

from pz_dataset.episode import Episode
from pz_dataset.errors import DatasetFormatError
from pz_dataset.io.manifest import DIMENSIONS, ManifestEntry
from pz_dataset.untrusted import MalformedJSON, load_json

__all__ = ["SCALE_BITS", "STATS_FEATURES", "STAT_KEYS", "Moments", "Totals", "aggregate",
           "check_against_entries", "episode_stats", "from_json", "merge", "parse_stats",
           "predates_features",
           "stats_from_entries", "to_json"]

#: exact sums are integers in units of 2**-SCALE_BITS: the square of the smallest
#: float64 (2**-1074) is 2**-2148, so every sum of values and of squares is exact
SCALE_BITS = 2200

#: the keys of every feature's statistics, in LeRobot's order
STAT_KEYS = ("min", "max", "mean", "std", "count")

#: feature -> (unit, what one component is), in the order stats.json lists them
STATS_FEATURES: dict[str, tuple[str, str]] = {
    "tracks": ("m", "per axis x, y, z (world frame)"),
    "cond_tracks": ("m", "per axis x, y, z (world frame)"),
    "actuators": ("m, -", "per component: x, y, z, quaternion w, x, y, z, closure"),
    "depth": ("m", "every pixel with a surface (depth > 0): objects, support, room"),
    "depth_object": ("m", "object pixels only (instance > 0, depth > 0)"),
    "rgb": ("-", "per channel R, G, B, scaled to [0, 1]"),
    "visible": ("-", "fraction of visible point-frames"),
    **{d: ("-", "per episode") for d in DIMENSIONS},
}

#: the number of components of each feature
WIDTHS: dict[str, int] = {"tracks": 3, "cond_tracks": 3, "actuators": 8, "depth": 1,
                         "depth_object": 1, "rgb": 3,
                          "visible": 1, **{d: 1 for d in DIMENSIONS}}


class Moments:
    """count, mean, sum of squared deviations (M2), min and max of each component,
    in float64; mergeable without the data (Chan et al.'s parallel algorithm)."""

    __slots__ = ("count", "m2", "max", "mean", "min")

    def __init__(self, count: int, mean: np.ndarray, m2: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray):
        self.count = int(count)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.m2 = np.asarray(m2, dtype=np.float64)
        self.min = np.asarray(lo, dtype=np.float64)
        self.max = np.asarray(hi, dtype=np.float64)

    @classmethod
    def of(cls, values: np.ndarray) -> Moments:
        """The moments of ``values`` of shape (count, components)."""
        values = np.asarray(values)
        n = values.shape[0]
        mean = values.mean(axis=0, dtype=np.float64)
        m2 = ((values - mean) ** 2).sum(axis=0, dtype=np.float64)
        return cls(n, mean, m2, values.min(axis=0), values.max(axis=0))

    @classmethod
    def of_uint8(cls, values: np.ndarray, scale: float) -> Moments:
        """Exact moments of uint8 ``values`` (count, components) times ``scale``,
        from one 256-bin histogram per component (faster than float arithmetic)."""
        n, width = values.shape
        levels = np.arange(256, dtype=np.float64) * scale
        mean, m2, lo, hi = (np.empty(width) for _ in range(4))
        for c in range(width):
            hist = np.bincount(values[:, c], minlength=256).astype(np.float64)
            mean[c] = hist @ levels / n
            m2[c] = hist @ (levels - mean[c]) ** 2
            used = np.flatnonzero(hist)
            lo[c], hi[c] = levels[used[0]], levels[used[-1]]
        return cls(n, mean, m2, lo, hi)

    def merged(self, other: Moments) -> Moments:
        if other.count == 0:
            return self
        if self.count == 0:
            return other
        n = self.count + other.count
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.count / n)
        m2 = self.m2 + other.m2 + delta ** 2 * (self.count * other.count / n)
        return Moments(n, mean, m2, np.minimum(self.min, other.min),
                       np.maximum(self.max, other.max))

    def to_dict(self) -> dict[str, list[float] | list[int]]:
        """The stats.json object: min, max, mean, std (population), count."""
        std = np.sqrt(np.maximum(self.m2 / self.count, 0.0))
        return {"min": _floats(self.min), "max": _floats(self.max), "mean": _floats(self.mean),
                "std": _floats(std), "count": [self.count]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], width: int, where: str) -> Moments:
        """Moments from a stats.json object (checks its shape; ``where`` names it)."""
        parsed = _check_feature(d, width, where)
        n = parsed["count"]
        return cls(n, parsed["mean"], parsed["std"] ** 2 * n, parsed["min"], parsed["max"])


def _floats(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.atleast_1d(a)]


def episode_stats(ep: Episode) -> dict[str, dict[str, Any]]:
    """The statistics of one episode (stats.json's shape), from its arrays in memory."""
    dims = ep.dims
    out: dict[str, Moments] = {
        "tracks": Moments.of(ep.tracks.reshape(-1, 3)),
        "cond_tracks": Moments.of(ep.cond_tracks.reshape(-1, 3)),
        "rgb": Moments.of_uint8(ep.rgb.reshape(-1, 3), 1.0 / 255.0),
        "visible": Moments.of(ep.visible.reshape(-1, 1).astype(np.float32)),
    }
    if dims["G"]:
        out["actuators"] = Moments.of(ep.actuators.reshape(-1, 8))
    depth = ep.depth[ep.depth > 0]
    if depth.size:
        out["depth"] = Moments.of(depth.reshape(-1, 1))
    on_object = ep.depth[(ep.instance > 0) & (ep.depth > 0)]
    if on_object.size:
        out["depth_object"] = Moments.of(on_object.reshape(-1, 1))
    for d in DIMENSIONS:
        out[d] = Moments(1, [dims[d]], [0.0], [dims[d]], [dims[d]])
    return {k: out[k].to_dict() for k in STATS_FEATURES if k in out}


def predates_features(stats: Any) -> bool:
    """Whether one episode's kept statistics were written before ``depth_object``
    existed (they have ``depth`` but not it: every episode with tracked points has
    object pixels), so they are computed again from the episode's arrays."""
    return isinstance(stats, Mapping) and "depth" in stats and "depth_object" not in stats


def merge(total: dict[str, Moments], stats: Mapping[str, Mapping[str, Any]],
          where: str = "episode stats") -> None:
    """Add one episode's (or one dataset's) statistics to ``total`` in place."""
    for name, d in stats.items():
        if name not in WIDTHS:
            continue  # a feature of a newer toolkit: ignored
        m = Moments.from_dict(d, WIDTHS[name], f"{where}: {name}")
        total[name] = total[name].merged(m) if name in total else m


def aggregate(stats: Iterable[Mapping[str, Mapping[str, Any]]]) -> dict[str, Moments]:
    """The totals of many episodes' statistics, in any order (:class:`Totals`)."""
    total = Totals()
    for s in stats:
        total.add(s)
    return total.moments()


def _scaled(x: float) -> tuple[int, int]:
    """``x`` and ``x**2`` exactly, as integers in units of 2**-SCALE_BITS."""
    num, den = float(x).as_integer_ratio()  # den is a power of two
    k = den.bit_length() - 1
    return num << (SCALE_BITS - k), (num * num) << (SCALE_BITS - 2 * k)


class _Exact:
    """Exact sums of one feature: count, sum of values and of squares per component
    (scaled integers), min and max."""

    __slots__ = ("count", "hi", "lo", "s1", "s2")

    def __init__(self, width: int):
        self.count = 0
        self.s1 = [0] * width
        self.s2 = [0] * width
        self.lo = [math.inf] * width
        self.hi = [-math.inf] * width

    def add(self, parsed: Mapping[str, Any]) -> None:
        n = parsed["count"]
        self.count += n
        for c, (mean, std, lo, hi) in enumerate(zip(parsed["mean"], parsed["std"],
                                                     parsed["min"], parsed["max"], strict=True)):
            m1, m2 = _scaled(mean)
            _, v = _scaled(std)
            self.s1[c] += n * m1
            self.s2[c] += n * (m2 + v)  # n (mean^2 + std^2) = the sum of squares
            self.lo[c] = min(self.lo[c], float(lo))
            self.hi[c] = max(self.hi[c], float(hi))

    def moments(self) -> Moments:
        n, scale = self.count, 1 << SCALE_BITS
        mean = [float(Fraction(s1, n * scale)) for s1 in self.s1]
        # M2 = S2 - S1^2 / n, exactly (>= 0: it is the sum of squared deviations)
        m2 = [float(Fraction(s2 * n * scale - s1 * s1, n * scale * scale))
              for s1, s2 in zip(self.s1, self.s2, strict=True)]
        return Moments(n, mean, m2, self.lo, self.hi)


class Totals:
    """The statistics of many episodes, added in exact arithmetic: the result does
    not depend on the order of :meth:`add` calls (see the module's docstring)."""

    def __init__(self) -> None:
        self._features: dict[str, _Exact] = {}

    def add(self, stats: Mapping[str, Mapping[str, Any]], where: str = "episode stats") -> None:
        """Add one episode's statistics (stats.json's shape); unknown features are
        ignored.

        Raises:
            DatasetFormatError: a feature that is not well formed (``where`` named).
        """
        if not isinstance(stats, Mapping):
            raise DatasetFormatError(f"{where}: not a JSON object")
        parsed = {name: _check_feature(d, WIDTHS[name], f"{where}: {name}")
                  for name, d in stats.items() if name in WIDTHS}
        for name, p in parsed.items():  # all checked first: a bad one adds nothing
            self._features.setdefault(name, _Exact(WIDTHS[name])).add(p)

    def moments(self) -> dict[str, Moments]:
        """Each feature's moments, rounded to float64, in :data:`STATS_FEATURES` order."""
        return {k: self._features[k].moments() for k in STATS_FEATURES if k in self._features}

    def __bool__(self) -> bool:
        return bool(self._features)


def to_json(total: Mapping[str, Moments]) -> str:
    """``stats.json``'s text: features in :data:`STATS_FEATURES` order."""
    body = {k: total[k].to_dict() for k in STATS_FEATURES if k in total}
    return json.dumps(body, indent=2, allow_nan=False) + "\n"


def from_json(text: str | bytes, where: str) -> dict[str, Moments]:
    """Parse ``stats.json`` (untrusted: :func:`pz_dataset.untrusted.load_json`);
    raises :class:`DatasetFormatError` naming what is wrong."""
    try:
        raw = load_json(text, where)
    except MalformedJSON as exc:
        raise DatasetFormatError(str(exc)) from None
    return parse_stats(raw, where)


def parse_stats(raw: Any, where: str) -> dict[str, Moments]:
    """Check the shape of a stats.json object (known features: their lists have
    the feature's width, count a positive integer, min <= mean <= max, std >= 0)."""
    if not isinstance(raw, dict):
        raise DatasetFormatError(f"{where}: not a JSON object")
    return {name: Moments.from_dict(d, WIDTHS[name], f"{where}: feature {name!r}")
            for name, d in raw.items() if name in WIDTHS}


def _check_feature(d: Any, width: int, where: str) -> dict[str, Any]:
    if not isinstance(d, Mapping):
        raise DatasetFormatError(f"{where}: not a JSON object")
    missing = [k for k in STAT_KEYS if k not in d]
    if missing:
        raise DatasetFormatError(f"{where}: missing {', '.join(missing)}")
    count = d["count"]
    if (not isinstance(count, list) or len(count) != 1 or isinstance(count[0], bool)
            or not isinstance(count[0], int) or count[0] < 1):
        raise DatasetFormatError(f"{where}: count must be [n] with n >= 1, got {count!r}")
    out: dict[str, Any] = {"count": count[0]}
    for k in ("min", "max", "mean", "std"):
        v = d[k]
        if (not isinstance(v, list) or len(v) != width
                or not all(isinstance(x, int | float) and not isinstance(x, bool)
                           and math.isfinite(x) for x in v)):
            raise DatasetFormatError(f"{where}: {k} must be a list of {width} finite "
                                     f"numbers, got {v!r}")
        out[k] = np.asarray(v, dtype=np.float64)
    tol = 1e-9 * np.maximum(1.0, np.abs(out["mean"]))
    if (np.any(out["std"] < 0) or np.any(out["min"] > out["mean"] + tol)
            or np.any(out["mean"] > out["max"] + tol)):
        raise DatasetFormatError(f"{where}: needs min <= mean <= max and std >= 0")
    return out


def stats_from_entries(entries: Iterable[ManifestEntry]) -> dict[str, Moments]:
    """The size features (``T``, ``N``, ...) as the manifest's entries give them."""
    rows = [[getattr(e, d) for d in DIMENSIONS] for e in entries]
    if not rows:
        return {}
    values = np.asarray(rows, dtype=np.float64)
    m = Moments.of(values)
    return {d: Moments(m.count, m.mean[i:i + 1], m.m2[i:i + 1], m.min[i:i + 1],
                       m.max[i:i + 1]) for i, d in enumerate(DIMENSIONS)}


def check_against_entries(stats: Mapping[str, Moments],
                          entries: list[ManifestEntry]) -> list[str]:
    """What in ``stats`` disagrees with the manifest (empty: consistent).

    Checks the size features exactly (count, min, max; mean and std to 1e-9),
    that ``tracks`` and ``visible`` count T * N values per episode and ``rgb``
    T * H * W. Reads nothing but the two.
    """
    if not entries:
        return [] if not stats else [f"has {len(stats)} features, the manifest no episode"]
    problems = []
    expected = stats_from_entries(entries)
    for d, want in expected.items():
        got = stats.get(d)
        if got is None:
            problems.append(f"no {d!r}")
            continue
        a, b = got.to_dict(), want.to_dict()
        if a["count"] != b["count"] or a["min"] != b["min"] or a["max"] != b["max"] \
                or not np.allclose(a["mean"], b["mean"], rtol=1e-9, atol=1e-9) \
                or not np.allclose(a["std"], b["std"], rtol=1e-6, atol=1e-6):
            problems.append(f"{d!r} is {_short(a)}, the manifest gives {_short(b)}")
    if "depth" in stats and "depth_object" not in stats:
        problems.append("no 'depth_object' (object pixels' depth): written by an older toolkit")
    per_episode = {"tracks": sum(e.T * e.N for e in entries),
                   "visible": sum(e.T * e.N for e in entries),
                   "cond_tracks": sum(e.T * e.Na for e in entries),
                   "rgb": sum(e.T * e.H * e.W for e in entries)}
    for name, n in per_episode.items():
        got = stats.get(name)
        if got is None:
            problems.append(f"no {name!r}")
        elif got.count != n:
            problems.append(f"{name!r} counts {got.count} values, the manifest's episodes "
                            f"have {n}")
    return problems


def _short(d: dict[str, Any]) -> str:
    return (f"count {d['count'][0]}, min {d['min'][0]:g}, max {d['max'][0]:g}, "
            f"mean {d['mean'][0]:g}")
