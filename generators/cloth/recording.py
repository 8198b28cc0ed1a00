"""Simulating sampled cloth worlds in phases: settle, optionally pre-fold and settle
again, then record the action, dynamically, as quasi-static settling or as static
equilibria (``generators/cloth/equilibrium.py``).

Every phase returns what it recorded (a :class:`Recorded`); :func:`record_worlds`
joins them into one :class:`ClothRecording` per world. Nothing is written into the
worlds or the plans.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from generators.cloth.actions import ActionPlan
from generators.cloth.commands import command_table, held_runs
from generators.cloth.config import ClothConfig
from generators.cloth.equilibrium import (
    Equilibrium,
    solve_equilibrium,
    solve_static_path,
    static_world,
)
from generators.cloth.sampling import ClothWorld, maybe_prefold, sample_action
from generators.cloth.sim import ClothSim, CommandTable, WorldSpec, wp

__all__ = ["COMMAND_CHUNK", "BuiltWorlds", "ClothRecording", "PhaseTimes", "Recorded",
           "build_worlds", "command_table", "held_runs", "record_equilibria", "record_static",
           "record_worlds", "run_phase"]

#: quasi_static: substeps between two rest checks
_REST_CHECK_STEPS = 12


@dataclass(frozen=True)
class Recorded:
    """What phases recorded, per world: the stored frames and the largest particle speed
    and grasp error at them (0 where none was recorded)."""

    frames: tuple[tuple[np.ndarray, ...], ...]
    max_speed: tuple[float, ...]
    grasp_error: tuple[float, ...]

    @classmethod
    def nothing(cls, worlds: int) -> Recorded:
        return cls(((),) * worlds, (0.0,) * worlds, (0.0,) * worlds)

    def then(self, later: Recorded) -> Recorded:
        """This record followed by ``later``'s."""
        return Recorded(tuple(a + b for a, b in zip(self.frames, later.frames, strict=True)),
                        tuple(max(a, b) for a, b in zip(self.max_speed, later.max_speed,
                                                         strict=True)),
                        tuple(max(a, b) for a, b in zip(self.grasp_error, later.grasp_error,
                                                         strict=True)))


@dataclass(frozen=True)
class ClothRecording:
    """One world's simulated episode.

    Attributes:
        frames: the garment's positions at the T stored frames [m], shape (T, V, 3).
        plan: the recorded action's plan (from the settled positions).
        prefold: the unrecorded pre-fold's plan, None without one.
        max_speed: the largest particle speed at a stored frame [m/s].
        grasp_error: the largest distance of a held particle from its commanded
            position at a stored frame [m].
        equilibrium: static_equilibrium: each stored frame's solve (frame 0: the
            settling, after the pre-fold's release where there was one); empty in the
            other modes.
    """

    frames: np.ndarray
    plan: ActionPlan
    prefold: ActionPlan | None
    max_speed: float
    grasp_error: float
    equilibrium: tuple[Equilibrium, ...] = ()


def _host_static(config: ClothConfig) -> bool:
    """Whether the config's frames come from the host-side static solver (no model)."""
    return config.action_mode == "static_equilibrium" and config.equilibrium_solver == "newton"


@dataclass
class BuiltWorlds:
    """A batch's worlds with their Newton model built (:func:`build_worlds`), ready for
    :func:`record_worlds`; ``sim`` is None where the config's path builds none (the
    host-side static solver) and once the generator has recorded it."""

    worlds: list[ClothWorld]
    sim: ClothSim | None
    build_s: float


def build_worlds(config: ClothConfig, worlds: list[ClothWorld]) -> BuiltWorlds:
    """The Newton model of ``worlds`` (:class:`ClothSim`), timed; the part of
    :func:`record_worlds` that a pipelined schedule builds while another batch runs."""
    if _host_static(config):
        return BuiltWorlds(list(worlds), None, 0.0)
    specs = [WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material,
                       pusher_radius_m=w.pusher_radius_m,
                       pusher_half_length_m=w.pusher_half_length_m)
             for w in worlds]
    tic = time.perf_counter()
    sim = ClothSim(specs, dataclasses.replace(config.sim))
    return BuiltWorlds(list(worlds), sim, time.perf_counter() - tic)


