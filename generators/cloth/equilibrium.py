"""Recording cloth worlds as static equilibria (``action_mode = "static_equilibrium"``).

The paper's cloth frames: given the action points' constraints, the other points are
solved for static equilibrium. ``equilibrium_solver = "newton"`` (the default) solves
each frame globally, by Newton's method on the garment's potential energy
(:mod:`generators.cloth.statics`; :func:`solve_static_path` and below, one world at a
time, no Newton model). ``equilibrium_solver = "vbd"``: every solve is a run of fully
damped implicit VBD steps (:meth:`ClothSim.relax`: one implicit step of
``equilibrium_step_s`` from rest, then every velocity set to zero), a proximal descent
on the elastic, gravity, table and self-contact energy, warm-started from the previous
frame's equilibrium. Between two frames the grippers (or the pusher) move on along their
commanded path by at most ``equilibrium_ramp_m`` per step, then stay at the frame's pose
until no free particle of any world moves by more than ``equilibrium_tolerance * g *
step^2`` in a step, or for at most ``equilibrium_max_steps`` steps.

A step of length ``dt`` from rest moves a particle of mass ``m`` by ``dt^2 / m`` times
the net force at its end (implicit Euler with zero start velocity), so the displacement
stands for the net force; the residual reported per frame is that force as a fraction
of the particle's weight, ``|dx| / (g dt^2)``, its largest and 99th-percentile value over
the free particles. A step that moves nothing leaves every vertex block at zero net
force: the equilibrium.

Dynamic time plays no part: drag and internal damping (velocity forces) vanish at rest,
and the settling before the recording, the pre-fold and a drop's fall after the release
are equilibria too (the released garment lies on the table at the next frame).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from generators.cloth.actions import ActionPlan
from generators.cloth.commands import command_table, held_runs
from generators.cloth.config import ClothConfig
from generators.cloth.sim import ClothSim, CommandTable
from generators.cloth.statics import Capsule, Friction, GarmentEnergy, newton_minimize

log = logging.getLogger(__name__)

__all__ = ["GRAVITY", "Equilibrium", "StaticWorld", "constraints_at", "equilibrium_figures",
           "jump_steps", "move_held", "ramp_steps", "solve_continued", "solve_equilibrium",
           "solve_static", "solve_static_path", "static_world"]

#: the gravity the residual is measured against [m/s^2] (the model's)
GRAVITY = 9.81
#: the global solve's table friction: the slip [m] up to which friction acts as a stiff
#: spring (static friction), beyond it as the sliding force mu N
FRICTION_SLIP_M = 1.0e-4
#: the global solve's self-contact stiffness [N/m] (its cubic penalty's k: a layer of
#: 1 mN per particle sinks about 0.2 mm into the 4 mm contact layer under it)
SELF_CONTACT_KE = 100.0
#: the global solve's unrecorded solves on the way between two frames (the grippers'
#: path) stop at this residual or after this many Newton iterations
PATH_TOLERANCE = 0.5
PATH_ITERATIONS = 15


@dataclass(frozen=True)
class Equilibrium:
    """One world's equilibrium solve for one frame.

    Attributes:
        steps: relaxation steps run (the ramp's included).
        residual_max: the largest free particle's net force over its weight in the last
            step, ``|dx| / (g dt^2)``.
        residual_p99: its 99th percentile over the world's free particles.
        converged: ``residual_max`` is within the tolerance.
        grasp_error_m: the global solve with IPC contact: the largest distance of a held
            particle from its commanded position (the grippers stop where going on would
            drag the cloth through itself); 0 otherwise.
    """

    steps: int
    residual_max: float
    residual_p99: float
    converged: bool
    grasp_error_m: float = 0.0


def ramp_steps(plans: list[ActionPlan | None], t0: float, t1: float, ramp_m: float) -> int:
    """Steps that move every commanded point from its pose at ``t0`` to that at ``t1``
    by at most ``ramp_m`` per step, along the path (at least 1)."""
    length = 0.0
    s = np.linspace(t0, t1, 33)
    for plan in plans:
        if plan is None:
            continue
        p = plan.grasp_points(s)  # (33, G, 3)
        length = max(length, float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum(axis=0)
                                   .max(initial=0.0)))
    return max(1, int(np.ceil(length / ramp_m - 1e-9)))


def solve_equilibrium(config: ClothConfig, sim: ClothSim, plans: list[ActionPlan | None],
                      t0: float, t1: float) -> tuple[list[Equilibrium], CommandTable | None]:
    """Move the constraints of ``plans`` (None: nothing held) from their pose at ``t0``
    to that at ``t1`` (:func:`ramp_steps` steps, held, at rest), then relax every world
    until its free particles' largest step is within the tolerance (all worlds step
    together until the last one is) or ``equilibrium_max_steps`` steps have run.
    Returns each world's :class:`Equilibrium` and the last command table loaded (its
    last row is the pose at ``t1``)."""
    dt = config.equilibrium_step_s
    tol_m = config.equilibrium_tolerance * GRAVITY * dt * dt
    # friction may creep a tenth of the tolerance per step (ClothSim.relax)
    eps = 0.1 * tol_m / dt
    n = ramp_steps(plans, t0, t1, config.equilibrium_ramp_m)
    t = t0 + (t1 - t0) * np.arange(1, n + 1) / n
    steps = 0
    table = None
    for a, b in held_runs(plans, t):
        table = command_table(sim.offsets, plans, t[a:b], hold=True)
        sim.command(table)
        for _ in range(b - a):
            sim.relax(dt, eps)
            steps += 1
    cap = max(config.equilibrium_max_steps, steps)
    while True:
        moved = sim.relax_world_moved()
        if (moved <= tol_m).all() or steps >= cap:
            break
        sim.relax(dt, eps)
        steps += 1
    per_particle = sim.relax_moved()
    free = sim.free_mask()
    out = []
    for o, c in zip(sim.offsets, sim.counts, strict=True):
        d = per_particle[o:o + c][free[o:o + c]]
        r = d / (GRAVITY * dt * dt) if len(d) else np.zeros(1)
        worst = float(r.max())
        out.append(Equilibrium(steps, worst, float(np.percentile(r, 99)),
                               worst <= config.equilibrium_tolerance))
    return out, table


def equilibrium_figures(config: ClothConfig, frames: list[Equilibrium]) -> dict:
    """The per-frame residuals as ``meta["physics"]["equilibrium"]``: the solver, the
    tolerance and step, and per stored frame the steps run (VBD relaxation steps or
    Newton iterations), the largest and 99th-percentile residual (net force over
    weight) and whether it converged; the global solve adds its self-contact model
    (``contact``: ``penalty`` or ``ipc``)."""
    out = {"solver": config.equilibrium_solver, "step_s": config.equilibrium_step_s,
           "tolerance": config.equilibrium_tolerance,
           "steps": [e.steps for e in frames],
           "residual_max": [e.residual_max for e in frames],
           "residual_p99": [e.residual_p99 for e in frames],
           "converged": [e.converged for e in frames]}
    if config.equilibrium_solver == "newton":
        out["contact"] = config.equilibrium_contact
    return out


# -- the global solve (equilibrium_solver = "newton", generators/cloth/statics.py) -------

@dataclass
class StaticWorld:
    """One world's garment energy for the global solve, its current equilibrium
    positions (V, 3), its cloth-table friction coefficient and the table's normal force
    on each particle there (V,) [N]."""

    energy: GarmentEnergy
    x: np.ndarray
    friction: float
    normal: np.ndarray
    #: ``equilibrium_extrapolate``: the time of ``x`` and the equilibrium before it (at
    #: an earlier time) with its time; None before the first solve
    t: float | None = None
    x_prev: np.ndarray | None = None
    t_prev: float | None = None

    def history(self) -> tuple:
        """The positions, normal forces and times, for :meth:`restore`."""
        return (self.x.copy(), self.normal.copy(), self.t, self.x_prev, self.t_prev)

    def restore(self, state: tuple) -> None:
        self.x, self.normal, self.t, self.x_prev, self.t_prev = state


def static_world(config: ClothConfig, world) -> StaticWorld:
    """The :class:`StaticWorld` of a sampled :class:`~generators.cloth.sampling.ClothWorld`
    at its initial pose: its material as Newton's VBD takes it (stretch as ``tri_ke``,
    shear as ``tri_ka``, the hinge stiffness of the bending stiffness), the table and
    pusher contact of ``config.sim`` (``contact_ke``, ``particle_radius_m``) and its
    self-contact at ``self_contact_margin_m`` with the same stiffness."""
    m, s = world.material, config.sim
    energy = GarmentEnergy(world.garment.vertices, world.garment.faces, stretch=m.stretch,
                           shear=m.shear, bending=m.bending, density=m.density,
                           particle_radius_m=s.particle_radius_m, contact_ke=s.contact_ke,
                           thickness_m=s.self_contact_margin_m, self_ke=SELF_CONTACT_KE,
                           contact=config.equilibrium_contact,
                           barrier_load=config.equilibrium_barrier_load,
                           assembly=config.equilibrium_assembly)
    return StaticWorld(energy, np.asarray(world.initial, dtype=np.float64).copy(),
                       float(m.friction), np.zeros(energy.n))


def constraints_at(plan: ActionPlan | None, t: float
                   ) -> tuple[np.ndarray, np.ndarray, Capsule | None]:
    """The held particles (cloth-local ids) and their commanded positions at time ``t``
    (as :func:`~generators.cloth.commands.command_table` places them) and the pusher's
    capsule (None without one)."""
    none = (np.zeros(0, np.int64), np.zeros((0, 3)), None)
    if plan is None:
        return none
    if plan.kind == "push":
        c, _, _ = plan.pusher_pose(float(t))
        d = plan.pusher.direction
        axis = np.array([-d[1], d[0], 0.0])
        axis /= np.linalg.norm(axis)
        return (none[0], none[1], Capsule(np.asarray(c, dtype=np.float64), axis,
                                          plan.pusher.half_length_m, plan.pusher.radius_m))
    if not plan.held_now(float(t)):
        return none
    gp = plan.grasp_points(np.asarray([float(t)]))[0]  # (G, 3)
    ids = np.concatenate(plan.held)
    pos = np.concatenate([plan.held_start[g] + (gp[g] - plan.start[g])
                          for g in range(len(plan.held))])
    return ids.astype(np.int64), pos, None


def solve_static(config: ClothConfig, sw: StaticWorld, plan: ActionPlan | None, t: float,
                 rounds: int = 3, tolerance: float | None = None,
                 max_iterations: int | None = None) -> Equilibrium:
    """One equilibrium of ``sw`` under ``plan``'s constraints at time ``t``, from its
    current positions, which it replaces (and its table normal forces).

    Friction is lagged (:class:`~generators.cloth.statics.Friction`): the free particles
    on the table now resist slipping from where they are with ``mu`` times their normal
    force now; a particle that leaves the table in the solve loses its friction and the
    frame is solved again from there (at most ``rounds`` solves). ``tolerance`` and
    ``max_iterations`` default to the config's."""
    tol = config.equilibrium_tolerance if tolerance is None else tolerance
    cap_its = config.equilibrium_newton_iterations if max_iterations is None else max_iterations
    e = sw.energy
    ids, pos, cap = constraints_at(plan, t)
    free = np.ones(e.n, dtype=bool)
    free[ids] = False
    on = np.flatnonzero(free & (sw.normal > 0))
    mu_n = sw.friction * sw.normal[on]
    entry = sw.x
    start = _extrapolated(sw, t, free) if config.equilibrium_extrapolate else None
    x, its = move_held(config, sw, ids, pos, free, cap, start)
    grasp = float(np.linalg.norm(x[ids] - pos, axis=1).max()) if len(ids) else 0.0
    for k in range(rounds):
        fr = Friction(on, sw.x[on, :2].copy(), mu_n, FRICTION_SLIP_M)
        out = newton_minimize(e, x, free, tolerance=tol, max_iterations=cap_its,
                              capsule=cap, friction=fr, proximal_s=config.equilibrium_step_s,
                              max_move_m=config.equilibrium_jump_m)
        its += out.iterations
        x = out.x
        left = out.normal[on] <= 0
        if not left.any() or k == rounds - 1:
            break
        on, mu_n = on[~left], mu_n[~left]
    if sw.t is None or t != sw.t:
        sw.x_prev, sw.t_prev, sw.t = entry, sw.t, float(t)
    sw.x = x
    sw.normal = out.normal
    res = out.residual
    worst = float(res.max()) if res.size else 0.0
    return Equilibrium(its, worst, float(np.percentile(res, 99)) if res.size else 0.0,
                       worst <= tol and grasp <= config.max_grasp_error_m, grasp)


