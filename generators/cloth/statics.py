"""A garment's potential energy and its static equilibrium by a global solve
(``equilibrium_solver = "newton"``: Newton's method on the whole mesh, not the Newton
physics library).

:class:`GarmentEnergy` holds one garment (its rest mesh, material and particle masses) and
evaluates, at positions ``x`` (V, 3), the potential energy, its gradient and a positive
semi-definite approximation of its Hessian, vectorized over triangles, hinges and contact
pairs (numpy; no loops over elements). The terms:

- membrane: the stable Neo-Hookean membrane of Newton's VBD (``particle_vbd_kernels``,
  ``_evaluate_membrane_from_vertices``), with the same parameters: per triangle of rest
  area ``A``, ``A [mu/2 (tr F^T F - 2) + lam'/2 (J - alpha)^2]`` with ``mu = tri_ke``
  (the material's ``stretch``), ``lam' = tri_ka + tri_ke`` (``tri_ka`` is the material's
  ``shear``), ``alpha = 1 + mu / lam'`` and ``J`` the area ratio; its 6x6 Hessian in the
  deformation gradient is projected to PSD per triangle (absolute eigenvalues);
- bending: VBD's dihedral-angle hinges, ``0.5 k L (theta - theta0)^2`` per interior edge
  of rest length ``L``, ``k = 1.5 B / (h1 + h2)`` (``generators.cloth.sim._set_vbd_bending``),
  with the Gauss-Newton Hessian ``k L grad(theta) grad(theta)^T``;
- gravity ``m g z`` with Newton's lumped masses (density x area / 3 per corner);
- the table: a bound ``z >= r`` on every free particle (``r`` the particle radius), kept
  by the solve (:func:`newton_minimize`), whose normal force is what it cancels;
- the pusher (a capsule): ``0.5 k_c (R + r - d)^2`` where a particle is closer than
  ``R + r`` to the capsule's axis segment;
- self-contact: every particle against every triangle not touching it or its mesh
  neighbours closer than the contact thickness ``h``, the cubic (C2) penalty
  ``k_s / (3 h) (h - d)^3`` with ``d`` the point-triangle distance
  (candidates from a ``scipy.spatial.cKDTree`` of the triangle centroids, refreshed every
  Newton iteration; edge-edge contacts are not modelled);
- friction on the table, lagged (:class:`Friction`): the particles on the table at the
  previous equilibrium resist slipping from their position there with a smoothed
  Coulomb friction of the previous normal force (a stiff spring up to a slip of
  ``eps``, the force ``mu N`` beyond), while they are on the table (the set is
  refreshed every Newton iteration).

:func:`newton_minimize` minimizes the energy over the free particles with the held ones
fixed: projected Newton with a sparse direct solve (SuperLU), a Levenberg-Marquardt
term ``lambda M`` (for the garment's free rigid motions on a frictionless table), a step
bound that keeps every particle-triangle pair within the candidate distance from crossing
(its distance changes by at most the pair's relative displacement) and an Armijo
backtracking line search. Its residual, per free particle, is the net force (minus the
energy gradient, contact and friction included) over the particle's weight ``m g``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

#: a factorization of the Newton matrix is reused for at most this many iterations
#: (while its steps are taken whole and the free degrees of freedom stay the same)
REFACTOR_EVERY = 4
#: skip the Hessian after a step whose factorization the next iteration may reuse
#: (evaluated there when it is not reused after all): the same iterations, bit for bit
LAZY_HESSIAN = True

__all__ = ["ASSEMBLIES", "GRAVITY", "Capsule", "Friction", "GarmentEnergy", "Minimized",
           "closest_on_triangles", "dihedral_angles", "hinges", "lumped_masses",
           "newton_minimize"]

#: gravity [m/s^2] (the Newton model's)
GRAVITY = 9.81
#: how the Newton matrix is assembled from the Hessian's COO entries: ``coo`` (SciPy's
#: COO to CSC conversion, which sorts and sums every entry each iteration) and ``cached``
#: (the membrane's, bending's and diagonal entries summed into the mesh's sparsity
#: pattern, computed once, by ``numpy.bincount``; the contact and friction entries, whose
#: pattern changes, added as a small COO matrix; the same matrix up to the order of the
#: sums' terms)
ASSEMBLIES = ("coo", "cached")
#: the self-contact models of :class:`GarmentEnergy`: ``penalty`` (a cubic penalty on
#: point-triangle distances, no edge-edge terms) and ``ipc`` (IPC's barrier on
#: point-triangle and edge-edge distances with continuous collision detection, from the
#: IPC Toolkit, ``ipctk``)
CONTACT_MODELS = ("penalty", "ipc")


class Barrier:
    """IPC self-contact of one garment (the IPC Toolkit, ``ipctk``): the barrier
    potential of Li et al. 2020 on every point-triangle and edge-edge pair of the mesh
    closer than ``dmin + dhat`` (pairs sharing a vertex left out), infinite at ``dmin``,
    and the continuous collision detection that keeps every step of a solve from bringing
    a pair to ``dmin`` (so a garment that starts intersection-free stays so).

    The barrier's stiffness is set so that one point-triangle pair at ``dmin + dhat / 2``
    pushes with ``weight_n`` (a typical particle's weight): a layer resting on another
    sits about half the activation distance above it."""

    def __init__(self, rest: np.ndarray, faces: np.ndarray, *, dmin_m: float, dhat_m: float,
                 weight_n: float):
        import ipctk  # the IPC Toolkit; imported here so the penalty model needs none

        if not (dmin_m >= 0 and dhat_m > 0):
            raise ValueError(f"Barrier needs dmin >= 0 and dhat > 0, got {dmin_m}, {dhat_m}")
        # one thread: ipctk's parallel sums of the gradient and Hessian change their order
        # from run to run, and the same seed must give a bit-identical episode (episodes
        # run in parallel as processes instead)
        ipctk.set_num_threads(1)
        self._ipc = ipctk
        f = np.asfortranarray(np.asarray(faces, dtype=np.int32))
        self.mesh = ipctk.CollisionMesh(np.asfortranarray(rest, dtype=np.float64),
                                        ipctk.edges(f), f)
        self.dmin, self.dhat = float(dmin_m), float(dhat_m)
        # stiffness: the force of one pair at dmin + dhat / 2 with unit stiffness
        probe = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                          [0.25, 0.25, self.dmin + 0.5 * self.dhat]])
        pf = np.array([[0, 1, 2]], dtype=np.int32)
        pm = ipctk.CollisionMesh(probe, ipctk.edges(pf), pf)
        unit = ipctk.BarrierPotential(self.dhat, 1.0, True)
        pc = ipctk.NormalCollisions()
        pc.build(pm, probe, self.dhat, self.dmin)
        f1 = float(np.abs(unit.gradient(pc, pm, probe)[-1]))
        self.stiffness = float(weight_n) / f1
        self.potential = ipctk.BarrierPotential(self.dhat, self.stiffness, True)
        self._last: tuple[np.ndarray, object] | None = None

    def _collisions(self, x: np.ndarray):
        """The pairs within ``dmin + dhat`` at x; the last build is kept and reused at
        the same positions (a solve evaluates the energy where its line search ended
        again, with the Hessian)."""
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        c = self._ipc.NormalCollisions()
        c.build(self.mesh, x, self.dhat, self.dmin)
        self._last = (np.array(x, copy=True), c)
        return c

    def terms(self, x: np.ndarray, hessian: bool, project: bool = True
              ) -> tuple[float, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
        """The barrier energy at x (V, 3), its gradient (V, 3) and (with ``hessian``) its
        Hessian as COO entries (projected to PSD per pair with ``project``); the energy
        is ``inf`` where a pair is at or below ``dmin``."""
        x = np.asfortranarray(x, dtype=np.float64)
        c = self._collisions(x)
        if not len(c):
            return 0.0, np.zeros_like(x), None
        # (ipctk's minimum distance is a squared distance)
        if c.compute_minimum_distance(self.mesh, x) <= self.dmin * self.dmin:
            return float("inf"), np.zeros_like(x), None
        e = float(self.potential(c, self.mesh, x))
        g = np.asarray(self.potential.gradient(c, self.mesh, x)).reshape(-1, 3)
        if not hessian:
            return e, g, None
        method = (self._ipc.PSDProjectionMethod.CLAMP if project
                  else self._ipc.PSDProjectionMethod.NONE)
        h = self.potential.hessian(c, self.mesh, x, method).tocoo()
        return e, g, (h.row.astype(np.int64), h.col.astype(np.int64), h.data)

    def step_fraction(self, x0: np.ndarray, x1: np.ndarray) -> float:
        """The largest fraction of the straight step x0 -> x1 that brings no pair to
        ``dmin`` (continuous collision detection; 1: the whole step)."""
        return float(self._ipc.compute_collision_free_stepsize(
            self.mesh, np.asfortranarray(x0, dtype=np.float64),
            np.asfortranarray(x1, dtype=np.float64), self.dmin))

    def step_is_free(self, x0: np.ndarray, x1: np.ndarray) -> bool:
        """Whether the straight step x0 -> x1 keeps every pair above ``dmin``."""
        return bool(self._ipc.is_step_collision_free(
            self.mesh, np.asfortranarray(x0, dtype=np.float64),
            np.asfortranarray(x1, dtype=np.float64), self.dmin))

    def min_distance(self, x: np.ndarray) -> float:
        """The smallest distance of two non-adjacent elements within ``dmin + dhat``
        (``inf`` if none is)."""
        x = np.asfortranarray(x, dtype=np.float64)
        c = self._collisions(x)
        if not len(c):
            return float("inf")
        return float(np.sqrt(c.compute_minimum_distance(self.mesh, x)))  # ipctk's is squared

    def intersecting(self, x: np.ndarray) -> bool:
        """Whether an edge of the mesh crosses one of its triangles at x."""
        return bool(self._ipc.has_intersections(self.mesh,
                                                np.asfortranarray(x, dtype=np.float64)))


def lumped_masses(rest: np.ndarray, faces: np.ndarray, density: float) -> np.ndarray:
    """Particle masses [kg] as Newton's ``add_cloth_mesh`` gives them: a third of each
    incident triangle's rest area times the areal density, shape (V,)."""
    rest = np.asarray(rest, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(rest[f[:, 1]] - rest[f[:, 0]],
                                         rest[f[:, 2]] - rest[f[:, 0]]), axis=1)
    m = np.zeros(len(rest))
    for c in range(3):
        np.add.at(m, f[:, c], density * area / 3.0)
    return m


def hinges(faces: np.ndarray) -> np.ndarray:
    """The interior edges of a consistently oriented triangle mesh as hinges
    (o0, o1, a, b), shape (H, 4): the edge a -> b lies in the face (a, b, o0) and b -> a
    in the face (b, a, o1), VBD's vertex order (opposite 0, opposite 1, edge start,
    edge end)."""
    f = np.asarray(faces, dtype=np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    o = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    n = int(f.max()) + 1 if len(f) else 0
    key = a * n + b
    rev = b * n + a
    order = np.argsort(key)
    pos = np.searchsorted(key[order], rev)
    pos = np.minimum(pos, len(key) - 1)
    found = key[order][pos] == rev
    mine = found & (a < b)  # each interior edge once
    other = order[pos[mine]]
    return np.stack([o[mine], o[other], a[mine], b[mine]], axis=1)


def dihedral_angles(x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each hinge's signed dihedral angle theta (as VBD's ``atan2(sin, cos)`` of its
    face normals), its gradient (H, 4, 3) and a validity mask (non-degenerate faces)."""
    x0, x1, x2, x3 = (x[h[:, k]] for k in range(4))
    e = x3 - x2
    n1 = np.cross(x2 - x0, x3 - x0)
    n2 = np.cross(x3 - x1, x2 - x1)
    le = np.linalg.norm(e, axis=1)
    l1 = np.linalg.norm(n1, axis=1)
    l2 = np.linalg.norm(n2, axis=1)
    ok = (le > 1e-6) & (l1 > 1e-2 * le * le) & (l2 > 1e-2 * le * le)
    le_s, l1_s, l2_s = (np.where(ok, v, 1.0) for v in (le, l1, l2))
    n1h, n2h, eh = n1 / l1_s[:, None], n2 / l2_s[:, None], e / le_s[:, None]
    sin = (np.cross(n1h, n2h) * eh).sum(axis=1)
    cos = (n1h * n2h).sum(axis=1)
    theta = np.arctan2(sin, cos)
    # d theta / d x (Bridson et al. 2003's forms, in this orientation)
    q1 = n1 / (l1_s * l1_s)[:, None]
    q2 = n2 / (l2_s * l2_s)[:, None]
    g = np.empty((len(h), 4, 3))
    g[:, 0] = -le_s[:, None] * q1
    g[:, 1] = -le_s[:, None] * q2
    g[:, 2] = (((x0 - x3) * eh).sum(axis=1)[:, None] * q1
               + ((x1 - x3) * eh).sum(axis=1)[:, None] * q2)
    g[:, 3] = (((x2 - x0) * eh).sum(axis=1)[:, None] * q1
               + ((x2 - x1) * eh).sum(axis=1)[:, None] * q2)
    g[:, 2] *= -1.0
    g[:, 3] *= -1.0
    theta = np.where(ok, theta, 0.0)
    g[~ok] = 0.0
    return theta, g, ok


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                         ) -> np.ndarray:
    """Barycentric coordinates (N, 3) of the point of each triangle (a, b, c) closest to
    p (all (N, 3)); Ericson's region tests, vectorized."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = len(p)
    bary = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)

    def put(mask, w):
        nonlocal done
        m = mask & ~done
        bary[m] = w[m]
        done |= m

    one = np.ones(n)
    zero = np.zeros(n)
    put((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], 1))
    put((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], 1))
    put((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - v, v, zero], 1))
        w = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - w, zero, w], 1))
        u = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zero, 1 - u, u], 1))
        den = va + vb + vc
        v = vb / den
        w = vc / den
        put(np.ones(n, dtype=bool), np.stack([1 - v - w, v, w], 1))
    return np.nan_to_num(bary, nan=1.0 / 3.0)


