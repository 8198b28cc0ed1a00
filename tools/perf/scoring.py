"""Scoring throughput on the benchmark's own predictions: seconds per scene, and the
full split.

Usage: ``python -m tools.perf.scoring [--episodes 2] [--data DIR] [--no-write]``

Scenes are the real pairs of ``tools.perf.emd`` (small generated datasets of
every category, made once into ``--data``; N = 2048 benchmark points, T = 10). Each
analytic entry (``static``, ``nearest-track``, ``rigid-fit``) predicts S = 10 samples
and the scene is scored by :func:`benchmarks.harness.score_scene` exactly as ``pz
bench run`` does: deterministic entries once (their errors copied to all samples),
with the four final-frame metrics and the MSE / MDE / Chamfer curves over all frames.
A stochastic entry is stood in for by each analytic prediction plus 1 cm of Gaussian
noise per sample (S different samples: the EMD of every sample, the pointwise medoid
and its metrics, the curves of all samples). The full-split estimates take 30,000
scenes in the proportions of the paper's mix (``generators.mix.PAPER_PARTS``:
42.7 % deformable, 43.1 % articulated, 14.2 % rigid), in one process and with
:class:`benchmarks.harness.ScenePool` scoring in two worker processes (each entry's
scenes scored both ways on the wall clock, the ratio applied to the one-process
estimate); a GPU rate for the EMDs is derived from the rest.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from benchmarks.metrics import emd
from tools.perf.emd import ENTRIES, make_datasets
from tools.perf.report import calibration_ms, table, write_section

SCENES = 30_000
#: worker processes of the pooled measurement (this machine's cores)
POOL_WORKERS = 2
CATEGORY = {"towel": "deformable", "tshirt": "deformable", "shorts": "deformable",
            "articulated": "articulated", "rigid": "rigid"}


def scenes(paths: dict[str, Path], episodes: int, n: int):
    """``(dataset name, Scene, gt tracks (T, N, 3))`` of the first episodes of each."""
    from benchmarks.harness import benchmark_scenes
    from pz_dataset import open_dataset

    for name, path in paths.items():
        ds = open_dataset(str(path))
        for scene, gt in benchmark_scenes(ds, list(ds.entries)[:episodes], n, progress=False):
            yield name, scene, gt


def mix_shares() -> dict[str, float]:
    """Each category's share of the paper's mix (of frames, hence of episodes)."""
    from generators.mix import PAPER_PARTS

    cat = {"cloth": "deformable", "articulated": "articulated", "rigid": "rigid"}
    total = sum(p.weight for p in PAPER_PARTS)
    out: dict[str, float] = {}
    for p in PAPER_PARTS:
        out[cat[p.generator]] = out.get(cat[p.generator], 0.0) + p.weight / total
    return out


def pooled_seconds(jobs: list[tuple[dict, np.ndarray, np.ndarray]], workers: int) -> float:
    """Wall time of scoring ``jobs`` (info, pred, gt) as deterministic scenes through
    :class:`benchmarks.harness.ScenePool` (workers started before the clock, and
    warmed up on the first job)."""
    from benchmarks.harness import ScenePool

    with ScenePool(workers) as pool:
        for _ in range(workers):  # start the processes and load the compiled solvers
            pool.submit(*jobs[0], True)
        pool.finish()
        t = time.perf_counter()
        done = []
        for info, pred, gt in jobs:
            done += pool.submit(info, pred, gt, True)
        done += pool.finish()
        dt = time.perf_counter() - t
    assert len(done) == len(jobs)
    return dt


def _timed(fn, *args, **kw) -> float:
    t = time.perf_counter()
    fn(*args, **kw)
    return time.perf_counter() - t


def main() -> None:
    from benchmarks.harness import model_samples, score_scene
    from benchmarks.protocol import get_model

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2, help="episodes per dataset")
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache" / "pointzero" /
                    "perf-emd", help="where the small datasets are (made if missing)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    paths = make_datasets(args.data, args.episodes)
    x = np.random.default_rng(0).random((2, 64, 3))
    emd(x[0], x[1])  # compile (numba cache)
    emd(x[0], x[1] + 5.0)
    cal = calibration_ms()
    models = {name: get_model(name) for name in ENTRIES}
    det: dict[tuple[str, str], list[tuple[float, float]]] = {}
    sto: dict[str, list[tuple[float, float]]] = {}
    rng = np.random.default_rng(0)
    items = list(scenes(paths, args.episodes, args.points))
    jobs: dict[str, list] = {e: [] for e in ENTRIES}
    for name, scene, gt in tqdm(items, desc="scenes", unit="scene"):
        cat = CATEGORY[name]
        for entry, model in models.items():
            pred = model_samples(model, scene, gt.shape, args.samples, 0)
            jobs[entry].append(({"episode_id": scene.episode_id}, pred, gt))
            t_emd = _timed(emd, pred[0, -1].astype(np.float64), gt[-1])
            t_all = _timed(score_scene, pred, gt, deterministic=True)
            det.setdefault((cat, entry), []).append((t_all, t_emd))
            if entry == "nearest-track":  # the stochastic stand-in, one entry's worth
                noisy = pred + rng.normal(scale=0.01, size=pred.shape)
                t_s = _timed(score_scene, noisy, gt)
                t_se = _timed(emd, noisy[:, -1], np.broadcast_to(gt[-1], noisy[:, -1].shape))
                sto.setdefault(cat, []).append((t_s, t_se))
    pooled = {e: (pooled_seconds(jobs[e], 1), pooled_seconds(jobs[e], POOL_WORKERS))
              for e in tqdm(ENTRIES, desc="pooled", unit="entry")}
    share = mix_shares()
    rows = []
    for (cat, entry), v in det.items():
        a = np.array(v)
        rows.append([cat, entry, "1 (deterministic)", str(len(a)),
                     f"{np.median(a[:, 0]) * 1e3:.0f} / {a[:, 0].max() * 1e3:.0f}",
                     f"{a[:, 0].mean() * 1e3:.0f}", f"{a[:, 1].mean() * 1e3:.0f}"])
    for cat, v in sto.items():
        a = np.array(v)
        rows.append([cat, "nearest-track + 1 cm noise", f"{args.samples} (stochastic)",
                     str(len(a)), f"{np.median(a[:, 0]) * 1e3:.0f} / {a[:, 0].max() * 1e3:.0f}",
                     f"{a[:, 0].mean() * 1e3:.0f}", f"{a[:, 1].mean() * 1e3:.0f}"])
    text = table(["category", "entry", "scored samples", "scenes",
                  "per scene median / worst [ms]", "mean [ms]", "of which EMD, mean [ms]"],
                 rows)

    def split_hours(mean_of) -> float:
        return SCENES * sum(share[c] * mean_of(c) for c in share) / 3600

    lines, pool_lines, h_pool = [], [], []
    for entry in ENTRIES:
        h = split_hours(lambda c, entry=entry: np.mean([t for t, _ in det[(c, entry)]]))
        lines.append(f"`{entry}`: {h:.2f} h")
        one, many = pooled[entry]
        h_pool.append(h * many / one)
        pool_lines.append(f"`{entry}`: {h_pool[-1]:.2f} h ({len(jobs[entry])} scenes in "
                          f"{one:.2f} s with one, {many:.2f} s with {POOL_WORKERS})")
    h_sto = split_hours(lambda c: np.mean([t for t, _ in sto[c]]))
    h_rest = split_hours(lambda c: np.mean([t - te for t, te in sto[c]]))
    emds = SCENES * args.samples
    left = 3600 - h_rest * 3600
    need = (f"at least {emds / left:.0f} EMDs per second (its {emds:,} EMDs in the "
            f"{left / 60:.0f} min the rest of the scoring leaves of an hour)" if left > 0 else
            "more than the EMD alone: the rest of the scoring already takes over an hour")
    body = (f"S = {args.samples} samples, N = {args.points} points, T = 10; "
            f"{len(items)} scenes ({args.episodes} episodes of each dataset of "
            f"`tools.perf.emd`), one process (numba's passes use both cores). "
            f"Calibration {cal:.0f} ms.\n\n{text}\n\n"
            f"A 30,000-scene split (categories as in the paper's mix: "
            f"{', '.join(f'{share[c]:.1%} {c}' for c in share)}), deterministic entries "
            f"scored once: in one process {'; '.join(lines)}; with `ScenePool` scoring in "
            f"{POOL_WORKERS} processes (`pz bench run --workers {POOL_WORKERS}`) "
            f"{'; '.join(pool_lines)} (target: at most 1 h on this machine's two cores; "
            f"{'met' if max(h_pool) <= 1 else 'not met'}). A "
            f"10-sample stochastic entry: {h_sto:.1f} h on the CPU, of which "
            f"{h_rest:.1f} h is not EMD (curves, medoid, the other metrics); for the whole "
            f"split in an hour the GPU EMD (`metrics.emd(backend='torch')`, section "
            f"\"Exact EMD on the GPU\") must sustain {need}.")
    print(body)
    if not args.no_write:
        print("wrote", write_section("scoring", "Scoring throughput", body))


if __name__ == "__main__":
    main()
