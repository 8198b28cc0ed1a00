"""Simulating sampled cloth worlds in phases: settle, optionally pre-fold and settle
again, then record the action, dynamically or as quasi-static equilibria.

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
from generators.cloth.config import ClothConfig
from generators.cloth.sampling import PREFOLD_S, ClothWorld, maybe_prefold, sample_action
from generators.cloth.sim import ClothSim, WorldSpec

__all__ = ["ClothRecording", "Recorded", "record_worlds", "run_phase"]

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
    """

    frames: np.ndarray
    plan: ActionPlan
    prefold: ActionPlan | None
    max_speed: float
    grasp_error: float


def record_worlds(config: ClothConfig,
                  worlds: list[ClothWorld]) -> tuple[list[ClothRecording], dict[str, float]]:
    """Settle, optionally pre-fold, then record the action of every world in one Newton
    model. Returns each world's recording and the wall-clock timings."""
    t_start = time.perf_counter()
    specs = [WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material,
                       pusher_radius_m=w.pusher_radius_m,
                       pusher_half_length_m=w.pusher_half_length_m)
             for w in worlds]
    sim = ClothSim(specs, dataclasses.replace(config.sim))
    dt = config.sim.substep_s
    per_frame = int(round(1.0 / (config.fps * dt)))
    none = [None] * len(worlds)
    run_phase(sim, none, int(round(config.settle_s / dt)))
    # optional pre-fold, unrecorded, then settle again
    pre = [maybe_prefold(config, w, sim.world_positions(w_i)) for w_i, w in enumerate(worlds)]
    if any(p is not None for p in pre):
        run_phase(sim, pre, int(round(PREFOLD_S / dt)))
        run_phase(sim, none, int(round(0.5 * config.settle_s / dt)))
    t_settle = time.perf_counter()
    first = [sim.world_positions(w_i) for w_i in range(len(worlds))]
    plans = [sample_action(config, w, q) for w, q in zip(worlds, first, strict=True)]
    if config.action_mode == "dynamic":
        rec = run_phase(sim, plans, per_frame * (config.num_frames - 1), record_every=per_frame)
    else:
        rec = record_quasi_static(config, sim, plans, per_frame)
    t_end = time.perf_counter()
    out = [ClothRecording(np.stack([q.copy(), *rec.frames[w_i]]), plans[w_i], pre[w_i],
                          rec.max_speed[w_i], rec.grasp_error[w_i])
           for w_i, q in enumerate(first)]
    return out, {"settle_s": t_settle - t_start, "action_s": t_end - t_settle}


def run_phase(sim: ClothSim, plans: list[ActionPlan | None], steps: int, t0: float = 0.0,
              record_every: int = 0, hold: bool = False, settle_rate: float = 0.0) -> Recorded:
    """``steps`` substeps from time ``t0``, every ``record_every``-th recorded (none at 0);
    with ``hold`` the grippers and pusher stay at their pose of ``t0`` at rest;
    ``settle_rate`` as in :meth:`ClothSim.step`."""
    dt = sim.settings.substep_s
    n_worlds = len(sim.offsets)
    frames: list[list[np.ndarray]] = [[] for _ in range(n_worlds)]
    max_speed = [0.0] * n_worlds
    grasp_error = [0.0] * n_worlds
    for k in range(steps):
        t = t0 if hold else t0 + (k + 1) * dt
        kin, pushers = _commanded(sim, plans, t, hold)
        sim.set_held(kin[0] if kin is not None else np.zeros(0, np.int64))
        sim.step(kin, pushers or None, settle_rate=settle_rate)
        if record_every and (k + 1) % record_every == 0:
            q = sim.positions()
            qd = sim.velocities()
            for w_i in range(n_worlds):
                o, n = sim.offsets[w_i], sim.counts[w_i]
                frames[w_i].append(q[o:o + n].copy())
                max_speed[w_i] = max(max_speed[w_i],
                                     float(np.linalg.norm(qd[o:o + n], axis=1).max()))
            if kin is not None:
                err = np.linalg.norm(q[kin[0]] - kin[1], axis=1)
                for w_i in range(n_worlds):
                    o, n = sim.offsets[w_i], sim.counts[w_i]
                    mine = (kin[0] >= o) & (kin[0] < o + n)
                    if mine.any():
                        grasp_error[w_i] = max(grasp_error[w_i], float(err[mine].max()))
    return Recorded(tuple(tuple(f) for f in frames), tuple(max_speed), tuple(grasp_error))


def _commanded(sim: ClothSim, plans: list[ActionPlan | None], t: float, hold: bool):
    """The held particles' commanded state at time ``t`` (global ids, positions,
    velocities; None when nothing is held) and the pushers' poses."""
    ids, pos, vel, pushers = [], [], [], []
    for w_i, plan in enumerate(plans):
        if plan is None:
            continue
        off = sim.offsets[w_i]
        if plan.kind == "push":
            p, quat, v = plan.pusher_pose(t)
            pushers.append((w_i, p, quat, 0.0 * v if hold else v))
        elif plan.held_now(t):
            gp = plan.grasp_points(t)
            gv = 0.0 * plan.grasp_points(t) if hold else plan.grasp_velocities(t)
            for g_i, held in enumerate(plan.held):
                shift = gp[g_i] - plan.start[g_i]
                ids.append(held + off)
                pos.append(plan.held_start[g_i] + shift)
                vel.append(np.tile(gv[g_i], (len(held), 1)))
    if not ids:
        return None, pushers
    return (np.concatenate(ids), np.concatenate(pos), np.concatenate(vel)), pushers


def record_quasi_static(config: ClothConfig, sim: ClothSim, plans: list[ActionPlan],
                        per_frame: int) -> Recorded:
    """Each stored frame: move the grippers (or pusher) on to that frame's pose over one
    frame interval, then hold them there while the cloth settles (damped) to rest."""
    dt = sim.settings.substep_s
    check = _REST_CHECK_STEPS
    max_checks = int(np.ceil(config.quasi_static_settle_s / (check * dt)))
    rate = config.quasi_static_damping
    rec = Recorded.nothing(len(plans))
    for f in range(1, config.num_frames):
        t0 = (f - 1) * per_frame * dt
        run_phase(sim, plans, per_frame, t0=t0, settle_rate=rate)
        t_f = f * per_frame * dt
        for _ in range(max_checks):
            free = sim.model.particle_mass.numpy() > 0
            speed = np.linalg.norm(sim.velocities()[free], axis=1)
            if not len(speed) or speed.max() < config.quasi_static_rest_mps:
                break
            run_phase(sim, plans, check, t0=t_f, hold=True, settle_rate=rate)
        # the stored frame, as run_phase records it (with the hold's kinematic state)
        rec = rec.then(run_phase(sim, plans, 1, t0=t_f, hold=True, record_every=1,
                                 settle_rate=rate))
    return rec