@dataclass(frozen=True)
class Capsule:
    """A pusher: its axis segment's center [m] (3,), unit axis (3,), half length and
    radius [m]."""

    center: np.ndarray
    axis: np.ndarray
    half_length_m: float
    radius_m: float


@dataclass(frozen=True)
class Friction:
    """The lagged table friction of one solve (IPC's smoothed Coulomb friction with the
    normal forces and the slip's origin taken from the previous equilibrium): particles
    ``ids`` (A,) slip by ``u = xy - anchor_xy`` (A, 2); each has the friction potential
    ``mu N f(|u|)`` with ``mu N`` [N] (A,) and IPC's C2 smoothing ``f(u) = -u^3 /
    (3 eps^2) + u^2 / eps + eps / 3`` up to ``u = eps``, then ``u``: a stiff spring
    (``2 mu N / eps`` at rest) while the slip is below ``eps`` [m] (static friction) and
    the constant force ``mu N`` against the slip beyond it (sliding)."""

    ids: np.ndarray
    anchor_xy: np.ndarray
    mu_n: np.ndarray
    eps: float

    def on_table(self, x: np.ndarray, radius: float) -> Friction:
        """This friction for the particles of ``ids`` on the table at x (``z <= radius``)
        only: one lifted off it has none."""
        keep = x[self.ids, 2] <= radius + 1e-12
        return Friction(self.ids[keep], self.anchor_xy[keep], self.mu_n[keep], self.eps)

    def energy(self, x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The friction energy, its gradient (A, 2) and Hessian blocks (A, 2, 2) at x."""
        u = x[self.ids, :2] - self.anchor_xy
        n = np.linalg.norm(u, axis=1)
        eps = self.eps
        stick = n < eps
        # IPC's f0: -u^3 / (3 eps^2) + u^2 / eps + eps / 3 below eps, u beyond (C2)
        f = np.where(stick, -n ** 3 / (3 * eps * eps) + n * n / eps + eps / 3, n)
        e = float((self.mu_n * f).sum())
        unit = u / np.maximum(n, 1e-30)[:, None]
        # f'(u) / u = 2 / eps - u / eps^2 below eps (the gradient is f'(u) u / |u|)
        f1_over_u = np.where(stick, 2.0 / eps - n / (eps * eps), 1.0 / np.maximum(n, eps))
        g = (f1_over_u * self.mu_n)[:, None] * u
        # Hessian: f'/u I + (f'' - f'/u) unit unit^T, f'' = 2/eps - 2u/eps^2 (0 beyond eps)
        f2 = np.where(stick, 2.0 / eps - 2.0 * n / (eps * eps), 0.0)
        outer = unit[:, :, None] * unit[:, None, :]
        hs = f1_over_u[:, None, None] * np.eye(2)[None] + (f2 - f1_over_u)[:, None, None] * outer
        # PSD: f'' >= 0 and f'/u >= 0
        return e, g, hs * self.mu_n[:, None, None]


class GarmentEnergy:
    """The potential energy of one garment at positions (V, 3) [m, J].

    Args:
        rest: the rest pattern (V, 3) (flat).
        faces: triangles (F, 3), consistently oriented.
        stretch, shear: VBD's ``tri_ke`` and ``tri_ka`` [N/m].
        bending: plate bending stiffness B [N m].
        density: areal density [kg/m^2].
        particle_radius_m: the particles' collision radius against the table and pusher.
        contact_ke: table and pusher contact stiffness [N/m].
        thickness_m: self-contact thickness [m]; self_ke its stiffness [N/m].
        contact: the self-contact model (:data:`CONTACT_MODELS`).
        barrier_dmin_m: ``ipc``: the barrier's dmin (default a quarter of the
            thickness; dhat is the rest of it).
        barrier_load: ``ipc``: the barrier's stiffness, as the load one point-triangle
            pair pushes with at ``dmin + dhat / 2``, in median particle weights.
        assembly: how :func:`newton_minimize` sums the Hessian's entries into its sparse
            matrix (:data:`ASSEMBLIES`).
    """

    def __init__(self, rest: np.ndarray, faces: np.ndarray, *, stretch: float, shear: float,
                 bending: float, density: float, particle_radius_m: float, contact_ke: float,
                 thickness_m: float, self_ke: float, contact: str = "penalty",
                 barrier_dmin_m: float | None = None, barrier_load: float = 1.0,
                 assembly: str = "coo"):
        rest = np.asarray(rest, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if rest.ndim != 2 or rest.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"GarmentEnergy needs rest (V, 3) and faces (F, 3), got "
                             f"{rest.shape} and {f.shape}")
        self.n = len(rest)
        self.faces = f
        self.mass = lumped_masses(rest, f, density)
        if (self.mass <= 0).any():
            raise ValueError("GarmentEnergy: a vertex belongs to no triangle of positive area")
        # membrane: rest frame per triangle (VBD's tri_pose: the inverse of the 2x2 rest
        # edge matrix in the triangle's own plane)
        e1 = rest[f[:, 1]] - rest[f[:, 0]]
        e2 = rest[f[:, 2]] - rest[f[:, 0]]
        u = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
        nrm = np.cross(e1, e2)
        self.area = 0.5 * np.linalg.norm(nrm, axis=1)
        v = np.cross(nrm / (2 * self.area)[:, None], u)
        dm = np.empty((len(f), 2, 2))
        dm[:, 0, 0] = (e1 * u).sum(1)
        dm[:, 1, 0] = (e1 * v).sum(1)
        dm[:, 0, 1] = (e2 * u).sum(1)
        dm[:, 1, 1] = (e2 * v).sum(1)
        self.dm_inv = np.linalg.inv(dm)
        # dF/dx: F[:, c] = sum_v B[t, v, c] x_v
        b = np.empty((len(f), 3, 2))
        b[:, 1] = self.dm_inv[:, 0, :]
        b[:, 2] = self.dm_inv[:, 1, :]
        b[:, 0] = -(b[:, 1] + b[:, 2])
        self.b = b
        # d vec(F) / d x per triangle, (T, 6, 9): vec(F) is (f0, f1), x is (x0, x1, x2)
        self._dfdx = np.einsum("tvc,ab->tcavb", b, np.eye(3)).reshape(len(f), 6, 9)
        self.mu = float(stretch)
        lam = float(shear) + self.mu
        self.lam = float(np.sign(lam) * max(abs(lam), 1e-6))
        self.alpha = 1.0 + self.mu / self.lam
        # bending hinges
        self.hinges = hinges(f)
        h = self.hinges
        a, c = rest[h[:, 2]], rest[h[:, 3]]
        length = np.linalg.norm(c - a, axis=1)
        axis = (c - a) / length[:, None]
        heights = np.zeros(len(h))
        for o in (h[:, 0], h[:, 1]):
            d = rest[o] - a
            heights += np.linalg.norm(d - (d * axis).sum(1, keepdims=True) * axis, axis=1)
        self.hinge_k = 1.5 * float(bending) / heights * length  # k L
        self.theta0 = dihedral_angles(rest, h)[0]
        self.radius = float(particle_radius_m)
        self.contact_ke = float(contact_ke)
        self.thickness = float(thickness_m)
        self.self_ke = float(self_ke)
        self.weight = self.mass * GRAVITY
        #: project the membrane's element Hessians to PSD (off: the exact Hessian)
        self.project = True
        # sparse assembly indices: per triangle 9x9, per hinge 12x12
        self._tri_rows, self._tri_cols = _block_indices(f)
        self._hinge_rows, self._hinge_cols = _block_indices(h)
        # self-contact leaves out the triangles touching the particle or one of its mesh
        # neighbours (those lie about an edge length away within the sheet)
        nv, nt = self.n, len(f)
        inc = sp.csr_matrix((np.ones(3 * nt), (f.reshape(-1), np.repeat(np.arange(nt), 3))),
                            shape=(nv, nt))
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        adj = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]],
                                                   np.r_[e[:, 1], e[:, 0]])),
                            shape=(nv, nv)) + sp.identity(nv, format="csr")
        near = (adj @ inc).tocsr()
        near.data[:] = 1.0
        self._near = near
        self._centroid_reach = float(np.max(np.linalg.norm(
            rest[f] - rest[f].mean(axis=1, keepdims=True), axis=2)))
        if contact not in CONTACT_MODELS:
            raise ValueError(f"GarmentEnergy: contact must be one of {list(CONTACT_MODELS)}, "
                             f"got {contact!r}")
        if assembly not in ASSEMBLIES:
            raise ValueError(f"GarmentEnergy: assembly must be one of {list(ASSEMBLIES)}, "
                             f"got {assembly!r}")
        self.assembly = assembly
        self._pattern = _MeshPattern(self) if assembly == "cached" else None
        self.contact = contact
        self.barrier: Barrier | None = None
        if contact == "ipc":
            dmin = 0.25 * self.thickness if barrier_dmin_m is None else float(barrier_dmin_m)
            self.barrier = Barrier(rest, f, dmin_m=dmin, dhat_m=self.thickness - dmin,
                                   weight_n=float(barrier_load) * float(np.median(self.weight)))

    # -- contact candidates -------------------------------------------------------------
    def contact_pairs(self, x: np.ndarray, reach: float) -> np.ndarray:
        """(particle, triangle) pairs, shape (N, 2), whose point-triangle distance may be
        below ``reach`` (centroid within reach + the largest rest centroid-corner distance
        x 1.5), triangles incident to the particle left out; none with the ``ipc``
        contact model (its pairs are the barrier's own)."""
        if self.barrier is not None:
            return np.zeros((0, 2), np.int64)
        cent = x[self.faces].mean(axis=1)
        r = reach + 1.5 * self._centroid_reach
        tree_t = cKDTree(cent)
        tree_p = cKDTree(x)
        pairs = tree_p.sparse_distance_matrix(tree_t, r, output_type="ndarray")
        if not len(pairs):
            return np.zeros((0, 2), np.int64)
        p = pairs["i"].astype(np.int64)
        t = pairs["j"].astype(np.int64)
        incident = np.asarray(self._near[p, t]).ravel() > 0
        out = np.stack([p[~incident], t[~incident]], axis=1)
        return out[np.lexsort((out[:, 1], out[:, 0]))]

    def pair_distances(self, x: np.ndarray, pairs: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance (N,), unit direction from the closest point to the particle (N, 3)
        and the closest point's barycentric coordinates (N, 3) of each pair."""
        p = x[pairs[:, 0]]
        tri = x[self.faces[pairs[:, 1]]]
        bary = closest_on_triangles(p, tri[:, 0], tri[:, 1], tri[:, 2])
        q = (bary[:, :, None] * tri).sum(axis=1)
        d = p - q
        dist = np.linalg.norm(d, axis=1)
        n = d / np.maximum(dist, 1e-12)[:, None]
        return dist, n, bary

    # -- energy -------------------------------------------------------------------------
    def energy(self, x: np.ndarray, pairs: np.ndarray, capsule: Capsule | None = None,
               friction: Friction | None = None, hessian: bool = True,
               triplets: bool = False):
        """The energy at x, its gradient (V, 3) and (with ``hessian``) the PSD Hessian
        approximation as a sparse (3V, 3V) matrix (else None); with ``triplets`` the
        Hessian as its unsummed COO entries (rows, cols, values) instead."""
        x = np.asarray(x, dtype=np.float64)
        grad = np.zeros((self.n, 3))
        rows, cols, vals = [], [], []
        e = 0.0
        # membrane
        f = self.faces
        xs = x[f]  # (T, 3 vertices, 3 coords)
        F = np.matmul(xs.transpose(0, 2, 1), self.b)  # (T, 3 coords, 2 columns)
        f0, f1 = F[:, :, 0], F[:, :, 1]
        cr = np.cross(f0, f1)
        J = np.sqrt(np.maximum((cr * cr).sum(1), 1e-20))
        nrm = cr / J[:, None]
        g0 = np.cross(f1, nrm)
        g1 = np.cross(nrm, f0)
        mu, lam, alpha = self.mu, self.lam, self.alpha
        ic = (f0 * f0).sum(1) + (f1 * f1).sum(1)
        e += float((self.area * (0.5 * mu * (ic - 2.0) + 0.5 * lam * (J - alpha) ** 2)).sum())
        s = lam * (J - alpha)
        P = mu * F + s[:, None, None] * np.stack([g0, g1], axis=2)  # (T, 3, 2)
        gv = np.matmul(self.b, P.transpose(0, 2, 1)) * self.area[:, None, None]
        # the membrane's and the hinges' gradients are summed per vertex below, in the
        # order of np.add.at over the triangles' corners, then the hinges' vertices
        parts_ids, parts_g = [f[:, k] for k in range(3)], [gv[:, k] for k in range(3)]
        if hessian:
            hf = self._membrane_hessian_F(f0, f1, nrm, J, g0, g1, s)  # (T, 6, 6)
            d = self._dfdx
            hx = np.matmul(np.matmul(d.transpose(0, 2, 1), hf), d) * self.area[:, None, None]
            rows.append(self._tri_rows)
            cols.append(self._tri_cols)
            vals.append(hx.reshape(-1))
        # bending
        h = self.hinges
        if len(h):
            theta, dth, _ = dihedral_angles(x, h)
            dtheta = theta - self.theta0
            dtheta = (dtheta + np.pi) % (2 * np.pi) - np.pi
            e += float((0.5 * self.hinge_k * dtheta ** 2).sum())
            gb = (self.hinge_k * dtheta)[:, None, None] * dth
            parts_ids += [h[:, k] for k in range(4)]
            parts_g += [gb[:, k] for k in range(4)]
            if hessian:
                flat = dth.reshape(-1, 12)
                hb = self.hinge_k[:, None, None] * flat[:, :, None] * flat[:, None, :]
                rows.append(self._hinge_rows)
                cols.append(self._hinge_cols)
                vals.append(hb.reshape(-1))
        ids_all, g_all = np.concatenate(parts_ids), np.concatenate(parts_g)
        for c in range(3):  # (bincount sums each bin's weights in order, from 0)
            grad[:, c] = np.bincount(ids_all, weights=g_all[:, c], minlength=self.n)
        # gravity
        e += float((self.weight * x[:, 2]).sum())
        grad[:, 2] += self.weight
        diag = np.zeros((self.n, 3))
        # pusher
        if capsule is not None:
            dist, n = _capsule_distance(x, capsule)
            pen = capsule.radius_m + self.radius - dist
            on = pen > 0
            if on.any():
                e += float(0.5 * self.contact_ke * (pen[on] ** 2).sum())
                grad[on] -= (self.contact_ke * pen[on])[:, None] * n[on]
                if hessian:
                    ids = np.flatnonzero(on)
                    blk = self.contact_ke * n[on][:, :, None] * n[on][:, None, :]
                    r, c = _vertex_block_indices(ids)
                    rows.append(r)
                    cols.append(c)
                    vals.append(blk.reshape(-1))
        # self-contact
        if len(pairs):
            dist, n, bary = self.pair_distances(x, pairs)
            pen = self.thickness - dist
            on = pen > 0
            if on.any():
                pr, n, bary, pen = pairs[on], n[on], bary[on], pen[on]
                # cubic penalty k / (3 h) (h - d)^3: C2 where contact starts
                kh = self.self_ke / self.thickness
                e += float(kh / 3.0 * (pen ** 3).sum())
                coef = np.concatenate([np.ones((len(pr), 1)), -bary], axis=1)  # (N, 4)
                jac = coef[:, :, None] * n[:, None, :]  # d dist / d (p, t0, t1, t2)
                gsc = -(kh * pen * pen)[:, None, None] * jac
                ids = np.concatenate([pr[:, :1], self.faces[pr[:, 1]]], axis=1)  # (N, 4)
                for k in range(4):
                    np.add.at(grad, ids[:, k], gsc[:, k])
                if hessian:
                    flat = jac.reshape(-1, 12)
                    hs = (2.0 * kh * pen)[:, None, None] * flat[:, :, None] * flat[:, None, :]
                    r, c = _block_indices(ids)
                    rows.append(r)
                    cols.append(c)
                    vals.append(hs.reshape(-1))
        # self-contact, IPC's barrier
        if self.barrier is not None:
            eb, gb, hb = self.barrier.terms(x, hessian, self.project)
            if not np.isfinite(eb):
                return float("inf"), grad, None
            e += eb
            grad += gb
            if hessian and hb is not None:
                rows.append(hb[0])
                cols.append(hb[1])
                vals.append(hb[2])
        # friction
        if friction is not None and len(friction.ids):
            ef, gf, hf = friction.energy(x)
            e += ef
            grad[friction.ids, :2] += gf
            if hessian:
                blk = np.zeros((len(friction.ids), 3, 3))
                blk[:, :2, :2] = hf
                r, c = _vertex_block_indices(friction.ids)
                rows.append(r)
                cols.append(c)
                vals.append(blk.reshape(-1))
        if not hessian:
            return e, grad, None
        rows.append(np.arange(3 * self.n))
        cols.append(np.arange(3 * self.n))
        vals.append(diag.reshape(-1))
        if triplets:
            return e, grad, (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        H = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(3 * self.n, 3 * self.n)).tocsr()
        return e, grad, H

    def _membrane_hessian_F(self, f0, f1, nrm, J, g0, g1, s) -> np.ndarray:
        """The membrane energy density's Hessian in (f0, f1), projected to PSD, (T, 6, 6)."""
        t = len(f0)
        mu, lam = self.mu, self.lam
        g = np.concatenate([g0, g1], axis=1)  # dJ/dF (T, 6)
        # dc/dF for c = f0 x f1: [-[f1]x, [f0]x]
        dc = np.concatenate([-_skew(f1), _skew(f0)], axis=2)  # (T, 3, 6)
        proj = np.eye(3)[None] - nrm[:, :, None] * nrm[:, None, :]
        d2j = np.matmul(np.matmul(dc.transpose(0, 2, 1), proj), dc) / J[:, None, None]
        sk = _skew(nrm)
        d2j[:, 0:3, 3:6] -= sk
        d2j[:, 3:6, 0:3] += sk
        hf = mu * np.broadcast_to(np.eye(6), (t, 6, 6)) + lam * g[:, :, None] * g[:, None, :] \
            + s[:, None, None] * d2j
        if not self.project:
            return hf
        w, v = np.linalg.eigh(hf)
        w = np.abs(w)
        return np.matmul(v * w[:, None, :], v.transpose(0, 2, 1))  # V diag(|w|) V^T

    def residual(self, grad: np.ndarray, free: np.ndarray) -> np.ndarray:
        """Each free particle's net force over its weight, ``|grad E_i| / (m_i g)``."""
        return np.linalg.norm(grad[free], axis=1) / self.weight[free]


def _skew(v: np.ndarray) -> np.ndarray:
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1),
                     np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], axis=1)