#: IPC contact: the held particles' move to a frame's pose is cut into at most this many
#: collision-free pieces, the free particles relaxed between two
HELD_PIECES = 8


def _extrapolated(sw: StaticWorld, t: float, free: np.ndarray) -> np.ndarray | None:
    """``equilibrium_extrapolate``: the start of a solve at time ``t`` after the
    equilibria at ``sw.t_prev`` and ``sw.t``: the free particles off the table moved on
    by the last solve's motion, scaled by the ratio of the time steps (at most 1), kept
    above the table and, with IPC contact, cut by continuous collision detection (0.9
    of the collision-free fraction; none where a pair would end within dmin). None where
    there is nothing to extrapolate (the first solve, the same time again, a step
    back)."""
    if sw.x_prev is None or sw.t is None or sw.t_prev is None or not sw.t > sw.t_prev:
        return None
    scale = min(1.0, (float(t) - sw.t) / (sw.t - sw.t_prev))
    if not scale > 0:
        return None
    moving = free & (sw.normal <= 0)
    d = np.zeros_like(sw.x)
    d[moving] = scale * (sw.x[moving] - sw.x_prev[moving])
    if not np.abs(d).max(initial=0.0) > 0:
        return None
    r = sw.energy.radius
    cand = sw.x + d
    cand[moving, 2] = np.maximum(cand[moving, 2], r)
    b = sw.energy.barrier
    if b is not None:
        frac = min(1.0, b.step_fraction(sw.x, cand))
        if frac < 1.0:
            cand = sw.x + 0.9 * frac * (cand - sw.x)
        if not frac > 0 or not b.min_distance(cand) > b.dmin:
            return None
    return cand


