"""Sampling a cloth episode: the world (garment, material, initial pose, action) and the
action plans, drawn from the episode's rng.

Both are frozen: what the simulation learns later (the recorded frames, the settled
positions a plan starts from) goes into :class:`generators.cloth.recording.ClothRecording`
or into a plan sampled from those positions, never back into the world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.cloth.actions import ActionPlan, Pusher, grasp_candidates, held_patch
from generators.cloth.config import ClothConfig
from generators.cloth.garments import Garment, make_garment
from generators.cloth.sim import ClothMaterial
from generators.mathutil import log_uniform, uniform
from pz_dataset.geometry import axis_angle_to_matrix

__all__ = ["ClothWorld", "maybe_prefold", "sample_action", "sample_plan", "sample_world"]


@dataclass(frozen=True)
class ClothWorld:
    """One episode's sampled scene, before any simulation.

    Attributes:
        rng: the episode's generator; the plans, the textures and the observer draw
            from it after the world.
        kind: the garment kind (towel, tshirt, shorts).
        garment: the garment's rest mesh.
        material: its physical parameters.
        initial: its initial world positions [m], shape (V, 3).
        physics: the sampled facts recorded into the episode's ``meta["physics"]``.
        action: fold, lift, drop or push.
        pusher_radius_m: the pusher capsule's radius (push), else 0.
        pusher_half_length_m: half its cylinder length (push), else 0.
    """

    rng: np.random.Generator
    kind: str
    garment: Garment
    material: ClothMaterial
    initial: np.ndarray
    physics: dict
    action: str
    pusher_radius_m: float = 0.0
    pusher_half_length_m: float = 0.0


def sample_world(config: ClothConfig, rng: np.random.Generator) -> ClothWorld:
    """The garment, its material, its initial pose and the action, drawn from ``rng``
    (which the world keeps for the plan, the textures and the observer)."""
    kind = str(rng.choice(list(config.subtypes)))
    g = make_garment(kind, config.garment, rng)
    density = uniform(rng, config.density)
    stretch = log_uniform(rng, config.stretch)
    bending = log_uniform(rng, config.bending)
    damping = log_uniform(rng, config.damping)
    drag = uniform(rng, config.drag)
    friction = uniform(rng, config.friction)
    mat = ClothMaterial(density=density, stretch=stretch,
                        shear=stretch * uniform(rng, config.shear_ratio), bending=bending,
                        damping=damping, drag=drag, friction=friction)
    # initial pose: wrinkled, tilted, turned, lifted
    crumpled = bool(rng.random() < config.crumple_probability)
    amp = uniform(rng, config.wrinkle_crumpled_m if crumpled else config.wrinkle_flat_m)
    v = g.vertices.copy()
    for _ in range(3):
        k = rng.normal(size=2) * rng.uniform(4.0, 14.0)
        v[:, 2] += amp / 3 * np.sin(v[:, :2] @ k + rng.uniform(0, 2 * np.pi))
    yaw = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    tilt = np.deg2rad(uniform(rng, config.tilt_deg))
    R = axis_angle_to_matrix(axis * tilt) @ axis_angle_to_matrix(
        np.array([0.0, 0.0, rng.uniform(0, 2 * np.pi)]))
    v = v @ R.T
    v[:, 2] += uniform(rng, config.drop_height_m) + config.sim.particle_radius_m - v[:, 2].min()
    v[:, :2] += rng.uniform(-0.05, 0.05, 2)
    action = str(rng.choice(list(config.actions)))
    radius, half = ((uniform(rng, config.pusher_radius_m),
                     uniform(rng, config.pusher_half_length_m))
                    if action == "push" else (0.0, 0.0))
    physics = {"garment": kind, "garment_params": g.params, "material": mat.as_dict(),
               "crumpled": crumpled, "wrinkle_m": amp, "tilt_deg": float(np.rad2deg(tilt)),
               "action": action, "action_mode": config.action_mode,
               "num_particles": len(g.vertices),
               "num_triangles": len(g.faces)}
    return ClothWorld(rng, kind, g, mat, v, physics, action, radius, half)


def maybe_prefold(config: ClothConfig, world: ClothWorld, q: np.ndarray) -> ActionPlan | None:
    """With ``prefold_probability``, an unrecorded fold of the settled garment at
    positions ``q`` (V, 3); else None."""
    if world.rng.random() < config.prefold_probability:
        return sample_plan(config, world, q, "fold", config.prefold_s)
    return None


def sample_action(config: ClothConfig, world: ClothWorld, q: np.ndarray) -> ActionPlan:
    """The recorded action's plan, from the settled positions ``q`` (V, 3): its motion
    lasts ``action_fraction`` of the recording."""
    span = (config.num_frames - 1) / config.fps
    duration = span * uniform(world.rng, config.action_fraction)
    return sample_plan(config, world, q, world.action, duration)


def sample_plan(config: ClothConfig, world: ClothWorld, q: np.ndarray, action: str,
                duration: float) -> ActionPlan:
    """A plan of ``action`` lasting ``duration`` [s] for the garment at positions ``q``
    (V, 3), drawn from the world's rng."""
    if action == "push":
        return _push_plan(config, world, q, duration)
    rng, g = world.rng, world.garment
    rest = g.vertices
    mode = str(rng.choice(list(config.grasp_modes)))
    cands = grasp_candidates(rest, g.faces, mode)
    n_grasp = 2 if (rng.random() < config.two_grasp_probability and len(cands) > 1) else 1
    first = int(rng.choice(cands))
    grasp = [first]
    if n_grasp == 2:
        # the second grasp: a candidate at a distance from the first (an adjacent
        # corner, say), not the farthest, so that the pair spans one side
        dist = np.linalg.norm(rest[cands, :2] - rest[first, :2], axis=1)
        far = cands[dist > 0.2 * dist.max() + 1e-9]
        if len(far):
            near_first = far[np.argsort(np.linalg.norm(rest[far, :2] - rest[first, :2],
                                                       axis=1))]
            grasp.append(int(near_first[int(rng.integers(min(3, len(near_first))))]))
    grasp_v = np.asarray(grasp, dtype=np.int64)
    held = tuple(held_patch(q, i, config.grasp_radius_m) for i in grasp_v)
    start = q[grasp_v].copy()
    params: dict = {"grasp_mode": mode}
    release = np.inf
    if action == "fold":
        params.update(_fold_params(config, rng, q, start))
    else:
        drift = rng.normal(size=2)
        drift = drift / np.linalg.norm(drift) * uniform(rng, config.lift_drift_m)
        params["lift_offset"] = np.array([*drift, uniform(rng, config.lift_height_m)])
        if action == "drop":
            # the lift ends at the release, the rest of the recording is the fall
            duration *= uniform(rng, config.release_fraction)
            release = duration
    return ActionPlan(action, grasp_v, held, start, tuple(q[h] for h in held), duration,
                      release, params)


