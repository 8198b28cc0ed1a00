"""Geometry of articulated parts: pieces that are drawn, collided, or both.

A part (or the base) is a list of :class:`Piece`. A convex piece is drawn and
collided by the same shape: a MuJoCo primitive (box, cylinder, capsule,
sphere) or a convex point set (``hull``: rounded boxes, frusta), which MuJoCo
takes the convex hull of, exactly as drawn. A non-convex shape (a tube wall,
an arched handle, a ring) is one drawn-only piece (``visual``) plus its
convex decomposition as collide-only pieces, so MuJoCo never hulls a concave
surface. Visual triangles come from trimesh or from the sweeps below.

Every builder takes lengths in metres in the owner's frame (x out of the
object's front, z up); the generator scales them per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import fmt_floats as _fmt
from pz_dataset.geometry import mujoco_quat_to_matrix, quat_z_to

__all__ = ["KINDS", "Piece", "arc", "box", "capsule", "cylinder", "frustum", "hull",
           "mjcf_geoms", "part_mesh", "ring", "rounded_box", "sphere", "tube"]

#: the kinds of piece; all but ``visual`` are convex and collide
KINDS = ("box", "cylinder", "capsule", "sphere", "hull", "visual")
_IDENTITY = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Piece:
    """One shape of a part, in the part's frame.

    ``size`` follows MuJoCo: box half extents (3,), cylinder and capsule
    (radius, half length of the axis) with the axis along the piece's z,
    sphere (radius,). ``hull``: ``points`` (P, 3) whose convex hull is the
    shape. ``visual``: a triangle mesh ``points`` (V, 3), ``faces`` (F, 3),
    drawn only.
    """

    kind: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = _IDENTITY
    points: np.ndarray | None = None
    faces: np.ndarray | None = None
    #: drawn by the observer
    visible: bool = True
    #: a MuJoCo collision geom
    collides: bool = True

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"piece kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "visual" and self.collides:
            raise ValueError("a visual piece is not convex and cannot collide")
        if self.kind in ("hull", "visual") and self.points is None:
            raise ValueError(f"a {self.kind} piece needs its points")
        if self.kind == "visual" and self.faces is None:
            raise ValueError("a visual piece needs its faces")

    @property
    def rotation(self) -> np.ndarray:
        return mujoco_quat_to_matrix(np.asarray(self.quat, dtype=np.float64))

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Triangles of the piece in the part frame: vertices (V, 3) [m], faces (F, 3)."""
        import trimesh

        if self.kind == "box":
            from generators.meshes import box as box_mesh

            v, f, _ = box_mesh(np.asarray(self.size), subdivisions=1)
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.size[0], height=2 * self.size[1],
                                          sections=24)
            v, f = m.vertices, m.faces
        elif self.kind == "capsule":
            m = trimesh.creation.capsule(height=2 * self.size[1], radius=self.size[0],
                                         count=[12, 12])
            v, f = m.vertices, m.faces
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=2 if self.size[0] < 0.05 else 3,
                                           radius=self.size[0])
            v, f = m.vertices, m.faces
        elif self.kind == "hull":
            m = trimesh.convex.convex_hull(self.points)
            v, f = m.vertices, m.faces
        else:
            v, f = self.points, self.faces
        v = np.asarray(v, dtype=np.float64) @ self.rotation.T + np.asarray(self.pos)
        return v, np.asarray(f, dtype=np.int64)

    def inside(self, points: np.ndarray, tol: float) -> np.ndarray:
        """Which of ``points`` (N, 3), in the part frame [m], lie in the piece's
        collision shape grown by ``tol`` [m] (N,) bool. A ``visual`` piece holds none."""
        p = (np.asarray(points, dtype=np.float64) - np.asarray(self.pos)) @ self.rotation
        if self.kind == "box":
            return (np.abs(p) <= np.asarray(self.size) + tol).all(axis=1)
        if self.kind == "sphere":
            return np.linalg.norm(p, axis=1) <= self.size[0] + tol
        if self.kind == "cylinder":
            return ((np.linalg.norm(p[:, :2], axis=1) <= self.size[0] + tol)
                    & (np.abs(p[:, 2]) <= self.size[1] + tol))
        if self.kind == "capsule":
            z = np.clip(p[:, 2], -self.size[1], self.size[1])
            return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], 1), axis=1) <= self.size[0] + tol
        if self.kind == "hull":
            from scipy.spatial import ConvexHull

            eq = ConvexHull(self.points).equations  # (H, 4): n . x + d <= 0 inside
            return (p @ eq[:, :3].T + eq[:, 3] <= tol).all(axis=1)
        return np.zeros(len(p), dtype=bool)

    def scaled(self, s: float) -> Piece:
        """The piece with every length times ``s``."""
        return Piece(self.kind, tuple(float(x) * s for x in self.size),
                     tuple(float(x) * s for x in self.pos), self.quat,
                     None if self.points is None else self.points * s, self.faces,
                     self.visible, self.collides)