def record_worlds(config: ClothConfig, worlds: list[ClothWorld] | BuiltWorlds,
                  times: PhaseTimes | None = None
                  ) -> tuple[list[ClothRecording], dict[str, float]]:
    """Settle, optionally pre-fold, then record the action of every world in one Newton
    model (built here, or beforehand by :func:`build_worlds`). Returns each world's
    recording and the wall-clock timings: ``settle_s`` and ``action_s`` (model building
    counts as settling, and is also ``sim_build_s``), and over both the parts of
    :class:`PhaseTimes` (``sim_command_s``, ``sim_launch_s``, ``sim_sync_s``), which are
    also added to ``times`` (with the substep count) where given."""
    t_start = time.perf_counter()
    if isinstance(worlds, BuiltWorlds):  # built beforehand: its building still counts
        built = worlds
        t_start -= built.build_s
    else:
        built = build_worlds(config, worlds)
    worlds, sim, build_s = built.worlds, built.sim, built.build_s
    if _host_static(config):
        return record_static(config, worlds, t_start)
    if sim is None:
        raise ValueError("these worlds have no Newton model (recorded already?)")
    if config.action_mode == "static_equilibrium":
        return record_equilibria(config, sim, worlds, t_start)
    dt = config.sim.substep_s
    per_frame = int(round(1.0 / (config.fps * dt)))
    none = [None] * len(worlds)
    pt = times if times is not None else PhaseTimes()
    before = dataclasses.replace(pt)
    pt.build_s += build_s
    run_phase(sim, none, int(round(config.settle_s / dt)), times=pt)
    # optional pre-fold, unrecorded, then settle again
    pre = [maybe_prefold(config, w, sim.world_positions(w_i)) for w_i, w in enumerate(worlds)]
    if any(p is not None for p in pre):
        run_phase(sim, pre, int(round(config.prefold_s / dt)), times=pt)
        run_phase(sim, none, int(round(0.5 * config.settle_s / dt)), times=pt)
    t_settle = time.perf_counter()
    first = [sim.world_positions(w_i) for w_i in range(len(worlds))]
    plans = [sample_action(config, w, q) for w, q in zip(worlds, first, strict=True)]
    if config.action_mode == "dynamic":
        rec = run_phase(sim, plans, per_frame * (config.num_frames - 1), record_every=per_frame,
                        times=pt)
    else:
        rec = record_quasi_static(config, sim, plans, per_frame, times=pt)
    t_end = time.perf_counter()
    out = [ClothRecording(np.stack([q.copy(), *rec.frames[w_i]]), plans[w_i], pre[w_i],
                          rec.max_speed[w_i], rec.grasp_error[w_i])
           for w_i, q in enumerate(first)]
    return out, {"settle_s": t_settle - t_start, "action_s": t_end - t_settle,
                 "sim_build_s": build_s,
                 "sim_command_s": pt.command_s - before.command_s,
                 "sim_launch_s": pt.launch_s - before.launch_s,
                 "sim_sync_s": pt.sync_s - before.sync_s}


def record_equilibria(config: ClothConfig, sim: ClothSim, worlds: list[ClothWorld],
                      t_start: float) -> tuple[list[ClothRecording], dict[str, float]]:
    """:func:`record_worlds` in ``static_equilibrium`` mode: the start's settling, the
    optional pre-fold (the fold's end held, then released) and every stored frame are
    equilibria (:func:`solve_equilibrium`), each warm-started from the one before.
    The timings are ``settle_s`` and ``action_s`` (the sim_* parts are those of the
    dynamic phases and 0 here)."""
    n = len(worlds)
    none = [None] * n
    settled, _ = solve_equilibrium(config, sim, none, 0.0, 0.0)
    pre = [maybe_prefold(config, w, sim.world_positions(w_i)) for w_i, w in enumerate(worlds)]
    if any(p is not None for p in pre):
        solve_equilibrium(config, sim, pre, 0.0, config.prefold_s)
        settled, _ = solve_equilibrium(config, sim, none, 0.0, 0.0)
    t_settle = time.perf_counter()
    first = [sim.world_positions(w_i) for w_i in range(n)]
    plans = [sample_action(config, w, q) for w, q in zip(worlds, first, strict=True)]
    frames: list[list[np.ndarray]] = [[q.copy()] for q in first]
    solves: list[list[Equilibrium]] = [[e] for e in settled]
    grasp_error = [0.0] * n
    for f in range(1, config.num_frames):
        eq, table = solve_equilibrium(config, sim, plans, (f - 1) / config.fps, f / config.fps)
        q = sim.positions()
        for w_i, (o, c) in enumerate(zip(sim.offsets, sim.counts, strict=True)):
            frames[w_i].append(q[o:o + c].copy())
            solves[w_i].append(eq[w_i])
        if table is not None and len(table.held):
            err = np.linalg.norm(q[table.held] - table.held_q[-1], axis=1)
            for w_i, (o, c) in enumerate(zip(sim.offsets, sim.counts, strict=True)):
                mine = (table.held >= o) & (table.held < o + c)
                if mine.any():
                    grasp_error[w_i] = max(grasp_error[w_i], float(err[mine].max()))
    t_end = time.perf_counter()
    out = [ClothRecording(np.stack(frames[w_i]), plans[w_i], pre[w_i], 0.0, grasp_error[w_i],
                          tuple(solves[w_i]))
           for w_i in range(n)]
    return out, {"settle_s": t_settle - t_start, "action_s": t_end - t_settle,
                 "sim_command_s": 0.0, "sim_launch_s": 0.0, "sim_sync_s": 0.0}


