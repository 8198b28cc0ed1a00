"""A towel standing on the table, released: how fast it collapses, per solver setting.

Usage: ``python -m tools.perf.cloth_collapse [--device cpu|cuda] [--json PATH] [--no-write]``
``python -m tools.perf.cloth_collapse --from-json PATH`` (write rows measured elsewhere)

A 0.4 m square towel (300 vertices, the default material of
``generators.cloth.sim.ClothMaterial`` with drag off) stands on one edge on the
table, tilted 10 degrees from vertical, and is released at rest. Measured is the
time its top edge takes to come down to half and to a fifth of its starting
height, against two references:

- the free fall of the top edge through the same height, the lower bound, which
  a limp sheet nearly reaches: its elastic self-buckling height
  ``1.986 (B / (rho_A g))^(1/3)`` (B the bending stiffness, rho_A the areal
  density) is 3.4 cm for B = 1e-5 N m and rho_A = 0.2 kg/m^2, a tenth of the
  towel's, so it cannot hold itself up and folds down onto the table;
- a rigid plank of the same height pivoting about its bottom edge from the same
  tilt (``theta'' = 3 g sin(theta) / (2 L)``), the upper bound: a sheet that did
  not bend at all.

A physically plausible collapse lies between the two and near the free fall.
Writes the section "Cloth collapse" of docs/performance.md, one set of rows per
``--device`` (docs/performance-rows/cloth_collapse.json): GPU rows join the CPU's. Times
per substep are this process's CPU time on the CPU and wall time (synchronized) on a GPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import time
from pathlib import Path

import numpy as np

G = 9.81
SIDE_M = 0.4
TILT_DEG = 10.0
DURATION_S = 0.8
FRACTIONS = (0.5, 0.2)

#: Style3D and the former VBD setting at the former substep
_S3D = {"solver": "style3d", "substep_s": 1.0 / 240.0}
_VBD_240 = {"solver": "vbd", "substep_s": 1.0 / 240.0}
_VBD_OLD = {**_VBD_240, "self_contact_gap_m": 0.002, "vbd_contact_buffer": 32}

#: (label, SimSettings overrides, ClothMaterial overrides)
CASES = [
    ("vbd, self-contact on, 1/480 s, gap 2 cm (default)", {}, {}),
    ("vbd, self-contact on, 1/240 s, gap 4 cm", {**_VBD_240, "self_contact_gap_m": 0.04,
                                                 "vbd_contact_buffer": 128}, {}),
    ("vbd, self-contact on, 1/240 s, gap 2 mm (before)", _VBD_OLD, {}),
    ("vbd, self-contact off, 1/240 s", {**_VBD_240, "self_contact": False}, {}),
    ("style3d, 5 x 10 iterations, 1/240 s (the default before)", _S3D, {}),
    ("style3d, 20 x 10 iterations, 1/240 s", {**_S3D, "iterations": 20}, {}),
    ("style3d, stretch 100 N/m, 1/240 s", _S3D, {"stretch": 100.0, "shear": 30.0}),
]


def standing_towel(n: int = 300):
    """Rest pattern, faces and a start pose standing on one edge, tilted TILT_DEG."""
    from generators.cloth.garments import GarmentConfig, make_garment
    from pz_dataset.geometry import axis_angle_to_matrix

    cfg = GarmentConfig(target_vertices=n, towel_width_m=(SIDE_M, SIDE_M),
                        towel_aspect=(1.0, 1.0))
    g = make_garment("towel", cfg, np.random.default_rng(0))
    v = g.vertices - np.array([*g.vertices[:, :2].mean(axis=0), 0.0])
    v = v[:, [0, 2, 1]]  # the pattern's y becomes the height
    v[:, 2] -= v[:, 2].min()
    v = v @ axis_angle_to_matrix(np.array([np.deg2rad(TILT_DEG), 0.0, 0.0])).T
    return g, v


def plank_times(height_m: float, tilt_deg: float, fractions=FRACTIONS) -> list[float]:
    """Times for a rigid plank of length L pivoting about its foot from ``tilt_deg`` to
    bring its top to each fraction of its starting height."""
    length = height_m / np.cos(np.deg2rad(tilt_deg))
    th, w, t, dt = np.deg2rad(tilt_deg), 0.0, 0.0, 1e-5
    h0, out = length * np.cos(th), {}
    while len(out) < len(fractions) and t < 10:
        w += 1.5 * G / length * np.sin(th) * dt
        th += w * dt
        t += dt
        for f in fractions:
            if f not in out and length * np.cos(th) <= f * h0:
                out[f] = t
    return [out.get(f, np.nan) for f in fractions]


def measure(sim_over: dict, mat_over: dict, device: str = "cpu") -> dict:
    import warp as wp

    from generators.cloth.sim import ClothMaterial, ClothSim, SimSettings, WorldSpec

    g, v = standing_towel()
    settings = dataclasses.replace(SimSettings(), **{**sim_over, "device": device})
    v = v.copy()
    v[:, 2] += settings.particle_radius_m + 5e-4
    top = np.argsort(-v[:, 2])[: max(3, len(v) // 40)]
    mat = dataclasses.replace(ClothMaterial(drag=0.0), **mat_over)
    sim = ClothSim([WorldSpec(v, g.vertices, g.faces, mat)], settings)
    base = settings.particle_radius_m
    h0 = float(v[top, 2].mean()) - base
    clock = time.process_time if device == "cpu" else time.perf_counter
    heights, t0 = [h0], clock()
    over = 0
    for k in range(int(round(DURATION_S / settings.substep_s))):
        sim.step()
        heights.append(float(sim.positions()[top, 2].mean()) - base)
        if k % 24 == 0:
            over = max(over, sim.self_contact_overflow())
    wp.synchronize_device(sim.device)
    cpu = clock() - t0
    h = np.asarray(heights)
    times = []
    for f in FRACTIONS:
        hit = np.nonzero(h <= f * h0)[0]
        times.append(hit[0] * settings.substep_s if len(hit) else np.nan)
    return {"h0": h0, "times": times, "h_end": h[-1], "overflow": over,
            "ms_per_step": 1e3 * cpu / (len(h) - 1), "cpu_per_s": cpu / DURATION_S}


HEADER = ["setting", *[f"top at {f:.0%} height [s]" for f in FRACTIONS],
          f"top height after {DURATION_S} s", "ms per substep", "s per simulated s",
          "contact lists overflowed"]


def intro(h0: float) -> str:
    """The section's text above the table, with the two references for a top ``h0`` up."""
    ff = [np.sqrt(2 * (1 - f) * h0 / G) for f in FRACTIONS]
    pl = plank_times(h0, TILT_DEG)
    refs = " s and ".join(f"{t:.3f}" for t in ff)
    plank = " s and ".join(f"{t:.3f}" for t in pl)
    return (f"A {SIDE_M} m square towel (300 vertices, default material, drag off) stands "
            f"on one edge, tilted {TILT_DEG:.0f} degrees from vertical, and is released; the "
            f"time its top edge ({h0:.3f} m up) takes to reach half and a fifth of that "
            "height. A limp sheet (its self-buckling height is a tenth of its own) should "
            "come down close to the free-fall time; a rigid plank pivoting about its foot is "
            f"the slow bound. References: the free fall of the top takes {refs} s, the "
            f"rigid plank about its foot {plank} s. Times: the process's CPU time (one "
            "thread) on the CPU, wall time on a GPU; these include the first substep's "
            "kernel compilation. Style3D's "
            "slowness is its linear solve's isotropic matrix resisting out-of-plane motion; "
            "VBD with self-contact moves a particle at most 0.5 x 0.85 x (margin 4 mm + gap) "
            "per substep, 0.6 m/s with a 2 mm gap at 1/240 s, 4.9 m/s with a 2 cm gap at "
            "1/480 s (docs/generators.md, known artifacts). 'Contact lists overflowed': the "
            "most vertices and edges whose self-contact candidates exceeded their list "
            "(checked every 24 substeps; 0 = none dropped).")