def _block_indices(elems: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the dense (3k x 3k) blocks of elements of k vertices,
    flattened in the order of a (N, k, 3, k, 3) array."""
    elems = np.asarray(elems, dtype=np.int64)
    k = elems.shape[1]
    dof = (3 * elems[:, :, None] + np.arange(3)[None, None]).reshape(len(elems), 3 * k)
    rows = np.broadcast_to(dof[:, :, None], (len(elems), 3 * k, 3 * k)).reshape(-1)
    cols = np.broadcast_to(dof[:, None, :], (len(elems), 3 * k, 3 * k)).reshape(-1)
    return rows, cols


def _vertex_block_indices(ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _block_indices(np.asarray(ids, dtype=np.int64)[:, None])


def _capsule_distance(x: np.ndarray, cap: Capsule) -> tuple[np.ndarray, np.ndarray]:
    """Each particle's distance to the capsule's axis segment and the unit direction from
    the segment to it."""
    rel = x - cap.center
    s = np.clip(rel @ cap.axis, -cap.half_length_m, cap.half_length_m)
    d = rel - s[:, None] * cap.axis
    dist = np.linalg.norm(d, axis=1)
    return dist, d / np.maximum(dist, 1e-12)[:, None]


@dataclass(frozen=True)
class Minimized:
    """One :func:`newton_minimize` run.

    Attributes:
        x: the positions reached (V, 3).
        iterations: Newton iterations run.
        residual: each free particle's net force over its weight at ``x`` (F,).
        converged: the largest residual is within the tolerance.
        energy: the energy at ``x``.
        normal: each particle's table normal force at ``x`` [N] (0 off the table), (V,).
    """

    x: np.ndarray
    iterations: int
    residual: np.ndarray
    converged: bool
    energy: float
    normal: np.ndarray


def newton_minimize(energy: GarmentEnergy, x: np.ndarray, free: np.ndarray, *,
                    tolerance: float, max_iterations: int, capsule: Capsule | None = None,
                    friction: Friction | None = None, proximal_s: float = 0.02,
                    max_move_m: float = 0.05, exact_below: float = 1.0) -> Minimized:
    """Minimize ``energy`` over the particles ``free`` (bool mask (V,)) from ``x`` (the
    others stay where ``x`` has them) until every free particle's net force is within
    ``tolerance`` of its weight or ``max_iterations`` Newton iterations have run.

    Each iteration: contact candidates within the step's reach, the PSD Hessian with a
    Levenberg-Marquardt term ``lambda m / proximal_s^2`` per particle (lambda starts at 1
    and shrinks by 4 after an accepted step, grows by 10 after a failed one), a sparse
    direct solve, a step bound (no particle moves by more than ``max_move_m``; no
    particle-triangle pair within reach closes by more than half its distance) and an
    Armijo backtracking line search on the energy."""
    x = np.array(x, dtype=np.float64)
    free = np.asarray(free, dtype=bool)
    fdof = np.repeat(free, 3)
    m3 = np.repeat(energy.mass, 3)[fdof] / proximal_s ** 2
    lam = 1.0
    h = energy.thickness
    r = energy.radius
    x[free, 2] = np.maximum(x[free, 2], r)
    lagged = friction
    friction = None if lagged is None else lagged.on_table(x, r)
    pairs_now = energy.contact_pairs(x, h)
    e, g, H = energy.energy(x, pairs_now, capsule, friction, triplets=True)
    if not np.isfinite(e):
        # IPC contact: a start with a pair at or within dmin (an intersecting or
        # over-pressed state) has no finite energy to descend; it is no equilibrium
        log.debug("no finite energy at the start (a pair within the barrier's dmin)")
        inf = np.full(int(free.sum()), np.inf)
        return Minimized(x, 0, inf, False, e, np.zeros(energy.n))
    res, active = _bound_residual(energy, x, g, free)
    it = 0
    lu, lu_dof, lu_it, last_full = None, None, 0, False
    while it < max_iterations and res.size and res.max() > tolerance:
        it += 1
        # the particles resting on the table with a net load into it keep their height
        dof = fdof.copy()
        dof.reshape(-1, 3)[active, 2] = False
        sub = dof[fdof]
        gf = g.reshape(-1)[dof]
        tries = [H]
        if res.max() < exact_below:
            # near the solution, first the exact Hessian's step (quadratic convergence
            # where it is a descent the line search takes whole)
            energy.project = False
            try:
                tries.insert(0, energy.energy(x, pairs_now, capsule, friction,
                                              triplets=True)[2])
            finally:
                energy.project = True
        done = False
        reuse = (lu is not None and len(tries) == 1 and np.array_equal(dof, lu_dof)
                 and it - lu_it < REFACTOR_EVERY and last_full)
        for k, Hk in enumerate(tries):
            exact = k == 0 and len(tries) == 2
            if not reuse:
                if Hk is None:  # skipped after the last step, expecting a reuse
                    Hk = H = energy.energy(x, pairs_now, capsule, friction, triplets=True)[2]
                try:
                    lu = _factor(energy, Hk, dof, lam * m3[sub])
                except (RuntimeError, ValueError):
                    lu = None
                    continue
                lu_dof, lu_it = dof, it
            dx = -lu.solve(gf)
            if not np.isfinite(dx).all():
                lu = None
                continue
            slope = float(gf @ dx)
            if not slope < 0:
                continue
            step = np.zeros((energy.n, 3))
            step.reshape(-1)[dof] = dx
            move = float(np.linalg.norm(step, axis=1).max())
            # candidates within the step's reach (bounded: a longer step is shortened)
            reach = h + min(2.0 * move, 2.0 * max_move_m)
            pairs = energy.contact_pairs(x, reach)
            alpha = bound = _step_bound(energy, x, step, pairs, reach, max_move_m)
            if energy.barrier is not None:
                # continuous collision detection: no pair reaches dmin along the step
                alpha = bound = bound * energy.barrier.step_fraction(x, x + bound * step)
                if not alpha > 0:
                    continue
            for _ in range(2 if exact else 30):
                xt = x + alpha * step
                xt[free, 2] = np.maximum(xt[free, 2], r)
                if energy.barrier is not None and not energy.barrier.step_is_free(x, xt):
                    alpha *= 0.5  # the table's projection bent the step into a pair
                    continue
                actual = float((g * (xt - x)).sum())
                et, gt, _ = energy.energy(xt, pairs, capsule, friction, hessian=False)
                if actual < 0 and et <= e + 1e-4 * actual:
                    done = True
                    break
                alpha *= 0.5
            if done:
                break
        if not done:
            if reuse:  # an old factorization's step failed: refactor, same lambda
                lu = None
                continue
            lam *= 10.0
            if lam > 1e12:
                break
            continue
        last_full = alpha == bound
        log.debug("it %d e %.6g res %.3g alpha %.3g bound %.3g lam %.3g move %.3g pairs %d "
                  "exact %s", it, et, res.max(), alpha, bound, lam, move, len(pairs), exact)
        x = xt
        if not reuse:
            lam = max(lam / 4.0, 1e-2)
        searched = friction
        friction = None if lagged is None else lagged.on_table(x, r)
        pairs_now = energy.contact_pairs(x, h)
        # the Hessian is skipped where the next iteration may reuse this factorization
        # (it is evaluated there if it does not: the same matrix, later)
        may_reuse = (LAZY_HESSIAN and lu is not None and alpha == bound
                     and it + 1 - lu_it < REFACTOR_EVERY)
        if may_reuse and energy.barrier is not None and _same_friction(searched, friction):
            # the line search's energy and gradient at x are this energy's (IPC contact
            # has no candidate pairs; the same particles on the table)
            e, g, H = et, gt, None
        else:
            e, g, H = energy.energy(x, pairs_now, capsule, friction, hessian=not may_reuse,
                                    triplets=True)
        res, active = _bound_residual(energy, x, g, free)
    # the reported residual with fresh candidates at the solution (the thickness's reach)
    pairs = energy.contact_pairs(x, energy.thickness)
    friction = None if lagged is None else lagged.on_table(x, r)
    e, g, _ = energy.energy(x, pairs, capsule, friction, hessian=False)
    res, active = _bound_residual(energy, x, g, free)
    normal = np.where(active, g[:, 2], 0.0)
    return Minimized(x, it, res, bool(not res.size or res.max() <= tolerance), e, normal)


def _factor(energy: GarmentEnergy, trip: tuple[np.ndarray, np.ndarray, np.ndarray],
            dof: np.ndarray, lm: np.ndarray):
    """A factorization (``.solve(b)``) of the Newton matrix of the degrees of freedom
    ``dof`` (bool (3V,)): the Hessian's COO entries ``trip`` summed (as
    ``energy.assembly`` says) plus the Levenberg-Marquardt diagonal ``lm`` (one value per
    degree of freedom kept). RuntimeError or ValueError where it fails."""
    if energy._pattern is None:
        A = _reduced(trip, dof) + sp.diags(lm)
    else:
        A = energy._pattern.matrix(trip, dof, lm)
    return spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


class _MeshPattern:
    """The sparsity pattern of a garment's membrane, bending and diagonal Hessian
    entries (fixed by the mesh) as a canonical CSC matrix of the 3V degrees of freedom,
    and each entry's slot in it: :meth:`matrix` sums a Hessian's entries with
    ``numpy.bincount`` instead of sorting them every iteration."""

    def __init__(self, energy: GarmentEnergy):
        n3 = 3 * energy.n
        rows = np.concatenate([energy._tri_rows, energy._hinge_rows, np.arange(n3)])
        cols = np.concatenate([energy._tri_cols, energy._hinge_cols, np.arange(n3)])
        uniq, slot = np.unique(cols * n3 + rows, return_inverse=True)
        #: the COO entries of the membrane and the hinges come first in the Hessian's
        #: triplets (GarmentEnergy.energy), the diagonal last
        self.head = len(energy._tri_rows) + len(energy._hinge_rows)
        self.n3, self.nnz = n3, len(uniq)
        self.slot = slot[:self.head]
        self.diag_slot = slot[self.head:]
        self.indices = (uniq % n3).astype(np.int32)
        self.indptr = np.searchsorted(uniq // n3, np.arange(n3 + 1)).astype(np.int32)

    def matrix(self, trip: tuple[np.ndarray, np.ndarray, np.ndarray], dof: np.ndarray,
               lm: np.ndarray) -> sp.csc_matrix:
        n3 = self.n3
        full = self._full(trip)
        # the rows and columns of dof, renumbered
        red = np.full(n3, -1, dtype=np.int64)
        red[dof] = np.arange(int(dof.sum()))
        colof = np.repeat(np.arange(n3), np.diff(full.indptr))
        keep = dof[full.indices] & dof[colof]
        k = int(dof.sum())
        counts = np.bincount(red[colof[keep]], minlength=k)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        data = full.data[keep]
        # the Levenberg-Marquardt term on the kept diagonal
        r_new = red[full.indices[keep]]
        c_new = red[colof[keep]]
        data = data + np.where(r_new == c_new, lm[c_new], 0.0)
        return sp.csc_matrix((data, r_new.astype(np.int32), indptr.astype(np.int32)),
                             shape=(k, k))


    def _full(self, trip: tuple[np.ndarray, np.ndarray, np.ndarray]) -> sp.csc_matrix:
        """The Hessian of every degree of freedom, canonical CSC."""
        rows, cols, vals = trip
        n3 = self.n3
        data = np.bincount(self.slot, weights=vals[:self.head], minlength=self.nnz)
        data[self.diag_slot] += vals[len(vals) - n3:]
        full = sp.csc_matrix((data, self.indices, self.indptr), shape=(n3, n3))
        mid = slice(self.head, len(vals) - n3)
        if len(vals) - n3 > self.head:  # contact and friction entries
            full = full + sp.csc_matrix((vals[mid], (rows[mid], cols[mid])), shape=(n3, n3))
        full.sum_duplicates()
        return full


def _reduced(trip: tuple[np.ndarray, np.ndarray, np.ndarray], dof: np.ndarray) -> sp.csc_matrix:
    """The Hessian's rows and columns of the degrees of freedom ``dof`` (bool (3V,)) as a
    CSC matrix, from its COO entries (duplicates summed)."""
    rows, cols, vals = trip
    red = np.full(len(dof), -1, dtype=np.int64)
    red[dof] = np.arange(int(dof.sum()))
    r, c = red[rows], red[cols]
    keep = (r >= 0) & (c >= 0)
    n = int(dof.sum())
    return sp.csc_matrix((vals[keep], (r[keep], c[keep])), shape=(n, n))


def _same_friction(a: Friction | None, b: Friction | None) -> bool:
    """Whether two restrictions of one lagged friction (:meth:`Friction.on_table`) hold
    the same particles."""
    if a is None or b is None:
        return a is b
    return bool(np.array_equal(a.ids, b.ids))


def _bound_residual(energy: GarmentEnergy, x: np.ndarray, g: np.ndarray, free: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The free particles' residuals with the table's reaction: a free particle on the
    table (``z <= r``) whose energy gradient pushes it down is held up by the table's
    normal force, which cancels that component. Returns the residuals (F,) and the mask
    (V,) of those particles."""
    active = free & (x[:, 2] <= energy.radius + 1e-12) & (g[:, 2] > 0)
    net = g.copy()
    net[active, 2] = 0.0
    return energy.residual(net, free), active


def _step_bound(energy: GarmentEnergy, x: np.ndarray, step: np.ndarray, pairs: np.ndarray,
                reach: float, max_move_m: float) -> float:
    """The largest step fraction (at most 1) under which no particle moves by more than
    ``max_move_m`` or by more than half the candidate reach, and no candidate pair closes
    by more than half its current distance (a pair's distance changes by at most the
    largest relative displacement of the particle and a triangle corner)."""
    move = float(np.linalg.norm(step, axis=1).max()) if len(step) else 0.0
    alpha = 1.0
    if move > 0:
        alpha = min(alpha, max_move_m / move, 0.5 * (reach - energy.thickness) / move
                    if reach > energy.thickness else alpha)
    if len(pairs):
        dist, _, _ = energy.pair_distances(x, pairs)
        rel = np.linalg.norm(step[pairs[:, 0], None, :] - step[energy.faces[pairs[:, 1]]],
                             axis=2).max(axis=1)
        # pairs already deep in contact are left to the penalty
        keep = (rel > 0) & (dist > 0.25 * energy.thickness)
        if keep.any():
            alpha = min(alpha, float((0.5 * dist[keep] / rel[keep]).min()))
    return max(alpha, 1e-6)