def record_static(config: ClothConfig, worlds: list[ClothWorld], t_start: float
                  ) -> tuple[list[ClothRecording], dict[str, float]]:
    """:func:`record_worlds` in ``static_equilibrium`` mode with the global solve
    (``equilibrium_solver = "newton"``, no Newton model is built): per world, the
    start's settling, the optional pre-fold (the fold's end held, then released) and
    every stored frame are equilibria of :func:`~generators.cloth.statics.newton_minimize`
    (:func:`~generators.cloth.equilibrium.solve_static_path`), each from the one before
    (the settling from the sampled garment lowered onto the table). Worlds are solved one
    after the other. The held particles sit exactly at their
    commanded positions (grasp error 0; with IPC contact, where the grippers stopped short
    of a pose that would drag the cloth through itself, the distance by which they did);
    the stored speed is 0."""
    out = []
    t_settle = 0.0
    for w in worlds:
        tic = time.perf_counter()
        sw = static_world(config, w)
        # the start's settling is frictionless with nothing held: the garment is first
        # lowered as a whole onto the table (a rigid move, no pair's distance changes),
        # so the solve starts at its contact instead of descending the fall
        sw.x[:, 2] -= sw.x[:, 2].min() - sw.energy.radius
        settled = solve_static_path(config, sw, None, 0.0, 0.0)
        pre = maybe_prefold(config, w, sw.x)
        if pre is not None:
            solve_static_path(config, sw, pre, 0.0, config.prefold_s)
            settled = solve_static_path(config, sw, None, 0.0, 0.0)
        t_settle += time.perf_counter() - tic
        plan = sample_action(config, w, sw.x)
        frames = [sw.x.copy()]
        solves = [settled]
        for f in range(1, config.num_frames):
            solves.append(solve_static_path(config, sw, plan, (f - 1) / config.fps,
                                            f / config.fps))
            frames.append(sw.x.copy())
        grasp = max(e.grasp_error_m for e in solves)
        out.append(ClothRecording(np.stack(frames), plan, pre, 0.0, grasp, tuple(solves)))
    t_end = time.perf_counter()
    setup = t_start - t_start
    return out, {"settle_s": setup + t_settle, "action_s": t_end - t_start - t_settle,
                 "sim_command_s": 0.0, "sim_launch_s": 0.0, "sim_sync_s": 0.0}


#: the longest command table one upload holds [substeps] (host and device memory stay
#: bounded for long phases; the tables themselves do not depend on it)
COMMAND_CHUNK = 240


@dataclass
class PhaseTimes:
    """Wall-clock seconds of the phases' parts, summed over phases.

    Attributes:
        build_s: the host building the Newton model, its solver and collision pipeline
            (:class:`ClothSim`), added once per batch by :func:`record_worlds`.
        command_s: the host building the command tables and loading them.
        launch_s: in :meth:`ClothSim.step` (on a GPU the kernel launches, on the CPU
            device the kernels themselves).
        sync_s: reading frames and rest checks back, and waiting for the device at
            each phase's end.
        substeps: substeps run.
    """

    build_s: float = 0.0
    command_s: float = 0.0
    launch_s: float = 0.0
    sync_s: float = 0.0
    substeps: int = 0