def move_held(config: ClothConfig, sw: StaticWorld, ids: np.ndarray, pos: np.ndarray,
               free: np.ndarray, cap: Capsule | None, start: np.ndarray | None = None
               ) -> tuple[np.ndarray, int]:
    """The start of a solve: ``sw``'s positions with the held particles ``ids`` moved to
    ``pos``, and the Newton iterations spent on the way. With the penalty contact they
    jump there. With IPC contact they move as far as no pair of the mesh comes to the
    barrier's ``dmin`` on the way (continuous collision detection, the free particles
    standing still), then the free particles relax (to :data:`PATH_TOLERANCE`, at most
    :data:`PATH_ITERATIONS` iterations) and the held ones go on, at most
    :data:`HELD_PIECES` times; where they still fall short the grippers stop there (the
    cloth would have to pass through itself) and the caller reports the grasp error.
    ``start``: the positions to move from instead of ``sw.x``."""
    x = (sw.x if start is None else start).copy()
    b = sw.energy.barrier
    if b is None or not len(ids):
        x[ids] = pos
        return x, 0
    its = 0
    for _ in range(HELD_PIECES):
        target = x.copy()
        target[ids] = pos
        frac = b.step_fraction(x, target)
        if frac >= 1.0 and b.min_distance(target) > b.dmin:
            return target, its
        frac = min(frac, 1.0)
        if frac <= 1e-6:
            break
        # the detection's distance tolerance: a move it allows may still end a hair
        # within dmin of a pair pressed against the barrier, so the move is halved
        # until every pair is above dmin
        step = 0.9 * frac
        for _ in range(20):
            trial = x.copy()
            trial[ids] = x[ids] + step * (pos - x[ids])
            if b.min_distance(trial) > b.dmin:
                break
            step *= 0.5
        else:
            break
        x = trial
        out = newton_minimize(sw.energy, x, free, tolerance=PATH_TOLERANCE,
                              max_iterations=PATH_ITERATIONS, capsule=cap,
                              proximal_s=config.equilibrium_step_s,
                              max_move_m=config.equilibrium_jump_m)
        x, its = out.x, its + out.iterations
    log.debug("held particles %.4g m short of their pose (the step would cross the cloth)",
              float(np.linalg.norm(x[ids] - pos, axis=1).max()))
    return x, its


