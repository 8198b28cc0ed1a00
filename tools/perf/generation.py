"""Seconds per episode per core, split into simulation, rendering, tracking and writing.

Usage: ``python -m tools.perf.generation [--episodes 12]``

Runs each generator at its default config on one core (seeds 0, 1, ...;
rejected seeds are counted, not timed) and writes each accepted episode with
the dataset writer.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import Counter, defaultdict

import numpy as np

from pz_dataset.config import default_config
from pz_dataset.io.writer import DatasetWriter
from tools.perf.report import calibration_ms, table, write_section

GENERATORS = ("articulated", "rigid", "test-scene")
TARGET_S = 2.0  # issue 3: at most 2 s per episode per core at the default resolution


def timed_episodes(gen, config, episodes: int, out: str, *, seed0: int = 0
                   ) -> tuple[dict[str, float], list[dict], Counter]:
    """Generate and write ``episodes`` accepted episodes from seed ``seed0`` on.

    Returns the mean seconds per part (the timings :func:`generators.episodes.make_episode`
    returns beside each episode, plus ``write_s``, ``total_s`` and ``cpu_s``, the CPU time
    of this process per episode, which other jobs on the machine barely change), the
    accepted episodes' meta, and the rejections."""
    from generators.episodes import make_episode
    from generators.registry import Rejected

    parts: dict[str, list[float]] = defaultdict(list)
    metas: list[dict] = []
    rejected: Counter = Counter()
    seed = seed0
    with DatasetWriter(out, episodes_per_shard=64) as writer:
        while len(metas) < episodes:
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                made = make_episode(gen, config, seed=seed, episode_id=f"{gen.name}-{seed}")
            except Rejected as r:
                rejected[r.reason] += 1
                seed += 1
                continue
            ep = made.episode
            t1 = time.perf_counter()
            writer.write(ep)
            t2 = time.perf_counter()
            for k, v in made.timings.items():
                parts[k].append(v)
            parts["write_s"].append(t2 - t1)
            parts["total_s"].append(t2 - t0)
            parts["cpu_s"].append(time.process_time() - c0)
            metas.append(ep.meta)
            seed += 1
    return {k: float(np.mean(v)) for k, v in parts.items()}, metas, rejected


def measure(name: str, episodes: int, out: str) -> tuple[list[str], Counter]:
    from generators.registry import get_generator

    gen = get_generator(name)
    mean, _, rejected = timed_episodes(gen, default_config(gen.config_cls), episodes,
                                       f"{out}/{name}")
    row = [f"`{name}`", *(f"{mean[k]:.3f}" for k in ("simulate_s", "render_s", "track_s",
                                                    "write_s", "total_s", "cpu_s")),
           "yes" if mean["cpu_s"] <= TARGET_S else "no",
           ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) or "-"]
    return row, rejected


def main() -> None:
    from generators.registry import get_generator

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="pz-gen-")
    # compile and cache Warp's kernel first, so that no episode pays for it
    timed_episodes(get_generator("test-scene"), get_generator("test-scene").config_cls(), 1,
                   f"{out}/warm-up")
    cal = calibration_ms()
    rows = [measure(name, args.episodes, out)[0] for name in GENERATORS]
    body = (f"{args.episodes} accepted episodes per generator at its default config "
            f"(224x224, T = 10), one process on one core, seconds per episode (mean). "
            f"Render = camera, ray casting and shading of all frames; track = exact tracks, "
            f"visibility, conditioning and gates; write = zarr shard writing with checksums; "
            f"total = wall time; CPU = the process's CPU time per episode (all its threads), "
            f"which other jobs on a shared machine change little. Target: at most "
            f"{TARGET_S:.0f} s of CPU per episode (one core). Calibration before the "
            f"runs: {cal:.0f} ms.\n\n"
            + table(["generator", "simulate", "render", "track", "write", "total", "CPU",
                     f"<= {TARGET_S:.0f} s CPU", "rejected seeds"], rows))
    print(body)
    if not args.no_write:
        print("wrote", write_section("generation", "Generation speed", body))


if __name__ == "__main__":
    main()
