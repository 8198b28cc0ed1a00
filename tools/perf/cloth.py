"""Cloth generation speed: seconds per episode per core, and mesh resolution against
time and quality.

Usage: ``python -m tools.perf.cloth [--episodes 3] [--resolutions 300,600,1100,2000]``

The first table splits the default config's time into settling (drop, settle and
any pre-fold), the recorded action, rendering, tracking and writing. The second
runs one accepted episode per mesh resolution (``garment.target_vertices``) and
reports its time and the quality figures the gates use. Warp kernels are
compiled by a warm-up episode first.
"""

from __future__ import annotations

import argparse
import tempfile
from typing import TYPE_CHECKING

import numpy as np

from tools.perf.generation import timed_episodes
from tools.perf.report import calibration_ms, table, write_section

if TYPE_CHECKING:
    from generators.cloth import ClothConfig

TARGET_S = 30.0  # issue 5: at most 30 s per episode per core at the defaults


def _run(config: ClothConfig, episodes: int, out: str, seed0: int = 0):
    from generators.cloth import GENERATOR

    mean, metas, rejected = timed_episodes(GENERATOR, config, episodes, out, seed0=seed0)
    quality = [{**m["physics"]["quality"], "particles": m["physics"]["num_particles"],
                "points": m["stats"]["num_points"]} for m in metas]
    return mean, quality, rejected


def main() -> None:
    from generators.cloth import GENERATOR, ClothConfig
    from generators.registry import Rejected

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--resolutions", default="300,600,1100,2000")
    ap.add_argument("--res-episodes", type=int, default=2,
                    help="accepted episodes per resolution")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    out = tempfile.mkdtemp(prefix="pz-cloth-")
    warm = ClothConfig(num_frames=3, settle_s=0.05)
    warm.garment.target_vertices = 60
    for s in range(5):
        try:
            GENERATOR.generate(warm, seed=s, episode_id="warm-up")
            break
        except Rejected:
            pass
    cal = calibration_ms()
    cfg = ClothConfig()
    mean, quality, rejected = _run(cfg, args.episodes, f"{out}/default")
    row = [f"{np.mean([q['particles'] for q in quality]):.0f}",
           *(f"{mean[k]:.2f}" for k in ("settle_s", "action_s", "render_s", "track_s",
                                        "write_s", "total_s")),
           "yes" if mean["total_s"] <= TARGET_S else "no",
           ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())) or "-"]
    first = table(["particles", "settle", "action", "render", "track", "write", "total",
                   f"<= {TARGET_S:.0f} s", "rejected seeds"], [row])
    res_rows = []
    for n in [int(x) for x in args.resolutions.split(",")]:
        c = ClothConfig(prefold_probability=0.0)
        c.garment.target_vertices = n
        m, qs, rej = _run(c, args.res_episodes, f"{out}/res{n}", seed0=100)

        def worst(key, qs=qs):
            return max(q[key] for q in qs)

        res_rows.append([str(n), f"{np.mean([q['particles'] for q in qs]):.0f}",
                         f"{m['settle_s'] + m['action_s']:.1f}", f"{m['total_s']:.1f}",
                         f"{worst('strain_p99'):.3f}", f"{worst('strain_max'):.3f}",
                         str(worst("self_intersections")),
                         f"{worst('below_table_m') * 1e3:.2f}",
                         f"{np.mean([q['points'] for q in qs]):.0f}",
                         ", ".join(f"{k} {v}" for k, v in sorted(rej.items())) or "-"])
    second = table(["target vertices", "particles", "simulate [s]", "total [s]", "strain p99",
                    "strain max", "self-intersections", "below table [mm]", "tracked points",
                    "rejected seeds"], res_rows)
    body = (f"Default config (Newton Style3D, substep 1/240 s, 5 iterations, self-collision on, "
            f"T = 10 at 10 fps, 224x224), {args.episodes} accepted episodes, one process on "
            f"one core, seconds per episode (mean). Settle = drop, settling and any pre-fold "
            f"(probability 0.2); action = the recorded motion. Target: at most "
            f"{TARGET_S:.0f} s per episode per core with at least 1,000 particles. "
            f"Calibration {cal:.0f} ms.\n\n{first}\n\nMesh resolution against time and "
            f"quality ({args.res_episodes} accepted episodes each from seed 100, pre-fold off "
            f"so that every row simulates the same 1.5 s; time is the mean, quality figures "
            f"the worst episode):\n\n{second}")
    print(body)
    if not args.no_write:
        print("wrote", write_section("cloth", "Cloth generation speed", body))


if __name__ == "__main__":
    main()
