"""Cloth: towels, t-shirts and shorts on Newton (VBD solver): ``pz generate cloth``.

A procedural garment (``garments.py``) is dropped from a random pose onto the
table (the plane z = 0) and settles, flat or crumpled, optionally pre-folded;
then one or two grippers fold, lift or drop it, or a kinematic pusher slides it
(``actions.py``), while T frames are recorded. Newton's VBD solver (on Warp)
integrates the cloth with self-contact (``sim.py``; ``sim.solver=style3d`` selects
Newton's Style3D solver instead); the shared observer renders and tracks the
deforming mesh. The grasp (or pusher) paths are the conditioning tracks, with
``cond_idx = -1``; gripper and pusher poses are the ``actuators``.

Many episodes can share one Newton model as separate worlds
(:meth:`ClothGenerator.simulate_batch`, ``--set worlds=K``): on a GPU
(``--set sim.device=cuda:0``) that is how throughput is had.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from generators.cloth.actions import (
    ACTIONS,
    GRASP_MODES,
    ActionPlan,
    grasp_candidates,
    held_patch,
)
from generators.cloth.garments import KINDS, GarmentConfig, make_garment
from generators.cloth.quality import edge_strain, mesh_edges, self_intersections
from generators.cloth.sim import ClothMaterial, ClothSim, SimSettings, WorldSpec
from generators.common import floor_object
from generators.contract import GeneratorConfig, Simulated
from generators.episodes import EpisodeGenerator
from generators.mathutil import log_uniform, uniform
from pz_dataset.config import (
    FRACTION,
    ORDERED,
    POSITIVE,
    FractionRange,
    NonNegative,
    NonNegativeInt,
    NonNegativeRange,
    Positive,
    PositiveInt,
    PositiveRange,
    Probability,
    Range,
)
from pz_dataset.errors import Rejected
from pz_dataset.geometry import axis_angle_to_matrix
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory

__all__ = ["GENERATOR", "ClothConfig", "ClothGenerator"]

log = logging.getLogger(__name__)

ACTION_MODES = ("dynamic", "quasi_static")


@dataclass
class ClothConfig(GeneratorConfig):
    """Garments on a table, grasped and folded, lifted, dropped or pushed.

    Ranges are ``[low, high]``, uniform unless marked log-uniform.
    """

    #: garment kinds to draw from (towel, tshirt, shorts)
    subtypes: tuple[str, ...] = KINDS
    #: garment shapes and mesh resolution
    garment: GarmentConfig = field(default_factory=lambda: GarmentConfig(target_vertices=1100))
    #: actions to draw from (fold, lift, drop, push)
    actions: tuple[str, ...] = ACTIONS
    #: where grippers grasp (corner, edge, keypoint, random)
    grasp_modes: tuple[str, ...] = ("corner", "keypoint", "edge", "random")
    #: probability of two grippers instead of one (fold, lift, drop)
    two_grasp_probability: Probability = 0.5
    #: the gripper holds the particles within this distance of the grasped vertex [m]
    grasp_radius_m: NonNegative = 0.02
    #: the motion lasts this fraction of the recording ((T - 1) / fps)
    action_fraction: Annotated[tuple[float, float], ORDERED, POSITIVE, FRACTION] = (0.7, 0.9)
    #: dynamic: the cloth moves with the grippers in real time; quasi_static: every
    #: stored frame is the cloth's static equilibrium with the grippers (or pusher) held
    #: at that frame's pose (the paper's actions; docs/generators.md)
    action_mode: str = "dynamic"
    #: quasi_static: at each stored frame the cloth settles, its velocities damped at
    #: this rate [1/s], until no particle is faster than quasi_static_rest_mps [m/s] or
    #: for at most quasi_static_settle_s [s]
    quasi_static_damping: Positive = 30.0
    quasi_static_rest_mps: Positive = 0.01
    quasi_static_settle_s: NonNegative = 0.3
    #: fold: arc height over half the fold distance; fold position along the garment
    fold_arc_height: NonNegativeRange = (0.6, 1.0)
    fold_ratio: FractionRange = (0.35, 0.65)
    #: lift and drop: height gained [m] and horizontal drift [m]
    lift_height_m: NonNegativeRange = (0.12, 0.35)
    lift_drift_m: NonNegativeRange = (0.0, 0.15)
    #: drop: the lift ends and the grippers open at this fraction of the motion time
    release_fraction: FractionRange = (0.45, 0.65)
    #: push: pusher radius, half length and push distance [m]
    pusher_radius_m: PositiveRange = (0.015, 0.03)
    pusher_half_length_m: PositiveRange = (0.08, 0.18)
    push_distance_m: NonNegativeRange = (0.08, 0.2)
    #: material: areal density [kg/m^2]
    density: PositiveRange = (0.1, 0.4)
    #: membrane stretch stiffness [N/m], log-uniform; shear stiffness as a fraction of it
    stretch: PositiveRange = (3.0e2, 3.0e3)
    shear_ratio: PositiveRange = (0.05, 0.5)
    #: plate bending stiffness B [N m] (Style3D edge_aniso_ke; VBD hinges get
    #: 1.5 B / (h1 + h2), docs/generators.md), log-uniform
    bending: PositiveRange = (1.0e-6, 5.0e-5)
    #: internal damping: velocity relaxation towards the neighbours' mean [1/s], log-uniform
    damping: PositiveRange = (1.0, 30.0)
    #: air drag 0.5 rho_air C_d [N s^2/m^4] on the velocity normal to the cloth, relative
    #: to still air (0.2 to 1.2: C_d 0.33 to 2 at 1.2 kg/m^3)
    drag: NonNegativeRange = (0.2, 1.2)
    #: cloth-table friction coefficient
    friction: NonNegativeRange = (0.3, 1.0)
    #: initial pose: height of the lowest point above the table [m], tilt [deg]
    drop_height_m: NonNegativeRange = (0.02, 0.12)
    tilt_deg: Range = (0.0, 15.0)
    #: probability of a crumpled start (large wrinkles) instead of a nearly flat one
    crumple_probability: Probability = 0.4
    #: wrinkle amplitude [m] of flat and of crumpled starts
    wrinkle_flat_m: NonNegativeRange = (0.0, 0.01)
    wrinkle_crumpled_m: NonNegativeRange = (0.03, 0.08)
    #: probability of folding the garment once (unrecorded) before the recording
    prefold_probability: Probability = 0.2
    #: settling time before the recording (and again after a pre-fold) [s]
    settle_s: NonNegative = 0.6
    #: quality gates: deepest particle under the table [m]; 99th-percentile edge strain;
    #: self-intersecting edge-triangle pairs at the last frame; grasp deviation [m]
    max_below_table_m: NonNegative = 0.002
    max_strain: Positive = 0.15
    max_self_intersections: NonNegativeInt = 40
    max_grasp_error_m: NonNegative = 1.0e-4
    #: largest particle speed during the simulation [m/s] (explosion)
    max_speed_mps: Positive = 15.0
    #: episodes simulated together as separate worlds of one Newton model
    worlds: PositiveInt = 1
    #: solver settings (substep, iterations, self-contact, device)
    sim: SimSettings = field(default_factory=SimSettings)
    #: half side of the table square [m]
    table_half_m: Positive = 1.5

    def validate(self) -> None:
        super().validate()
        for name, known in (("subtypes", KINDS), ("actions", ACTIONS),
                            ("grasp_modes", GRASP_MODES)):
            value = getattr(self, name)
            if not value or set(value) - set(known):
                raise ValueError(f"{name} must be a non-empty subset of {list(known)}, "
                                 f"got {list(value)}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {list(ACTION_MODES)}, "
                             f"got {self.action_mode!r}")
        steps = 1.0 / (self.fps * self.sim.substep_s)
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"1 / (fps * sim.substep_s) = {steps:.4f} must be a whole number")
        self.garment.validate()
        self.sim.validate()


@dataclass
class _World:
    """One episode's sampled scene and, after simulation, its recorded motion."""

    rng: np.random.Generator
    kind: str
    garment: object
    material: ClothMaterial
    initial: np.ndarray
    physics: dict
    action: str
    pusher: tuple[float, float] = (0.0, 0.0)
    plan: ActionPlan | None = None
    prefold: ActionPlan | None = None
    frames: list = field(default_factory=list)
    grasp_error: float = 0.0
    max_speed: float = 0.0


