"""Running a model over a dataset split and scoring it: ``pz bench run``.

For every episode of the split the harness draws the scene's benchmark points
(``num_points`` of the episode's tracked points, chosen by a generator seeded
from the episode id, so every model is scored on the same points), asks the
model for S samples, checks them (shape, finite values) and computes every
metric at the final frame for every sample, the metrics of the pointwise medoid
and the per-timestep curves (MSE, MDE and Chamfer, averaged over samples; EMD
curves with ``emd_curves``). The results file (JSON, written atomically) holds
the per-scene errors, the sample statistics per category and overall with the
95 % bootstrap interval over scenes of each (:mod:`benchmarks.intervals`), the model
card, and the hash of the split's episode ids and content checksums.

With ``tapvid3d`` the harness also computes TAPVid-3D's metrics
(:mod:`benchmarks.tapvid3d`: APD, OA, 3D-AJ) over the whole tracks of every
sample and of the medoid, in the camera frame of each frame; they join the
results as three more metrics (higher is better).

The same scoring serves predictions files (:mod:`benchmarks.submission`): a
scene is scored by :func:`score_scene` whether its samples come from a model
run here or from a submitted file. :class:`ScenePool` scores scenes in worker
processes (``workers``) while this process makes or reads the next predictions;
the results, their order and every value are those of one process.
"""

from __future__ import annotations

import json
import logging
import os
import time
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

import numpy as np

from benchmarks.intervals import result_intervals
from benchmarks.metrics import DISPLAY_UNITS, METRICS, PAPER_METRICS, curves
from benchmarks.protocol import Model, Scene
from benchmarks.splits import benchmark_points, entries_hash, match_dataset, resolve_num_points
from benchmarks.stats import KIND, pointwise_medoid, summarize
from benchmarks.tapvid3d import TrackCamera
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.view import DatasetView
from pz_dataset.progress import progress_bar
from pz_dataset.summary import empty_selection_message, split_counts

log = logging.getLogger(__name__)

__all__ = ["RESULTS_VERSION", "ScenePool", "assemble_results", "benchmark_scenes",
           "model_samples", "prediction_problems", "run_model", "score_scene", "select_entries",
           "split_header", "write_results"]

RESULTS_VERSION = "1"