def run_phase(sim: ClothSim, plans: list[ActionPlan | None], steps: int, t0: float = 0.0,
              record_every: int = 0, hold: bool = False, settle_rate: float = 0.0,
              times: PhaseTimes | None = None) -> Recorded:
    """``steps`` substeps from time ``t0``, every ``record_every``-th recorded (none at 0);
    with ``hold`` the grippers and pusher stay at their pose of ``t0`` at rest;
    ``settle_rate`` as in :meth:`ClothSim.step`; the parts' times are added to
    ``times``. The commanded states come from :func:`command_table`, one table per run
    of substeps with the same held particles (at most :data:`COMMAND_CHUNK` long)."""
    times = times if times is not None else PhaseTimes()
    dt = sim.settings.substep_s
    n_worlds = len(sim.offsets)
    frames: list[list[np.ndarray]] = [[] for _ in range(n_worlds)]
    max_speed = [0.0] * n_worlds
    grasp_error = [0.0] * n_worlds
    t = np.full(steps, float(t0)) if hold else t0 + np.arange(1, steps + 1) * dt
    for a, b in held_runs(plans, t):
        for c in range(a, b, COMMAND_CHUNK):
            tic = time.perf_counter()
            table = command_table(sim.offsets, plans, t[c:min(b, c + COMMAND_CHUNK)], hold)
            sim.command(table)
            times.command_s += time.perf_counter() - tic
            for r in range(table.steps):
                k = c + r
                tic = time.perf_counter()
                sim.step(settle_rate=settle_rate)
                times.launch_s += time.perf_counter() - tic
                if not (record_every and (k + 1) % record_every == 0):
                    continue
                tic = time.perf_counter()
                _record(sim, table, r, frames, max_speed, grasp_error)
                times.sync_s += time.perf_counter() - tic
    tic = time.perf_counter()
    wp.synchronize_device(sim.device)
    times.sync_s += time.perf_counter() - tic
    times.substeps += steps
    return Recorded(tuple(tuple(f) for f in frames), tuple(max_speed), tuple(grasp_error))


def _record(sim: ClothSim, table: CommandTable, row: int, frames, max_speed,
            grasp_error) -> None:
    """Store each world's frame, its largest speed and its held particles' largest
    distance from row ``row`` of ``table`` (the substep just run)."""
    q = sim.positions()
    qd = sim.velocities()
    for w_i, (o, n) in enumerate(zip(sim.offsets, sim.counts, strict=True)):
        frames[w_i].append(q[o:o + n].copy())
        max_speed[w_i] = max(max_speed[w_i], float(np.linalg.norm(qd[o:o + n], axis=1).max()))
    if len(table.held):
        err = np.linalg.norm(q[table.held] - table.held_q[row], axis=1)
        for w_i, (o, n) in enumerate(zip(sim.offsets, sim.counts, strict=True)):
            mine = (table.held >= o) & (table.held < o + n)
            if mine.any():
                grasp_error[w_i] = max(grasp_error[w_i], float(err[mine].max()))


def record_quasi_static(config: ClothConfig, sim: ClothSim, plans: list[ActionPlan],
                        per_frame: int, times: PhaseTimes | None = None) -> Recorded:
    """Each stored frame: move the grippers (or pusher) on to that frame's pose over one
    frame interval, then hold them there while the cloth settles (damped) to rest."""
    times = times if times is not None else PhaseTimes()
    dt = sim.settings.substep_s
    check = _REST_CHECK_STEPS
    max_checks = int(np.ceil(config.quasi_static_settle_s / (check * dt)))
    rate = config.quasi_static_damping
    rec = Recorded.nothing(len(plans))
    for f in range(1, config.num_frames):
        t0 = (f - 1) * per_frame * dt
        run_phase(sim, plans, per_frame, t0=t0, settle_rate=rate, times=times)
        t_f = f * per_frame * dt
        for _ in range(max_checks):
            tic = time.perf_counter()
            speed = np.linalg.norm(sim.velocities()[sim.free_mask()], axis=1)
            times.sync_s += time.perf_counter() - tic
            if not len(speed) or speed.max() < config.quasi_static_rest_mps:
                break
            run_phase(sim, plans, check, t0=t_f, hold=True, settle_rate=rate, times=times)
        # the stored frame, as run_phase records it (with the hold's kinematic state)
        rec = rec.then(run_phase(sim, plans, 1, t0=t_f, hold=True, record_every=1,
                                 settle_rate=rate, times=times))
    return rec