def mjcf_geoms(pieces: list[Piece], prefix: str) -> tuple[str, str]:
    """The MJCF ``<geom>`` elements of the colliding pieces and the ``<mesh>`` assets
    of their hulls, named after ``prefix``."""
    geoms, assets = [], []
    for i, p in enumerate(q for q in pieces if q.collides):
        place = f'pos="{_fmt(p.pos)}" quat="{_fmt(p.quat)}"'
        if p.kind == "hull":
            name = f"{prefix}_hull{i}"
            assets.append(f'<mesh name="{name}" vertex="{_fmt(p.points)}"/>')
            geoms.append(f'<geom type="mesh" mesh="{name}" {place}/>')
        else:
            geoms.append(f'<geom type="{p.kind}" size="{_fmt(p.size)}" {place}/>')
    return "".join(geoms), "".join(assets)


def part_mesh(pieces: list[Piece]) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The drawn triangles of ``pieces`` as one mesh: vertices (V, 3) [m], faces
    (F, 3) and per-corner texture coordinates (F, 3, 2) planar along each face's
    dominant axis, one texture across the part. None when nothing is drawn."""
    from generators.rigid.shapes import planar_uv

    drawn = [p.mesh() for p in pieces if p.visible]
    if not drawn:
        return None
    offsets = np.cumsum([0] + [len(v) for v, _ in drawn[:-1]])
    v = np.concatenate([v for v, _ in drawn])
    f = np.concatenate([f + o for (_, f), o in zip(drawn, offsets, strict=True)])
    return v, f, planar_uv(v, f, max(float(np.ptp(v, axis=0).max()), 1e-6))


# --- builders -------------------------------------------------------------------------


def _axis_quat(axis) -> tuple[float, float, float, float]:
    a = np.asarray(axis, dtype=np.float64)
    return tuple(float(x) for x in quat_z_to(a / np.linalg.norm(a)))


def box(half, center, quat=_IDENTITY) -> Piece:
    """A box of half extents ``half`` (3,) centred at ``center``."""
    return Piece("box", tuple(float(x) for x in half), tuple(float(x) for x in center),
                 tuple(float(x) for x in quat))


def cylinder(radius: float, p0, p1) -> Piece:
    """A solid cylinder of ``radius`` between the centres of its end discs ``p0``, ``p1``."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    return Piece("cylinder", (float(radius), float(np.linalg.norm(p1 - p0) / 2)),
                 tuple((p0 + p1) / 2), _axis_quat(p1 - p0))


def capsule(radius: float, p0, p1) -> Piece:
    """A capsule of ``radius`` around the segment ``p0``-``p1``."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    return Piece("capsule", (float(radius), float(np.linalg.norm(p1 - p0) / 2)),
                 tuple((p0 + p1) / 2), _axis_quat(p1 - p0))


def sphere(radius: float, center) -> Piece:
    return Piece("sphere", (float(radius),), tuple(float(x) for x in center))


def hull(points) -> Piece:
    """The convex hull of ``points`` (P, 3), drawn and collided as one convex piece."""
    return Piece("hull", points=np.asarray(points, dtype=np.float64))


def rounded_box(half, center, radius: float) -> Piece:
    """A box of half extents ``half`` whose edges and corners are rounded by ``radius``
    (at most the smallest half extent): the convex hull of eight corner spheres."""
    h = np.asarray(half, dtype=np.float64)
    r = min(float(radius), float(h.min()) * 0.999)
    u = _unit_sphere(3)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    pts = (corners[:, None] * (h - r) + r * u[None]).reshape(-1, 3)
    return hull(pts + np.asarray(center, dtype=np.float64))


def frustum(r0: float, r1: float, p0, p1, sections: int = 24) -> Piece:
    """A truncated cone from radius ``r0`` at ``p0`` to ``r1`` at ``p1`` (a cone when one is ~0)."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    R = mujoco_quat_to_matrix(np.asarray(_axis_quat(p1 - p0)))
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    c = np.stack([np.cos(a), np.sin(a), 0 * a], 1)
    ring0 = p0 + max(r0, 1e-4) * c @ R.T
    ring1 = p1 + max(r1, 1e-4) * c @ R.T
    return hull(np.concatenate([ring0, ring1]))


def _unit_sphere(n: int) -> np.ndarray:
    """Points on the unit sphere: ``n`` rings of latitude, poles included."""
    th = np.linspace(0, np.pi, n + 2)
    ph = np.linspace(0, 2 * np.pi, 2 * n + 2, endpoint=False)
    T, P = np.meshgrid(th[1:-1], ph, indexing="ij")
    body = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    return np.concatenate([body, [[0, 0, 1.0], [0, 0, -1.0]]])


