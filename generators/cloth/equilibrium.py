"""Recording cloth worlds as static equilibria (``action_mode = "static_equilibrium"``).

The paper's cloth frames: given the action points' constraints, the other points are
solved for static equilibrium. Here every solve is a run of fully damped implicit VBD
steps (:meth:`ClothSim.relax`: one implicit step of ``equilibrium_step_s`` from rest,
then every velocity set to zero), a proximal descent on the elastic, gravity, table and
self-contact energy, warm-started from the previous frame's equilibrium. Between two
frames the grippers (or the pusher) move on along their commanded path by at most
``equilibrium_ramp_m`` per step, then stay at the frame's pose until no free particle
of any world moves by more than ``equilibrium_tolerance * g * step^2`` in a step, or
for at most ``equilibrium_max_steps`` steps.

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

from dataclasses import dataclass

import numpy as np

from generators.cloth.actions import ActionPlan
from generators.cloth.commands import command_table, held_runs
from generators.cloth.config import ClothConfig
from generators.cloth.sim import ClothSim, CommandTable

__all__ = ["GRAVITY", "Equilibrium", "equilibrium_figures", "ramp_steps", "solve_equilibrium"]

#: the gravity the residual is measured against [m/s^2] (the model's)
GRAVITY = 9.81


@dataclass(frozen=True)
class Equilibrium:
    """One world's equilibrium solve for one frame.

    Attributes:
        steps: relaxation steps run (the ramp's included).
        residual_max: the largest free particle's net force over its weight in the last
            step, ``|dx| / (g dt^2)``.
        residual_p99: its 99th percentile over the world's free particles.
        converged: ``residual_max`` is within the tolerance.
    """

    steps: int
    residual_max: float
    residual_p99: float
    converged: bool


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
    """The per-frame residuals as ``meta["physics"]["equilibrium"]``: the tolerance and
    step, and per stored frame the steps run, the largest and 99th-percentile residual
    (net force over weight) and whether it converged."""
    return {"step_s": config.equilibrium_step_s, "tolerance": config.equilibrium_tolerance,
            "steps": [e.steps for e in frames],
            "residual_max": [e.residual_max for e in frames],
            "residual_p99": [e.residual_p99 for e in frames],
            "converged": [e.converged for e in frames]}
