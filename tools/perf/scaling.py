"""Generation at scale: episodes per second with 1 and 2 workers, and the paper's plan.

Usage: ``python -m tools.perf.scaling [--episodes 16] [--cloth-episodes 4] [--no-write]``

For each category's generator at its default config, the same run (same seed,
so the same episodes) is made twice through
:func:`generators.runner.generate_dataset`: with ``workers=1`` (in this process,
warmed up first) and with ``workers=2`` (two spawned worker processes, whose
start-up, imports and Warp kernel loading are part of the time). Scaling
efficiency = rate with 2 workers / (2 x rate with 1 worker). Bytes per episode
are the manifest's on-disk sizes.

Writes ``generators/mix/costs.json`` (read by ``pz generate mix --dry-run``) and
the "Generation at scale" section of docs/performance.md, with the plan of the
paper's 2.9M-frame mix priced from these measurements.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import multiprocessing as mp
import os
import resource
import tempfile
import time
from collections import Counter, defaultdict
from typing import Any

from pz_dataset.config import default_config
from pz_dataset.io.reader import open_dataset
from tools.perf.report import calibration_ms, machine, table, write_section

GENERATORS = ("articulated", "rigid", "cloth")
PAPER_FRAMES = 2_900_000
SEED = 11


def _warm_up(name: str, out: str) -> None:
    """One episode in this process, so that the 1-worker run pays no first-episode
    imports or kernel loading (cloth: a small garment, the same kernels)."""
    from generators.registry import get_generator
    from generators.runner import generate_dataset

    gen = get_generator(name)
    config = default_config(gen.config_cls)
    if name == "cloth":
        config = dataclasses.replace(config, garment=dataclasses.replace(
            config.garment, target_vertices=100))
    generate_dataset(gen, config, out, num_episodes=1, seed=SEED + 1000, progress=False,
                     workers=1)


def _start_worker(name: str) -> None:
    import warp as wp

    from generators.registry import get_generator

    get_generator(name)
    wp.init()


def startup_s(name: str) -> float:
    """Wall time of a spawned process that imports the generator and starts Warp: the
    fixed cost every worker of a parallel run pays before its first episode."""
    ctx = mp.get_context("spawn")
    t0 = time.perf_counter()
    proc = ctx.Process(target=_start_worker, args=(name,))
    proc.start()
    proc.join()
    return time.perf_counter() - t0


def _cpu_s() -> float:
    """CPU seconds of this process and of its finished (joined) children."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _machine_cpu_s() -> float:
    """CPU seconds every process of this machine has used since boot (``/proc/stat``)."""
    from pathlib import Path

    user, nice, system, _idle, _iowait, irq, softirq, steal = (
        int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def wait_for_quiet(threshold: float = 0.2, max_wait_s: float = 900.0) -> float:
    """Wait until the machine's other processes use less than ``threshold`` cores over
    3 s (or ``max_wait_s`` passed); returns the last reading [cores]."""
    deadline = time.monotonic() + max_wait_s
    while True:
        c0 = _machine_cpu_s()
        time.sleep(3.0)
        busy = (_machine_cpu_s() - c0) / 3.0
        if busy < threshold or time.monotonic() > deadline:
            return busy


def measure(name: str, episodes: int, tmp: str, *, retries: int = 3,
            max_other_cores: float = 0.25) -> dict[str, Any]:
    """:func:`measure_once`, repeated (after waiting for a quiet machine) while other
    processes used more than ``max_other_cores`` cores during a timed run."""
    for attempt in range(retries):
        wait_for_quiet()
        result = measure_once(name, episodes, f"{tmp}/try{attempt}")
        if result["generator"]["other_cores"] <= max_other_cores:
            break
        print(f"{name}: other processes used {result['generator']['other_cores']:.2f} "
              "cores during the runs; measuring again", flush=True)
    return result


def measure_once(name: str, episodes: int, tmp: str) -> dict[str, Any]:
    """Rates with 1 and 2 workers and bytes per episode of ``episodes`` default episodes."""
    from generators.mix.scaling import spread_summary
    from generators.registry import get_generator
    from generators.runner import generate_dataset

    gen = get_generator(name)
    config = default_config(gen.config_cls)
    _warm_up(name, f"{tmp}/{name}-warm")
    rates, times, busy, other, reports, checks = {}, {}, {}, {}, {}, {}
    for workers in (1, 2):
        out = f"{tmp}/{name}-w{workers}"
        c0, m0 = _cpu_s(), _machine_cpu_s()
        t0 = time.perf_counter()
        rep = generate_dataset(gen, config, out, num_episodes=episodes, seed=SEED,
                               progress=False, workers=workers)
        times[workers] = time.perf_counter() - t0
        busy[workers] = (_cpu_s() - c0) / times[workers]
        other[workers] = max(0.0, (_machine_cpu_s() - m0) / times[workers] - busy[workers])
        rates[workers] = episodes / times[workers]
        reports[workers] = rep
        entries = open_dataset(out).entries
        checks[workers] = {e["episode_id"]: e["checksum"] for e in entries}
        if workers == 1:
            sizes = episode_bytes(out)
            by_subtype: dict[str, list[dict[str, Any]]] = defaultdict(list)
            for row in sizes:
                by_subtype[row["subtype"]].append(row)
            nbytes = [r["nbytes"] for r in sizes]
    if checks[1] != checks[2]:
        raise RuntimeError(f"{name}: 1 and 2 workers made different episodes")
    start = startup_s(name)
    steady = episodes / max(times[2] - start, 1e-9) / (2 * rates[1])
    worlds = int(getattr(config, "worlds", 1))
    samples = list(reports[1].episode_s)
    if worlds > 1:  # a batch's seconds fall on its first episode: per batch, per world
        samples = [sum(samples[i:i + worlds]) / len(samples[i:i + worlds])
                   for i in range(0, len(samples), worlds)]
    result = {
        "generator_version": gen.version,
        "s_per_episode": 1.0 / rates[1],
        "s_per_episode_spread": spread_summary(samples),
        "bytes_per_episode": sum(nbytes) / len(nbytes),
        "bytes_per_episode_spread": spread_summary(nbytes),
        "bytes_parts": _mean_parts(sizes),
        "measured_at": measured_at(config, sizes),
        "step_s_per_episode": {k: v / max(1, reports[1].written)
                               for k, v in sorted(reports[1].seconds.items())},
        "episodes_per_s_1": rates[1],
        "episodes_per_s_2": rates[2],
        "efficiency_2": rates[2] / (2 * rates[1]),
        "worker_startup_s": start,
        "cores_busy_1": busy[1],
        "cores_busy_2": busy[2],
        "other_cores": max(other.values()),
        "efficiency_2_steady": min(1.0, steady),
        "episodes": episodes,
        "rejected": dict(sum((Counter(r.rejections) for r in reports.values()), Counter())),
        "failed": sum(r.failed for r in reports.values()),
    }
    subtypes = {s: {"bytes_per_episode": sum(r["nbytes"] for r in v) / len(v),
                    "bytes_per_episode_spread": spread_summary([r["nbytes"] for r in v]),
                    "bytes_parts": _mean_parts(v), "episodes": len(v)}
                for s, v in sorted(by_subtype.items())}
    return {"generator": result, "subtypes": subtypes}


def episode_bytes(out: str) -> list[dict[str, Any]]:
    """Per episode of the local dataset folder ``out``, in manifest order: its
    ``subtype``, ``nbytes`` (the manifest's) and the bytes of each kind of
    :data:`generators.mix.scaling.BYTE_PARTS` (``pixels``: the arrays with an image
    dimension; ``points``: those with a point dimension; ``fixed``: the rest, the
    episode's meta and every array's metadata included), ``N`` its points."""
    from generators.mix.scaling import array_part
    from pz_dataset.io.layout import SHARDS_DIR, episode_path

    rows = []
    for e in open_dataset(out).entries:
        folder = os.path.join(out, SHARDS_DIR, e["shard"], episode_path(e["episode_id"]))
        parts = {"pixels": 0, "points": 0}
        for name in sorted(os.listdir(folder)):
            path = os.path.join(folder, name)
            kind = array_part(name) if os.path.isdir(path) else "fixed"
            if kind == "fixed":
                continue
            parts[kind] += sum(os.path.getsize(os.path.join(d, f))
                               for d, _, files in os.walk(path) for f in files)
        nbytes = int(e["nbytes"])
        rows.append({"subtype": e["subtype"], "nbytes": nbytes, "N": int(e["N"]),
                     "H": int(e["H"]), "W": int(e["W"]), "T": int(e["T"]), **parts,
                     "fixed": nbytes - parts["pixels"] - parts["points"]})
    return rows


def _mean_parts(rows: list[dict[str, Any]]) -> dict[str, float]:
    from generators.mix.scaling import BYTE_PARTS

    return {k: sum(r[k] for r in rows) / len(rows) for k in BYTE_PARTS}


def measured_at(config: Any, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The dims a cost entry was measured at (``H``, ``W``, ``T``, ``supersample``) and
    its mean points per episode ``N``."""
    return {"H": int(config.observer.camera.height), "W": int(config.observer.camera.width),
            "T": int(config.num_frames), "supersample": int(config.observer.supersample),
            "N": sum(r["N"] for r in rows) / len(rows)}


def paper_plan(costs: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """Markdown tables of the paper-scale plan priced by ``costs``, and its estimate."""
    from generators.mix import MixRecipe, estimate, plan_mix

    plan = plan_mix(PAPER_FRAMES, MixRecipe())
    est = estimate(plan, costs)
    if est["core_hours"] is None:
        missing = sorted({p.generator for p, e in zip(plan, est["parts"], strict=True)
                          if e["core_hours"] is None})
        return f"(not priced: no measurement of {', '.join(missing)})", est
    cats: dict[str, list[float]] = {}
    for p, e in zip(plan, est["parts"], strict=True):
        c = cats.setdefault(p.category, [0, 0, 0.0, 0.0, 0.0])
        c[0] += p.num_episodes
        c[1] += p.frames
        c[2] += p.share
        c[3] += e["core_hours"]
        c[4] += e["bytes"]
    rows = [[c, f"{n:,}", f"{f:,}", f"{100 * s:.2f}%", f"{h:,.1f}", f"{b / 1e9:,.1f}"]
            for c, (n, f, s, h, b) in cats.items()]
    rows.append(["**total**", f"{sum(p.num_episodes for p in plan):,}",
                 f"{sum(p.frames for p in plan):,}", "100.00%", f"{est['core_hours']:,.1f}",
                 f"{est['bytes'] / 1e9:,.1f}"])
    wall = [[label, f"{w['cores']:,}", _hours(w["ideal"]), _hours(w["measured_efficiency"])]
            for label, w in est["wall_hours"].items()]
    text = (table(["category", "episodes", "frames", "share of frames", "core-hours", "GB"],
                  rows) + "\n\nWall time of the whole plan:\n\n"
            + table(["machine", "cores", "ideal (core-hours / cores)",
                     "at the measured 2-worker efficiency"], wall))
    return text, est


def _hours(h: float) -> str:
    return f"{h * 60:.0f} min" if h < 1 else f"{h:,.1f} h"


def main() -> None:
    from generators.mix import COSTS_FILE

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=16,
                    help="episodes per run for articulated and rigid")
    ap.add_argument("--cloth-episodes", type=int, default=4, help="episodes per run for cloth")
    ap.add_argument("--only", action="append", choices=GENERATORS,
                    help="measure only this generator (repeatable; implies --no-write)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    cal = calibration_ms()
    with tempfile.TemporaryDirectory(prefix="pz-scaling-") as tmp:
        measured = {name: measure(name, args.cloth_episodes if name == "cloth"
                                  else args.episodes, tmp) for name in args.only or GENERATORS}
    cal_after = calibration_ms()
    costs_table: dict[str, Any] = {}
    for name, m in measured.items():
        costs_table[name] = m["generator"]
        if name == "cloth":  # one timing for the three garments, bytes per garment
            for sub, s in m["subtypes"].items():
                costs_table[f"{name}/{sub}"] = {**s, "s_per_episode": None,
                                                "generator_version": m["generator"][
                                                    "generator_version"]}
    costs = {"script": "python -m tools.perf.scaling",
             "date": _dt.date.today().isoformat(), "machine": machine(),
             "calibration_ms": [round(cal, 1), round(cal_after, 1)],
             "about": "s_per_episode: one warm process on one core through generate_dataset "
             "(writing and rejected attempts included), at each generator's default config; "
             "bytes_per_episode: on disk, from the manifest; efficiency_2: episodes/s with 2 "
             "worker processes (spawn included) / (2 x episodes/s with 1); "
             "efficiency_2_steady: the same with one worker start-up taken off; a "
             "generator/subtype "
             "entry without s_per_episode uses its generator's; generator_version: the "
             "generator's version when the entry was measured (a dry run notes an entry "
             "measured at another version than today's); s_per_episode_spread, "
             "bytes_per_episode_spread: min, median and max per episode over the "
             "`episodes` measured (seconds: the 1-worker run's wall time from one written "
             "episode to the next, rejected attempts included; null: not recorded, the "
             "spread is unknown); bytes_parts: mean bytes per episode of the image arrays "
             "(pixels), the per-point arrays (points) and the rest (fixed); measured_at: "
             "the config's H, W, T, supersample and the mean points N; step_s_per_episode: "
             "each step's seconds per episode written (the 1-worker run); a dry run scales "
             "bytes and time to each part's config with them (generators.mix.scaling)",
             "costs": costs_table}
    if COSTS_FILE.exists():  # the GPU figures (tools.gpu.gen_costs) are not ours to drop
        devices = json.loads(COSTS_FILE.read_text()).get("devices")
        if devices:
            costs["devices"] = devices
    rows = []
    for name, m in measured.items():
        g = m["generator"]
        rows.append([f"`{name}`", str(g["episodes"]), f"{g['episodes_per_s_1']:.3f}",
                     f"{g['episodes_per_s_2']:.3f}", f"{g['efficiency_2']:.2f}",
                     f"{g['cores_busy_1']:.2f} / {g['cores_busy_2']:.2f}",
                     f"{g['worker_startup_s']:.1f}", f"{g['efficiency_2_steady']:.2f}",
                     f"{g['s_per_episode']:.2f}", f"{g['bytes_per_episode'] / 1e6:.2f}",
                     ", ".join(f"{k} {v}" for k, v in sorted(g["rejected"].items())) or "-"])
    cloth_bytes = ", ".join(f"{s} {v['bytes_per_episode'] / 1e6:.2f} MB ({v['episodes']})"
                            for s, v in measured.get("cloth", {}).get("subtypes", {}).items())
    plan_text, _ = paper_plan(costs)
    body = (
        "Each generator at its default config (224x224, T = 10): the same run (seed "
        f"{SEED}, hence the same episodes, checked by checksum) made by `generate_dataset` "
        "with 1 worker (in this process, after a warm-up episode) and with 2 workers (two "
        "spawned processes: their start-up, imports and Warp kernel loading are in the "
        "time, which weighs on short runs). Writing and rejected attempts are included. "
        "Efficiency = rate with 2 workers / (2 x rate with 1 worker). Cores busy = CPU "
        "time of the run (this process and its workers) / wall time: one process uses "
        "a little more than one core (library threads), and 2 workers use less than two "
        "where a worker waits for the other's last task. Each pair of runs starts on a quiet "
        "machine and is repeated (up to 3 times) while other processes used more than a "
        "quarter of a core during it (`other_cores` in the JSON file). Worker start-up = "
        "wall time of one spawned process that imports the generator and starts Warp; "
        "efficiency after start-up takes it off the 2-worker time once (both workers start "
        "together), an estimate of the long-run efficiency, where a worker starts once "
        "per part of a mix. This machine has "
        f"{os.cpu_count()} cores; calibration before and after: {cal:.0f} / "
        f"{cal_after:.0f} ms.\n\n"
        + table(["generator", "episodes per run", "episodes/s, 1 worker",
                 "episodes/s, 2 workers", "efficiency", "cores busy, 1 / 2 workers",
                 "worker start-up [s]",
                 "efficiency after start-up", "s/episode/core", "MB/episode",
                 "rejected attempts (both runs)"], rows)
        + f"\n\nCloth bytes per episode by garment (episodes): {cloth_bytes}.\n\n"
        f"**The paper's mix at scale** (`pz generate mix --frames 2.9M`, "
        f"{PAPER_FRAMES:,} frames), priced from these measurements "
        "(s/episode/core of the 1-worker runs; cloth's one figure for all three garments):"
        "\n\n" + plan_text
        + "\n\nThe ideal column assumes per-core speed as measured here on every core; the "
        "other divides each category's core-hours by its 2-worker efficiency after "
        "start-up measured above (a many-core node shares memory bandwidth among more "
        "workers than this; measure there before relying on it). The figures are also in "
        "`generators/mix/costs.json`, which `pz generate mix --dry-run` reads.")
    print(body)
    if not (args.no_write or args.only):
        COSTS_FILE.write_text(json.dumps(costs, indent=2) + "\n")
        print("wrote", COSTS_FILE)
        print("wrote", write_section("scaling", "Generation at scale", body))


if __name__ == "__main__":
    main()