def _sweep(path: np.ndarray, radius: float, closed: bool, sections: int = 10
           ) -> tuple[np.ndarray, np.ndarray]:
    """A tube of ``radius`` along the polyline ``path`` (K, 3), capped unless ``closed``."""
    K = len(path)
    tang = np.gradient(path, axis=0) if not closed else np.roll(path, -1, 0) - np.roll(path, 1, 0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tang[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    verts, frames = [], []
    n = np.cross(tang[0], ref)
    for k in range(K):  # parallel transport of the normal along the path
        n = n - tang[k] * (n @ tang[k])
        n /= np.linalg.norm(n)
        frames.append((n, np.cross(tang[k], n)))
    a = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    for k, (n, b) in enumerate(frames):
        verts.append(path[k] + radius * (np.cos(a)[:, None] * n + np.sin(a)[:, None] * b))
    v = np.concatenate(verts)
    faces = []
    rings = K if closed else K - 1
    for k in range(rings):
        k1 = (k + 1) % K
        for j in range(sections):
            j1 = (j + 1) % sections
            a0, a1, b0, b1 = k * sections + j, k * sections + j1, k1 * sections + j, \
                k1 * sections + j1
            faces += [[a0, b0, b1], [a0, b1, a1]]
    if not closed:
        for k, sgn in ((0, -1), (K - 1, 1)):
            c = len(v)
            v = np.concatenate([v, path[k][None]])
            for j in range(sections):
                j1 = (j + 1) % sections
                i0, i1 = k * sections + j, k * sections + j1
                faces.append([c, i1, i0] if sgn < 0 else [c, i0, i1])
    return v, np.asarray(faces, dtype=np.int64)


def _circle(center, radius: float, a0: float, a1: float, u, w, n: int) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return (np.asarray(center, dtype=np.float64) + radius
            * (np.cos(a)[:, None] * np.asarray(u, dtype=np.float64)
               + np.sin(a)[:, None] * np.asarray(w, dtype=np.float64)))


def arc(center, radius: float, wire: float, a0: float, a1: float, u, w,
        segments: int = 6) -> list[Piece]:
    """A bent rod (arched handle, bucket bail): a tube of radius ``wire`` along the
    circle ``center + radius (cos a u + sin a w)`` for ``a`` in [a0, a1]. Drawn as a
    swept tube (not convex); collided as ``segments`` capsules on the arc's chords,
    thickened by the sagitta so that they cover the drawn tube."""
    path = _circle(center, radius, a0, a1, u, w, 4 * segments + 1)
    v, f = _sweep(path, wire, closed=False)
    knots = path[::4]
    grow = wire + radius * (1 - np.cos((a1 - a0) / segments / 2))
    return [Piece("visual", points=v, faces=f, collides=False)] + [
        Piece("capsule", *_capsule_args(grow, knots[k], knots[k + 1]), visible=False)
        for k in range(segments)]


def ring(center, radius: float, wire: float, u=(1, 0, 0), w=(0, 1, 0),
         segments: int = 12) -> list[Piece]:
    """A closed ring (a torus: toilet seats, porthole rims): drawn as a swept tube,
    collided as ``segments`` capsules on its chords, thickened by the sagitta."""
    path = _circle(center, radius, 0.0, 2 * np.pi, u, w, 4 * segments + 1)[:-1]
    v, f = _sweep(path, wire, closed=True)
    knots = np.concatenate([path[::4], path[:1]])
    grow = wire + radius * (1 - np.cos(np.pi / segments))
    return [Piece("visual", points=v, faces=f, collides=False)] + [
        Piece("capsule", *_capsule_args(grow, knots[k], knots[k + 1]), visible=False)
        for k in range(segments)]


def _capsule_args(r, p0, p1):
    c = capsule(r, p0, p1)
    return c.size, c.pos, c.quat


def tube(r_in: float, r_out: float, z0: float, z1: float, center=(0.0, 0.0),
         segments: int = 16) -> list[Piece]:
    """A round vertical wall (pots, bins, drums) between radii ``r_in`` and ``r_out``,
    from z0 to z1, axis through ``center`` (x, y). Drawn as trimesh's annulus (not
    convex); collided as ``segments`` boxes around the wall, each covering its sector
    of the wall (outer face tangent to the outer radius, inner face on the chord of
    the inner one)."""
    import trimesh

    m = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=z1 - z0, sections=32)
    cx, cy = float(center[0]), float(center[1])
    v = np.asarray(m.vertices) + [cx, cy, (z0 + z1) / 2]
    out = [Piece("visual", points=v, faces=np.asarray(m.faces), collides=False)]
    inner = r_in * np.cos(np.pi / segments)
    t = r_out - inner
    half_w = r_out * np.tan(np.pi / segments)
    for k in range(segments):
        a = 2 * np.pi * (k + 0.5) / segments
        c = (r_out - t / 2) * np.array([np.cos(a), np.sin(a)])
        q = (np.cos(a / 2), 0.0, 0.0, np.sin(a / 2))
        out.append(Piece("box", (t / 2, half_w, (z1 - z0) / 2), (cx + c[0], cy + c[1],
                                                                  (z0 + z1) / 2), q,
                         visible=False))
    return out
