"""Cloth model building alone: seconds to sample the worlds and build their Newton model
(``ClothSim``: builder, colouring, contact filters, solver) against the number of worlds,
with no simulation.

Usage: ``python -m tools.perf.cloth_build [--worlds 1,16,64] [--device cpu]``

Prints one row per worlds count (seeds 0, 1, ...; a one-world build first, to load the
kernels). The figures of docs/generators.md's "Fourth run" on this VM came from it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tools.perf.report import machine, table


def measure(counts: list[int], device: str) -> list[dict]:
    from generators.cloth import ClothConfig
    from generators.cloth.recording import build_worlds
    from generators.cloth.sampling import sample_world
    from pz_dataset.config import load_config

    cfg = load_config(ClothConfig, overrides=[f"sim.device={device}"])
    build_worlds(cfg, [sample_world(cfg, np.random.default_rng(100))])  # warm-up
    rows = []
    for n in counts:
        t0 = time.perf_counter()
        worlds = [sample_world(cfg, np.random.default_rng(i)) for i in range(n)]
        sample_s = time.perf_counter() - t0
        built = build_worlds(cfg, worlds)
        rows.append({"worlds": n, "sample_s": sample_s, "build_s": built.build_s})
        print(f"{n} worlds: sampling {sample_s:.2f} s, building {built.build_s:.2f} s",
              flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default="1,16,64", help="comma-separated worlds counts")
    ap.add_argument("--device", default="cpu", help="Warp device (cpu, cuda:0)")
    args = ap.parse_args()
    rows = measure([int(x) for x in args.worlds.split(",")], args.device)
    print(f"\n{machine()}, device {args.device}\n")
    print(table(["worlds", "sampling [s]", "model building [s]", "building per world [s]"],
                [[str(r["worlds"]), f"{r['sample_s']:.2f}", f"{r['build_s']:.2f}",
                  f"{r['build_s'] / r['worlds']:.3f}"] for r in rows]))


if __name__ == "__main__":
    main()