class ClothGenerator(EpisodeGenerator):
    """Generator object registered as ``cloth``."""

    __test__ = False
    name = "cloth"
    version = "1.0.0"
    category = "deformable"
    config_cls = ClothConfig
    packages = ("newton", "warp", "scipy")

    def simulate(self, config: ClothConfig, rng: np.random.Generator) -> Simulated:
        """One episode: :meth:`simulate_batch` with one world."""
        result = self.simulate_batch(config, [rng])[0]
        if isinstance(result, Rejected):
            raise result
        return result

    def simulate_batch(self, config: ClothConfig,
                       rngs: list[np.random.Generator]) -> list[Simulated | Rejected]:
        """Simulate one episode per rng together, one world each, in one Newton model.
        Returns the Simulated or the Rejected of each, in order; the timings are the
        batch's divided by its size."""
        worlds = [self.sample_world(config, rng) for rng in rngs]
        timings = self.run_worlds(config, worlds)
        timings = {k: v / len(worlds) for k, v in timings.items()}
        out: list[Simulated | Rejected] = []
        for w in worlds:
            try:
                out.append(self._simulated(config, w, timings))
            except Rejected as r:
                out.append(r)
        return out

    def sheet_variants(self, config: ClothConfig) -> list[tuple[str, ClothConfig]]:
        """One contact-sheet tile per garment kind and action (``pz sheet cloth``)."""
        return [(f"{kind} {action}", dataclasses.replace(config, subtypes=(kind,),
                                                         actions=(action,)))
                for kind in config.subtypes for action in config.actions]

    # -- sampling ----------------------------------------------------------------------
    def sample_world(self, config: ClothConfig, rng: np.random.Generator) -> _World:
        """The garment, its material, its initial pose and the action, drawn from ``rng``
        (which the world keeps for the plan, the textures and the observer)."""
        kind = str(rng.choice(list(config.subtypes)))
        g = make_garment(kind, config.garment, rng)
        mat = ClothMaterial(
            density=uniform(rng, config.density), stretch=log_uniform(rng, config.stretch),
            bending=log_uniform(rng, config.bending), damping=log_uniform(rng, config.damping),
            drag=uniform(rng, config.drag), friction=uniform(rng, config.friction))
        mat.shear = mat.stretch * uniform(rng, config.shear_ratio)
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
        pusher = ((uniform(rng, config.pusher_radius_m), uniform(rng, config.pusher_half_length_m))
                  if action == "push" else (0.0, 0.0))
        physics = {"garment": kind, "garment_params": g.params, "material": mat.as_dict(),
                   "crumpled": crumpled, "wrinkle_m": amp, "tilt_deg": float(np.rad2deg(tilt)),
                   "action": action, "action_mode": config.action_mode,
                   "num_particles": len(g.vertices),
                   "num_triangles": len(g.faces)}
        return _World(rng, kind, g, mat, v, physics, action, pusher)

    def _plan(self, config: ClothConfig, w: _World, q: np.ndarray, action: str,
              duration: float) -> ActionPlan:
        rng, g = w.rng, w.garment
        rest = g.vertices
        if action == "push":
            d_ang = rng.uniform(0, 2 * np.pi)
            d = np.array([np.cos(d_ang), np.sin(d_ang), 0.0])
            r, half = w.pusher
            # start just outside the cloth, on the side opposite to the push direction
            c = q.mean(axis=0)
            back = float(((q - c) @ d).min())
            start = c + d * (back - r - 0.01)
            start[2] = r
            dist = uniform(rng, config.push_distance_m) + r
            plan = ActionPlan("push", np.zeros(0, np.int64), [], start[None], duration,
                              params={"direction": d.tolist(), "distance_m": dist},
                              pusher=(start, d, dist, r, half))
            return plan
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
        held = [held_patch(q, i, config.grasp_radius_m) for i in grasp_v]
        start = q[grasp_v].copy()
        params: dict = {"grasp_mode": mode}
        release = np.inf
        if action == "fold":
            c = q.mean(axis=0)
            m = start.mean(axis=0)
            axis = m[:2] - c[:2]
            axis = axis / max(np.linalg.norm(axis), 1e-9)
            # fold line across the garment, at fold_ratio of the way from the grasp side
            proj = (q[:, :2] - c[:2]) @ axis
            s_grasp = float((m[:2] - c[:2]) @ axis)
            s_line = s_grasp - uniform(rng, config.fold_ratio) * (s_grasp - proj.min())
            mid = start.copy()
            sg = (start[:, :2] - c[:2]) @ axis
            mid[:, :2] = start[:, :2] - np.outer(sg - s_line, axis)
            mid[:, 2] = start[:, 2]
            params.update(fold_mid=mid, arc_height_ratio=uniform(rng, config.fold_arc_height),
                          end_lift_m=0.01)
        else:
            drift = rng.normal(size=2)
            drift = drift / np.linalg.norm(drift) * uniform(rng, config.lift_drift_m)
            params["lift_offset"] = np.array([*drift, uniform(rng, config.lift_height_m)])
            if action == "drop":
                # the lift ends at the release, the rest of the recording is the fall
                duration *= uniform(rng, config.release_fraction)
                release = duration
        return ActionPlan(action, grasp_v, held, start, duration, release, params)

    # -- simulation --------------------------------------------------------------------
    def _run_phase(self, sim: ClothSim, worlds: list[_World], plans: list[ActionPlan | None],
                   steps: int, t0: float = 0.0, record_every: int = 0,
                   hold: bool = False, settle_rate: float = 0.0) -> None:
        """``steps`` substeps from time ``t0``; with ``hold`` the grippers and pusher stay
        at their pose of ``t0`` at rest; ``settle_rate`` as in :meth:`ClothSim.step`."""
        dt = sim.settings.substep_s
        for k in range(steps):
            t = t0 if hold else t0 + (k + 1) * dt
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
            held_ids = np.concatenate(ids) if ids else np.zeros(0, np.int64)
            sim.set_held(held_ids)
            kin = (held_ids, np.concatenate(pos), np.concatenate(vel)) if ids else None
            sim.step(kin, pushers or None, settle_rate=settle_rate)
            if record_every and (k + 1) % record_every == 0:
                q = sim.positions()
                qd = sim.velocities()
                for w_i, w in enumerate(worlds):
                    o, n = sim.offsets[w_i], sim.counts[w_i]
                    w.frames.append(q[o:o + n].copy())
                    w.max_speed = max(w.max_speed, float(np.linalg.norm(qd[o:o + n],
                                                                        axis=1).max()))
                if kin is not None:
                    err = np.linalg.norm(q[kin[0]] - kin[1], axis=1)
                    for w_i, w in enumerate(worlds):
                        o, n = sim.offsets[w_i], sim.counts[w_i]
                        mine = (kin[0] >= o) & (kin[0] < o + n)
                        if mine.any():
                            w.grasp_error = max(w.grasp_error, float(err[mine].max()))

    def run_worlds(self, config: ClothConfig, worlds: list[_World]) -> dict[str, float]:
        """Settle, optionally pre-fold, then record the action of every world.
        Fills ``frames`` (T positions) of each world; returns wall-clock timings."""
        t_start = time.perf_counter()
        specs = [WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material,
                           pusher_radius_m=w.pusher[0], pusher_half_length_m=w.pusher[1])
                 for w in worlds]
        sim = ClothSim(specs, dataclasses.replace(config.sim))
        dt = config.sim.substep_s
        per_frame = int(round(1.0 / (config.fps * dt)))
        settle = int(round(config.settle_s / dt))
        none = [None] * len(worlds)
        self._run_phase(sim, worlds, none, settle)
        # optional pre-fold, unrecorded, then settle again
        pre = []
        for w_i, w in enumerate(worlds):
            if w.rng.random() < config.prefold_probability:
                w.prefold = self._plan(config, w, sim.world_positions(w_i), "fold", 0.6)
                w.prefold.held_start = [sim.world_positions(w_i)[h] for h in w.prefold.held]
                w.physics["prefold"] = True
            pre.append(w.prefold)
        if any(p is not None for p in pre):
            self._run_phase(sim, worlds, pre, int(round(0.6 / dt)))
            self._run_phase(sim, worlds, none, int(round(0.5 * config.settle_s / dt)))
        t_settle = time.perf_counter()
        span = (config.num_frames - 1) / config.fps
        plans = []
        for w_i, w in enumerate(worlds):
            q = sim.world_positions(w_i)
            duration = span * uniform(w.rng, config.action_fraction)
            w.plan = self._plan(config, w, q, w.action, duration)
            w.plan.held_start = [q[h] for h in w.plan.held]
            w.frames = [q.copy()]
            plans.append(w.plan)
        if config.action_mode == "dynamic":
            self._run_phase(sim, worlds, plans, per_frame * (config.num_frames - 1),
                            record_every=per_frame)
        else:
            self._record_quasi_static(config, sim, worlds, plans, per_frame)
        t_end = time.perf_counter()
        return {"settle_s": t_settle - t_start, "action_s": t_end - t_settle}

    def _record_quasi_static(self, config: ClothConfig, sim: ClothSim, worlds: list[_World],
                             plans: list[ActionPlan], per_frame: int) -> None:
        """Each stored frame: move the grippers (or pusher) on to that frame's pose over one
        frame interval, then hold them there while the cloth settles (damped) to rest."""
        dt = sim.settings.substep_s
        check = 12
        max_checks = int(np.ceil(config.quasi_static_settle_s / (check * dt)))
        for f in range(1, config.num_frames):
            t0 = (f - 1) * per_frame * dt
            self._run_phase(sim, worlds, plans, per_frame, t0=t0,
                            settle_rate=config.quasi_static_damping)
            t_f = f * per_frame * dt
            for _ in range(max_checks):
                free = sim.model.particle_mass.numpy() > 0
                speed = np.linalg.norm(sim.velocities()[free], axis=1)
                if not len(speed) or speed.max() < config.quasi_static_rest_mps:
                    break
                self._run_phase(sim, worlds, plans, check, t0=t_f, hold=True,
                                settle_rate=config.quasi_static_damping)
            # the stored frame, as _run_phase records it (with the hold's kinematic state)
            self._run_phase(sim, worlds, plans, 1, t0=t_f, hold=True, record_every=1,
                            settle_rate=config.quasi_static_damping)

    # -- scenes ------------------------------------------------------------------------
    def _gates(self, config: ClothConfig, w: _World, frames: np.ndarray) -> dict:
        g = w.garment
        if not np.isfinite(frames).all():
            raise Rejected("nan", "cloth positions became non-finite")
        if w.max_speed > config.max_speed_mps:
            raise Rejected("explosion", f"particle speed {w.max_speed:.1f} m/s")
        below = float(max(0.0, -frames[..., 2].min()))
        if below > config.max_below_table_m:
            raise Rejected("through_table", f"a particle {below * 1e3:.1f} mm under the table")
        edges = mesh_edges(g.faces)
        rest = np.linalg.norm(g.vertices[edges[:, 0]] - g.vertices[edges[:, 1]], axis=1)
        strain = np.abs(edge_strain(frames, edges, rest))
        p99 = float(np.percentile(strain, 99, axis=1).max())
        if p99 > config.max_strain:
            raise Rejected("strain", f"99th-percentile edge strain {p99:.2f} > "
                           f"{config.max_strain}")
        if w.grasp_error > config.max_grasp_error_m:
            raise Rejected("grasp_lost", f"a held particle is {w.grasp_error * 1e3:.2f} mm off "
                           "its commanded path")
        si = self_intersections(frames[-1], g.faces, edges)
        if si > config.max_self_intersections:
            raise Rejected("self_intersection", f"{si} edge-triangle crossings at the end")
        return {"strain_p99": p99, "strain_max": float(strain.max()),
                "below_table_m": below, "self_intersections": si,
                "grasp_error_m": w.grasp_error, "max_speed_mps": w.max_speed}

    def _simulated(self, config: ClothConfig, w: _World, timings: dict) -> Simulated:
        """The recorded world past the physics gates, as a scene to observe."""
        import newton
        import warp

        frames = np.stack(w.frames)
        quality = self._gates(config, w, frames)
        rng, g, plan = w.rng, w.garment, w.plan
        times = np.arange(config.num_frames) / config.fps
        if plan.kind == "push":
            cond = plan.grasp_points(times)
        else:
            # the grasped points: on the commanded path while held, then on the cloth
            cond = frames[:, plan.grasp_vertices]
        front = procedural_texture(rng)
        back = procedural_texture(rng) if rng.random() < 0.5 else None
        cloth = MeshObject(g.kind, g.faces, frames, None, instance=1,
                           appearance=Appearance(texture=front, uv=g.uv, back_texture=back))
        objects = [cloth, floor_object(config.table_half_m, config.num_frames, rng,
                                       tiles=(2.0, 8.0))]
        center = 0.5 * (frames[0].mean(axis=0) + frames[-1].mean(axis=0))
        center[2] = 0.05
        physics = {**w.physics, "action_params": _jsonable(plan.params),
                   "num_grasps": len(plan.grasp_vertices),
                   "grasp_vertices": plan.grasp_vertices.tolist(),
                   "held_particles": [len(h) for h in plan.held],
                   "action_duration_s": plan.duration_s,
                   "release_s": None if np.isinf(plan.release_s) else plan.release_s,
                   "pusher": None if plan.pusher is None else
                   {"radius_m": plan.pusher[3], "half_length_m": plan.pusher[4]},
                   "quality": quality}
        scene = SceneTrajectory(
            config.fps, objects, actuators=plan.actuators(times), cond_paths=cond,
            center=center, physics=physics,
            simulator={"name": f"newton ({config.sim.solver})", "version": newton.__version__,
                       "warp": warp.__version__, "substep_s": config.sim.substep_s,
                       "iterations": config.sim.iterations,
                       "self_contact": config.sim.self_contact, "device": config.sim.device})
        return Simulated(scene, w.kind, stats={"action": plan.kind}, timings=timings)


def _jsonable(d: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


GENERATOR = ClothGenerator()
