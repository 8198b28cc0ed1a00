"""Free fall of a cloth in air with each Newton solver: how much of g t it reaches.

Usage: ``python -m benchmarks.perf.cloth_freefall``

A 300-vertex towel (no drag, no damping) falls from 2 m for 0.4 s at the
generator's substep (1/240 s) and settings; printed is its mean vertical speed as
a fraction of the exact g t (the "known artifacts" of docs/generators.md).
"""

from __future__ import annotations

import numpy as np


def main() -> None:
    from generators.cloth.garments import GarmentConfig, make_garment
    from generators.cloth.sim import ClothMaterial, ClothSim, SimSettings, WorldSpec

    g = make_garment("towel", GarmentConfig(target_vertices=300), np.random.default_rng(0))
    v0 = g.vertices.copy()
    v0[:, 2] += 2.0
    for solver in ("style3d", "vbd"):
        sim = ClothSim([WorldSpec(v0, g.vertices, g.faces, ClothMaterial(drag=0.0, damping=0.0))],
                       SimSettings(solver=solver))
        steps = int(round(0.4 / sim.settings.substep_s))
        for _ in range(steps):
            sim.step()
        vz = float(sim.velocities()[:, 2].mean())
        print(f"{solver}: after 0.4 s the mean vertical speed is {vz:.3f} m/s, "
              f"{vz / (-9.81 * 0.4):.0%} of g t")


if __name__ == "__main__":
    main()
