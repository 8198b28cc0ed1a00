"""Sample statistics over S seeded predictions per scene, as the paper defines them.

Given S predictions of every scene, each metric is summarized seven ways
(:data:`STATISTICS`; their kinds in :data:`KIND`, their labels in :data:`LABELS`):

- ``first``: the error of the first prediction (kind ``scene-mean``);
- ``mean``: the mean of a scene's S errors (``scene-mean``);
- ``medoid``: the error of the pointwise medoid, each point's final position
  chosen among its S samples to minimize the summed distance to the other S - 1,
  without ground truth; points may come from different samples (``scene-mean``);
- ``oracle``: the per-metric oracle, the best of the S errors (the lowest; the
  highest for a score such as TAPVid-3D's, ``Metric.higher_is_better``), per
  scene and per metric, so each metric may pick another sample; it chooses with
  the ground truth (``oracle``);
- ``oracle_mde``: best-of-S by MDE, per scene the one sample of lowest MDE (the
  lowest sample index on a tie), and every metric of that sample; it chooses
  with the ground truth (``oracle``); the paper's real-world statistic;
- ``pooled_median``: per category, the median over all scene-sample pairs of
  the category; ``overall`` the mean of the category medians (``pooled-median``);
- ``pooled_median_subdataset``: the paper's pooled scalar median, the median
  over all scene-sample pairs of each sub-dataset (:func:`sub_dataset`: shorts,
  tshirt and towel for deformables, else the category), then per category the
  mean of its sub-datasets' medians, and for ``overall`` the mean of every
  sub-dataset's median (``pooled-median``).

Scene-mean and oracle statistics average per-scene values over scenes (per
group, and over all scenes for ``overall``); :func:`per_scene` computes those
values. Statistics of different kinds summarize different quantities and
are never ranked together (:data:`KIND`); the leaderboard keeps them apart.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from benchmarks.metrics import METRICS

__all__ = ["KIND", "LABELS", "PER_SCENE_STATISTICS", "SELECTING_METRIC", "STATISTICS",
           "SUBTYPE_DATASETS", "per_scene", "pointwise_medoid", "sub_dataset", "summarize"]

STATISTICS = ("first", "mean", "medoid", "oracle", "oracle_mde", "pooled_median",
              "pooled_median_subdataset")
#: the statistics that average a per-scene value over scenes (:func:`per_scene`)
PER_SCENE_STATISTICS = ("first", "mean", "medoid", "oracle", "oracle_mde")

#: statistic -> kind; only statistics of one kind may be compared or ranked
KIND = {"first": "scene-mean", "mean": "scene-mean", "medoid": "scene-mean",
        "oracle": "oracle", "oracle_mde": "oracle", "pooled_median": "pooled-median",
        "pooled_median_subdataset": "pooled-median"}

#: statistic -> what it is, in a few words (tables' footers and captions)
LABELS = {"first": "first sample", "mean": "mean of the S samples' errors",
          "medoid": "pointwise medoid of the S samples",
          "oracle": "per-metric oracle: best of S per scene and metric, with ground truth",
          "oracle_mde": "best-of-S by MDE: all metrics of the sample of lowest MDE, "
                        "an oracle with ground truth",
          "pooled_median": "pooled median per category",
          "pooled_median_subdataset": "pooled median per sub-dataset, averaged per category"}

#: the metric whose per-scene best sample ``oracle_mde`` reports
SELECTING_METRIC = "mde"

#: categories whose subtypes the paper treats as separate datasets (its
#: shorts, t-shirt and towel sets); a scene of another category belongs to
#: the sub-dataset named after its category
SUBTYPE_DATASETS = ("deformable",)


def sub_dataset(category: str, subtype: str | None) -> str:
    """The sub-dataset of a scene for ``pooled_median_subdataset``: its subtype for a
    category of :data:`SUBTYPE_DATASETS` (``"towel"``), else its category (``"rigid"``).

    Raises:
        ValueError: a deformable scene without a subtype."""
    if category in SUBTYPE_DATASETS:
        if not isinstance(subtype, str) or not subtype:
            raise ValueError(f"a {category} scene needs its subtype (the sub-dataset "
                             f"of the pooled median per sub-dataset), got {subtype!r}")
        return subtype
    return category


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


def per_scene(metric: str, errors: np.ndarray, medoid: np.ndarray | float,
              selecting: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Each scene's value of ``metric`` at every statistic that averages over scenes
    (:data:`PER_SCENE_STATISTICS`), from its S errors, shape (S, B) or (S,) for one
    scene, the medoid's error(s) and ``selecting``, the same scenes' S errors of
    :data:`SELECTING_METRIC` (MDE), which pick the sample of ``oracle_mde`` (default:
    ``errors`` when ``metric`` is MDE itself; without them, no ``oracle_mde``).

    Raises:
        ValueError: errors or ``selecting`` of the wrong shape."""
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim not in (1, 2) or len(e) < 1:
        raise ValueError(f"{metric}: errors must have shape (S >= 1, B) or (S,), got {e.shape}")
    if selecting is None and metric == SELECTING_METRIC:
        selecting = e
    higher = metric in METRICS and METRICS[metric].higher_is_better
    out = {"first": e[0], "mean": e.mean(axis=0),
           "medoid": np.asarray(medoid, dtype=np.float64),
           "oracle": e.max(axis=0) if higher else e.min(axis=0)}
    if selecting is not None:
        sel = np.asarray(selecting, dtype=np.float64)
        if sel.shape != e.shape:
            raise ValueError(f"{metric}: errors {e.shape} and the {SELECTING_METRIC} errors "
                             f"that select the oracle_mde sample {sel.shape} differ in shape")
        pick = sel.argmin(axis=0)  # the first of equal MDEs: the lowest sample index
        out["oracle_mde"] = np.take_along_axis(e, np.expand_dims(pick, 0), axis=0)[0]
    return out


