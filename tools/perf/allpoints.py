"""Scoring every observed point against 2,048: seconds per scene and metric, and how
far the scores move.

Usage::

    python -m tools.perf.allpoints [--episodes 2] [--data DIR] [--no-write]
        [--skip-timing] [--skip-board]
    python -m tools.perf.allpoints --device cuda --skip-board --out-json F  # a GPU machine
    python -m tools.perf.allpoints --from-json F                          # here, after

Scenes are the small datasets of :mod:`tools.perf.emd` (towel, tshirt, shorts,
articulated, rigid at the observer's default 224 x 224, ``--episodes`` each, made once
into ``--data``); every scene is taken twice, at N = 2048 benchmark points
(``benchmarks.splits.benchmark_points``) and at every tracked point (``--num-points
all``), and each analytic entry (``static``, ``nearest-track``, ``rigid-fit``) predicts it.

Timing (section ``allpoints`` of docs/performance.md): per scene and entry, the
final-frame metrics one at a time, each on one core: ``metrics.mse``, ``metrics.mde``,
``metrics.chamfer`` (SciPy's cKDTree) and the EMD (``benchmarks.emd.emd_assignment``,
what ``metrics.emd`` runs per problem, so the path it took is known), then
``benchmarks.harness.score_scene(..., deterministic=True)``, the whole scene as ``pz
bench run`` scores a deterministic entry (the four metrics and the MSE / MDE / Chamfer
curves over all T frames). With ``--device cuda`` the same pairs as float64 tensors on
the GPU: the torch metrics and ``metrics.emd(backend="torch")``
(``benchmarks.emd_torch``, Triton when available), one problem per call, synchronized
around each; ``--out-json`` keeps the figures for ``--from-json`` to write the section
``allpoints_gpu`` here.

Board (the block between ``<!-- allpoints:board:begin -->`` and ``<!-- allpoints:board:end
-->`` of docs/benchmark.md): ``benchmarks.harness.run_model`` scores the three entries
on every scene at 2048 points and at all points (S = 1: the entries are deterministic,
so first = mean = medoid); per entry, metric and category the table shows both means
with the 95 % intervals their results files carry (``benchmarks.intervals``: paired
bootstrap over scenes, B = 10,000, seed 0) and the paired difference (all - 2048) with
its interval.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from tools.perf.emd import ENTRIES, make_datasets
from tools.perf.report import machine, table, write_section

#: the two point counts compared
SETTINGS = (2048, "all")
METRIC_NAMES = ("mse", "mde", "chamfer", "emd")
CATEGORY = {"towel": "deformable", "tshirt": "deformable", "shorts": "deformable",
            "articulated": "articulated", "rigid": "rigid"}
BENCH_DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmark.md"
BOARD = "allpoints:board"
TITLE = "Scoring every point (`--num-points all`)"


def scene_items(paths: dict[str, Path], episodes: int, num_points):
    """``(dataset name, Scene, gt tracks (T, N, 3) [m])`` of the first episodes of each."""
    from benchmarks.harness import benchmark_scenes
    from pz_dataset import open_dataset

    for name, path in paths.items():
        ds = open_dataset(str(path))
        for scene, gt in benchmark_scenes(ds, list(ds.entries)[:episodes], num_points,
                                          progress=False):
            yield name, scene, gt


def _cpu_times(pred: np.ndarray, gt: np.ndarray, tracks: np.ndarray,
               gt_tracks: np.ndarray) -> dict:
    from benchmarks.emd import emd_assignment
    from benchmarks.harness import score_scene
    from benchmarks.metrics import chamfer, mde, mse

    out = {}
    for name, fn in (("mse", mse), ("mde", mde), ("chamfer", chamfer)):
        t = time.perf_counter()
        fn(pred, gt)
        out[name] = time.perf_counter() - t
    t = time.perf_counter()
    r = emd_assignment(pred, gt)
    out["emd"] = time.perf_counter() - t
    out["emd_path"], out["emd_gap"] = r.method, r.gap
    t = time.perf_counter()
    score_scene(tracks[None], gt_tracks, deterministic=True)
    out["scene"] = time.perf_counter() - t
    return out


def _gpu_times(pred: np.ndarray, gt: np.ndarray) -> dict:
    import torch

    from benchmarks.metrics import chamfer, emd, mde, mse

    p = torch.as_tensor(pred, dtype=torch.float64, device="cuda")
    g = torch.as_tensor(gt, dtype=torch.float64, device="cuda")
    out = {}
    for name, fn in (("mse", mse), ("mde", mde), ("chamfer", chamfer),
                     ("emd", lambda a, b: emd(a, b, backend="torch"))):
        torch.cuda.synchronize()
        t = time.perf_counter()
        fn(p, g)
        torch.cuda.synchronize()
        out[name] = time.perf_counter() - t
    return out


def measure(paths: dict[str, Path], episodes: int, device: str) -> list[dict]:
    """One row per (setting, scene, entry): N, the category and each metric's seconds."""
    from benchmarks.harness import model_samples
    from benchmarks.protocol import get_model

    models = {name: get_model(name) for name in ENTRIES}
    warm = np.random.default_rng(0).random((2, 64, 3))
    if device == "cuda":
        _gpu_times(warm[0], warm[1])
        _gpu_times(warm[0], warm[1] + 5.0)
    else:
        _cpu_times(warm[0], warm[1], warm[None, 0], warm[None, 1])  # compile (numba cache)
        _cpu_times(warm[0], warm[1] + 5.0, warm[None, 0], warm[None, 1])
    rows = []
    for setting in SETTINGS:
        items = list(scene_items(paths, episodes, setting))
        for name, scene, gt in tqdm(items, desc=f"{setting} points", unit="scene"):
            for entry, model in models.items():
                pred = model_samples(model, scene, gt.shape, 1, 0)[0].astype(np.float64)
                times = (_gpu_times(pred[-1], gt[-1]) if device == "cuda"
                         else _cpu_times(pred[-1], gt[-1], pred, gt))
                rows.append({"setting": str(setting), "dataset": name,
                             "category": CATEGORY[name], "episode_id": scene.episode_id,
                             "entry": entry, "n": int(gt.shape[1]), **times})
    return rows


