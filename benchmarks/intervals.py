"""Paired bootstrap intervals over scenes, and ranks that intervals share.

A score shown by the toolkit is a mean over scenes. Its uncertainty is the
spread of that mean when the scenes themselves are redrawn: the bootstrap
resamples the scene indices with replacement ``B`` times and takes the mean of
every resample; the 95 % interval is the 2.5th and 97.5th percentile of those
``B`` means (numpy's default linear interpolation). Defaults, recorded in every
results file: ``B =`` :data:`BOOTSTRAP_RESAMPLES` (10,000) resamples drawn by
``numpy.random.default_rng(`` :data:`BOOTSTRAP_SEED` ``)`` (seed 0) as one
``(B, n)`` integer matrix ``rng.integers(0, n, (B, n))``.

*Paired* means every entry is resampled with the *same* index matrix: the
scenes are aligned by episode id (sorted, so the order of a file's scenes does
not matter), and the difference of two entries is bootstrapped as the mean of
their per-scene differences under those shared resamples. A per-category
interval resamples that category's scenes only (its own ``(B, n_category)``
matrix from a fresh ``default_rng(seed)``); ``overall`` resamples all scenes.
Entries scored on different scene sets cannot be paired: :func:`align_scenes`
raises :class:`SceneMismatchError` naming the missing episode ids.

Shared ranks (:func:`shared_ranks`): entries are ordered by mean (best first);
an entry's *position* is its competition rank by mean (1 + the number of
entries with a strictly better mean). An entry's rank is the position of the
best-placed entry (itself included) whose difference interval with it contains
0. So an entry that no better entry beats with 95 % confidence shares rank 1,
and an entry never shares the rank of one that beats it. (Being "not
distinguishable" is not transitive, so two entries whose interval holds 0 may
still get different ranks when the better one shares a rank further up.)

Only statistics that are means over scenes get intervals
(:data:`INTERVAL_STATISTICS`: ``first``, ``mean``, ``medoid``, ``oracle``,
``oracle_mde``); the pooled medians (per category and per sub-dataset) are not
means over scenes and have none: :func:`scene_value` refuses them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.stats import PER_SCENE_STATISTICS, SELECTING_METRIC, per_scene
from pz_dataset.errors import UsageError

__all__ = ["BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "INTERVAL_STATISTICS", "LEVEL",
           "PairedBootstrap", "SceneMismatchError", "align_scenes", "bootstrap_ci",
           "group_bootstrap", "interval_header", "paired_bootstrap", "resample_indices",
           "result_intervals", "scene_table", "scene_value", "shared_ranks"]

#: bootstrap resamples B of every interval
BOOTSTRAP_RESAMPLES = 10_000
#: seed of ``numpy.random.default_rng`` that draws the resampled scene indices
BOOTSTRAP_SEED = 0
#: coverage of the percentile interval
LEVEL = 0.95
#: the statistics that are means over scenes, and so get intervals
INTERVAL_STATISTICS = PER_SCENE_STATISTICS
#: at most this many missing episode ids are named in a mismatch error
_NAMED = 8


class SceneMismatchError(UsageError, ValueError):
    """Entries to be paired were scored on different scene sets (a usage error: the
    command line exits 2)."""


def resample_indices(n: int, *, resamples: int = BOOTSTRAP_RESAMPLES,
                     seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """The bootstrap's resampled scene indices, shape (resamples, n), int64 in [0, n)."""
    if n < 1:
        raise ValueError(f"cannot resample {n} scenes (need at least 1)")
    if resamples < 1:
        raise ValueError(f"resamples must be >= 1, got {resamples}")
    return np.random.default_rng(seed).integers(0, n, (resamples, n))


def _percentiles(means: np.ndarray) -> tuple[float, float]:
    tail = 100 * (1 - LEVEL) / 2
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)


def bootstrap_ci(values: Iterable[float], *, resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED, indices: np.ndarray | None = None
                 ) -> tuple[float, float]:
    """95 % percentile interval of the mean of ``values`` over bootstrap resamples.

    Args:
        values: one value per scene, in a fixed order.
        resamples, seed: the bootstrap's B and seed (:func:`resample_indices`).
        indices: a (B, n) index matrix to use instead of drawing one.
    Returns:
        (lo, hi); ``(nan, nan)`` for no values.
    """
    v = np.asarray(list(values), dtype=np.float64)
    if len(v) == 0:
        return math.nan, math.nan
    idx = resample_indices(len(v), resamples=resamples, seed=seed) if indices is None \
        else _checked_indices(indices, len(v))
    return _percentiles(v[idx].mean(axis=1))


def _checked_indices(indices: np.ndarray, n: int) -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 2 or idx.shape[1] != n or idx.shape[0] < 1 \
            or not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() >= n:
        raise ValueError(f"indices must be a (B >= 1, {n}) integer matrix in [0, {n}), "
                         f"got shape {idx.shape}, dtype {idx.dtype}")
    return idx


