"""Cloth simulation on Newton (Warp): Style3D or VBD, one or many worlds per model.

Units are SI: meters, kilograms, seconds; z is up and the table top is the
plane z = 0. One :class:`ClothSim` holds one Newton model with one world per
garment; worlds share nothing but the time step, so on a GPU many independent
episodes advance together (``device="cuda:0"``), and on the CPU the same code
runs with one or a few worlds.

With Style3D, worlds are also placed ``world_spacing_m`` apart along x (5 m; shifted
back in every position this class returns), because its self-collision does not look
at world ids. VBD's worlds share one place: its self-contact BVH queries each world's
own primitives and Newton's particle-shape contacts skip other worlds' shapes, so
worlds do not interact, and none of them loses float32 resolution far from the origin
(at 128 worlds 5 m apart the last one would sit at 635 m, where float32 steps by 61 um,
more than a slow particle moves in a substep).

Grasped particles are kinematic: their mass is zero while held (both solvers
then keep them exactly where they are put) and their position is written before every
substep, so they follow the commanded path exactly; releasing one restores its
mass. The pusher is a kinematic capsule body whose pose is written before every
substep. Both come from a :class:`CommandTable` of many substeps, uploaded once
(:meth:`ClothSim.command`) and written row by row on the device by :meth:`ClothSim.step`,
so a substep costs the host only its kernel launches (or one graph replay,
``SimSettings.graph_capture``).

Air drag is pressure drag on each triangle relative to still air: with ``v_n``
the triangle's mean velocity along its normal ``n`` and ``A`` its area, the force
``-drag * A * |v_n| v_n n`` is shared by its three vertices (``drag`` = 0.5 rho_air
C_d [N s^2/m^4], as in FleX, which the paper uses; sliding in its own plane meets
no air resistance). Internal damping pulls each particle's velocity towards the
mean of its mesh neighbours' at a rate ``damping`` [1/s] (rigid motion is not
damped). Neither solver has an aerodynamic model and Style3D has no damping of
its own, so both are forces written before every substep.

Style3D's velocity update (Newton 1.9, ``update_velocity``) multiplies the implicit
Euler velocity ``(x - x_prev) / dt`` by a hard-coded 0.998 every substep: a drag of
about 0.5 1/s at 240 Hz that no parameter controls and that leaves a free fall at
91 % of g t after 0.4 s. With ``SimSettings.exact_velocity`` (the default) the
velocity is recomputed from the positions after every substep, so damping and drag
are only the ones above.
"""

from __future__ import annotations

import contextlib
import io
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from generators.cloth.contact_filter import external_maps, topological_filters
from pz_dataset.config import OMIT_DEFAULT
from pz_dataset.observe.warp_init import quiet_warp

wp = quiet_warp()  # Warp, initialized without its banner (in worker processes too)

log = logging.getLogger(__name__)

__all__ = ["SOLVERS", "ClothMaterial", "ClothModel", "ClothSim", "CommandTable", "SimSettings",
           "SolverKind", "WorldSpec", "build_model", "make_style3d_solver", "make_vbd_solver"]


@dataclass(frozen=True)
class ClothMaterial:
    """Physical parameters of one garment.

    Attributes:
        density: areal density [kg/m^2].
        stretch: membrane stretch stiffness [N/m] (Style3D weft and warp
            ``tri_aniso_ke``; VBD ``tri_ke``).
        shear: membrane shear stiffness [N/m] (Style3D shear ``tri_aniso_ke``; VBD
            ``tri_ka``).
        bending: plate bending stiffness B [N m] (Style3D ``edge_aniso_ke``; VBD hinge
            stiffness ``1.5 B / (h1 + h2)``, see ``_set_vbd_bending``).
        damping: rate at which a particle's velocity relaxes towards its neighbours'
            mean [1/s] (internal damping, applied as a force).
        drag: quadratic air (pressure) drag coefficient 0.5 rho_air C_d [N s^2/m^4]
            on the velocity normal to the cloth, relative to still air.
        friction: cloth-table Coulomb friction coefficient.
    """

    density: float = 0.2
    stretch: float = 1.0e3
    shear: float = 3.0e2
    bending: float = 1.0e-5
    damping: float = 5.0
    drag: float = 0.7
    friction: float = 0.6

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


#: Style3D's distance between neighbouring worlds [m] (SimSettings.world_spacing_m unset)
STYLE3D_WORLD_SPACING_M = 5.0

#: SimSettings.self_contact_detection's choices (Newton's CollisionFrequencyType names)
SELF_CONTACT_DETECTION = ("pre_post_init", "pre_init")


