"""Trace one cloth episode substep by substep: where and when the garment passes through
itself, stretches, speeds up to VBD's cap or sinks into the table.

Usage::

    python -m tools.cloth_trace SEED [--every 24] [--from-step A] [--to-step B]
        [--set KEY=VALUE ...] [--json PATH]

The episode of ``SEED`` at the default cloth config (with ``--set`` overrides, as
``pz generate cloth --set``), one world on the CPU, simulated as the generator does
(:func:`generators.cloth.recording.record_worlds`: settle, optional pre-fold and its
settling, the recorded action). Every ``--every`` substeps (within ``--from-step`` ..
``--to-step``) it prints and collects: the phase, the time, the number of
edge-triangle crossings (the self-intersection gate's count), the 99th-percentile and
largest edge |strain|, the fastest particle (its mean speed since the last read)
against VBD's speed cap (``SimSettings.vbd_speed_cap_mps``), the lowest particle's
height and, where edges cross, how far those edges are from the held particles on the
rest pattern and how high they are. The gates' verdict on the recording comes last.

It adds nothing to the simulation but reads of its positions, so the episode is the one
``pz generate cloth`` and ``tools.perf.cloth_quality`` make for that seed (tracing is
for the dynamic action mode, whose substeps it wraps).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def trace(seed: int, every: int = 24, first: int = 0, last: int | None = None,
          sets: tuple[str, ...] = (), echo: bool = True) -> dict:
    """Trace the episode of ``seed``; returns the rows and the gates' verdict."""
    import generators.cloth.recording as recording
    from generators.cloth import GENERATOR, ClothConfig
    from generators.cloth.quality import check_gates, edge_crossings, edge_strain, mesh_edges
    from generators.cloth.sampling import sample_world
    from pz_dataset.config import load_config
    from pz_dataset.errors import Rejected

    if every < 1:
        raise ValueError(f"--every must be >= 1, got {every}")
    config = GENERATOR.config_on_device(
        load_config(ClothConfig, overrides=["worlds=1", *sets]), "cpu")
    config.validate()
    if config.action_mode != "dynamic":
        raise ValueError(f"tracing wraps the dynamic mode's substeps; action_mode is "
                         f"{config.action_mode!r}")
    world = sample_world(config, np.random.default_rng(seed))
    faces, rest = world.garment.faces, world.garment.vertices
    edges = mesh_edges(faces)
    rest_len = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    built = recording.build_worlds(config, [world])
    sim = built.sim
    dt = config.sim.substep_s
    cap = config.sim.vbd_speed_cap_mps() if config.sim.solver == "vbd" else float("inf")
    state = {"n": 0, "phase": "", "plan": None, "prev": None, "prev_n": 0}
    rows: list[dict] = []
    run_phase = recording.run_phase

    def phase_wrapper(s, plans, steps, *args, **kwargs):
        plan = plans[0]
        kind = ("action" if kwargs.get("record_every") else
                "prefold" if plan is not None else "settle")
        state["phase"], state["plan"] = kind, plan
        return run_phase(s, plans, steps, *args, **kwargs)

    step = sim.step

    def step_wrapper(*args, **kwargs):
        step(*args, **kwargs)
        state["n"] += 1
        n = state["n"]
        if n < first or (last is not None and n > last) or n % every:
            return
        x = sim.world_positions(0)
        strain = np.abs(edge_strain(x, edges, rest_len))
        cross = edge_crossings(x, faces, edges)
        prev = state["prev"]
        speed = (float(np.linalg.norm(x - prev, axis=1).max()) / ((n - state["prev_n"]) * dt)
                 if prev is not None else float("nan"))
        state["prev"], state["prev_n"] = x, n
        row = {"step": n, "t_s": n * dt, "phase": state["phase"],
               "crossings": int(cross.sum()), "strain_p99": float(np.percentile(strain, 99)),
               "strain_max": float(strain.max()), "speed_mps": speed, "speed_cap_mps": cap,
               "z_min_mm": float(x[:, 2].min() * 1e3)}
        bad = np.flatnonzero(cross)
        plan = state["plan"]
        if len(bad):
            row["crossing_z_mm"] = float(np.median(x[edges[bad], 2]) * 1e3)
            if plan is not None and len(plan.held):
                held = np.concatenate(plan.held)
                d = np.linalg.norm(rest[:, None, :] - rest[held][None], axis=2).min(axis=1)
                dist = np.minimum(d[edges[bad, 0]], d[edges[bad, 1]])
                row["crossing_from_held_cm"] = [float(dist.min() * 100),
                                                float(np.median(dist) * 100)]
        rows.append(row)
        if echo:
            extra = ""
            if "crossing_z_mm" in row:
                extra = f"  crossings at z {row['crossing_z_mm']:.1f} mm"
            if "crossing_from_held_cm" in row:
                a, b = row["crossing_from_held_cm"]
                extra += f", {a:.1f} (median {b:.1f}) cm from the held particles"
            print(f"{row['phase']:>7} step {n:5d} t {row['t_s']:.3f} s  crossings "
                  f"{row['crossings']:4d}  strain p99 {row['strain_p99']:.3f} max "
                  f"{row['strain_max']:.3f}  fastest {speed:.2f} m/s (cap {cap:.2f})  "
                  f"lowest {row['z_min_mm']:.2f} mm{extra}", flush=True)

    sim.step = step_wrapper
    recording.run_phase = phase_wrapper
    try:
        recs, _ = recording.record_worlds(config, built)
    finally:
        recording.run_phase = run_phase
    rec = recs[0]
    try:
        figures = check_gates(config, world.garment, rec)
        verdict = {"accepted": True, "figures": figures}
    except Rejected as r:
        verdict = {"accepted": False, "reason": r.reason, "detail": str(r)}
    out = {"seed": seed, "kind": world.kind, "action": world.action,
           "particles": int(len(rest)), "prefold": rec.prefold is not None,
           "sets": list(sets), "rows": rows, "verdict": verdict}
    if echo:
        print(f"seed {seed}: {world.kind} {world.action}"
              f"{' after a pre-fold' if rec.prefold is not None else ''}, {len(rest)} "
              f"particles: " + ("accepted" if verdict["accepted"] else verdict["detail"]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("seed", type=int)
    ap.add_argument("--every", type=int, default=24, help="substeps between two reads")
    ap.add_argument("--from-step", type=int, default=0)
    ap.add_argument("--to-step", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a cloth config override (as pz generate cloth --set)")
    ap.add_argument("--json", type=Path, help="write the rows and the verdict here")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
        out = trace(args.seed, args.every, args.from_step, args.to_step, tuple(args.set))
    except ValueError as exc:
        print(f"cloth_trace: {exc}", file=sys.stderr)
        return 2
    if args.json:
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
