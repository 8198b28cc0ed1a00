"""Cloth simulation on Newton's VBD solver (Warp), one or many worlds per model.

Units are SI: meters, kilograms, seconds; z is up and the table top is the
plane z = 0. One :class:`ClothSim` holds one Newton model with one world per
garment; worlds share nothing but the time step, so on a GPU many independent
episodes advance together (``device="cuda:0"``), and on the CPU the same code
runs with one or a few worlds.

Grasped particles are kinematic: their mass is zero while held (VBD then keeps
them exactly where they are put) and their position is written before every
substep, so they follow the commanded path exactly; releasing one restores its
mass. The pusher is a kinematic capsule body whose pose is written before every
substep. Air drag is an external force ``-drag * area_i * v_i`` on every particle
(VBD has no aerodynamic model of its own).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import warp as wp

log = logging.getLogger(__name__)

__all__ = ["ClothMaterial", "ClothSim", "SimSettings", "WorldSpec"]


@dataclass
class ClothMaterial:
    """Physical parameters of one garment (VBD's StVK membrane and dihedral bending).

    Attributes:
        density: areal density [kg/m^2].
        stretch: membrane stiffness ``tri_ke`` (first Lame parameter) [N/m].
        shear: membrane stiffness ``tri_ka`` (second Lame parameter) [N/m].
        bending: dihedral bending stiffness ``edge_ke`` [N m].
        damping: membrane damping ``tri_kd`` [s].
        bending_damping: bending damping ``edge_kd`` [s].
        drag: linear air drag per unit area [N s/m^3].
        friction: cloth-table Coulomb friction coefficient.
    """

    density: float = 0.2
    stretch: float = 1.0e3
    shear: float = 1.0e3
    bending: float = 1.0e-3
    damping: float = 1.0e-4
    bending_damping: float = 1.0e-5
    drag: float = 0.5
    friction: float = 0.6

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


@dataclass
class SimSettings:
    """Solver settings shared by all worlds of a model."""

    #: substep [s]; 1/240 s with 5 VBD iterations was the fastest stable setting measured
    #: (docs/generators.md)
    substep_s: float = 1.0 / 240.0
    #: VBD iterations per substep
    iterations: int = 5
    #: vertex-triangle and edge-edge self-contact
    self_contact: bool = True
    #: self-contact interaction distance [m]
    self_contact_margin_m: float = 0.004
    #: extra detection distance [m]
    self_contact_gap_m: float = 0.002
    #: cloth-cloth friction coefficient
    self_friction: float = 0.4
    #: particle-table contact stiffness [N/m] and damping [N s/m]
    contact_ke: float = 1.0e4
    contact_kd: float = 1.0e-1
    #: collision radius of each particle against the table [m]
    particle_radius_m: float = 0.003
    #: Warp device ("cpu", "cuda:0", ...)
    device: str = "cpu"

    def validate(self) -> None:
        if not 0 < self.substep_s <= 0.02:
            raise ValueError(f"substep_s must lie in (0, 0.02], got {self.substep_s}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.self_contact_margin_m <= 0 or self.self_contact_gap_m < 0:
            raise ValueError("self_contact_margin_m must be > 0 and self_contact_gap_m >= 0")
        if self.contact_ke <= 0 or self.contact_kd < 0 or self.particle_radius_m <= 0:
            raise ValueError("contact_ke and particle_radius_m must be > 0, contact_kd >= 0")
        if self.self_friction < 0:
            raise ValueError("self_friction must be >= 0")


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
def _drag_and_pin(qd: wp.array[wp.vec3], area: wp.array[float], drag: wp.array[float],
                  f: wp.array[wp.vec3]):
    i = wp.tid()
    f[i] = f[i] - drag[i] * area[i] * qd[i]


@wp.kernel
def _set_kinematic(idx: wp.array[wp.int32], pos: wp.array[wp.vec3], vel: wp.array[wp.vec3],
                   q: wp.array[wp.vec3], qd: wp.array[wp.vec3]):
    k = wp.tid()
    q[idx[k]] = pos[k]
    qd[idx[k]] = vel[k]


def _vertex_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    a = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    out = np.zeros(len(v))
    for k in range(3):
        np.add.at(out, f[:, k], a / 3.0)
    return out


#: the commanded kinematic state at a time: (particle ids, positions (k, 3), velocities (k, 3))
KinematicFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
#: the commanded pusher pose at a time: (position (3,), quaternion xyzw (4,), velocity (3,))
PusherFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


class ClothSim:
    """A Newton model of one or more garments on a table, stepped with VBD."""

    def __init__(self, worlds: list[WorldSpec], settings: SimSettings | None = None):
        import newton

        self.settings = settings or SimSettings()
        self.settings.validate()
        if not worlds:
            raise ValueError("ClothSim needs at least one world")
        s = self.settings
        self.device = wp.get_device(s.device)
        b = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
        self.offsets: list[int] = []
        self.counts: list[int] = []
        self.pusher_bodies: list[int] = []
        areas, drags = [], []
        for w, spec in enumerate(worlds):
            m = spec.material
            b.begin_world(label=f"cloth_{w}")
            cfg = b.default_shape_cfg.copy()
            cfg.ke, cfg.kd = s.contact_ke, s.contact_kd
            # VBD mixes friction as sqrt(soft_contact_mu * shape_mu)
            cfg.mu = m.friction ** 2 / max(s.self_friction, 1e-6)
            b.add_ground_plane(cfg=cfg)
            if spec.pusher_radius_m > 0:
                body = b.add_body(xform=wp.transform(wp.vec3(0.0, 0.0, -10.0),
                                                     wp.quat_identity()),
                                  mass=1.0, is_kinematic=True, label=f"pusher_{w}")
                pcfg = b.default_shape_cfg.copy()
                pcfg.ke, pcfg.kd, pcfg.mu = s.contact_ke, s.contact_kd, 0.1
                b.add_shape_capsule(body, radius=spec.pusher_radius_m,
                                    half_height=spec.pusher_half_length_m, cfg=pcfg)
                self.pusher_bodies.append(body)
            else:
                self.pusher_bodies.append(-1)
            rest = np.asarray(spec.rest_vertices, dtype=np.float64)
            self.offsets.append(b.particle_count)
            self.counts.append(len(rest))
            b.add_cloth_mesh(pos=wp.vec3(0.0, 0.0, 0.0), rot=wp.quat_identity(), scale=1.0,
                             vel=wp.vec3(0.0, 0.0, 0.0),
                             vertices=[wp.vec3(*p) for p in rest],
                             indices=np.asarray(spec.faces, dtype=np.int32).ravel().tolist(),
                             density=m.density, tri_ke=m.stretch, tri_ka=m.shear,
                             tri_kd=m.damping, edge_ke=m.bending, edge_kd=m.bending_damping,
                             particle_radius=s.particle_radius_m)
            b.end_world()
            areas.append(_vertex_areas(rest, np.asarray(spec.faces)))
            drags.append(np.full(len(rest), m.drag))
        b.color(include_bending=True)
        self.model = model = b.finalize(device=self.device)
        model.soft_contact_ke = s.contact_ke
        model.soft_contact_kd = s.contact_kd
        model.soft_contact_mu = s.self_friction
        self.mass = model.particle_mass.numpy().copy()
        self._mass_now = self.mass.copy()
        self.area = wp.array(np.concatenate(areas).astype(np.float32), dtype=float,
                             device=self.device)
        self.drag = wp.array(np.concatenate(drags).astype(np.float32), dtype=float,
                             device=self.device)
        self.pipeline = newton.CollisionPipeline(model, soft_contact_gap=s.particle_radius_m)
        kw = {}
        if s.self_contact:
            kw = dict(particle_enable_self_contact=True,
                      particle_self_contact_margin=s.self_contact_margin_m,
                      particle_self_contact_gap=s.self_contact_gap_m)
        self.solver = newton.solvers.SolverVBD(
            model, iterations=s.iterations, collision_pipeline=self.pipeline,
            integrate_with_external_rigid_solver=True, **kw)
        self.state0, self.state1 = model.state(), model.state()
        self.control = model.control()
        # initial positions (the rest shape was used only to build the elements)
        q = np.concatenate([np.asarray(spec.vertices, dtype=np.float32) for spec in worlds])
        self.state0.particle_q.assign(q)
        self.state1.particle_q.assign(q)
        self.time = 0.0

    # -- kinematic control -------------------------------------------------------------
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

    def positions(self) -> np.ndarray:
        """All particle positions [m], shape (P, 3), float64."""
        return self.state0.particle_q.numpy().astype(np.float64)

    def velocities(self) -> np.ndarray:
        return self.state0.particle_qd.numpy().astype(np.float64)

    def world_positions(self, w: int) -> np.ndarray:
        o, n = self.offsets[w], self.counts[w]
        return self.positions()[o:o + n]

    def step(self, kinematic: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
             pushers: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] | None = None
             ) -> None:
        """Advance one substep. ``kinematic`` = (global ids, positions, velocities) at the
        end of the substep; ``pushers`` = [(world, position, quaternion xyzw, velocity)]."""
        dt = self.settings.substep_s
        s0, s1 = self.state0, self.state1
        s0.clear_forces()
        if kinematic is not None and len(kinematic[0]):
            idx, pos, vel = kinematic
            wp.launch(_set_kinematic, dim=len(idx), device=self.device,
                      inputs=[wp.array(np.asarray(idx, dtype=np.int32), dtype=wp.int32,
                                       device=self.device),
                              wp.array(np.asarray(pos, dtype=np.float32), dtype=wp.vec3,
                                       device=self.device),
                              wp.array(np.asarray(vel, dtype=np.float32), dtype=wp.vec3,
                                       device=self.device)],
                      outputs=[s0.particle_q, s0.particle_qd])
        if pushers:
            bq = s0.body_q.numpy()
            bqd = s0.body_qd.numpy()
            for w, p, quat, v in pushers:
                body = self.pusher_bodies[w]
                bq[body, :3], bq[body, 3:] = p, quat
                bqd[body, :3], bqd[body, 3:] = v, 0.0
            s0.body_q.assign(bq)
            s0.body_qd.assign(bqd)
            s1.body_q.assign(bq)
            s1.body_qd.assign(bqd)
        wp.launch(_drag_and_pin, dim=self.model.particle_count, device=self.device,
                  inputs=[s0.particle_qd, self.area, self.drag], outputs=[s0.particle_f])
        self.solver.step(s0, s1, self.control, None, dt)
        self.state0, self.state1 = s1, s0
        self.time += dt