@dataclass
class SimSettings:
    """Solver settings shared by all worlds of a model."""

    #: Newton solver: vbd (the default: a leaning sheet collapses at a plausible speed
    #: with self-contact on) or style3d (faster, but out-of-plane motion is heavily
    #: over-damped; docs/generators.md)
    solver: str = "vbd"
    #: substep [s]; VBD's self-contact bounds each particle's motion between two
    #: detections by 0.5 x vbd_bound_relaxation x (margin + gap), so this, the gap and
    #: the detections per substep (self_contact_detection) set its speed cap
    substep_s: float = 1.0 / 480.0
    #: non-linear iterations per substep
    iterations: int = 5
    #: Style3D: preconditioned conjugate-gradient iterations per non-linear iteration
    linear_iterations: int = 10
    #: vertex-triangle and edge-edge self-contact
    self_contact: bool = True
    #: self-contact interaction distance [m]
    self_contact_margin_m: float = 0.004
    #: extra detection distance [m] (VBD: widens the per-substep motion bound above; at
    #: 2 cm and 1/480 s substeps particles may move up to 4.9 m/s)
    self_contact_gap_m: float = 0.02
    #: cloth-cloth friction coefficient
    self_friction: float = 0.4
    #: particle-table contact stiffness [N/m] and damping [N s/m]
    contact_ke: float = 1.0e4
    contact_kd: float = 1.0e-1
    #: collision radius of each particle against the table [m]
    particle_radius_m: float = 0.003
    #: Warp device ("cpu", "cuda:0", ...)
    device: str = "cpu"
    #: distance between neighbouring worlds along x [m]; unset (the default), VBD's worlds
    #: share one place (world ids keep their contacts apart, and every world keeps
    #: float32's resolution near the origin) and Style3D's are 5 m apart (its
    #: self-collision ignores world ids)
    world_spacing_m: float | None = None
    #: Style3D: recompute the velocity as (x - x_prev) / dt after every substep, undoing
    #: the solver's hard-coded 0.998 velocity scaling (free fall then reaches g t)
    exact_velocity: bool = True
    #: VBD: the conservative-bound relaxation of its penetration-free truncation, in (0, 1)
    vbd_bound_relaxation: float = 0.85
    #: VBD: capacity of each vertex's vertex-triangle candidate list (edges get twice as
    #: many); candidates beyond it are dropped, so it must grow with the detection distance
    vbd_contact_buffer: int = 64
    #: replay each substep's solver work (forces, collision detection, the VBD step) as a
    #: captured Warp graph instead of launching its kernels one by one from Python: a
    #: CUDA graph on a GPU, Warp's CPU graph on the CPU, with the same results (VBD only;
    #: the commanded kinematic state is still written by up to two launches per substep
    #: outside the graph; left out of the config's JSON while off)
    graph_capture: bool = field(default=False, metadata=OMIT_DEFAULT)
    #: VBD: when a substep detects self-contacts: "pre_post_init" (Newton's default:
    #: before and after the solver's initial guess) or "pre_init" (once, before it: half
    #: the detection work, which is 45 % of a 32-world batch's device time; left out of
    #: the config's JSON at its default)
    self_contact_detection: str = field(default="pre_post_init", metadata=OMIT_DEFAULT)

    def validate(self) -> None:
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be {' or '.join(SOLVERS)}, got {self.solver!r}")
        if not 0 < self.substep_s <= 0.02:
            raise ValueError(f"substep_s must lie in (0, 0.02], got {self.substep_s}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.linear_iterations < 1:
            raise ValueError(f"linear_iterations must be >= 1, got {self.linear_iterations}")
        if self.self_contact_margin_m <= 0 or self.self_contact_gap_m < 0:
            raise ValueError("self_contact_margin_m must be > 0 and self_contact_gap_m >= 0")
        if self.contact_ke <= 0 or self.contact_kd < 0 or self.particle_radius_m <= 0:
            raise ValueError("contact_ke and particle_radius_m must be > 0, contact_kd >= 0")
        if self.self_friction < 0:
            raise ValueError("self_friction must be >= 0")
        if self.vbd_contact_buffer < 1:
            raise ValueError(f"vbd_contact_buffer must be >= 1, got {self.vbd_contact_buffer}")
        if not 0 < self.vbd_bound_relaxation < 1:
            raise ValueError("vbd_bound_relaxation must lie in (0, 1), got "
                             f"{self.vbd_bound_relaxation}")
        if self.self_contact_detection not in SELF_CONTACT_DETECTION:
            raise ValueError("self_contact_detection must be "
                             f"{' or '.join(SELF_CONTACT_DETECTION)}, got "
                             f"{self.self_contact_detection!r}")
        if self.self_contact_detection != "pre_post_init" and self.solver != "vbd":
            raise ValueError("self_contact_detection applies to solver vbd only")
        if self.world_spacing_m is not None and (
                self.world_spacing_m < 0 or (self.solver == "style3d"
                                             and self.world_spacing_m == 0)):
            raise ValueError("world_spacing_m must be >= 0 (> 0 with style3d, whose "
                             f"self-collision ignores world ids), got {self.world_spacing_m}")
        if self.graph_capture and self.solver != "vbd":
            raise ValueError("graph_capture needs solver vbd (Style3D rebuilds its collision "
                             "BVH on a host-side schedule, which one graph cannot replay)")

    def spacing_m(self) -> float:
        """The distance between neighbouring worlds along x that is used [m]."""
        if self.world_spacing_m is not None:
            return float(self.world_spacing_m)
        return 0.0 if self.solver == "vbd" else STYLE3D_WORLD_SPACING_M

    def vbd_speed_cap_mps(self) -> float:
        """The fastest a particle can move under VBD's self-contact motion bound [m/s]
        (one bound per substep: detecting before every iteration does not widen it,
        measured)."""
        return (0.5 * self.vbd_bound_relaxation
                * (self.self_contact_margin_m + self.self_contact_gap_m) / self.substep_s)


@dataclass
class WorldSpec:
    """One garment in one world.

    Attributes:
        vertices: initial world positions [m], shape (V, 3).
        rest_vertices: rest shape (flat pattern) [m], shape (V, 3).
        faces: triangles, shape (F, 3).
        material: physical parameters.
        pusher_radius_m: radius of the kinematic capsule pusher, 0 for none.
        pusher_half_length_m: half length of the pusher's cylinder part [m].
    """

    vertices: np.ndarray
    rest_vertices: np.ndarray
    faces: np.ndarray
    material: ClothMaterial = field(default_factory=ClothMaterial)
    pusher_radius_m: float = 0.0
    pusher_half_length_m: float = 0.0


@wp.kernel
def _air_drag(q: wp.array[wp.vec3], qd: wp.array[wp.vec3], tris: wp.array[wp.int32],
              drag: wp.array[float], density: wp.array[float], dt: float,
              f: wp.array[wp.vec3]):
    """Quadratic pressure drag on triangle t relative to still air, shared by its vertices."""
    t = wp.tid()
    i, j, k = tris[3 * t], tris[3 * t + 1], tris[3 * t + 2]
    c = wp.cross(q[j] - q[i], q[k] - q[i])
    twice_area = wp.length(c)
    if twice_area < 1.0e-12 or drag[t] <= 0.0:
        return
    n = c / twice_area
    vn = wp.dot((qd[i] + qd[j] + qd[k]) / 3.0, n)
    # the coefficient is capped so that one explicit substep never more than stops
    # the normal motion (the exact drag decelerates by less than that)
    coef = wp.min(drag[t] * wp.abs(vn), density[t] / dt)
    fi = -(0.5 * twice_area / 3.0) * coef * vn * n
    wp.atomic_add(f, i, fi)
    wp.atomic_add(f, j, fi)
    wp.atomic_add(f, k, fi)


@wp.kernel
def _implicit_velocity(q: wp.array[wp.vec3], q_prev: wp.array[wp.vec3], dt: float,
                       qd: wp.array[wp.vec3]):
    i = wp.tid()
    qd[i] = (q[i] - q_prev[i]) / dt


@wp.kernel
def _rest_after_relaxation(qd: wp.array[wp.vec3], mass: wp.array[float],
                           world: wp.array[wp.int32], dt: float, moved: wp.array[float],
                           world_moved: wp.array[float]):
    """After a relaxation step: each free particle's displacement |x_new - x_old| [m]
    (``dt * |qd|``, the solver's velocity) into ``moved`` and its world's largest into
    ``world_moved``; then every velocity is set to zero (a fully damped step)."""
    i = wp.tid()
    d = float(0.0)  # noqa: UP018 (a mutable Warp variable)
    if mass[i] > 0.0:
        d = wp.length(qd[i]) * dt
        wp.atomic_max(world_moved, world[i], d)
    moved[i] = d
    qd[i] = wp.vec3(0.0, 0.0, 0.0)


@wp.kernel
def _settle_damping(mass: wp.array[float], factor: float, qd: wp.array[wp.vec3]):
    i = wp.tid()
    if mass[i] > 0.0:
        qd[i] = qd[i] * factor


@wp.kernel
def _neighbour_damping(qd: wp.array[wp.vec3], mass: wp.array[float], rate: wp.array[float],
                       start: wp.array[wp.int32], nbr: wp.array[wp.int32], dt: float,
                       f: wp.array[wp.vec3]):
    i = wp.tid()
    a = start[i]
    b = start[i + 1]
    if b <= a or mass[i] == 0.0:
        return
    mean = wp.vec3(0.0, 0.0, 0.0)
    for k in range(a, b):
        mean = mean + qd[nbr[k]]
    mean = mean / float(b - a)
    # relax towards the neighbours' mean by 1 - exp(-rate dt) in one substep
    frac = 1.0 - wp.exp(-rate[i] * dt)
    f[i] = f[i] + mass[i] * frac * (mean - qd[i]) / dt


@wp.kernel
def _set_kinematic(step: int, count: int, idx: wp.array[wp.int32], pos: wp.array[wp.vec3],
                   vel: wp.array[wp.vec3], q: wp.array[wp.vec3], qd: wp.array[wp.vec3]):
    """Held particle j at substep ``step`` of a loaded command table (row-major
    (substeps, count))."""
    j = wp.tid()
    q[idx[j]] = pos[step * count + j]
    qd[idx[j]] = vel[step * count + j]


@wp.kernel
def _set_pushers(step: int, count: int, bodies: wp.array[wp.int32],
                 pose: wp.array[wp.transform], twist: wp.array[wp.spatial_vector],
                 q0: wp.array[wp.transform], qd0: wp.array[wp.spatial_vector],
                 q1: wp.array[wp.transform], qd1: wp.array[wp.spatial_vector]):
    """Pusher j's pose and velocity at substep ``step``, into both states."""
    j = wp.tid()
    b = bodies[j]
    q0[b] = pose[step * count + j]
    qd0[b] = twist[step * count + j]
    q1[b] = pose[step * count + j]
    qd1[b] = twist[step * count + j]


def _neighbour_lists(faces: np.ndarray, n: int, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists of each vertex's mesh neighbours (global ids: + offset)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    both = np.concatenate([e, e[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    start = np.zeros(n + 1, dtype=np.int64)
    np.add.at(start, both[:, 0] + 1, 1)
    return np.cumsum(start), both[:, 1] + offset


def _set_vbd_bending(model, worlds: list[tuple[int, int, WorldSpec]]) -> None:
    """Give VBD's hinges the stiffness of the material's bending stiffness B [N m].

    VBD's hinge energy is ``0.5 k L (theta - theta0)^2`` for an edge of rest length L,
    so ``k`` [N] is not a plate bending stiffness. A plate bent to curvature c across
    the edge stores ``0.5 B c^2`` per area; the hinge's share of area is
    ``L (h1 + h2) / 6`` (a third of each triangle, heights h1, h2 over the edge) and its
    angle ``theta = c (h1 + h2) / 3`` (the distance between the triangles' centroids),
    which gives ``k = 1.5 B / (h1 + h2)`` (about 40 B on a 2 cm mesh). Style3D's
    ``edge_aniso_ke`` is B itself (its quadratic bending energy)."""
    edges = model.edge_indices.numpy()
    props = model.edge_bending_properties.numpy()
    for offset, count, spec in worlds:
        rest = np.asarray(spec.rest_vertices, dtype=np.float64)
        mine = (edges[:, 2] >= offset) & (edges[:, 2] < offset + count)
        inner = mine & (edges[:, 0] >= 0) & (edges[:, 1] >= 0)
        e = edges[inner] - offset
        a, c = rest[e[:, 2]], rest[e[:, 3]]
        axis = (c - a) / np.linalg.norm(c - a, axis=1, keepdims=True)
        heights = 0.0
        for o in (e[:, 0], e[:, 1]):
            d = rest[o] - a
            heights = heights + np.linalg.norm(
                d - (d * axis).sum(axis=1, keepdims=True) * axis, axis=1)
        props[inner, 0] = 1.5 * spec.material.bending / heights
    model.edge_bending_properties.assign(props)


@dataclass(frozen=True)
class CommandTable:
    """The commanded kinematic state of a run of S substeps during which the same
    particles are held: what :meth:`ClothSim.command` loads and :meth:`ClothSim.step`
    writes, one row per substep. Positions are in each world's own frame, float64 (cast
    to float32 on loading).

    Attributes:
        held: the held particles' global ids, shape (H,), int64 (kinematic for all S
            substeps; the others are dynamic).
        held_q, held_qd: their positions [m] and velocities [m/s] at the end of each
            substep, shape (S, H, 3).
        pusher_worlds: the worlds whose pusher is moved, shape (B,).
        pusher_q: the pushers' centers [m], shape (S, B, 3).
        pusher_quat: their orientations, quaternion (x, y, z, w), shape (B, 4).
        pusher_qd: their linear velocities [m/s], shape (S, B, 3).
    """

    held: np.ndarray
    held_q: np.ndarray
    held_qd: np.ndarray
    pusher_worlds: np.ndarray
    pusher_q: np.ndarray
    pusher_quat: np.ndarray
    pusher_qd: np.ndarray

    @property
    def steps(self) -> int:
        return len(self.held_q)

    @classmethod
    def free(cls, steps: int) -> CommandTable:
        """``steps`` substeps with nothing held and no pusher moved."""
        return cls(np.zeros(0, np.int64), np.zeros((steps, 0, 3)), np.zeros((steps, 0, 3)),
                   np.zeros(0, np.int64), np.zeros((steps, 0, 3)), np.zeros((0, 4)),
                   np.zeros((steps, 0, 3)))


@dataclass(frozen=True)
class ClothModel:
    """A finalized Newton model of one garment (and maybe a pusher) per world, with the
    per-element data the substep's drag and damping kernels read (host arrays).

    Attributes:
        model: the ``newton.Model``.
        offsets: each world's first particle id.
        counts: each world's particle count.
        pusher_bodies: each world's pusher body id, -1 for none.
        shift: each world's placement along x [m], shape (W, 3).
        tris: every triangle's global particle ids, shape (F, 3).
        drag, density: per triangle, the material's drag and areal density, shape (F,).
        rate: per particle, the material's damping rate [1/s], shape (P,).
        neighbours: per world, CSR lists of each particle's mesh neighbours (starts,
            global ids).
    """

    model: Any
    offsets: tuple[int, ...]
    counts: tuple[int, ...]
    pusher_bodies: tuple[int, ...]
    shift: np.ndarray
    tris: np.ndarray
    drag: np.ndarray
    density: np.ndarray
    rate: np.ndarray
    neighbours: tuple[tuple[np.ndarray, np.ndarray], ...]


@dataclass(frozen=True)
class SolverKind:
    """What one Newton solver needs of the model and how it is made.

    Attributes:
        prepare: registers the solver's attributes on a fresh ``ModelBuilder``.
        add_cloth: adds one garment's mesh to the builder (builder, the mesh's common
            keyword arguments, its material).
        finish: last touches to the builder before it is finalized.
        tune: sets the finalized model's per-element parameters (model, the worlds as
            (first particle, particle count, spec)).
        make: the solver and its contacts (None where it detects its own) for a model,
            its collision pipeline and the settings.
        start: readies the solver for the first substep from the initial state.
    """

    prepare: Callable[[Any], None]
    add_cloth: Callable[[Any, dict, ClothMaterial], None]
    finish: Callable[[Any], None]
    tune: Callable[[Any, list[tuple[int, int, WorldSpec]]], None]
    make: Callable[[Any, Any, SimSettings], tuple[Any, Any]]
    start: Callable[[Any, Any, SimSettings], None]


def _nothing(*_args) -> None:
    return None


def _style3d_prepare(builder) -> None:
    import newton

    newton.solvers.SolverStyle3D.register_custom_attributes(builder)


def _style3d_add_cloth(builder, common: dict, m: ClothMaterial) -> None:
    from newton.solvers import style3d as s3d

    s3d.add_cloth_mesh(builder, **common,
                       tri_aniso_ke=wp.vec3(m.stretch, m.stretch, m.shear),
                       edge_aniso_ke=wp.vec3(m.bending, m.bending, m.bending))


def make_style3d_solver(model, pipeline, s: SimSettings) -> tuple[Any, Any]:
    """Newton's Style3D solver; the table and pusher contacts come from ``pipeline``."""
    import newton

    contacts = pipeline.contacts()
    with contextlib.redirect_stdout(io.StringIO()):  # its set-up timer prints
        solver = newton.solvers.SolverStyle3D(
            model, config=newton.solvers.SolverStyle3D.Config(
                iterations=s.iterations, linear_iterations=s.linear_iterations))
    if s.self_contact:
        solver.collision.radius = s.self_contact_margin_m
    else:
        # keep the collision object: it also handles the table and the pusher
        c = solver.collision
        c.stiff_vf = c.stiff_ee = c.stiff_ef = 0.0
    return solver, contacts


def _style3d_start(solver, state, s: SimSettings) -> None:
    if s.self_contact:
        solver.rebuild_bvh(state)


def _vbd_add_cloth(builder, common: dict, m: ClothMaterial) -> None:
    builder.add_cloth_mesh(**common, scale=1.0, tri_ke=m.stretch, tri_ka=m.shear,
                           tri_kd=1e-4, edge_ke=m.bending, edge_kd=1e-5)


def _vbd_finish(builder, worlds: list[tuple[int, int]]) -> None:
    """Colour each world's particle graph on its own (Newton's ``color_graph``, with the
    graph ``ModelBuilder.color(include_bending=True)`` builds) and merge colour k of every
    world into the model's colour k: a world's Gauss-Seidel order is the one it has
    alone, whatever else is in the batch, and colouring costs the same per world."""
    from newton.utils import color_graph

    tris = np.asarray(builder.tri_indices, dtype=np.int64).reshape(-1, 3)
    edges = np.asarray(builder.edge_indices, dtype=np.int64).reshape(-1, 4)
    # as Newton's graph: hinges with a stiffness or a damping, both opposite vertices
    props = np.asarray(builder.edge_bending_properties, dtype=np.float64).reshape(-1, 2)
    edges = edges[(props[:, 0] != 0) | (props[:, 1] != 0)]
    lame = np.asarray(builder.tri_materials, dtype=np.float64).reshape(len(tris), -1)
    tris = tris[(lame[:, 0] != 0) | (lame[:, 1] != 0)]  # elements with a stiffness
    groups: list[list[np.ndarray]] = []
    for offset, count in worlds:
        t = tris[(tris[:, 0] >= offset) & (tris[:, 0] < offset + count)] - offset
        e = edges[(edges[:, 2] >= offset) & (edges[:, 2] < offset + count)]
        e = e[(e[:, 0] >= 0) & (e[:, 1] >= 0), :2] - offset  # hinges' opposite vertices
        pairs = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]], e])
        pairs = np.unique(np.sort(pairs, axis=1), axis=0).astype(np.int32)
        colours = color_graph(count, wp.array(pairs, dtype=int, device="cpu"))
        for k, c in enumerate(colours):
            if k == len(groups):
                groups.append([])
            groups[k].append(np.asarray(c, dtype=np.int64) + offset)
    builder.set_coloring([np.concatenate(g) for g in groups])