def _push_plan(config: ClothConfig, world: ClothWorld, q: np.ndarray,
               duration: float) -> ActionPlan:
    rng = world.rng
    d_ang = rng.uniform(0, 2 * np.pi)
    d = np.array([np.cos(d_ang), np.sin(d_ang), 0.0])
    r = world.pusher_radius_m
    # start just outside the cloth, on the side opposite to the push direction
    c = q.mean(axis=0)
    back = float(((q - c) @ d).min())
    start = c + d * (back - r - 0.01)
    start[2] = r
    dist = uniform(rng, config.push_distance_m) + r
    return ActionPlan("push", np.zeros(0, np.int64), (), start[None], (), duration,
                      params={"direction": d.tolist(), "distance_m": dist},
                      pusher=Pusher(start, d, dist, r, world.pusher_half_length_m))


def _fold_params(config: ClothConfig, rng: np.random.Generator, q: np.ndarray,
                 start: np.ndarray) -> dict:
    """A fold line across the garment, at ``fold_ratio`` of the way from the grasp side,
    and the arc the grasp points follow over it."""
    c = q.mean(axis=0)
    m = start.mean(axis=0)
    axis = m[:2] - c[:2]
    axis = axis / max(np.linalg.norm(axis), 1e-9)
    proj = (q[:, :2] - c[:2]) @ axis
    s_grasp = float((m[:2] - c[:2]) @ axis)
    s_line = s_grasp - uniform(rng, config.fold_ratio) * (s_grasp - proj.min())
    mid = start.copy()
    sg = (start[:, :2] - c[:2]) @ axis
    mid[:, :2] = start[:, :2] - np.outer(sg - s_line, axis)
    mid[:, 2] = start[:, 2]
    return {"fold_mid": mid, "arc_height_ratio": uniform(rng, config.fold_arc_height),
            "end_lift_m": 0.01}
