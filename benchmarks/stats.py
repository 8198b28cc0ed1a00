"""Sample statistics over S seeded predictions per scene, as the paper defines them.

Given S predictions of every scene, each metric is summarized five ways:

- ``first``: the error of the first prediction (kind ``scene-mean``);
- ``mean``: the mean of a scene's S errors (``scene-mean``);
- ``medoid``: the error of the pointwise medoid, each point's final position
  chosen among its S samples to minimize the summed distance to the other S - 1,
  without ground truth; points may come from different samples (``scene-mean``);
- ``oracle``: the best of the S errors (the lowest; the highest for a score
  such as TAPVid-3D's, ``Metric.higher_is_better``), per scene and per metric;
  it chooses with the ground truth (``oracle``);
- ``pooled_median``: the median over all scene-sample pairs of a group, then the
  mean of the group medians (``pooled-median``).

Scene-mean statistics average over scenes (per group, and over all scenes for
``overall``). Statistics of different kinds summarize different quantities and
are never ranked together (:data:`KIND`); the leaderboard keeps them apart.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from benchmarks.metrics import METRICS

__all__ = ["KIND", "STATISTICS", "per_scene", "pointwise_medoid", "summarize"]

STATISTICS = ("first", "mean", "medoid", "oracle", "pooled_median")

#: statistic -> kind; only statistics of one kind may be compared or ranked
KIND = {"first": "scene-mean", "mean": "scene-mean", "medoid": "scene-mean",
        "oracle": "oracle", "pooled_median": "pooled-median"}


def pointwise_medoid(samples: np.ndarray, chunk: int = 1 << 16) -> np.ndarray:
    """Per point, the sample closest in summed distance to the other samples.

    Args:
        samples: shape (S, ..., N, 3); sample axis first.
    Returns:
        shape (..., N, 3): for every point, one of its S positions.
    """
    s = np.asarray(samples)
    if s.ndim < 3 or s.shape[-1] != 3 or s.shape[0] < 1:
        raise ValueError(f"samples must have shape (S, ..., N, 3), got {s.shape}")
    S = s.shape[0]
    flat = s.reshape(S, -1, 3)
    out = np.empty_like(flat[0])
    for a in range(0, flat.shape[1], chunk):
        block = flat[:, a:a + chunk].astype(np.float64)  # (S, M, 3)
        d = np.linalg.norm(block[:, None] - block[None], axis=-1)  # (S, S, M)
        pick = d.sum(axis=1).argmin(axis=0)  # (M,), ties to the lower sample index
        out[a:a + chunk] = flat[pick, a + np.arange(block.shape[1])]
    return out.reshape(s.shape[1:])


def per_scene(metric: str, errors: np.ndarray, medoid: np.ndarray | float
              ) -> dict[str, np.ndarray]:
    """Each scene's value of ``metric`` at every statistic that averages over scenes
    (``first``, ``mean``, ``medoid``, ``oracle``), from its S errors, shape (S, B) or
    (S,) for one scene, and the medoid's error(s)."""
    e = np.asarray(errors, dtype=np.float64)
    higher = metric in METRICS and METRICS[metric].higher_is_better
    return {"first": e[0], "mean": e.mean(axis=0),
            "medoid": np.asarray(medoid, dtype=np.float64),
            "oracle": e.max(axis=0) if higher else e.min(axis=0)}


def summarize(errors: dict[str, np.ndarray], medoid_errors: dict[str, np.ndarray],
              groups: Sequence[str]) -> dict[str, dict[str, dict[str, float]]]:
    """All statistics of all metrics, per group and overall.

    Args:
        errors: metric -> errors of shape (S, B) (sample, scene).
        medoid_errors: metric -> errors of the pointwise medoid, shape (B,).
        groups: the group (category) of each scene, length B.
    Returns:
        statistic -> metric -> {group: value, ..., "overall": value}.
    """
    groups = np.asarray(groups)
    names = sorted(set(groups.tolist()))
    out: dict[str, dict[str, dict[str, float]]] = {s: {} for s in STATISTICS}
    for metric, e in errors.items():
        e = np.asarray(e, dtype=np.float64)
        if e.ndim != 2 or e.shape[1] != len(groups):
            raise ValueError(f"{metric}: errors must have shape (S, B={len(groups)}), "
                             f"got {e.shape}")
        med = np.asarray(medoid_errors[metric], dtype=np.float64)
        for stat, v in per_scene(metric, e, med).items():
            row = {g: float(v[groups == g].mean()) for g in names}
            row["overall"] = float(v.mean())
            out[stat][metric] = row
        pooled = {g: float(np.median(e[:, groups == g])) for g in names}
        pooled["overall"] = float(np.mean(list(pooled.values())))
        out["pooled_median"][metric] = pooled
    return out