def select_entries(dataset: DatasetView, split: str, *, limit: int | None = None,
                   split_file: dict[str, Any] | None = None
                   ) -> tuple[DatasetView, list[ManifestEntry]]:
    """The dataset view and manifest entries to score, in order.

    With a pinned ``split_file`` (:func:`benchmarks.splits.load_split_file`) the
    episodes are the file's, and a dataset that does not hold them with the same
    content checksums raises :class:`benchmarks.splits.SplitMismatchError`; a
    ``limit`` below 1 raises ``ValueError`` (a negative slice once scored 2 of 3)."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int)
                              or limit < 1):
        raise ValueError(f"limit must be an integer >= 1 (or None: every scene), got {limit!r}")
    if split_file is not None:
        entries = match_dataset(split_file, dataset)
        view = dataset
    else:
        view = dataset if split == "all" else dataset.filter(split=split)
        entries = list(view.entries)
    entries = entries[:limit] if limit else entries
    if not entries:
        raise ValueError(empty_selection_message(
            dataset.url, f"split {split!r}", dataset.entries,
            fix=_split_fix(dataset.entries)))
    return view, entries


def _split_fix(entries) -> str:
    """What to do when a split is empty: name the splits that have episodes."""
    present = [f"--split {s}" for s in split_counts(entries)]
    if not present:
        return "generate or convert episodes into the dataset first (pz generate)"
    return (f"pass {' or '.join(present)} or --split all, or pin a split with "
            "pz bench split DATA --split SPLIT")


def _scene(ep, idx: np.ndarray) -> tuple[Scene, np.ndarray]:
    tracks = np.asarray(ep.tracks)
    gt = tracks[:, idx].astype(np.float64)
    meta = {k: ep.meta.get(k) for k in ("category", "subtype", "fps")}
    scene = Scene(ep.episode_id, tracks[0, idx].astype(np.float32), tracks.shape[0],
                  np.asarray(ep.rgb[0]), np.asarray(ep.depth[0]), np.asarray(ep.K),
                  np.asarray(ep.cam_to_world[0]), np.asarray(ep.track_uv)[idx],
                  np.asarray(ep.cond_tracks).astype(np.float32), meta)
    return scene, gt


def benchmark_scenes(view: DatasetView, entries: list[ManifestEntry], num_points: int | str, *,
                     desc: str = "bench", progress: bool = True, with_camera: bool = False
                     ) -> Iterator[tuple[Any, ...]]:
    """Each entry's :class:`Scene` and its ground-truth tracks (T, N, 3) float64 [m]
    (and, ``with_camera``, the :class:`benchmarks.tapvid3d.TrackCamera` of the
    scored points, as a third item).

    A team that holds the dataset can iterate over this to write a predictions
    file (predict ``scene``, store the result under ``scene.episode_id``); one that
    holds the split's inputs folder only gets the same scenes from
    :meth:`benchmarks.inputs.InputsFolder.scenes`."""
    bar = progress_bar(entries, desc=desc, unit="scene", enabled=progress)
    for entry in bar:
        ep = view[entry.episode_id]
        idx = benchmark_points(ep.episode_id, int(np.asarray(ep.tracks).shape[1]), num_points)
        bar.set_postfix(N=f"{len(idx):,}", refresh=False)  # all points: N varies
        scene, gt = _scene(ep, idx)
        yield (scene, gt, TrackCamera.of_episode(ep, idx)) if with_camera else (scene, gt)


def prediction_problems(pred: Any, want: tuple[int, ...], where: str) -> list[str]:
    """Every reason ``pred`` is not a valid (S, T, N, 3) prediction; [] when valid."""
    arr = np.asarray(pred)
    if arr.shape != want:
        return [f"{where}: shape {arr.shape}, expected {want} (samples, frames, points, xyz)"]
    if not np.issubdtype(arr.dtype, np.floating):
        return [f"{where}: dtype {arr.dtype}, expected floating point"]
    bad = ~np.isfinite(arr)
    if bad.any():
        return [f"{where}: {int(bad.sum())} NaN or infinite values"]
    return []


def model_samples(model: Model, scene: Scene, shape: tuple[int, ...], samples: int,
                  seed: int) -> np.ndarray:
    """S samples of ``model`` for ``scene``, drawn with the scene's seeded generator
    ``default_rng([seed, crc32(episode id)])``; refused (ValueError) unless they
    have shape (S, *shape) and finite values."""
    rng = np.random.default_rng([seed, zlib.crc32(scene.episode_id.encode())])
    pred = np.asarray(model.predict(scene, samples, rng))
    problems = prediction_problems(pred, (samples, *shape), f"{model.name} on "
                                   f"{scene.episode_id}")
    if problems:
        raise ValueError(problems[0])
    return pred


def score_scene(pred: np.ndarray, gt: np.ndarray, *, deterministic: bool = False,
                emd_curves: bool = False, camera: TrackCamera | None = None) -> dict[str, Any]:
    """Errors of S samples (S, T, N, 3) against ground truth (T, N, 3), both [m].

    Returns ``errors`` (metric -> S final-frame values), ``medoid`` (metric ->
    the pointwise medoid's final-frame value) and ``curves`` (metric -> T values,
    the per-timestep metric averaged over samples). ``deterministic`` scores the
    first sample only and copies its errors (the samples must then be equal).
    With ``camera`` the metrics that need one (TAPVid-3D's) are computed too, over
    all frames (the medoid's per point and frame); without, they are left out."""
    pred = np.asarray(pred, np.float64)
    samples = len(pred)
    scored = pred[:1] if deterministic else pred
    names = [n for n, m in METRICS.items() if camera is not None or not m.needs_camera]
    errors = {}
    for name in names:
        metric = METRICS[name]
        if metric.needs_camera:
            e = np.asarray(metric(scored, gt, camera))
        else:
            e = np.asarray(metric(scored[:, -1], np.broadcast_to(gt[-1], scored[:, -1].shape)))
        errors[name] = np.resize(e, samples).tolist()
    if len(scored) == 1:  # identical samples: the medoid is the prediction itself
        medoid = {name: errors[name][0] for name in names}
    else:
        med = pointwise_medoid(pred[:, -1])
        med_tracks = pointwise_medoid(pred) if camera is not None else None
        medoid = {}
        for name in names:
            metric = METRICS[name]
            medoid[name] = float(metric(med_tracks, gt, camera)
                                 if metric.needs_camera else metric(med, gt[-1]))
    crv = {}
    for name, metric in METRICS.items():
        if metric.needs_camera or not (metric.default_curves or emd_curves):
            continue
        c = curves(name, scored, np.broadcast_to(gt, scored.shape))
        crv[name] = np.asarray(c).mean(axis=0).tolist()
    return {"errors": errors, "medoid": medoid, "curves": crv}


def _score_job(pred: np.ndarray, gt: np.ndarray, samples: int, deterministic: bool,
               emd_curves: bool, camera: TrackCamera | None = None) -> dict[str, Any]:
    """:func:`score_scene` of a job: a deterministic scene travels as its first
    sample only, and its errors are copied to all ``samples`` here."""
    out = score_scene(pred, gt, deterministic=deterministic, emd_curves=emd_curves,
                      camera=camera)
    if deterministic:
        out["errors"] = {m: v[:1] * samples for m, v in out["errors"].items()}
    return out


def _worker_init() -> None:
    # each worker scores one scene at a time on one core: numba's parallel passes
    # would otherwise start a thread per core in every worker
    try:
        import numba

        numba.set_num_threads(1)
    except ImportError:  # pragma: no cover - numba is in the bench extra
        pass


class ScenePool:
    """Scores scenes in order, in this process (``workers`` <= 1) or in ``workers``
    spawned processes, at most ``2 * workers`` scenes in flight.

    ``submit(info, pred, gt, deterministic, camera=None)`` queues one scene (``info``: the
    scene's fields of the results, e.g. episode id and category) and returns the
    scenes finished meanwhile, in submission order, each ``{**info, **scores}``;
    ``finish()`` returns the rest. Use as a context manager (the workers stop on
    exit, also on error)."""

    def __init__(self, workers: int = 1, *, emd_curves: bool = False):
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.emd_curves = emd_curves
        self.workers = workers
        self._pending: deque[tuple[dict[str, Any], Future]] = deque()
        self._pool = None
        if workers > 1:
            import multiprocessing as mp

            self._pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                                             initializer=_worker_init)

    def __enter__(self) -> ScenePool:
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def submit(self, info: dict[str, Any], pred: np.ndarray, gt: np.ndarray,
               deterministic: bool, camera: TrackCamera | None = None
               ) -> list[dict[str, Any]]:
        samples = len(pred)
        job = (pred[:1] if deterministic else pred, gt, samples, deterministic,
               self.emd_curves, camera)
        if self._pool is None:
            return [{**info, **_score_job(*job)}]
        self._pending.append((info, self._pool.submit(_score_job, *job)))
        done = []
        while len(self._pending) > 2 * self.workers or (
                self._pending and self._pending[0][1].done()):
            info0, fut = self._pending.popleft()
            done.append({**info0, **fut.result()})
        return done

    def finish(self) -> list[dict[str, Any]]:
        done = [{**info, **fut.result()} for info, fut in self._pending]
        self._pending.clear()
        return done


def assemble_results(scenes_out: list[dict[str, Any]], **header: Any) -> dict[str, Any]:
    """The results dict: ``header`` fields, the sample statistics, their 95 %
    bootstrap intervals over scenes (``intervals``:
    :func:`benchmarks.intervals.result_intervals`; absent for no scenes), the EMD
    solver (``emd``: :func:`benchmarks.emd.emd_solver` of the largest scene), the
    display units tables show (``display_units``: the defaults unless ``header``
    has them) and the scenes (of the metrics every scene has). The pooled median
    per sub-dataset needs every scene's ``subtype``."""
    names = [m for m in METRICS if all(m in s["errors"] for s in scenes_out)] \
        if scenes_out else list(PAPER_METRICS)
    errors = {m: np.array([s["errors"][m] for s in scenes_out]).T for m in names}
    medoid = {m: np.array([s["medoid"][m] for s in scenes_out]) for m in names}
    summary = summarize(errors, medoid, [s["category"] for s in scenes_out],
                        [s.get("subtype") for s in scenes_out])
    extra = {"intervals": result_intervals(scenes_out, names)} if scenes_out else {}
    if scenes_out and "emd" in names:  # the EMD solver, its exactness and its paths
        from benchmarks.emd import emd_solver

        extra["emd"] = emd_solver(max(int(s.get("num_points", 1)) for s in scenes_out))
    shown = {m: METRICS[m].display_unit for m in DISPLAY_UNITS}
    return {"results_version": RESULTS_VERSION, "display_units": shown, **header,
            "num_scenes": len(scenes_out), "units": {m: METRICS[m].unit for m in names},
            "statistic_kinds": KIND, "summary": summary, **extra, "scenes": scenes_out}


def split_header(split: str, entries: list[ManifestEntry],
                 split_file: dict[str, Any] | None) -> dict[str, Any]:
    """The results' split fields: the split, its hash and the pinned split file's
    name, version and hash (when scored on one)."""
    out = {"split": split, "split_hash": entries_hash(entries)}
    if split_file is not None:
        out["split_file"] = {k: split_file[k] for k in ("name", "split_version", "hash")}
    return out


def run_model(model: Model, dataset: DatasetView, *, split: str, samples: int, seed: int = 0,
              num_points: int | str | None = None, emd_curves: bool = False,
              limit: int | None = None, progress: bool = True,
              split_file: dict[str, Any] | None = None, workers: int = 1,
              tapvid3d: bool = False) -> dict[str, Any]:
    """Score ``model`` on the episodes of ``split`` ("all" for every episode).

    ``tapvid3d`` adds TAPVid-3D's metrics (APD, OA, 3D-AJ; the model predicts no
    occlusion, so every point counts as predicted visible).

    ``num_points``: benchmark points per scene, an integer or ``"all"`` (every
    tracked point; default: the split file's, else 2048). With ``split_file`` the
    episodes and ``num_points`` are the pinned split's (another ``num_points``
    given is refused: ValueError). ``workers`` > 1 scores scenes in that many
    processes (:class:`ScenePool`) while the model predicts the next ones here; the
    results are the same."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    num_points = resolve_num_points(num_points, split_file)
    if split_file is not None:
        split = split_file["split"]
    view, entries = select_entries(dataset, split, limit=limit, split_file=split_file)
    scenes_out = []
    t0 = time.perf_counter()
    deterministic = bool(getattr(model, "deterministic", False))
    with ScenePool(workers, emd_curves=emd_curves) as pool:
        for scene, gt, *camera in benchmark_scenes(view, entries, num_points,
                                                   desc=f"bench {model.name}",
                                                   progress=progress, with_camera=tapvid3d):
            pred = model_samples(model, scene, gt.shape, samples, seed)
            info = {"episode_id": scene.episode_id, "category": scene.meta["category"],
                    "subtype": scene.meta["subtype"], "num_points": int(gt.shape[1])}
            scenes_out += pool.submit(info, pred, gt, deterministic, *camera)
        scenes_out += pool.finish()
    return assemble_results(
        scenes_out, model=model.name, card=getattr(model, "card", {"name": model.name}),
        data=dataset.url, **split_header(split, entries, split_file), samples=samples,
        seed=seed, num_points=num_points, seconds=time.perf_counter() - t0)


def write_results(results: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """Write a results JSON atomically (a path or an fsspec URL); returns where."""
    from pz_dataset.io.layout import Location

    text = os.fspath(out)
    try:  # a NaN would make a file no reader accepts: refuse it before writing
        body = json.dumps(results, indent=1, allow_nan=False)
    except ValueError as exc:
        raise ValueError(f"{text}: the results hold a NaN or infinite number ({exc}); "
                         "nothing written") from None
    parent, _, name = text.rpartition("/")
    Location(parent or ".").write_text_atomic(body, name)
    return text
