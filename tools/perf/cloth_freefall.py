"""Free fall of a cloth in air with each Newton solver: how much of g t it reaches.

Usage: ``python -m tools.perf.cloth_freefall [--device cpu|cuda] [--json PATH] [--no-write]``
``python -m tools.perf.cloth_freefall --from-json PATH`` (write rows measured elsewhere)

A 300-vertex towel falls from 2 m for 0.4 s at the generator's settings (or a
row's), with drag and internal damping off (and, in the last row, with the
default drag). Printed, and written to the section "Cloth free fall" of
docs/performance.md, is its mean vertical speed as a fraction of the exact g t,
and its mean drop as a fraction of g t^2 / 2 (implicit Euler overshoots that by
1 / n for n substeps, 1 % here).

Style3D's own velocity update scales the implicit Euler velocity by a hard-coded
0.998 every substep (``exact_velocity=False`` shows it): after n = 96 substeps
that leaves sum_k 0.998^k / n = 91 % of g t. The generator recomputes the
velocity from the positions instead (``SimSettings.exact_velocity``, the default).

``--device`` runs the solvers on that Warp device; the section keeps one set of rows per
device (docs/performance-rows/cloth_freefall.json), so GPU rows join the CPU's. The time
per substep is this process's CPU time on the CPU and wall time (synchronized) on a GPU,
the first substep (kernel compilation) left out.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import time
from pathlib import Path

import numpy as np

G = 9.81
FALL_S = 0.4

_S3D = {"solver": "style3d", "substep_s": 1.0 / 240.0}
_VBD_240 = {"solver": "vbd", "substep_s": 1.0 / 240.0}

#: (label, solver settings, material overrides)
CASES = [
    ("vbd, self-contact on, 1/480 s, gap 2 cm (default)", {}, {}),
    ("vbd, self-contact on, 1/240 s, gap 2 mm (before)",
     {**_VBD_240, "self_contact_gap_m": 0.002, "vbd_contact_buffer": 32}, {}),
    ("vbd, self-contact off, 1/240 s", {**_VBD_240, "self_contact": False}, {}),
    ("style3d, solver's own velocity (0.998 per substep), 1/240 s",
     {**_S3D, "exact_velocity": False}, {}),
    ("style3d, exact velocity, 5 x 10 iterations, 1/240 s (the default before)", _S3D, {}),
    ("style3d, 5 x 20 iterations, 1/240 s", {**_S3D, "linear_iterations": 20}, {}),
    ("vbd (default), air drag 0.7 N s^2/m^4", {}, {"drag": 0.7}),
    # the kit's smaller-reach levers (docs/generators.md, "Seventh run"): their speed caps,
    # 4.1 and 3.3 m/s, fall below g t = 3.9 m/s within this fall
    ("vbd, self-contact on, 1/480 s, gap 1.6 cm (lever)", {"self_contact_gap_m": 0.016}, {}),
    ("vbd, self-contact on, 1/480 s, gap 1.2 cm (lever)", {"self_contact_gap_m": 0.012}, {}),
]


def measure(settings: dict, material: dict,
            device: str = "cpu") -> tuple[float, float, float]:
    from generators.cloth.garments import GarmentConfig, make_garment
    from generators.cloth.sim import ClothMaterial, ClothSim, SimSettings, WorldSpec

    g = make_garment("towel", GarmentConfig(target_vertices=300), np.random.default_rng(0))
    v0 = g.vertices.copy()
    v0[:, 2] += 2.0
    mat = ClothMaterial(**{"drag": 0.0, "damping": 0.0, **material})
    import warp as wp

    sim = ClothSim([WorldSpec(v0, g.vertices, g.faces, mat)],
                   SimSettings(**{**settings, "device": device}))
    steps = int(round(FALL_S / sim.settings.substep_s))
    clock = time.process_time if device == "cpu" else time.perf_counter
    sim.step()  # the first substep compiles kernels: not timed
    wp.synchronize_device(sim.device)
    t0 = clock()
    for _ in range(steps - 1):
        sim.step()
    wp.synchronize_device(sim.device)
    cpu = clock() - t0
    vz = float(sim.velocities()[:, 2].mean())
    dz = float((sim.positions()[:, 2] - v0[:, 2]).mean())
    return vz / (-G * FALL_S), dz / (-0.5 * G * FALL_S ** 2), 1e3 * cpu / (steps - 1)


HEADER = ["setting", "speed / g t", "drop / (g t^2 / 2)", "ms per substep"]
INTRO = (f"A 300-vertex towel falls for {FALL_S} s, drag and damping off unless the row "
         "says otherwise; its mean vertical speed as a fraction of g t and its mean drop "
         "as a fraction of g t^2 / 2 (implicit Euler overshoots the drop by 1 / n for n "
         "substeps). The generator's default is the first row. VBD's self-contact caps "
         "each substep's motion at 0.5 x 0.85 x (margin 4 mm + gap): 0.6 m/s with the "
         "2 mm gap at 1/240 s (the second row), 4.9 m/s with 2 cm at 1/480 s, 4.1 and "
         "3.3 m/s with 1.6 and 1.2 cm (the last two rows: g t is 3.9 m/s). Style3D's "
         "own velocity update scales the velocity by 0.998 every substep. Times per "
         "substep: the process's CPU time on the CPU, wall time on a GPU (rows measured "
         "before the device column counted the first substep's kernel compilation too).")


def main(argv: list[str] | None = None) -> None:
    from tools.perf.report import device_label, machine, write_device_section

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N")
    ap.add_argument("--json", type=Path, help="also write the rows here (for --from-json)")
    ap.add_argument("--from-json", type=Path, help="write the section from rows measured "
                    "elsewhere (a --json file) instead of measuring")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)
    if args.from_json:
        got = json.loads(args.from_json.read_text())
    else:
        import warp as wp

        wp.config.quiet = True
        device = "cuda:0" if args.device == "cuda" else args.device
        rows = []
        for label, settings, material in CASES:
            v, d, ms = measure(settings, material, device)
            rows.append([label, f"{v:.1%}", f"{d:.1%}", f"{ms:.1f}"])
            print(" | ".join(rows[-1]), flush=True)
        got = {"device": device_label(device), "machine": machine(),
               "date": _dt.date.today().isoformat(), "rows": rows}
        if args.json:
            args.json.write_text(json.dumps(got, indent=1) + "\n")
    if not args.no_write:
        write_device_section("cloth_freefall", "Cloth free fall", INTRO, HEADER, got["device"],
                             got["rows"], measured_on=got["machine"], date=got["date"])


if __name__ == "__main__":
    main()