def timing_body(rows: list[dict], device: str, load: str) -> str:
    """The section's text: per setting and category, median and largest seconds per
    scene of each metric, and the EMD paths taken."""
    head = ["points", "category", "scenes x entries", "N (median, range)",
            *(f"{m} per scene (median / max)" for m in METRIC_NAMES)]
    extra = device != "cuda"
    if extra:
        head += ["whole scene (median / max)", "EMD paths"]
    out_rows = []
    for setting in map(str, SETTINGS):
        for cat in ("deformable", "articulated", "rigid", "overall"):
            sel = [r for r in rows if r["setting"] == setting
                   and (cat == "overall" or r["category"] == cat)]
            if not sel:
                continue
            n = np.array([r["n"] for r in sel])
            cells = [setting, cat, str(len(sel)),
                     f"{int(np.median(n)):,} ({n.min():,}-{n.max():,})"]
            for m in METRIC_NAMES + (("scene",) if extra else ()):
                t = np.array([r[m] for r in sel])
                cells.append(f"{_s(np.median(t))} / {_s(t.max())}")
            if extra:
                paths = sorted({r["emd_path"] for r in sel})
                cells.append(", ".join(f"{p} {sum(r['emd_path'] == p for r in sel)}"
                                       for p in paths))
            out_rows.append(cells)
    where = ("CPU, in one process: numba's parallel passes of the EMD on both cores, the "
             "rest on one" if device != "cuda" else "GPU, float64 tensors, one problem "
             "per call")
    lines = [f"Scoring time per scene at 2048 points and at every tracked point ({where}); "
             f"machine load while measuring: {load}.", "",
             table(head, out_rows), ""]
    if extra:
        gaps = [r["emd_gap"] for r in rows]
        lines += [f"Every EMD exact to its certificate (largest certified gap "
                  f"{max(gaps):.1e}; paths: `sparse` kNN graph, `dense` all pairs with "
                  f"the cost matrix, `rows` all pairs without it, N > 8192). The whole "
                  f"scene holds the same EMD a second time, so where its largest time is "
                  f"below the EMD column's the difference is the machine's load, not the "
                  f"code.", "",
                  "GPU rows (`--device cuda`: the torch metrics and `benchmarks.emd_torch`, "
                  "Triton where available): pending, not measured (no GPU was available "
                  "when this section was written). On a GPU machine `python -m "
                  "tools.perf.allpoints --device cuda --skip-board --out-json F`, then here "
                  "`--from-json F` writes them as the section `allpoints_gpu`."]
    return "\n".join(lines)


def _s(t: float) -> str:
    return f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.1f} s"


def _load() -> str:
    import os

    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min) / {five:.1f} (5 min) on {os.cpu_count()} cores"


# -- the board ------------------------------------------------------------------------------

def board_results(paths: dict[str, Path], episodes: int) -> dict[str, dict[str, dict]]:
    """entry -> setting -> the results dict of its scenes over every dataset (scenes of
    every dataset together, as one results file of ``pz bench run`` holds them)."""
    from benchmarks.harness import assemble_results, run_model
    from benchmarks.protocol import get_model
    from benchmarks.splits import make_split_file, split_hash
    from pz_dataset import open_dataset

    out: dict[str, dict[str, dict]] = {}
    for entry in ENTRIES:
        model = get_model(entry)
        for setting in SETTINGS:
            scenes = []
            for name, path in paths.items():
                ds = open_dataset(str(path))
                pinned = make_split_file(ds, split="all", num_points=setting, samples=1)
                pinned["episodes"] = pinned["episodes"][:episodes]
                pinned["hash"] = split_hash((e["episode_id"], e["checksum"])
                                            for e in pinned["episodes"])
                res = run_model(model, ds, split="all", samples=1, split_file=pinned,
                                progress=False)
                # the datasets' ids may repeat (one seed each): named by dataset here
                scenes += [{**s, "episode_id": f"{name}/{s['episode_id']}"}
                           for s in res["scenes"]]
            out.setdefault(entry, {})[str(setting)] = assemble_results(
                scenes, model=entry, samples=1, num_points=setting)
    return out