def make_vbd_solver(model, pipeline, s: SimSettings) -> tuple[Any, Any]:
    """Newton's VBD solver, detecting contacts through ``pipeline`` itself."""
    import newton

    kw: dict[str, Any] = {}
    filters = None
    if s.self_contact:
        # Newton's own two-ring filters, built with sparse products instead of its
        # Python loops (the same lists: generators/cloth/contact_filter.py); the solver's
        # own topological filter is off (threshold 1)
        filters = topological_filters(model.edge_indices.numpy(), model.tri_indices.numpy(),
                                      model.particle_count)
        kw = dict(particle_enable_self_contact=True,
                  particle_self_contact_margin=s.self_contact_margin_m,
                  particle_self_contact_gap=s.self_contact_gap_m,
                  particle_vertex_contact_buffer_size=s.vbd_contact_buffer,
                  particle_edge_contact_buffer_size=2 * s.vbd_contact_buffer,
                  particle_topological_contact_filter_threshold=1)
        if s.self_contact_detection != "pre_post_init":
            base = newton.solvers.SolverBase
            kw["collision_frequency_type"] = {
                base.CollisionSlot.SOFT_SELF_CONTACT:
                    base.CollisionFrequencyType[s.self_contact_detection.upper()]}
    kw["dat_conservative_bound_relaxation"] = s.vbd_bound_relaxation

    def make(**extra):
        return newton.solvers.SolverVBD(
            model, iterations=s.iterations, collision_pipeline=pipeline,
            integrate_with_external_rigid_solver=True, **kw, **extra)

    if filters is None:
        return make(), None
    # the lists go straight into the pipeline's detector (a private attribute of Newton
    # 1.9's CollisionPipeline, read before any detection); where it is missing, through
    # the solver's public external maps (the same lists, built into the detector by
    # Newton's slower set-based code)
    solver = make()
    detector = getattr(pipeline, "_soft_self_contact_detector", None)
    if detector is None or not hasattr(detector, "set_collision_filter_list"):
        log.debug("no self-contact detector on the pipeline: filters through the maps")
        vertex_map, edge_map = external_maps(filters)
        return make(particle_external_vertex_contact_filtering_map=vertex_map,
                    particle_external_edge_contact_filtering_map=edge_map), None
    dev = model.device
    detector.set_collision_filter_list(
        wp.array(filters.vertex_tris, dtype=wp.int32, device=dev),
        wp.array(filters.vertex_tris_offsets, dtype=wp.int32, device=dev),
        wp.array(filters.edge_edges, dtype=wp.int32, device=dev),
        wp.array(filters.edge_edges_offsets, dtype=wp.int32, device=dev))
    return solver, None