@dataclass(frozen=True)
class PairedBootstrap:
    """Paired bootstrap of several entries on the same scenes.

    Attributes:
        entries: entry names, in the order given.
        scenes: the episode ids resampled, sorted.
        mean: per entry, its mean over the scenes.
        ci95: per entry, the (lo, hi) interval of its mean.
        diff: per ordered pair (a, b), a != b, the mean of a - b.
        diff_ci95: per ordered pair (a, b), the (lo, hi) interval of a - b
            (that of (b, a) is its mirror image).
        resamples, seed: the bootstrap's B and seed (None when an index matrix
            was passed in).
    """

    entries: tuple[str, ...]
    scenes: tuple[str, ...]
    mean: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    diff: dict[tuple[str, str], float]
    diff_ci95: dict[tuple[str, str], tuple[float, float]]
    resamples: int | None
    seed: int | None

    def indistinct(self, a: str, b: str) -> bool:
        """Whether the interval of a - b contains 0 (always for a == b)."""
        if a == b:
            return True
        lo, hi = self.diff_ci95[(a, b)]
        return lo <= 0.0 <= hi


def align_scenes(per_entry: Mapping[str, Mapping[str, float]], *, where: str = ""
                 ) -> tuple[list[str], np.ndarray]:
    """Per-scene values of every entry, aligned by episode id.

    Args:
        per_entry: entry -> episode id -> value.
        where: what is aligned, prefixed to an error (e.g. ``"mean mde rigid"``).
    Returns:
        (sorted episode ids, values of shape (entries, scenes) float64).
    Raises:
        SceneMismatchError: when the entries' scene sets differ; it names, per
            entry, the episode ids it lacks (the first few, and how many).
        ValueError: no entries, or no scenes.
    """
    if not per_entry:
        raise ValueError(f"{where + ': ' if where else ''}no entries to bootstrap")
    every = sorted(set().union(*(set(v) for v in per_entry.values())))
    if not every:
        raise ValueError(f"{where + ': ' if where else ''}no scenes to bootstrap")
    problems = []
    for name, values in per_entry.items():
        missing = [s for s in every if s not in values]
        if missing:
            shown = ", ".join(missing[:_NAMED]) + (
                f" and {len(missing) - _NAMED} more" if len(missing) > _NAMED else "")
            problems.append(f"{name} lacks {len(missing)} of the {len(every)} scenes ({shown})")
    if problems:
        raise SceneMismatchError(
            f"{where + ': ' if where else ''}entries were scored on different scenes, so "
            f"they cannot be compared scene by scene: {'; '.join(problems)}")
    return every, np.array([[float(v[s]) for s in every] for v in per_entry.values()],
                           dtype=np.float64).reshape(len(per_entry), len(every))


def paired_bootstrap(per_entry: Mapping[str, Mapping[str, float]], *,
                     resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                     indices: np.ndarray | None = None, where: str = "") -> PairedBootstrap:
    """Means, intervals and pairwise difference intervals of entries on the same scenes.

    Args:
        per_entry: entry -> episode id -> value (e.g. a metric in m).
        resamples, seed: B and the seed of the index matrix (:func:`resample_indices`).
        indices: a (B, n) matrix of indices into the sorted episode ids, used
            instead of drawing one (tests pass a small hand-made one).
        where: prefixed to errors.
    Raises:
        SceneMismatchError: see :func:`align_scenes`.
    """
    scenes, v = align_scenes(per_entry, where=where)  # (E, n)
    idx = resample_indices(len(scenes), resamples=resamples, seed=seed) if indices is None \
        else _checked_indices(indices, len(scenes))
    # (E, B): every entry under the same resamples, each computed as bootstrap_ci does
    # (bit for bit: an entry's interval does not depend on the other entries)
    boot = np.stack([row[idx].mean(axis=1) for row in v])
    names = tuple(per_entry)
    mean = {a: float(v[i].mean()) for i, a in enumerate(names)}
    ci = {a: _percentiles(boot[i]) for i, a in enumerate(names)}
    diff, diff_ci = {}, {}
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if i != j:
                diff[(a, b)] = float((v[i] - v[j]).mean())
                diff_ci[(a, b)] = _percentiles(boot[i] - boot[j])
    own = indices is None
    return PairedBootstrap(names, tuple(scenes), mean, ci, diff, diff_ci,
                           resamples if own else None, seed if own else None)


def shared_ranks(means: Sequence[float | None], indistinct: Any,
                 higher_is_better: bool = False) -> list[int | None]:
    """Ranks in which entries that no better entry beats share its rank.

    Args:
        means: per entry, its mean, or None (unranked).
        indistinct: ``indistinct(i, j) -> bool``, whether the difference interval
            of entries i and j contains 0.
        higher_is_better: whether the largest mean ranks first.
    Returns:
        per entry, the position (competition rank by mean) of the best-placed
        entry whose difference interval with it contains 0 (see the module's
        docstring); None where the mean is None.
    """
    present = [v for v in means if v is not None]
    pos = [None if v is None else
           1 + sum((w > v) if higher_is_better else (w < v) for w in present) for v in means]
    ranks: list[int | None] = []
    for i, p in enumerate(pos):
        if p is None:
            ranks.append(None)
            continue
        ranks.append(min(q for j, q in enumerate(pos)
                         if q is not None and q <= p and (i == j or indistinct(i, j))))
    return ranks