def main(argv: list[str] | None = None) -> None:
    import logging

    from tools.perf.report import device_label, machine, write_device_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N")
    ap.add_argument("--json", type=Path, help="also write the rows here (for --from-json)")
    ap.add_argument("--from-json", type=Path, help="write the section from rows measured "
                    "elsewhere (a --json file) instead of measuring")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.from_json:
        got = json.loads(args.from_json.read_text())
    else:
        import warp as wp

        wp.config.quiet = True
        device = "cuda:0" if args.device == "cuda" else args.device
        rows, h0 = [], None
        for label, sim_over, mat_over in CASES:
            r = measure(sim_over, mat_over, device)
            h0 = r["h0"]
            fmt = [f"not within {DURATION_S:.1f} s" if np.isnan(t) else f"{t:.3f}"
                   for t in r["times"]]
            rows.append([label, *fmt, f"{r['h_end'] / h0:.0%}", f"{r['ms_per_step']:.1f}",
                         f"{r['cpu_per_s']:.1f}", str(r["overflow"])])
            print(" | ".join(rows[-1]), flush=True)
        got = {"device": device_label(device), "machine": machine(), "h0": h0,
               "date": _dt.date.today().isoformat(), "rows": rows}
        if args.json:
            args.json.write_text(json.dumps(got, indent=1) + "\n")
    print(intro(got["h0"]))
    if not args.no_write:
        write_device_section("cloth_collapse", "Cloth collapse", intro(got["h0"]), HEADER,
                             got["device"], got["rows"], measured_on=got["machine"],
                             date=got["date"])


if __name__ == "__main__":
    main()