def summarize(errors: dict[str, np.ndarray], medoid_errors: dict[str, np.ndarray],
              groups: Sequence[str], subtypes: Sequence[str | None] | None = None
              ) -> dict[str, dict[str, dict[str, float]]]:
    """All statistics of all metrics, per group and overall.

    Args:
        errors: metric -> errors of shape (S, B) (sample, scene); must hold
            :data:`SELECTING_METRIC` (MDE), which ``oracle_mde`` selects by.
        medoid_errors: metric -> errors of the pointwise medoid, shape (B,).
        groups: the group (category) of each scene, length B.
        subtypes: the subtype of each scene, length B; without them there is no
            ``pooled_median_subdataset``.
    Returns:
        statistic -> metric -> {group: value, ..., "overall": value}.
    """
    groups = np.asarray(groups)
    names = sorted(set(groups.tolist()))
    if SELECTING_METRIC not in errors:
        raise ValueError(f"errors hold no {SELECTING_METRIC!r}, which oracle_mde selects by")
    datasets = None
    if subtypes is not None:
        if len(subtypes) != len(groups):
            raise ValueError(f"{len(subtypes)} subtypes for {len(groups)} scenes")
        datasets = np.asarray([sub_dataset(str(g), s)
                               for g, s in zip(groups.tolist(), subtypes, strict=True)])
    stats = [s for s in STATISTICS if datasets is not None or s != "pooled_median_subdataset"]
    out: dict[str, dict[str, dict[str, float]]] = {s: {} for s in stats}
    selecting = np.asarray(errors[SELECTING_METRIC], dtype=np.float64)
    for metric, e in errors.items():
        e = np.asarray(e, dtype=np.float64)
        if e.ndim != 2 or e.shape[1] != len(groups) or e.shape != selecting.shape:
            raise ValueError(f"{metric}: errors must have shape (S, B={len(groups)}) like "
                             f"those of {SELECTING_METRIC} {selecting.shape}, got {e.shape}")
        med = np.asarray(medoid_errors[metric], dtype=np.float64)
        for stat, v in per_scene(metric, e, med, selecting).items():
            row = {g: float(v[groups == g].mean()) for g in names}
            row["overall"] = float(v.mean())
            out[stat][metric] = row
        pooled = {g: float(np.median(e[:, groups == g])) for g in names}
        pooled["overall"] = float(np.mean(list(pooled.values())))
        out["pooled_median"][metric] = pooled
        if datasets is not None:
            medians = {d: float(np.median(e[:, datasets == d]))
                       for d in sorted(set(datasets.tolist()))}
            row = {g: float(np.mean([medians[d] for d in sorted(set(datasets[groups == g]))]))
                   for g in names}
            row["overall"] = float(np.mean(list(medians.values())))
            out["pooled_median_subdataset"][metric] = row
    return out
