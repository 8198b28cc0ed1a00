"""Running a model over a dataset split and scoring it: ``pz bench run``.

For every episode of the split the harness draws the scene's benchmark points
(``num_points`` of the episode's tracked points, chosen by a generator seeded
from the episode id, so every model is scored on the same points), asks the
model for S samples, checks them (shape, finite values) and computes every
metric at the final frame for every sample, the metrics of the pointwise medoid
and the per-timestep curves (MSE, MDE and Chamfer, averaged over samples; EMD
curves with ``emd_curves``). The results file (JSON, written atomically) holds
the per-scene errors, the sample statistics per category and overall, the model
card, and the hash of the split's episode ids and content checksums.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
import zlib
from typing import Any

import numpy as np
from tqdm import tqdm

from benchmarks.metrics import METRICS, curves
from benchmarks.protocol import Model, Scene
from benchmarks.stats import KIND, pointwise_medoid, summarize

log = logging.getLogger(__name__)

__all__ = ["RESULTS_VERSION", "benchmark_points", "run_model", "split_hash"]

RESULTS_VERSION = "1"


def benchmark_points(episode_id: str, n_available: int, num_points: int) -> np.ndarray:
    """The scene's benchmark point indices: a seeded subset, the same for every model."""
    rng = np.random.default_rng(zlib.crc32(episode_id.encode()))
    if n_available <= num_points:
        return np.arange(n_available)
    return np.sort(rng.choice(n_available, num_points, replace=False))


def split_hash(entries: list[dict[str, Any]]) -> str:
    """sha256 over the sorted (episode id, content checksum) pairs of a split."""
    h = hashlib.sha256()
    for e in sorted(entries, key=lambda e: e["episode_id"]):
        h.update(f"{e['episode_id']}:{e.get('checksum', '')}\n".encode())
    return h.hexdigest()


def _scene(ep, idx: np.ndarray) -> tuple[Scene, np.ndarray]:
    tracks = np.asarray(ep.tracks)
    gt = tracks[:, idx].astype(np.float64)
    meta = {k: ep.meta.get(k) for k in ("category", "subtype", "fps")}
    scene = Scene(ep.episode_id, tracks[0, idx].astype(np.float32), tracks.shape[0],
                  np.asarray(ep.rgb[0]), np.asarray(ep.depth[0]), np.asarray(ep.K),
                  np.asarray(ep.cam_to_world[0]), np.asarray(ep.track_uv)[idx],
                  np.asarray(ep.cond_tracks).astype(np.float32), meta)
    return scene, gt


def run_model(model: Model, dataset, *, split: str, samples: int, seed: int = 0,
              num_points: int = 2048, emd_curves: bool = False, limit: int | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Score ``model`` on the episodes of ``split`` ("all" for every episode)."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    view = dataset if split == "all" else dataset.filter(split=split)
    entries = list(view.entries)[:limit] if limit else list(view.entries)
    if not entries:
        raise ValueError(f"{dataset.url}: no episodes in split {split!r}")
    scenes_out = []
    t0 = time.perf_counter()
    for entry in tqdm(entries, desc=f"bench {model.name}", unit="scene", disable=not progress):
        ep = view[entry["episode_id"]]
        n_avail = int(np.asarray(ep.tracks).shape[1])
        idx = benchmark_points(ep.episode_id, n_avail, num_points)
        scene, gt = _scene(ep, idx)
        rng = np.random.default_rng([seed, zlib.crc32(ep.episode_id.encode())])
        pred = np.asarray(model.predict(scene, samples, rng))
        want = (samples, gt.shape[0], gt.shape[1], 3)
        if pred.shape != want:
            raise ValueError(f"{model.name} returned shape {pred.shape} for "
                             f"{ep.episode_id}; expected {want}")
        if not np.isfinite(pred).all():
            raise ValueError(f"{model.name} returned NaN or infinite values for "
                             f"{ep.episode_id}")
        pred = pred.astype(np.float64)
        scored = pred[:1] if getattr(model, "deterministic", False) else pred
        errors = {}
        for name, fn in METRICS.items():
            e = np.asarray(fn(scored[:, -1], np.broadcast_to(gt[-1], scored[:, -1].shape)))
            errors[name] = np.resize(e, samples).tolist()
        if len(scored) == 1:  # identical samples: the medoid is the prediction itself
            medoid = {name: errors[name][0] for name in METRICS}
        else:
            med = pointwise_medoid(pred[:, -1])
            medoid = {name: float(fn(med, gt[-1])) for name, fn in METRICS.items()}
        crv = {}
        for name in METRICS:
            if name == "emd" and not emd_curves:
                continue
            c = curves(name, scored, np.broadcast_to(gt, scored.shape))
            crv[name] = np.asarray(c).mean(axis=0).tolist()
        scenes_out.append({"episode_id": ep.episode_id, "category": ep.meta["category"],
                           "subtype": ep.meta["subtype"], "num_points": int(len(idx)),
                           "errors": errors, "medoid": medoid, "curves": crv})
    errors = {m: np.array([s["errors"][m] for s in scenes_out]).T for m in METRICS}
    medoid = {m: np.array([s["medoid"][m] for s in scenes_out]) for m in METRICS}
    summary = summarize(errors, medoid, [s["category"] for s in scenes_out])
    return {
        "results_version": RESULTS_VERSION, "model": model.name,
        "card": getattr(model, "card", {"name": model.name}),
        "data": dataset.url, "split": split, "split_hash": split_hash(entries),
        "num_scenes": len(scenes_out), "samples": samples, "seed": seed,
        "num_points": num_points, "units": {"mse": "m^2", "mde": "m", "chamfer": "m",
                                            "emd": "m"},
        "statistic_kinds": KIND, "summary": summary, "scenes": scenes_out,
        "seconds": time.perf_counter() - t0,
    }


def write_results(results: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """Write a results JSON atomically (a path or an fsspec URL); returns where."""
    from pz_dataset.io.layout import Location

    text = os.fspath(out)
    parent, _, name = text.rpartition("/")
    Location(parent or ".").write_text_atomic(json.dumps(results, indent=1), name)
    return text