def jump_steps(config: ClothConfig, plan: ActionPlan | None, t0: float, t1: float) -> int:
    """Solves between the poses at ``t0`` and ``t1``: the grippers move by at most
    ``equilibrium_jump_m`` between two, a pusher by at most that or half its radius
    (a particle it covers is then pushed out on its front side)."""
    if plan is None or t1 <= t0:
        return 1
    jump = config.equilibrium_jump_m
    if plan.kind == "push":
        jump = min(jump, 0.5 * plan.pusher.radius_m)
    return ramp_steps([plan], t0, t1, jump)


def solve_static_path(config: ClothConfig, sw: StaticWorld, plan: ActionPlan | None,
                      t0: float, t1: float, splits: int = 2) -> Equilibrium:
    """The equilibrium at ``t1`` reached from the one at ``t0`` through
    :func:`jump_steps` solves at evenly spaced times. The solves before the last are
    the path only (unrecorded): they stop at :data:`PATH_TOLERANCE` or after
    :data:`PATH_ITERATIONS` iterations. The last is solved to the config's tolerance
    (going on from where it ended, :func:`solve_continued`); if it does not converge,
    the last jump is redone from where it started as two of half the jump (at most
    ``splits`` times over). Returns the last solve's figures with every Newton
    iteration run counted in ``steps``."""
    n = jump_steps(config, plan, t0, t1)
    ts = t0 + (t1 - t0) * np.arange(n + 1) / n
    steps = 0
    for b in ts[1:-1]:
        steps += solve_static(config, sw, plan, float(b), tolerance=PATH_TOLERANCE,
                              max_iterations=PATH_ITERATIONS).steps
    last = _solve_span(config, sw, plan, float(ts[-2]), float(ts[-1]), splits)
    return Equilibrium(steps + last.steps, last.residual_max, last.residual_p99,
                       last.converged, last.grasp_error_m)