#: the solvers ``SimSettings.solver`` names
SOLVERS: dict[str, SolverKind] = {
    "style3d": SolverKind(prepare=_style3d_prepare, add_cloth=_style3d_add_cloth,
                          finish=_nothing, tune=_nothing, make=make_style3d_solver,
                          start=_style3d_start),
    "vbd": SolverKind(prepare=_nothing, add_cloth=_vbd_add_cloth, finish=_vbd_finish,
                      tune=_set_vbd_bending, make=make_vbd_solver, start=_nothing),
}


def build_model(worlds: list[WorldSpec], s: SimSettings, device) -> ClothModel:
    """One Newton model with a world per spec: the table, the pusher (where the spec has
    one) and the garment's rest mesh, on ``device``, with ``s.solver``'s elements."""
    import newton

    kind = SOLVERS[s.solver]
    b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
    kind.prepare(b)
    offsets, counts, pusher_bodies = [], [], []
    shift = np.zeros((len(worlds), 3))
    tris, drags, densities, rates, neighbours = [], [], [], [], []
    for w, spec in enumerate(worlds):
        m = spec.material
        shift[w, 0] = w * s.spacing_m()
        # each world in a builder of its own, merged in whole: Newton's element adders
        # convert the builder's whole particle list on every call, which in one shared
        # builder grows with the worlds already added (quadratic in the batch)
        wb = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
        kind.prepare(wb)
        cfg = wb.default_shape_cfg.copy()
        cfg.ke, cfg.kd = s.contact_ke, s.contact_kd
        # both solvers mix friction as sqrt(soft_contact_mu * shape_mu)
        cfg.mu = m.friction ** 2 / max(s.self_friction, 1e-6)
        wb.add_ground_plane(cfg=cfg)
        pusher = _add_pusher(wb, spec, s, w) if spec.pusher_radius_m > 0 else -1
        rest = np.asarray(spec.rest_vertices, dtype=np.float64)
        faces = np.asarray(spec.faces, dtype=np.int64)
        offset = b.particle_count
        offsets.append(offset)
        counts.append(len(rest))
        # float32 vertices: what a list of wp.vec3 holds, without building one
        common = dict(pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(),
                      vel=wp.vec3(0.0, 0.0, 0.0), vertices=rest.astype(np.float32),
                      indices=faces.astype(np.int32).ravel().tolist(), density=m.density,
                      particle_radius=s.particle_radius_m)
        kind.add_cloth(wb, common, m)
        bodies = b.body_count
        b.begin_world(label=f"cloth_{w}")
        b.add_builder(wb)
        b.end_world()
        pusher_bodies.append(bodies + pusher if pusher >= 0 else -1)
        tris.append(faces + offset)
        drags.append(np.full(len(faces), m.drag))
        densities.append(np.full(len(faces), m.density))
        rates.append(np.full(len(rest), m.damping))
        neighbours.append(_neighbour_lists(faces, len(rest), offset))
    kind.finish(b, list(zip(offsets, counts, strict=True)))
    model = b.finalize(device=device)
    kind.tune(model, [(offsets[w], counts[w], spec) for w, spec in enumerate(worlds)])
    model.soft_contact_ke = s.contact_ke
    model.soft_contact_kd = s.contact_kd
    model.soft_contact_mu = s.self_friction
    return ClothModel(model, tuple(offsets), tuple(counts), tuple(pusher_bodies), shift,
                      np.concatenate(tris), np.concatenate(drags), np.concatenate(densities),
                      np.concatenate(rates), tuple(neighbours))


