"""The cloth generator's configuration (``pz generate cloth --set ...``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from generators.cloth.actions import ACTIONS, GRASP_MODES
from generators.cloth.garments import KINDS, GarmentConfig
from generators.cloth.sim import SimSettings
from generators.cloth.statics import ASSEMBLIES, CONTACT_MODELS
from generators.contract import GeneratorConfig
from pz_dataset.config import (
    FRACTION,
    OMIT_DEFAULT,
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

__all__ = ["ACTION_MODES", "EQUILIBRIUM_SOLVERS", "ClothConfig"]

ACTION_MODES = ("dynamic", "quasi_static", "static_equilibrium")
EQUILIBRIUM_SOLVERS = ("newton", "vbd")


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
    #: stored frame is the cloth settled (damped dynamics) with the grippers (or pusher)
    #: held at that frame's pose; static_equilibrium: every stored frame (and the settled
    #: start) is solved for static equilibrium under that frame's gripper or pusher pose
    #: (equilibrium_solver; the paper's actions; docs/generators.md)
    action_mode: str = "dynamic"
    #: static_equilibrium: how each frame is solved: newton (Newton's method on the whole
    #: mesh's potential energy, generators/cloth/statics.py) or vbd (fully damped implicit
    #: VBD steps, the first implementation; docs/generators.md)
    equilibrium_solver: str = field(default="newton", metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: at most this many Newton iterations per solve (a
    #: frame's last solve; a lagged-friction round solves again)
    equilibrium_newton_iterations: PositiveInt = field(default=60, metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: a frame's solve (or a settling) that ends short of the
    #: tolerance goes on from where it ended, with its friction lagged there, for at
    #: most this many more solves before its jump is halved (0: halved at once; each
    #: Newton step of a stiff membrane's large swings is about a millimetre, so the
    #: halving's restart from the jump's start discards that progress)
    equilibrium_continue_solves: NonNegativeInt = field(default=0, metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: the self-contact model: penalty (a cubic penalty on
    #: point-triangle distances) or ipc (IPC's barrier on point-triangle and edge-edge
    #: distances with continuous collision detection, the IPC Toolkit; docs/generators.md)
    equilibrium_contact: str = field(default="penalty", metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton, ipc: the barrier's stiffness, as the load one
    #: point-triangle pair pushes with at dmin + dhat / 2, in median particle weights
    #: (stiffer keeps pressed layers off dmin, where the solve is ill-conditioned)
    equilibrium_barrier_load: Positive = field(default=100.0, metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: how each Newton iteration sums the Hessian into its
    #: sparse matrix: coo (SciPy's conversion of every entry, each iteration) or cached
    #: (into the mesh's sparsity pattern, computed once; the same matrix up to the order
    #: of its sums' terms, faster; docs/generators.md)
    equilibrium_assembly: str = field(default="coo", metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: each solve at a new time starts from the last
    #: equilibrium with its free particles off the table moved on by the last solve's
    #: motion (scaled to the time step, cut by continuous collision detection with ipc)
    #: instead of standing still (docs/generators.md)
    equilibrium_extrapolate: bool = field(default=False, metadata=OMIT_DEFAULT)
    #: static_equilibrium, newton: the grippers move by at most this much between two
    #: solves [m] (a pusher by at most this or half its radius); a solve that does not
    #: converge is redone as two of half the jump (twice over at most)
    equilibrium_jump_m: Positive = field(default=0.05, metadata=OMIT_DEFAULT)
    #: static_equilibrium: vbd: the implicit relaxation step [s] (a larger step weakens
    #: the pull towards the previous positions; each step moves a particle at most VBD's
    #: self-contact motion bound); newton: the time scale of its Levenberg-Marquardt
    #: term (at most lambda m / step^2 per particle, lambda from 1 down to 0.01)
    equilibrium_step_s: Positive = field(default=0.02, metadata=OMIT_DEFAULT)
    #: static_equilibrium: a frame is at equilibrium when no free particle's net force
    #: exceeds this fraction of its weight (vbd: measured as its move in a step over
    #: g step^2; newton: the energy gradient, contact and friction included)
    equilibrium_tolerance: Positive = field(default=0.01, metadata=OMIT_DEFAULT)
    #: static_equilibrium, vbd: at most this many steps per stored frame (and for the
    #: start's settling, the pre-fold and its release); a frame short of the tolerance
    #: then is rejected (reason equilibrium, in both solvers)
    equilibrium_max_steps: PositiveInt = field(default=200, metadata=OMIT_DEFAULT)
    #: static_equilibrium, vbd: the grippers (or pusher) move on along their path by at
    #: most this much per step [m] between two frames
    equilibrium_ramp_m: Positive = field(default=0.01, metadata=OMIT_DEFAULT)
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
    #: how long the pre-fold's half turn lasts [s] (a slower fold whips less: at 0.6 s a
    #: towel's free edge reaches VBD's speed cap, docs/generators.md); left out of the
    #: episode's meta while it has its default
    prefold_s: Positive = field(default=0.6, metadata=OMIT_DEFAULT)
    #: settling time before the recording (and again after a pre-fold) [s]
    settle_s: NonNegative = 0.6
    #: quality gates: deepest particle under the table [m]; 99th-percentile edge strain;
    #: self-intersecting edge-triangle pairs at the last frame; grasp deviation [m]
    max_below_table_m: NonNegative = 0.002
    max_strain: Positive = 0.15
    max_self_intersections: NonNegativeInt = 40
    max_grasp_error_m: NonNegative = 1.0e-4
    #: the strain gate leaves out the edges in a held grasp's grip zone while the gripper
    #: holds (the grippers' point load; docs/generators.md, cloth quality gates); off by
    #: default, which keeps the recorded episodes' meta
    strain_outside_grip: bool = field(default=False, metadata=OMIT_DEFAULT)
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
        if self.equilibrium_solver not in EQUILIBRIUM_SOLVERS:
            raise ValueError(f"equilibrium_solver must be one of {list(EQUILIBRIUM_SOLVERS)}, "
                             f"got {self.equilibrium_solver!r}")
        if self.equilibrium_contact not in CONTACT_MODELS:
            raise ValueError(f"equilibrium_contact must be one of {list(CONTACT_MODELS)}, "
                             f"got {self.equilibrium_contact!r}")
        if self.equilibrium_assembly not in ASSEMBLIES:
            raise ValueError(f"equilibrium_assembly must be one of {list(ASSEMBLIES)}, "
                             f"got {self.equilibrium_assembly!r}")
        if self.action_mode == "static_equilibrium" and self.equilibrium_solver == "vbd" and not (
                self.sim.solver == "vbd" and self.sim.self_contact):
            raise ValueError("action_mode static_equilibrium with equilibrium_solver vbd needs "
                             "sim.solver vbd with "
                             "sim.self_contact on (its motion bound keeps every step within "
                             "the table's contact detection)")
        steps = 1.0 / (self.fps * self.sim.substep_s)
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"1 / (fps * sim.substep_s) = {steps:.4f} must be a whole number")
        self.garment.validate()
        self.sim.validate()
