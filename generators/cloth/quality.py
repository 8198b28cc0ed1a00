"""The cloth generator's quality gates (:func:`check_gates`) and the measures they use,
edge strain and self-intersections.

Used by the cloth generator's quality gates (``check_gates``, below) and by the solver
comparison of ``tools/perf/cloth_solvers.py``. Self-intersections are counted with a Warp
BVH (``wp.Mesh``): every mesh edge is tested against the triangles its bounding box
overlaps, skipping triangles that share a vertex with it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pz_dataset.errors import Rejected
from pz_dataset.observe.warp_init import quiet_warp

if TYPE_CHECKING:
    from generators.cloth.config import ClothConfig
    from generators.cloth.garments import Garment
    from generators.cloth.recording import ClothRecording

__all__ = ["GRIP_ZONE_RADII", "check_gates", "edge_crossings", "edge_strain", "gate_figures",
           "grip_zone_edges", "mesh_edges", "self_intersections"]

#: the grip zone: edges with an end within this many grasp radii (at least this many rest
#: edge lengths) of a grasped vertex on the rest pattern; while the gripper holds, the
#: cloth's weight and inertia pull on a few held particles there, a point load whose peak
#: strain grows as the mesh is refined (tools/perf/cloth_quality.py, docs/generators.md)
GRIP_ZONE_RADII = 3.0

wp = quiet_warp()  # Warp, initialized without its banner (in worker processes too)


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of a triangle mesh, shape (E, 2), sorted per row."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_strain(points: np.ndarray, edges: np.ndarray, rest_length: np.ndarray) -> np.ndarray:
    """Relative length change ``|x_i - x_j| / L0 - 1`` of every edge, shape (..., E).

    ``points`` has shape (..., V, 3); positive is stretch, negative compression.
    """
    p = np.asarray(points, dtype=np.float64)
    d = np.linalg.norm(p[..., edges[:, 0], :] - p[..., edges[:, 1], :], axis=-1)
    return d / rest_length - 1.0


@wp.kernel
def _edge_triangle_crossings(mesh: wp.uint64, points: wp.array[wp.vec3],
                             faces: wp.array[wp.int32], edges: wp.array2d[wp.int32],
                             count: wp.array[wp.int32]):
    e = wp.tid()
    i = edges[e, 0]
    j = edges[e, 1]
    a = points[i]
    b = points[j]
    lo = wp.min(a, b)
    hi = wp.max(a, b)
    query = wp.mesh_query_aabb(mesh, lo, hi)
    f = int(0)  # noqa: UP018 (a mutable Warp variable)
    n = int(0)  # noqa: UP018
    while wp.mesh_query_aabb_next(query, f):
        f0 = faces[3 * f]
        f1 = faces[3 * f + 1]
        f2 = faces[3 * f + 2]
        if f0 == i or f1 == i or f2 == i or f0 == j or f1 == j or f2 == j:
            continue
        p0 = points[f0]
        p1 = points[f1]
        p2 = points[f2]
        # segment a-b against triangle p0 p1 p2 (Moller-Trumbore)
        d = b - a
        e1 = p1 - p0
        e2 = p2 - p0
        pv = wp.cross(d, e2)
        det = wp.dot(e1, pv)
        if wp.abs(det) < 1.0e-12:
            continue
        inv = 1.0 / det
        tv = a - p0
        u = wp.dot(tv, pv) * inv
        if u < 0.0 or u > 1.0:
            continue
        qv = wp.cross(tv, e1)
        v = wp.dot(d, qv) * inv
        if v < 0.0 or u + v > 1.0:
            continue
        t = wp.dot(e2, qv) * inv
        if t >= 0.0 and t <= 1.0:
            n += 1
    count[e] = n


def grip_zone_edges(rest: np.ndarray, edges: np.ndarray, grasp_vertices: np.ndarray,
                    grasp_radius_m: float) -> np.ndarray:
    """Mask (E,) of the edges in the grip zone of any grasped vertex (:data:`GRIP_ZONE_RADII`),
    by distance on the rest pattern ``rest`` (V, 3); none without grasps."""
    if not len(grasp_vertices):
        return np.zeros(len(edges), dtype=bool)
    length = float(np.median(np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)))
    zone = GRIP_ZONE_RADII * max(grasp_radius_m, length)
    g = rest[np.asarray(grasp_vertices, dtype=np.int64)]
    near = (np.linalg.norm(rest[:, None, :] - g[None], axis=2) <= zone).any(axis=1)
    return near[edges[:, 0]] | near[edges[:, 1]]


def edge_crossings(points: np.ndarray, faces: np.ndarray,
                   edges: np.ndarray | None = None) -> np.ndarray:
    """Per edge (E,), the number of triangles sharing no vertex with it that it crosses."""
    edges = mesh_edges(faces) if edges is None else edges
    pts = wp.array(np.asarray(points, dtype=np.float32), dtype=wp.vec3, device="cpu")
    idx = wp.array(np.asarray(faces, dtype=np.int32).ravel(), dtype=wp.int32, device="cpu")
    mesh = wp.Mesh(points=pts, indices=idx)
    out = wp.zeros(len(edges), dtype=wp.int32, device="cpu")
    wp.launch(_edge_triangle_crossings, dim=len(edges),
              inputs=[mesh.id, pts, idx, wp.array(edges.astype(np.int32), dtype=wp.int32,
                                                  device="cpu")],
              outputs=[out], device="cpu")
    return out.numpy()


def self_intersections(points: np.ndarray, faces: np.ndarray,
                       edges: np.ndarray | None = None) -> int:
    """Number of (edge, triangle) pairs that cross, edges and triangles sharing no
    vertex. 0 for an intersection-free mesh; a cloth passing through itself
    scores at least a few (each crossing curve is cut by several edges)."""
    return int(edge_crossings(points, faces, edges).sum())


def check_gates(config: ClothConfig, garment: Garment, rec: ClothRecording, *,
                strain_outside_grip: bool | None = None) -> dict:
    """The cloth's physics gates on a recording, in order: finite positions, every
    frame at equilibrium (static_equilibrium mode), no explosion, nothing through the
    table, bounded edge strain, the grasp held, few
    self-intersections at the end. Raises :class:`Rejected` with the first that fails;
    returns the figures (``meta["physics"]["quality"]``).

    The strain gate takes the worst frame's 99th percentile of every edge's |strain|;
    with ``strain_outside_grip`` (not the generator's default: it would change the
    recorded episodes' meta, docs/generators.md) the edges in a held grasp's grip zone
    (:func:`grip_zone_edges`) are left out while the gripper holds (None: the config's
    ``strain_outside_grip``)."""
    if strain_outside_grip is None:
        strain_outside_grip = bool(config.strain_outside_grip)
    frames = rec.frames
    if not np.isfinite(frames).all():
        raise Rejected("nan", "cloth positions became non-finite")
    for k, e in enumerate(rec.equilibrium):
        if not e.converged and e.residual_max <= config.equilibrium_tolerance:
            # at equilibrium, but where the grippers stopped short of the frame's pose
            # (going on would drag the cloth through itself): the grasp gate's reason
            raise Rejected("grasp_lost", f"frame {k}: the held particles stopped "
                           f"{e.grasp_error_m * 1e3:.1f} mm short of the commanded pose "
                           f"(max_grasp_error_m {config.max_grasp_error_m}); the frame is "
                           f"at equilibrium there (largest net force "
                           f"{e.residual_max:.3f} of a particle's weight)")
        if not e.converged:
            raise Rejected("equilibrium", f"frame {k} not at equilibrium: the largest net "
                           f"force is {e.residual_max:.3f} of a particle's weight after "
                           f"{e.steps} steps (equilibrium_tolerance "
                           f"{config.equilibrium_tolerance})")
    if rec.max_speed > config.max_speed_mps:
        raise Rejected("explosion", f"particle speed {rec.max_speed:.1f} m/s")
    below = float(max(0.0, -frames[..., 2].min()))
    if below > config.max_below_table_m:
        raise Rejected("through_table", f"a particle {below * 1e3:.1f} mm under the table")
    edges = mesh_edges(garment.faces)
    rest = np.linalg.norm(garment.vertices[edges[:, 0]] - garment.vertices[edges[:, 1]], axis=1)
    strain = np.abs(edge_strain(frames, edges, rest))
    if strain_outside_grip:
        p99 = _p99_outside_grip(config, garment, rec, edges, strain)
    else:
        p99 = float(np.percentile(strain, 99, axis=1).max())
    if p99 > config.max_strain:
        raise Rejected("strain", f"99th-percentile edge strain {p99:.2f} > "
                       f"{config.max_strain}"
                       + (" (outside the grip zones)" if strain_outside_grip else ""))
    if rec.grasp_error > config.max_grasp_error_m:
        raise Rejected("grasp_lost", f"a held particle is {rec.grasp_error * 1e3:.2f} mm off "
                       "its commanded path")
    si = self_intersections(frames[-1], garment.faces, edges)
    if si > config.max_self_intersections:
        raise Rejected("self_intersection", f"{si} edge-triangle crossings at the end")
    out = {"strain_p99": p99, "strain_max": float(strain.max()),
           "below_table_m": below, "self_intersections": si,
           "grasp_error_m": rec.grasp_error, "max_speed_mps": rec.max_speed}
    if rec.equilibrium:
        out["equilibrium_residual_max"] = max(e.residual_max for e in rec.equilibrium)
    return out


def gate_figures(config: ClothConfig, garment: Garment, rec: ClothRecording) -> dict:
    """Every figure :func:`check_gates` tests, measured whether or not a gate fails
    (non-finite positions give NaN figures): for statistics of rejected episodes too
    (``tools/perf/cloth_quality.py``)."""
    frames = rec.frames
    finite = bool(np.isfinite(frames).all())
    edges = mesh_edges(garment.faces)
    rest = np.linalg.norm(garment.vertices[edges[:, 0]] - garment.vertices[edges[:, 1]], axis=1)
    strain = np.abs(edge_strain(frames, edges, rest))
    return {"finite": finite,
            "strain_p99": float(np.percentile(strain, 99, axis=1).max()) if finite else np.nan,
            "strain_max": float(strain.max()) if finite else np.nan,
            "below_table_m": float(max(0.0, -frames[..., 2].min())) if finite else np.nan,
            "self_intersections": (self_intersections(frames[-1], garment.faces, edges)
                                   if finite else -1),
            "strain_p99_outside_grip": (_p99_outside_grip(config, garment, rec, edges, strain)
                                        if finite else np.nan),
            "grasp_error_m": float(rec.grasp_error), "max_speed_mps": float(rec.max_speed),
            **({"equilibrium_residual_max": max(e.residual_max for e in rec.equilibrium),
                "equilibrium_converged": all(e.converged for e in rec.equilibrium),
                "equilibrium_steps": sum(e.steps for e in rec.equilibrium)}
               if rec.equilibrium else {})}


def _p99_outside_grip(config: ClothConfig, garment: Garment, rec: ClothRecording,
                      edges: np.ndarray, strain: np.ndarray) -> float:
    """The worst frame's 99th-percentile |strain| over the edges outside the grip zone
    while a gripper holds (every edge at the other frames)."""
    plan = rec.plan
    grip = grip_zone_edges(garment.vertices, edges, plan.grasp_vertices, config.grasp_radius_m)
    times = np.arange(len(strain)) / config.fps
    worst = 0.0
    for k, t in enumerate(times):
        keep = ~grip if (grip.any() and plan.held_now(float(t))) else slice(None)
        worst = max(worst, float(np.percentile(strain[k, keep], 99)))
    return worst