def _add_pusher(b, spec: WorldSpec, s: SimSettings, w: int) -> int:
    """A kinematic capsule body, parked under the table until the push moves it."""
    body = b.add_body(xform=wp.transform(wp.vec3(0.0, 0.0, -10.0), wp.quat_identity()),
                      mass=1.0, is_kinematic=True, label=f"pusher_{w}")
    pcfg = b.default_shape_cfg.copy()
    pcfg.ke, pcfg.kd, pcfg.mu = s.contact_ke, s.contact_kd, 0.1
    b.add_shape_capsule(body, radius=spec.pusher_radius_m,
                        half_height=spec.pusher_half_length_m, cfg=pcfg)
    return body


class ClothSim:
    """A Newton model of one or more garments on a table, stepped with Style3D or VBD."""

    def __init__(self, worlds: list[WorldSpec], settings: SimSettings | None = None):
        import newton

        self.settings = settings or SimSettings()
        self.settings.validate()
        if not worlds:
            raise ValueError("ClothSim needs at least one world")
        s = self.settings
        self.device = wp.get_device(s.device)
        built = build_model(worlds, s, self.device)
        self.model = model = built.model
        self.offsets, self.counts = list(built.offsets), list(built.counts)
        self.pusher_bodies = list(built.pusher_bodies)
        self.shift = built.shift
        self.mass = model.particle_mass.numpy().copy()
        self._mass_now = self.mass.copy()

        def arr(x, dtype=float):
            return wp.array(x, dtype=dtype, device=self.device)

        self.tris = arr(built.tris.astype(np.int32).ravel(), wp.int32)
        self.num_tris = len(built.tris)
        self.drag = arr(built.drag.astype(np.float32))
        self.density = arr(built.density.astype(np.float32))
        self.rate = arr(built.rate.astype(np.float32))
        starts, nbrs, base = [np.zeros(1, np.int32)], [], 0
        for st, nb in built.neighbours:
            starts.append((st[1:] + base).astype(np.int32))
            nbrs.append(nb.astype(np.int32))
            base += len(nb)
        self.nbr_start = arr(np.concatenate(starts), wp.int32)
        self.nbr = arr(np.concatenate(nbrs), wp.int32)
        # contacts of the pushers (kinematic) with the table (static) are kept, as
        # Newton 1.9 does when the argument is omitted (deprecated there: its default
        # will become False)
        self.pipeline = newton.CollisionPipeline(model, soft_contact_gap=s.particle_radius_m,
                                                 include_static_kinematic_pairs=True)
        kind = SOLVERS[s.solver]
        self.solver, self.contacts = kind.make(model, self.pipeline, s)
        self.state0, self.state1 = model.state(), model.state()
        self.control = model.control()
        # initial positions (the rest shape was used only to build the elements)
        q = np.concatenate([np.asarray(spec.vertices, dtype=np.float64) + self.shift[w]
                            for w, spec in enumerate(worlds)]).astype(np.float32)
        self.state0.particle_q.assign(q)
        self.state1.particle_q.assign(q)
        self._particle_shift = np.concatenate(
            [np.tile(self.shift[w], (n, 1)) for w, n in enumerate(self.counts)])
        kind.start(self.solver, self.state0, s)
        self.time = 0.0
        self.steps = 0
        # the loaded command table (device arrays) and how many of its rows were used
        self._commands: tuple | None = None
        self._command_steps = 0
        self._command_used = 0
        # graph_capture: one captured graph of the solver work per (input state, settle rate)
        self._graphs: dict[tuple[int, float], Any] = {}
        # relax: the last step's displacement per particle and its largest per world
        self._moved = None
        self._world_moved = None

    # -- kinematic control -------------------------------------------------------------
    def command(self, table: CommandTable) -> None:
        """Load the commanded state of the next ``table.steps`` substeps: its held
        particles become kinematic (masses are written only if the held set changed),
        and each :meth:`step` writes its row of positions, velocities and pusher poses
        from the device copy (one upload per table, no host work per substep)."""
        self.set_held(table.held)
        dev = self.device
        steps, n_held = table.held_q.shape[:2]
        n_push = len(table.pusher_worlds)
        held = None
        if n_held:
            ids = np.asarray(table.held, dtype=np.int64)
            q = np.asarray(table.held_q) + self._particle_shift[ids]
            held = (wp.array(ids.astype(np.int32), dtype=wp.int32, device=dev),
                    wp.array(q.astype(np.float32).reshape(-1, 3), dtype=wp.vec3, device=dev),
                    wp.array(np.asarray(table.held_qd, dtype=np.float32).reshape(-1, 3),
                             dtype=wp.vec3, device=dev))
        push = None
        if n_push:
            worlds = np.asarray(table.pusher_worlds, dtype=np.int64)
            pose = np.zeros((steps, n_push, 7), np.float32)
            pose[..., :3] = np.asarray(table.pusher_q) + self.shift[worlds]
            pose[..., 3:] = np.asarray(table.pusher_quat)
            twist = np.zeros((steps, n_push, 6), np.float32)
            twist[..., :3] = table.pusher_qd
            bodies = np.asarray(self.pusher_bodies, dtype=np.int64)[worlds]
            if (bodies < 0).any():
                raise ValueError("a commanded pusher's world has no pusher body")
            push = (wp.array(bodies.astype(np.int32), dtype=wp.int32, device=dev),
                    wp.array(pose.reshape(-1, 7), dtype=wp.transform, device=dev),
                    wp.array(twist.reshape(-1, 6), dtype=wp.spatial_vector, device=dev))
        self._commands = (n_held, held, n_push, push)
        self._command_steps = steps
        self._command_used = 0

    def set_held(self, held: np.ndarray) -> None:
        """Make exactly the particles ``held`` (global ids) kinematic; the others dynamic."""
        mass = self.mass.copy()
        mass[np.asarray(held, dtype=np.int64)] = 0.0
        if np.array_equal(mass, self._mass_now):
            return
        self._mass_now = mass
        inv = np.where(mass > 0, 1.0 / np.maximum(mass, 1e-30), 0.0)
        self.model.particle_mass.assign(mass.astype(np.float32))
        self.model.particle_inv_mass.assign(inv.astype(np.float32))

    def self_contact_overflow(self) -> int:
        """VBD: how many vertices and edges found more self-contact candidates at the last
        detection than their lists hold (those beyond the capacity are dropped); 0 for
        Style3D or without self-contact."""
        info = getattr(self.solver, "trimesh_collision_info", None)
        if self.settings.solver != "vbd" or info is None:
            return 0
        over = 0
        for kind in ("vertex_colliding_triangles", "edge_colliding_edges"):
            count = getattr(info, f"{kind}_count").numpy()
            size = getattr(info, f"{kind}_buffer_sizes").numpy()
            over += int((count > size).sum())
        return over

    def positions(self) -> np.ndarray:
        """All particle positions [m] in each world's own frame, shape (P, 3), float64."""
        return self.state0.particle_q.numpy().astype(np.float64) - self._particle_shift

    def velocities(self) -> np.ndarray:
        return self.state0.particle_qd.numpy().astype(np.float64)

    def world_positions(self, w: int) -> np.ndarray:
        o, n = self.offsets[w], self.counts[w]
        return self.positions()[o:o + n]

    def free_mask(self) -> np.ndarray:
        """Which particles are dynamic (not held) now, shape (P,) (host copy: no sync)."""
        return self._mass_now > 0

    def step(self, settle_rate: float = 0.0) -> None:
        """Advance one substep. With a command table loaded (:meth:`command`) its next row
        (the kinematic particles' state at the end of this substep, the pushers' poses)
        is written first; a step past its last row is an error. ``settle_rate`` [1/s] > 0
        damps every free particle's velocity towards rest at that rate after the substep
        (not physical: used only to reach a static equilibrium sooner, whose positions do
        not depend on damping)."""
        s0, s1 = self.state0, self.state1
        self._write_command_row(strict=True)
        if self.settings.graph_capture:
            self._replay(s0, s1, settle_rate)
        else:
            self._solve(s0, s1, settle_rate)
        self.state0, self.state1 = s1, s0
        self.time += self.settings.substep_s
        self.steps += 1

    def _write_command_row(self, strict: bool) -> None:
        """Write the loaded command table's next row (held particles and pushers) into the
        current state. Past its last row: an error if ``strict``, else nothing is written
        (the kinematic particles and pushers keep their last pose)."""
        if self._commands is None:
            return
        s0, s1 = self.state0, self.state1
        k = self._command_used
        if k >= self._command_steps:
            if not strict:
                return
            raise RuntimeError(f"the loaded command table has {self._command_steps} "
                               "substeps, all used: load the next one first")
        n_held, held, n_push, push = self._commands
        if n_held:
            wp.launch(_set_kinematic, dim=n_held, device=self.device,
                      inputs=[k, n_held, *held], outputs=[s0.particle_q, s0.particle_qd])
        if n_push:
            wp.launch(_set_pushers, dim=n_push, device=self.device,
                      inputs=[k, n_push, *push],
                      outputs=[s0.body_q, s0.body_qd, s1.body_q, s1.body_qd])
        self._command_used = k + 1

    # -- static equilibrium ------------------------------------------------------------
    def relax(self, step_s: float, friction_epsilon: float | None = None) -> None:
        """One relaxation step towards the static equilibrium under the kinematic
        constraints (VBD only): the loaded command table's next row is written where one
        is left (after its last row the held particles and pushers stay put), then one
        implicit VBD step of ``step_s`` [s] from rest (no velocity, so no drag or
        damping force: gravity, elasticity, table and self-contact only), after which
        every velocity is set to zero. Each free particle's displacement in this step is
        kept (:meth:`relax_moved`); a step that moves nothing leaves every VBD vertex
        block stationary with no inertial offset, i.e. at zero net force.

        The first call widens the table and pusher contact detection to
        ``self_contact_margin_m + self_contact_gap_m``: VBD's motion bound lets a particle
        move up to half of that in one step, and a particle that crosses the table
        between two detections is not pushed back out (measured: 3.5 mm under it).

        ``friction_epsilon`` [m/s], where given, replaces VBD's friction regularization
        for this step: its friction sticks only up to a slip of ``friction_epsilon *
        step_s`` per step, and a step from rest starts that allowance afresh, so a cloth
        under a tangential load creeps by up to that much every step (measured: a
        uniform 0.06 mm per 0.02 s step at VBD's default 0.01 m/s, which no residual
        below that can get past)."""
        if self.settings.solver != "vbd":
            raise ValueError("relaxation steps need sim.solver vbd")
        s = self.settings
        if self._moved is None:
            n = self.model.particle_count
            self._moved = wp.zeros(n, dtype=float, device=self.device)
            self._world_moved = wp.zeros(len(self.offsets), dtype=float, device=self.device)
            self.pipeline.set_collision_detection_range(
                soft_contact_gap=max(s.particle_radius_m,
                                     s.self_contact_margin_m + s.self_contact_gap_m))
        self._write_command_row(strict=False)
        s0, s1 = self.state0, self.state1
        s0.particle_qd.zero_()
        s0.clear_forces()
        regularization = self.solver.friction_epsilon
        if friction_epsilon is not None:
            self.solver.friction_epsilon = friction_epsilon
        try:
            self.solver.step(s0, s1, self.control, self.contacts, step_s)
        finally:
            self.solver.friction_epsilon = regularization
        self._world_moved.zero_()
        wp.launch(_rest_after_relaxation, dim=self.model.particle_count, device=self.device,
                  inputs=[s1.particle_qd, self.model.particle_mass, self.model.particle_world,
                          float(step_s)], outputs=[self._moved, self._world_moved])
        self.state0, self.state1 = s1, s0
        self.steps += 1

    def relax_world_moved(self) -> np.ndarray:
        """Each world's largest free-particle displacement in the last :meth:`relax` step
        [m], shape (W,) (a device read)."""
        return self._world_moved.numpy().astype(np.float64)

    def relax_moved(self) -> np.ndarray:
        """Every particle's displacement in the last :meth:`relax` step [m], shape (P,)
        (0 for held particles; a device read)."""
        return self._moved.numpy().astype(np.float64)

    def _replay(self, s0, s1, settle_rate: float) -> None:
        """:meth:`_solve` as a captured graph, one per input state (the states alternate)
        and settle rate: captured from the third substep on (the first two run
        uncaptured, so that the solver and the collision pipeline allocate their buffers
        outside a capture, as Newton's VBD asks), then replayed. Capturing records the
        launches without running them, so the captured substep is replayed at once."""
        key = (id(s0), float(settle_rate))
        graph = self._graphs.get(key)
        if graph is None:
            if self.steps < 2:
                self._solve(s0, s1, settle_rate)
                return
            with wp.ScopedCapture(device=self.device) as capture:
                self._solve(s0, s1, settle_rate)
            graph = self._graphs[key] = capture.graph
        wp.capture_launch(graph)

    def _solve(self, s0, s1, settle_rate: float) -> None:
        """One substep's solver work from ``s0`` into ``s1``: the drag and damping forces,
        (Style3D) collision detection, the solver step and the velocity fixes. The
        same kernels every substep, except Style3D's BVH rebuild every 24th."""
        dt = self.settings.substep_s
        s0.clear_forces()
        n = self.model.particle_count
        wp.launch(_air_drag, dim=self.num_tris, device=self.device,
                  inputs=[s0.particle_q, s0.particle_qd, self.tris, self.drag, self.density, dt],
                  outputs=[s0.particle_f])
        wp.launch(_neighbour_damping, dim=n, device=self.device,
                  inputs=[s0.particle_qd, self.model.particle_mass, self.rate, self.nbr_start,
                          self.nbr, dt], outputs=[s0.particle_f])
        if self.contacts is not None:  # Style3D: body and table contacts from the pipeline
            if self.settings.self_contact and self.steps % 24 == 0:
                self.solver.rebuild_bvh(s0)
            self.pipeline.collide(s0, self.contacts)
        self.solver.step(s0, s1, self.control, self.contacts, dt)
        if self.contacts is not None and self.settings.exact_velocity:
            wp.launch(_implicit_velocity, dim=n, device=self.device,
                      inputs=[s1.particle_q, self.solver.x_prev, dt], outputs=[s1.particle_qd])
        if settle_rate > 0:
            wp.launch(_settle_damping, dim=n, device=self.device,
                      inputs=[self.model.particle_mass, float(np.exp(-settle_rate * dt))],
                      outputs=[s1.particle_qd])