def board_body(results: dict[str, dict[str, dict]]) -> str:
    """The Markdown of the board: per entry, metric and group the 2048-point and
    all-point means with their intervals, and the paired difference with its interval."""
    from benchmarks.intervals import group_bootstrap, scene_table
    from benchmarks.metrics import METRICS

    rows = []
    n_scenes = None
    for entry, by in results.items():
        a, b = by["2048"], by["all"]
        n_scenes = a["num_scenes"]
        for m in METRIC_NAMES:
            metric = METRICS[m]
            boot = group_bootstrap({"2048": scene_table(a["scenes"], "mean", m),
                                    "all": scene_table(b["scenes"], "mean", m)})
            for g in ("deformable", "articulated", "rigid", "overall"):
                if g not in boot:
                    continue
                pb = boot[g]
                # the intervals the results files carry (the same bootstrap: checked)
                for key, res in (("2048", a), ("all", b)):
                    assert np.allclose(res["intervals"]["ci95"]["mean"][m][g], pb.ci95[key])
                    assert np.isclose(res["summary"]["mean"][m][g], pb.mean[key])
                k = metric.scale

                def cell(mean, ci, k=k):
                    return f"{mean * k:.3f} [{ci[0] * k:.3f}, {ci[1] * k:.3f}]"

                d, (lo, hi) = pb.diff[("all", "2048")], pb.diff_ci95[("all", "2048")]
                rel = d / pb.mean["2048"] * 100 if pb.mean["2048"] else float("nan")
                rows.append([entry, metric.column, g, str(len(pb.scenes)),
                             cell(pb.mean["2048"], pb.ci95["2048"]),
                             cell(pb.mean["all"], pb.ci95["all"]),
                             f"{d * k:+.3f} [{lo * k:+.3f}, {hi * k:+.3f}]", f"{rel:+.1f} %"])
    return (table(["entry", "metric", "category", "scenes", "2048 points: mean [95 % CI]",
                   "all points: mean [95 % CI]", "all - 2048 (paired) [95 % CI]",
                   "relative"], rows)
            + f"\n\n{n_scenes} scenes per entry; the intervals are those of the results "
            "files (paired bootstrap over scenes, 10,000 resamples, seed 0); a difference "
            "interval that holds 0 means this board cannot tell the two counts apart.")


def write_board(body: str, command: str, load: str) -> Path:
    """Replace the board block of docs/benchmark.md (atomic)."""
    import datetime as dt

    from pz_dataset.files import write_text_atomic

    begin, end = f"<!-- {BOARD}:begin -->", f"<!-- {BOARD}:end -->"
    text = BENCH_DOC.read_text()
    pattern = re.compile(rf"{re.escape(begin)}.*?{re.escape(end)}", re.S)
    if not pattern.search(text):
        raise SystemExit(f"{BENCH_DOC}: no {begin} ... {end} block to replace")
    block = (f"{begin}\nMeasured {dt.date.today().isoformat()} on {machine()} by "
             f"`{command}` ({load}).\n\n{body.rstrip()}\n{end}")
    return write_text_atomic(BENCH_DOC, pattern.sub(lambda _: block, text))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2, help="episodes per dataset")
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache" / "pointzero" /
                    "perf-emd", help="where the small datasets are (made if missing)")
    ap.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    ap.add_argument("--skip-timing", action="store_true")
    ap.add_argument("--skip-board", action="store_true")
    ap.add_argument("--out-json", type=Path, help="also keep the timing rows here")
    ap.add_argument("--from-json", type=Path, help="write the section of rows measured "
                    "elsewhere (--device cuda --out-json) and stop")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if args.from_json:
        data = json.loads(args.from_json.read_text())
        body = timing_body(data["rows"], data["device"], data["load"])
        print(body)
        if not args.no_write:
            gpu = data["device"] == "cuda"
            write_section("allpoints_gpu" if gpu else "allpoints",
                          "Scoring every point on the GPU" if gpu else TITLE, body,
                          command=data["command"], measured_on=data["machine"],
                          date=data["date"])
        return
    paths = make_datasets(args.data, args.episodes)
    command = f"python -m tools.perf.allpoints --episodes {args.episodes}"
    if not args.skip_timing:
        rows = measure(paths, args.episodes, args.device)
        load = _load()
        body = timing_body(rows, args.device, load)
        print(body)
        if args.out_json:
            import datetime as dt

            args.out_json.write_text(json.dumps({
                "rows": rows, "device": args.device, "load": load, "machine": machine(),
                "date": dt.date.today().isoformat(),
                "command": command + f" --device {args.device}"}))
        if not args.no_write and args.device == "cpu":
            write_section("allpoints", TITLE, body, command=command)
    if not args.skip_board:
        results = board_results(paths, args.episodes)
        load = _load()
        body = board_body(results)
        print(body)
        if not args.no_write:
            write_board(body, command + " --skip-timing", load)


if __name__ == "__main__":
    main()