def scene_value(scene: Mapping[str, Any], statistic: str, metric: str) -> float:
    """One scene's value of ``metric`` at ``statistic``, as ``benchmarks.stats.summarize``
    averages it: ``first`` the first sample's error, ``mean`` the mean of the S errors,
    ``medoid`` the medoid's error, ``oracle`` the best of the S errors, ``oracle_mde``
    the error of the sample of lowest MDE (the scene's ``errors`` must hold MDE)."""
    if statistic not in INTERVAL_STATISTICS:
        raise ValueError(f"statistic {statistic!r} has no per-scene value, so no interval "
                         f"(those that do: {', '.join(INTERVAL_STATISTICS)})")
    medoid = scene["medoid"][metric] if statistic == "medoid" else math.nan
    selecting = None
    if statistic == "oracle_mde":
        selecting = (scene.get("errors") or {}).get(SELECTING_METRIC)
        if selecting is None:
            raise ValueError(f"scene {scene.get('episode_id')!r} has no {SELECTING_METRIC!r} "
                             "errors, which select its oracle_mde sample")
        if len(selecting) != len(scene["errors"][metric]):
            raise ValueError(f"scene {scene.get('episode_id')!r}: {len(selecting)} "
                             f"{SELECTING_METRIC} errors but {len(scene['errors'][metric])} "
                             f"{metric} errors (one per sample each)")
    return float(per_scene(metric, scene["errors"][metric], medoid, selecting)[statistic])


def scene_table(scenes: Sequence[Mapping[str, Any]], statistic: str, metric: str, *,
                where: str = "") -> dict[str, dict[str, float]]:
    """Group -> episode id -> the scene's value (:func:`scene_value`), ``overall``
    holding every scene.

    Raises:
        ValueError: a scene without the metric or an episode id twice, naming ``where``.
    """
    out: dict[str, dict[str, float]] = {"overall": {}}
    for k, s in enumerate(scenes):
        eid = s.get("episode_id")
        if eid in out["overall"]:
            raise ValueError(f"{where}: scenes[{k}]: episode {eid!r} appears twice")
        src = s.get("medoid" if statistic == "medoid" else "errors") or {}
        if metric not in src:
            raise ValueError(f"{where}: scenes[{k}] ({eid}) has no {metric!r} value")
        try:
            v = scene_value(s, statistic, metric)
        except ValueError as exc:
            raise ValueError(f"{where}: scenes[{k}]: {exc}") from None
        out["overall"][eid] = v
        out.setdefault(str(s.get("category")), {})[eid] = v
    return out


def group_bootstrap(per_entry: Mapping[str, Mapping[str, Mapping[str, float]]], *,
                    resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                    where: str = "") -> dict[str, PairedBootstrap]:
    """Per group, :func:`paired_bootstrap` of the entries over that group's scenes.

    Args:
        per_entry: entry -> group -> episode id -> value (:func:`scene_table`).
    Returns:
        group -> its paired bootstrap, for every group any entry has.
    """
    groups = sorted(set().union(*(set(t) for t in per_entry.values())))
    return {g: paired_bootstrap({e: t.get(g, {}) for e, t in per_entry.items()},
                                resamples=resamples, seed=seed,
                                where=f"{where} {g}".strip())
            for g in groups}


def interval_header(resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED
                    ) -> dict[str, Any]:
    """How the intervals of a results file were computed (its ``intervals`` key, less ``ci95``)."""
    return {"method": "bootstrap over scenes, percentile interval", "level": LEVEL,
            "resamples": resamples, "seed": seed}


def result_intervals(scenes: Sequence[Mapping[str, Any]], metrics: Sequence[str], *,
                     resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED
                     ) -> dict[str, Any]:
    """The ``intervals`` of one results file: :func:`interval_header` and ``ci95``,
    statistic -> metric -> group -> [lo, hi] of the mean over the group's scenes
    (for :data:`INTERVAL_STATISTICS`). With one entry, these equal the entry's
    intervals in a paired bootstrap with any other entry on the same scenes."""
    ci: dict[str, dict[str, dict[str, list[float]]]] = {}
    for stat in INTERVAL_STATISTICS:
        ci[stat] = {}
        for m in metrics:
            table = scene_table(scenes, stat, m, where="results")
            ci[stat][m] = {g: list(bootstrap_ci([vals[s] for s in sorted(vals)],
                                                resamples=resamples, seed=seed))
                           for g, vals in table.items()}
    return {**interval_header(resamples, seed), "ci95": ci}
