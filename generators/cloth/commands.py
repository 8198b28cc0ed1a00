"""The commanded kinematic state of the grippers and pushers over runs of substeps
(or relaxation steps): :func:`held_runs` splits a time line where a held set changes,
:func:`command_table` builds one run's :class:`CommandTable`."""

from __future__ import annotations

import numpy as np

from generators.cloth.actions import ActionPlan
from generators.cloth.sim import CommandTable

__all__ = ["command_table", "held_runs"]


def held_runs(plans: list[ActionPlan | None], t: np.ndarray) -> list[tuple[int, int]]:
    """The runs [a, b) of the substeps ending at times ``t`` during which every world
    holds the same particles (a world holds its grasps while
    :meth:`ActionPlan.held_now`, which changes only at a drop's release)."""
    held = np.zeros((len(plans), len(t)), dtype=bool)
    for w_i, plan in enumerate(plans):
        if plan is not None and plan.kind != "push":
            held[w_i] = t < plan.release_s
    change = np.flatnonzero((held[:, 1:] != held[:, :-1]).any(axis=0)) + 1
    edges = [0, *change.tolist(), len(t)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def command_table(offsets: list[int], plans: list[ActionPlan | None], t: np.ndarray,
                  hold: bool) -> CommandTable:
    """The commanded state of the substeps ending at times ``t`` (one run of
    :func:`held_runs`), vectorized over the substeps: row k holds the same float64
    numbers as a per-substep loop over the worlds' plans at ``t[k]`` (the oracle of
    tests/generators/test_cloth_commands.py)."""
    t = np.asarray(t, dtype=np.float64)
    steps = len(t)
    ids, pos, vel = [], [], []
    p_worlds, p_q, p_quat, p_qd = [], [], [], []
    for w_i, plan in enumerate(plans):
        if plan is None:
            continue
        off = offsets[w_i]
        if plan.kind == "push":
            c, quat, v = plan.pusher_poses(t)
            p_worlds.append(w_i)
            p_q.append(c)
            p_quat.append(quat)
            p_qd.append(0.0 * v if hold else v)
            continue
        held = t < plan.release_s
        if not held.any():
            continue
        if not held.all():
            raise ValueError("command_table needs a run of substeps with one held set "
                             "(held_runs)")
        gp = plan.grasp_points(t)  # (S, G, 3)
        gv = 0.0 * plan.grasp_points(t) if hold else plan.grasp_velocities(t)
        for g_i, h in enumerate(plan.held):
            shift = gp[:, g_i] - plan.start[g_i]  # (S, 3)
            ids.append(h + off)
            pos.append(plan.held_start[g_i][None] + shift[:, None])
            vel.append(np.broadcast_to(gv[:, g_i, None], (steps, len(h), 3)))
    free = CommandTable.free(steps)
    return CommandTable(
        np.concatenate(ids) if ids else free.held,
        np.concatenate(pos, axis=1) if ids else free.held_q,
        np.concatenate(vel, axis=1) if ids else free.held_qd,
        np.asarray(p_worlds, dtype=np.int64),
        np.stack(p_q, axis=1) if p_worlds else free.pusher_q,
        np.stack(p_quat) if p_worlds else free.pusher_quat,
        np.stack(p_qd, axis=1) if p_worlds else free.pusher_qd)
