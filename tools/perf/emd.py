"""Exact EMD at N = 2048 on the benchmark's own pairs: our solver against scipy and POT.

Usage: ``python -m tools.perf.emd [--episodes 2] [--data DIR] [--no-write]``

Pairs, all float64, N = 2048 (fewer where an episode tracks fewer points):

- synthetic ``close`` (Y a shuffled copy of X, uniform in the unit cube, plus
  Gaussian noise of sigma 0.01) and ``unrelated`` (two independent uniform clouds),
  ``--episodes`` pairs each (seeds 0, 1, ...);
- real pairs from small generated datasets of every category (towel, tshirt,
  shorts on Newton cloth at 300 vertices; articulated; rigid), ``--episodes``
  episodes each with fixed seeds, made once into ``--data`` (resumed, not remade, on
  a second run): each episode's benchmark points (``benchmarks.harness``) and each
  analytic entry's prediction (``static``, ``nearest-track``, ``rigid-fit``) at the
  final frame against the ground truth's final frame, i.e. exactly the EMDs ``pz
  bench run`` computes for those entries. ``static`` is frame 0 against the final
  frame: a structured cloud moved by centimetres to decimetres.

scipy (``linear_sum_assignment``) and POT (``ot.emd2``, network simplex) get the
dense distance matrix, whose computation is in their time; ours is
``benchmarks.emd.emd_assignment``. Each solver runs once per pair, the three in turn
on the same pair. Per kind: the median and worst time of each, the certified gap,
the value differences to scipy's optimum, and the issue's targets (median time at
most POT's and a third of scipy's per kind; the median over the real pairs of the
per-pair speed-up against scipy at least 10x).
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.emd import emd_assignment
from tools.perf.report import calibration_ms, table, write_section

log = logging.getLogger(__name__)

#: real pair sets: name -> (generator, config overrides, run seed)
DATASETS = {
    "towel": ("cloth", {"subtypes": ["towel"], "garment": {"target_vertices": 300}}, 17),
    "tshirt": ("cloth", {"subtypes": ["tshirt"], "garment": {"target_vertices": 300}}, 17),
    "shorts": ("cloth", {"subtypes": ["shorts"], "garment": {"target_vertices": 300}}, 17),
    "articulated": ("articulated", {}, 17),
    "rigid": ("rigid", {}, 17),
}
ENTRIES = ("static", "nearest-track", "rigid-fit")
SYNTHETIC = ("close", "unrelated")


def synthetic_pair(kind: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A ``close`` or ``unrelated`` pair of uniform clouds, shape (N, 3) each."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3))
    if kind == "close":
        return x, x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3))
    if kind == "unrelated":
        return x, rng.random((n, 3))
    raise ValueError(f"unknown synthetic kind {kind!r}")


def make_datasets(root: Path, episodes: int) -> dict[str, Path]:
    """The small datasets of :data:`DATASETS` under ``root`` (made once, resumed)."""
    from generators.registry import get_generator
    from generators.runner import generate_dataset
    from pz_dataset.config import from_dict

    out = {}
    for name, (gen_name, overrides, seed) in DATASETS.items():
        gen = get_generator(gen_name)
        path = root / name
        generate_dataset(gen, from_dict(gen.config_cls, overrides), str(path),
                         num_episodes=episodes, seed=seed, episodes_per_shard=8,
                         progress=True)
        out[name] = path
    return out


def real_pairs(paths: dict[str, Path], episodes: int, n: int):
    """``(kind, episode id, pred final frame, gt final frame)`` for every dataset,
    episode and analytic entry, float64 [m]."""
    from benchmarks.harness import benchmark_scenes, model_samples
    from benchmarks.protocol import get_model
    from pz_dataset import open_dataset

    models = {name: get_model(name) for name in ENTRIES}
    for name, path in paths.items():
        ds = open_dataset(str(path))
        for scene, gt in benchmark_scenes(ds, list(ds.entries)[:episodes], n, progress=False):
            for entry, model in models.items():
                pred = model_samples(model, scene, gt.shape, 1, 0)[0, -1].astype(np.float64)
                yield f"{name} / {entry}", scene.episode_id, pred, gt[-1]


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def measure_pair(x: np.ndarray, y: np.ndarray) -> dict:
    """Times and values of scipy, POT and ours on one pair."""
    import ot
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    def scipy_emd():
        c = cdist(x, y)
        r, k = linear_sum_assignment(c)
        return float(c[r, k].mean())

    def pot_emd():
        w = np.full(len(x), 1.0 / len(x))
        return float(ot.emd2(w, w, cdist(x, y), numItermax=100_000_000))

    t_s, v_s = _timed(scipy_emd)
    t_p, v_p = _timed(pot_emd)
    t_o, res = _timed(lambda: emd_assignment(x, y))
    return {"scipy": t_s, "pot": t_p, "ours": t_o, "v_scipy": v_s, "v_pot": v_p,
            "v_ours": res.value, "gap": res.gap, "method": res.method, "bids": res.bids}


def summarize(kind: str, rows: list[dict]) -> list[str]:
    """One table row: medians and worst times, speed-ups, gaps, differences."""
    t = {s: np.array([r[s] for r in rows]) for s in ("scipy", "pot", "ours")}
    med = {s: float(np.median(v)) for s, v in t.items()}
    rel = lambda a: max(abs(r[a] - r["v_scipy"]) / max(r["v_scipy"], 1e-300) for r in rows)  # noqa: E731
    ok = med["ours"] <= med["pot"] and med["scipy"] / med["ours"] >= 3.0
    dense = sum(r["method"] == "dense" for r in rows)
    return [kind, str(len(rows)), f"{np.median([r['v_scipy'] for r in rows]) * 100:.2f}",
            f"{med['scipy'] * 1e3:.0f} / {t['scipy'].max() * 1e3:.0f}",
            f"{med['pot'] * 1e3:.0f} / {t['pot'].max() * 1e3:.0f}",
            f"{med['ours'] * 1e3:.0f} / {t['ours'].max() * 1e3:.0f}",
            f"{med['scipy'] / med['ours']:.1f}x", f"{med['pot'] / med['ours']:.1f}x",
            "yes" if ok else "no", f"{dense}/{len(rows)}",
            f"{max(r['gap'] for r in rows):.1e}", f"{rel('v_ours'):.1e}", f"{rel('v_pot'):.1e}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--episodes", type=int, default=2,
                    help="episodes per dataset and synthetic pairs per kind")
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache" / "pointzero" /
                    "perf-emd", help="where the small datasets are made (kept for reruns)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    emd_assignment(np.random.rand(64, 3), np.random.rand(64, 3))  # compile (numba cache)
    emd_assignment(np.random.rand(64, 3), np.random.rand(64, 3) + 5.0)
    paths = make_datasets(args.data, args.episodes)
    cal = calibration_ms()
    pairs = [(kind, f"seed {s}", *synthetic_pair(kind, args.n, s))
             for kind in SYNTHETIC for s in range(args.episodes)]
    pairs += list(real_pairs(paths, args.episodes, args.n))
    results: dict[str, list[dict]] = {}
    for kind, where, x, y in tqdm(pairs, desc="pairs", unit="pair"):
        r = measure_pair(x, y)
        results.setdefault(kind, []).append(r)
        log.info("%s (%s), N = %d: scipy %.0f ms, POT %.0f ms, ours %.0f ms (%s, gap %.1e)",
                 kind, where, len(x), r["scipy"] * 1e3, r["pot"] * 1e3, r["ours"] * 1e3,
                 r["method"], r["gap"])
    rows = [summarize(kind, rs) for kind, rs in results.items()]
    real = [r for kind, rs in results.items() if kind not in SYNTHETIC for r in rs]
    speed = np.array([r["scipy"] / r["ours"] for r in real])
    all_t = {s: np.array([r[s] for r in real]) for s in ("scipy", "pot", "ours")}
    rows.append(["all real pairs", str(len(real)),
                 f"{np.median([r['v_scipy'] for r in real]) * 100:.2f}",
                 *(f"{np.median(all_t[s]) * 1e3:.0f} / {all_t[s].max() * 1e3:.0f}"
                   for s in ("scipy", "pot", "ours")),
                 f"{np.median(speed):.1f}x (per pair)",
                 f"{np.median(all_t['pot'] / all_t['ours']):.1f}x (per pair)",
                 "yes" if np.median(speed) >= 10 else "no",
                 f"{sum(r['method'] == 'dense' for r in real)}/{len(real)}",
                 f"{max(r['gap'] for r in real):.1e}",
                 f"{max(abs(r['v_ours'] - r['v_scipy']) / r['v_scipy'] for r in real):.1e}",
                 f"{max(abs(r['v_pot'] - r['v_scipy']) / r['v_scipy'] for r in real):.1e}"])
    text = table(["pairs", "count", "EMD median [cm]", "scipy median / worst [ms]",
                  "POT median / worst [ms]", "ours median / worst [ms]", "vs scipy",
                  "vs POT", "target met", "dense path", "certified gap (max)",
                  "ours vs scipy (rel., max)", "POT vs scipy (rel., max)"], rows)
    body = (f"N = {args.n} (fewer where an episode tracks fewer points), float64, one "
            f"process; each solver once per pair, in turn. Real pairs: {args.episodes} "
            "episodes per dataset (cloth at 300 vertices, seed 17), each analytic entry's "
            "final frame against the truth's. 'vs scipy' / 'vs POT': ratio of the median "
            "times (for all real pairs: the median of the per-pair ratios). Target: per "
            "kind at most POT's median and a third of scipy's; over the real pairs a "
            "median speed-up of 10x on scipy. 'dense path': pairs solved by the dense "
            f"auction (the others by the sparse one). Calibration {cal:.0f} ms.\n\n{text}")
    print(body)
    if not args.no_write:
        print("wrote", write_section("emd", "Exact EMD", body))


if __name__ == "__main__":
    main()
