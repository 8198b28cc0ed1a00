"""The procedural shape library of rigid drops, and user meshes through trimesh.

A ``RigidShape`` is what the renderer sees (one triangle mesh with per-corner
UVs, in the body frame) and what MuJoCo collides (a list of geoms). Convex
families collide with one geom, a native primitive where MuJoCo has one and
the mesh itself (MuJoCo takes its convex hull) otherwise. The non-convex
``compound`` family (L, T, U and dumbbell shapes) is built from convex pieces,
which are its convex decomposition: each piece is one collision geom.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from generators.meshes import box
from pz_dataset.geometry import quat_z_to

FAMILIES = ("box", "cylinder", "capsule", "ellipsoid", "hull", "superquadric", "compound")
MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".ply", ".off")


@dataclass
class Geom:
    """One MuJoCo collision geom, in the body frame."""

    type: str  # "box", "cylinder", "capsule", "ellipsoid", "sphere" or "mesh"
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    vertices: np.ndarray | None = None  # (V, 3) for "mesh"


@dataclass
class RigidShape:
    family: str
    vertices: np.ndarray  # (V, 3) body frame [m]
    faces: np.ndarray  # (F, 3)
    uv: np.ndarray  # (F, 3, 2)
    geoms: list[Geom] = field(default_factory=list)

    @property
    def radius(self) -> float:
        """Bounding radius about the body origin [m]."""
        return float(np.linalg.norm(self.vertices, axis=1).max())


def planar_uv(vertices: np.ndarray, faces: np.ndarray, scale: float) -> np.ndarray:
    """Per-corner UVs by projecting each face along its dominant normal axis."""
    tri = vertices[faces]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    a, b = (axis + 1) % 3, (axis + 2) % 3
    F = np.arange(len(faces))[:, None]
    return np.stack([tri[F, np.arange(3), a[:, None]], tri[F, np.arange(3), b[:, None]]],
                    axis=-1) / scale + 0.5


def _from_trimesh(mesh, family: str, geoms: list[Geom], scale: float) -> RigidShape:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    return RigidShape(family, v, f, planar_uv(v, f, scale), geoms)


def make_shape(family: str, size: float, rng: np.random.Generator) -> RigidShape:
    """A random shape of ``family`` whose extent is about ``size`` [m]."""
    import trimesh

    s = size / 2
    if family == "box":
        h = s * rng.uniform(0.4, 1.0, 3)
        v, f, uv = box(h, subdivisions=2)
        return RigidShape(family, v, f, uv, [Geom("box", tuple(h))])
    if family == "cylinder":
        r, hh = s * rng.uniform(0.3, 0.9), s * rng.uniform(0.4, 1.0)
        m = trimesh.creation.cylinder(radius=r, height=2 * hh, sections=32)
        return _from_trimesh(m, family, [Geom("cylinder", (r, hh))], size)
    if family == "capsule":
        r, hh = s * rng.uniform(0.25, 0.5), s * rng.uniform(0.3, 0.6)
        m = trimesh.creation.capsule(height=2 * hh, radius=r, count=[16, 16])
        return _from_trimesh(m, family, [Geom("capsule", (r, hh))], size)
    if family == "ellipsoid":
        axes = s * rng.uniform(0.4, 1.0, 3)
        m = trimesh.creation.icosphere(subdivisions=3)
        m.vertices = m.vertices * axes
        return _from_trimesh(m, family, [Geom("ellipsoid", tuple(axes))], size)
    if family == "hull":
        pts = rng.standard_normal((int(rng.integers(8, 24)), 3)) * s * rng.uniform(0.4, 1.0, 3)
        m = trimesh.convex.convex_hull(pts)
        m.vertices = m.vertices - m.centroid
        return _from_trimesh(m, family, [Geom("mesh", vertices=np.asarray(m.vertices))], size)
    if family == "superquadric":
        return _superquadric(s * rng.uniform(0.5, 1.0, 3), rng.uniform(0.3, 1.0, 2), size)
    if family == "compound":
        return _compound(s, rng, size)
    raise ValueError(f"unknown shape family {family!r}; known: {', '.join(FAMILIES)}")


def _superquadric(axes: np.ndarray, eps: np.ndarray, size: float, n: int = 24) -> RigidShape:
    """A superellipsoid (exponents <= 1: convex, from rounded boxes to ellipsoids)."""
    import trimesh

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    eta = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    om = np.linspace(-np.pi, np.pi, 2 * n, endpoint=False)
    E, O = np.meshgrid(eta, om, indexing="ij")
    x = axes[0] * spow(np.cos(E), eps[0]) * spow(np.cos(O), eps[1])
    y = axes[1] * spow(np.cos(E), eps[0]) * spow(np.sin(O), eps[1])
    z = axes[2] * spow(np.sin(E), eps[0])
    pts = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    m = trimesh.convex.convex_hull(pts)  # convex for these exponents: the hull is the shape
    return _from_trimesh(m, "superquadric", [Geom("mesh", vertices=np.asarray(m.vertices))],
                         size)


def _compound(s: float, rng: np.random.Generator, size: float) -> RigidShape:
    """Non-convex L, T, U or dumbbell shapes made of boxes and capsules (their pieces)."""
    kind = str(rng.choice(["L", "T", "U", "dumbbell"]))
    t = s * rng.uniform(0.18, 0.3)  # bar half-thickness
    L = s * rng.uniform(0.6, 1.0)  # bar half-length
    pieces: list[tuple[np.ndarray, np.ndarray]] = []  # (half extent, center) of boxes
    if kind == "L":
        pieces = [(np.array([L, t, t]), np.array([0.0, 0, 0])),
                  (np.array([t, L, t]), np.array([L - t, L - t, 0]))]
    elif kind == "T":
        pieces = [(np.array([L, t, t]), np.array([0.0, 0, 0])),
                  (np.array([t, L, t]), np.array([0.0, -L + t, 0]))]
    elif kind == "U":
        pieces = [(np.array([L, t, t]), np.array([0.0, 0, 0])),
                  (np.array([t, L, t]), np.array([L - t, L - t, 0])),
                  (np.array([t, L, t]), np.array([-L + t, L - t, 0]))]
    verts, faces, uvs, geoms = [], [], [], []
    if kind == "dumbbell":
        import trimesh

        r = t * 0.8
        bar = trimesh.creation.cylinder(radius=r, height=2 * L, sections=24)
        bar.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        ends = []
        for sx in (-1.0, 1.0):
            e = trimesh.creation.icosphere(subdivisions=2, radius=2.2 * t)
            e.apply_translation([sx * L, 0, 0])
            ends.append(e)
            geoms.append(Geom("sphere", (2.2 * t,), pos=(sx * L, 0.0, 0.0)))
        along_x = tuple(float(x) for x in quat_z_to(np.array([1.0, 0, 0])))
        geoms.append(Geom("cylinder", (r, L), quat=along_x))
        m = trimesh.util.concatenate([bar, *ends])
        return _from_trimesh(m, "compound", geoms, size)
    offset = 0
    center = np.mean([c for _, c in pieces], axis=0)
    for h, c in pieces:
        v, f, uv = box(h, subdivisions=2)
        verts.append(v + c - center)
        faces.append(f + offset)
        uvs.append(uv)
        offset += len(v)
        geoms.append(Geom("box", tuple(h), pos=tuple(c - center)))
    return RigidShape("compound", np.concatenate(verts), np.concatenate(faces),
                      np.concatenate(uvs), geoms)


def load_user_meshes(folder: str | Path) -> list[Path]:
    """Mesh files (OBJ, STL, GLB, ...) under ``folder``, sorted, so choices are seeded."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"mesh folder {root} does not exist")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise ValueError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) under {root}")
    return files


def user_shape(path: Path, size: float) -> RigidShape:
    """A user mesh scaled to ``size``; it collides as its convex hull."""
    import trimesh

    m = trimesh.load(str(path), force="mesh")
    if len(m.faces) == 0:
        raise ValueError(f"{path}: no triangles")
    m.vertices = m.vertices - m.bounding_box.centroid
    m.vertices = m.vertices * (size / max(float(np.ptp(m.vertices, axis=0).max()), 1e-9))
    hull = m.convex_hull
    return _from_trimesh(m, f"user:{path.name}", [Geom("mesh", vertices=np.asarray(hull.vertices))],
                         size)
