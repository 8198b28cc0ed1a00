"""Scoring throughput: scenes per second with S = 10 samples of N = 2048 points.

Usage: ``python -m benchmarks.perf.scoring [--scenes 20]``

Each synthetic scene has T = 10 frames of ground truth (uniform points moved by a
random rigid motion) and S stochastic predictions (truth plus 1 cm noise, the
"close" case of a good model). Scoring is what ``pz bench run`` does per scene:
the four metrics at the final frame for every sample, the pointwise medoid and
its metrics, and MSE / MDE / Chamfer curves over all frames.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.metrics import METRICS, curves
from benchmarks.perf.report import calibration_ms, table, write_section
from benchmarks.stats import pointwise_medoid


def _scene(rng, S, T, N):
    x = rng.random((N, 3))
    gt = np.stack([x + np.array([0.02, 0.0, 0.01]) * t for t in range(T)])
    return gt, gt[None] + rng.normal(scale=0.01, size=(S, T, N, 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    S, T, N = args.samples, 10, args.points
    gt, pred = _scene(rng, S, T, 64)
    METRICS["emd"](pred[:, -1], np.broadcast_to(gt[-1], pred[:, -1].shape))  # compile
    cal = calibration_ms()
    parts = {"final-frame metrics": 0.0, "of which EMD": 0.0, "medoid": 0.0, "curves": 0.0}
    for _ in range(args.scenes):
        gt, pred = _scene(rng, S, T, N)
        g_last = np.broadcast_to(gt[-1], pred[:, -1].shape)
        t0 = time.perf_counter()
        for name, fn in METRICS.items():
            t = time.perf_counter()
            fn(pred[:, -1], g_last)
            if name == "emd":
                parts["of which EMD"] += time.perf_counter() - t
        t1 = time.perf_counter()
        med = pointwise_medoid(pred[:, -1])
        for fn in METRICS.values():
            fn(med, gt[-1])
        t2 = time.perf_counter()
        for name in ("mse", "mde", "chamfer"):
            curves(name, pred, np.broadcast_to(gt, pred.shape))
        t3 = time.perf_counter()
        parts["final-frame metrics"] += t1 - t0
        parts["medoid"] += t2 - t1
        parts["curves"] += t3 - t2
    per = {k: v / args.scenes for k, v in parts.items()}
    total = per["final-frame metrics"] + per["medoid"] + per["curves"]
    rows = [[k, f"{v * 1e3:.0f}"] for k, v in per.items()]
    rows.append(["total per scene", f"{total * 1e3:.0f}"])
    hours = 30_000 * total / 3600
    body = (f"S = {S} samples, N = {N} points, T = {T}, close predictions (1 cm noise), "
            f"{args.scenes} scenes, one process on the CPU. Calibration {cal:.0f} ms.\n\n"
            + table(["part", "ms per scene"], rows)
            + f"\n\n{1 / total:.1f} scenes per second: a 30,000-scene test split with ten "
              f"samples takes about {hours:.1f} h on this machine. The batched GPU EMD "
              "(`benchmarks.emd_torch`, `metrics.emd(backend='torch')`) is the path for "
              "the full split; its speed is in the section \"Exact EMD on the GPU\" once "
              "measured.")
    print(body)
    if not args.no_write:
        print("wrote", write_section("scoring", "Scoring throughput", body))


if __name__ == "__main__":
    main()
