"""Exact EMD at N = 2048: our certified auction against scipy and POT.

Usage: ``python -m benchmarks.perf.emd [--n 2048] [--repeats 3] [--pairs 3]``

Clouds: ``close`` is a prediction-like pair (Y is a shuffled copy of X, uniform in
the unit cube, plus 1 cm-scale Gaussian noise, sigma 0.01); ``unrelated`` is two
independent uniform clouds. scipy (``linear_sum_assignment``) and POT (``ot.emd2``,
network simplex) are given the dense distance matrix, and its computation is
included in their time. Each time is the best of ``--repeats`` runs, averaged over
``--pairs`` pairs of clouds (seeds 0, 1, ...); the issue's targets are 3x
scipy on close and 10x on unrelated clouds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.emd import emd_assignment
from benchmarks.perf.report import calibration_ms, table, write_section


def _clouds(kind: str, n: int, rng: np.random.Generator):
    x = rng.random((n, 3))
    if kind == "close":
        return x, x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3))
    return x, rng.random((n, 3))


def _best(fn, repeats: int) -> tuple[float, float]:
    best, value = np.inf, np.nan
    for _ in range(repeats):
        t = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t)
    return best, value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--pairs", type=int, default=3, help="pairs of clouds per kind")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    import ot
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    emd_assignment(np.random.rand(64, 3), np.random.rand(64, 3))  # compile (numba cache)
    cal = calibration_ms()
    rows = []
    for kind in ("close", "unrelated"):
        t_s = t_p = t_o = 0.0
        gap = dev_o = dev_p = 0.0
        for pair in range(args.pairs):
            x, y = _clouds(kind, args.n, np.random.default_rng(pair))

            def scipy_emd(x=x, y=y):
                c = cdist(x, y)
                r, k = linear_sum_assignment(c)
                return c[r, k].mean()

            def pot_emd(x=x, y=y):
                w = np.full(len(x), 1.0 / len(x))
                return ot.emd2(w, w, cdist(x, y), numItermax=10_000_000)

            res = None

            def ours(x=x, y=y):
                nonlocal res
                res = emd_assignment(x, y)
                return res.value

            ts, v_s = _best(scipy_emd, args.repeats)
            tp, v_p = _best(pot_emd, args.repeats)
            to, v_o = _best(ours, args.repeats)
            t_s, t_p, t_o = t_s + ts, t_p + tp, t_o + to
            gap = max(gap, res.gap)
            dev_o = max(dev_o, abs(v_o - v_s) / v_s)
            dev_p = max(dev_p, abs(v_p - v_s) / v_s)
        t_s, t_p, t_o = t_s / args.pairs, t_p / args.pairs, t_o / args.pairs
        target = 3.0 if kind == "close" else 10.0
        rows.append([kind, f"{t_s * 1e3:.1f}", f"{t_p * 1e3:.1f}", f"{t_o * 1e3:.1f}",
                     f"{t_s / t_o:.1f}x", f"{target:.0f}x",
                     "yes" if t_s / t_o >= target else "no", f"{gap:.1e}",
                     f"{dev_o:.1e}", f"{dev_p:.1e}"])
    text = table(["clouds", "scipy [ms]", "POT [ms]", "ours [ms]", "speed-up vs scipy",
                  "target", "met", "certified gap (max)", "ours vs scipy (rel. diff., max)",
                  "POT vs scipy (rel. diff., max)"], rows)
    body = (f"N = {args.n}, float64; times are the mean over {args.pairs} pairs of clouds "
            f"(seeds 0 to {args.pairs - 1}) of the best of {args.repeats} runs each; one "
            f"process (numba uses both cores in the kNN and certificate passes). "
            f"Calibration {cal:.0f} ms.\n\n{text}")
    print(body)
    if not args.no_write:
        print("wrote", write_section("emd", "Exact EMD", body))


if __name__ == "__main__":
    main()