def solve_continued(config: ClothConfig, sw: StaticWorld, plan: ActionPlan | None,
                    t: float) -> Equilibrium:
    """:func:`solve_static` at time ``t``; while it ends short of the tolerance, at most
    ``equilibrium_continue_solves`` more solves from where the last ended (its friction
    lagged there, a fresh Levenberg-Marquardt term and iteration budget). Returns the
    last solve's figures with every solve's Newton iterations in ``steps``."""
    eq = solve_static(config, sw, plan, t)
    steps = eq.steps
    for _ in range(config.equilibrium_continue_solves):
        if eq.converged:
            break
        log.debug("equilibrium at t=%.4f not reached (residual %.3g): going on", t,
                  eq.residual_max)
        eq = solve_static(config, sw, plan, t)
        steps += eq.steps
    return Equilibrium(steps, eq.residual_max, eq.residual_p99, eq.converged,
                       eq.grasp_error_m)


def _solve_span(config: ClothConfig, sw: StaticWorld, plan: ActionPlan | None, ta: float,
                tb: float, splits: int) -> Equilibrium:
    start = sw.history()
    eq = solve_continued(config, sw, plan, tb)
    if eq.converged or splits == 0 or plan is None or tb <= ta:
        return eq
    log.debug("equilibrium at t=%.4f not reached (residual %.3g): halving the jump", tb,
              eq.residual_max)
    sw.restore(start)
    tm = 0.5 * (ta + tb)
    first = solve_static(config, sw, plan, tm, tolerance=PATH_TOLERANCE,
                         max_iterations=PATH_ITERATIONS)
    second = _solve_span(config, sw, plan, tm, tb, splits - 1)
    return Equilibrium(eq.steps + first.steps + second.steps, second.residual_max,
                       second.residual_p99, second.converged, second.grasp_error_m)
