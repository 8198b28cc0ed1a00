"""Which Newton cloth solver the cloth generator uses, measured: VBD, XPBD, Style3D.

Usage: ``python -m tools.perf.cloth_solvers [--edge 0.02] [--seconds 1.0]``

Two scenes on one towel mesh (same mesh, mass and gravity for every solver),
each with the solver's own self-collision switched on:

- ``drop``: the towel, tilted and wrinkled, falls 0.15 m onto the table and
  folds onto itself; measured are the deepest point under the table, the
  self-intersections at the end (edge-triangle crossings, generators/cloth/quality.py)
  and the largest edge strain.
- ``hang``: a 4-particle patch at one corner is held still 0.5 m above the
  table and the towel swings down under gravity; measured is the edge strain
  (the solver's convergence on a stiff membrane), p99 and max over the run.

Wall time is per simulated second on one CPU core (Warp's CPU backend is single
threaded). Writes the "Cloth solver choice" section of docs/performance.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import warp as wp

from tools.perf.report import calibration_ms, table, write_section

SUBSTEP = 1.0 / 240.0
DENSITY = 0.2  # kg/m^2
STIFF = 1.0e3  # membrane stiffness [N/m]


def _towel(edge: float):
    from generators.cloth.garments import GarmentConfig, make_garment

    return make_garment("towel", GarmentConfig(edge_length_m=edge,
                                               towel_width_m=(0.5, 0.5),
                                               towel_aspect=(1.4, 1.4)),
                        np.random.default_rng(0))


def _initial(g, scene: str) -> np.ndarray:
    v = g.vertices.copy()
    if scene == "drop":
        x, y = v[:, 0], v[:, 1]
        v[:, 2] = 0.15 + 0.05 * np.sin(9 * x) * np.cos(7 * y) + 0.4 * np.clip(x, 0, None)
    else:
        v[:, 2] += 0.5
    return v


def _build(solver: str, g, v0: np.ndarray):
    import newton

    b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
    if solver == "style3d":
        from newton.solvers import style3d

        newton.solvers.SolverStyle3D.register_custom_attributes(b)
        style3d.add_cloth_mesh(b, pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(),
                               vel=wp.vec3(0.0, 0.0, 0.0),
                               vertices=[wp.vec3(*p) for p in g.vertices],
                               indices=g.faces.ravel().tolist(), density=DENSITY,
                               tri_aniso_ke=wp.vec3(STIFF, STIFF, STIFF / 10),
                               edge_aniso_ke=wp.vec3(1e-5, 1e-5, 1e-5),
                               particle_radius=0.003)
    else:
        b.add_cloth_mesh(pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(), scale=1.0,
                         vel=wp.vec3(0.0, 0.0, 0.0),
                         vertices=[wp.vec3(*p) for p in g.vertices],
                         indices=g.faces.ravel().tolist(), density=DENSITY, tri_ke=STIFF,
                         tri_ka=STIFF, tri_kd=1e-4, edge_ke=1e-3, edge_kd=1e-5,
                         particle_radius=0.005 if solver == "xpbd" else 0.003,
                         add_springs=solver == "xpbd", spring_ke=STIFF * 10, spring_kd=0.1)
    cfg = b.default_shape_cfg.copy()
    cfg.ke, cfg.kd, cfg.mu = 1e3, 1e-1, 0.6
    b.add_ground_plane(cfg=cfg)
    if solver == "vbd":
        b.color(include_bending=True)
    model = b.finalize(device="cpu")
    model.soft_contact_ke, model.soft_contact_kd, model.soft_contact_mu = 1e3, 1e-1, 0.4
    pipe = newton.CollisionPipeline(model, soft_contact_gap=0.003)
    if solver == "vbd":
        s = newton.solvers.SolverVBD(model, iterations=5, collision_pipeline=pipe,
                                     particle_enable_self_contact=True,
                                     particle_self_contact_margin=0.004,
                                     particle_self_contact_gap=0.002)
    elif solver == "xpbd":
        s = newton.solvers.SolverXPBD(model, iterations=10)
    else:
        s = newton.solvers.SolverStyle3D(model, config=newton.solvers.SolverStyle3D.Config(
            iterations=5))
    st0, st1 = model.state(), model.state()
    st0.particle_q.assign(v0.astype(np.float32))
    st1.particle_q.assign(v0.astype(np.float32))
    return model, s, pipe, st0, st1


def run(solver: str, scene: str, edge: float, seconds: float) -> dict:
    from generators.cloth.quality import edge_strain, mesh_edges, self_intersections

    g = _towel(edge)
    v0 = _initial(g, scene)
    model, s, pipe, st0, st1 = _build(solver, g, v0)
    import newton

    control = model.control()
    contacts = None if solver == "vbd" else pipe.contacts()
    held = np.argsort(np.linalg.norm(v0 - v0[np.argmax(v0[:, 0] + v0[:, 1])], axis=1))[:4]
    if scene == "hang":
        flags = model.particle_flags.numpy()
        mass, inv = model.particle_mass.numpy(), model.particle_inv_mass.numpy()
        if solver == "style3d":
            flags[held] &= ~int(newton.ParticleFlags.ACTIVE)
            model.particle_flags.assign(flags)
        mass[held], inv[held] = 0.0, 0.0
        model.particle_mass.assign(mass)
        model.particle_inv_mass.assign(inv)
    edges = mesh_edges(g.faces)
    rest = np.linalg.norm(g.vertices[edges[:, 0]] - g.vertices[edges[:, 1]], axis=1)
    steps = int(round(seconds / SUBSTEP))
    strains, zmin, finite = [], 0.0, True
    t_sim = 0.0
    for k in range(steps):
        t0 = time.perf_counter()
        st0.clear_forces()
        if solver == "vbd":
            s.step(st0, st1, control, None, SUBSTEP)
        else:
            pipe.collide(st0, contacts)
            s.step(st0, st1, control, contacts, SUBSTEP)
        st0, st1 = st1, st0
        if k > 0:  # step 0 compiles kernels
            t_sim += time.perf_counter() - t0
        if k % 24 == 23:
            q = st0.particle_q.numpy().astype(np.float64)
            finite &= bool(np.isfinite(q).all())
            strains.append(edge_strain(q, edges, rest))
            zmin = min(zmin, float(q[:, 2].min()))
    q = st0.particle_q.numpy().astype(np.float64)
    st = np.abs(np.stack(strains))
    return {"solver": solver, "scene": scene, "particles": len(g.vertices),
            "s_per_sim_s": t_sim / ((steps - 1) * SUBSTEP), "finite": finite,
            "below_table_mm": max(0.0, -zmin) * 1e3,
            "self_intersections": self_intersections(q, g.faces, edges) if finite else -1,
            "strain_p99": float(np.percentile(st, 99)), "strain_max": float(st.max())}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edge", type=float, default=0.02, help="mesh edge length [m]")
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated time per run [s]")
    ap.add_argument("--solvers", default="vbd,xpbd,style3d")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    wp.config.quiet = True
    cal = calibration_ms()
    rows = []
    for solver in args.solvers.split(","):
        for scene in ("drop", "hang"):
            r = run(solver, scene, args.edge, args.seconds)
            print(r, flush=True)
            rows.append([r["solver"], r["scene"], str(r["particles"]), f"{r['s_per_sim_s']:.1f}",
                         "yes" if r["finite"] else "NO", f"{r['below_table_mm']:.1f}",
                         str(r["self_intersections"]), f"{r['strain_p99']:.3f}",
                         f"{r['strain_max']:.3f}"])
    header = ["solver", "scene", "particles", "s per sim s", "finite", "below table [mm]",
              "self-intersections", "strain p99", "strain max"]
    text = table(header, rows)
    print(text)
    if not args.no_write:
        write_section("cloth_solvers", "Cloth solver choice", text + (
            f"\n\nTowel {args.edge} m edges, substep 1/240 s, {args.seconds} s simulated, "
            f"membrane stiffness {STIFF:g} N/m, density {DENSITY} kg/m^2; VBD 5 iterations "
            "with vertex-triangle and edge-edge self-contact, XPBD 10 iterations with "
            "particle-particle contact, Style3D 5 iterations with its own collision. "
            f"Calibration {cal:.1f} ms."))


if __name__ == "__main__":
    main()
