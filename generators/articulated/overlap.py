"""Collision checks between a PartNet-Mobility object's parts, on its triangle meshes.

PartNet-Mobility parts are drawn, not collided (their meshes are neither convex nor
closed, so MuJoCo's convex-hull contacts do not apply). Instead, points spread over
the moving part's surface are tested for lying inside the other parts' meshes at
every frame, with the generalized winding number (inside where it exceeds 1/2; it
is defined for open meshes too), as Warp's BVH mesh query computes it (its fast
winding number: a dipole approximation far from a BVH node's triangles).

Parts of PartNet-Mobility objects touch and often overlap a little as modelled (a
closed drawer inside its carcass), so what counts is the excess over the object's
rest pose (every joint at the value of its range nearest to 0, the pose the object
was modelled in): a scene is rejected (``parts_collide``) when, at some frame, more
of the moving part's points lie inside another part than in the rest pose, by more
than ``partnet.max_overlap_per_mille`` of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pz_dataset.errors import Rejected

__all__ = ["PartOverlap", "inside_mesh", "surface_points"]

_KERNEL = None


def _warp():
    from pz_dataset.observe.warp_init import quiet_warp

    return quiet_warp()


def _kernel():
    """The inside test, built (and cached by Warp on disk) on first use: per point,
    Warp's BVH query of the closest point with its sign from the fast winding number
    (inside where the winding number exceeds 1/2)."""
    global _KERNEL
    if _KERNEL is None:
        wp = _warp()

        @wp.kernel
        def inside(mesh: wp.uint64, points: wp.array(dtype=wp.vec3),
                   out: wp.array(dtype=wp.int32)):
            i = wp.tid()
            q = wp.mesh_query_point_sign_winding_number(mesh, points[i], 1.0e6, 2.0, 0.5)
            out[i] = 0
            if q.result and q.sign < 0.0:
                out[i] = 1

        _KERNEL = inside
    return _KERNEL


def _wp_mesh(vertices: np.ndarray, faces: np.ndarray):
    wp = _warp()
    return wp.Mesh(points=wp.array(np.asarray(vertices, dtype=np.float32), dtype=wp.vec3),
                   indices=wp.array(np.asarray(faces, dtype=np.int32).ravel(), dtype=wp.int32),
                   support_winding_number=True)


def inside_mesh(points: np.ndarray, mesh) -> np.ndarray:
    """Which ``points`` (P, 3), in the mesh's frame, lie inside ``mesh`` (a
    ``warp.Mesh`` built with winding numbers, or ``(vertices, faces)``): (P,) bool."""
    wp = _warp()
    if isinstance(mesh, tuple):
        mesh = _wp_mesh(*mesh)
    if not len(points):
        return np.zeros(0, dtype=bool)
    pts = wp.array(np.asarray(points, dtype=np.float32), dtype=wp.vec3)
    out = wp.zeros(len(points), dtype=wp.int32)
    wp.launch(_kernel(), dim=len(points), inputs=[mesh.id, pts, out])
    return out.numpy().astype(bool)


def surface_points(vertices: np.ndarray, faces: np.ndarray, count: int) -> np.ndarray:
    """``count`` points spread over the mesh's area, without randomness: the
    centroids of the faces at evenly spaced quantiles of the cumulative area; (count, 3)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cum = np.cumsum(area)
    if count <= 0 or cum[-1] <= 0:
        return np.zeros((0, 3))
    at = (np.arange(count) + 0.5) / count * cum[-1]
    idx = np.minimum(np.searchsorted(cum, at), len(faces) - 1)
    return tri[idx].mean(axis=1)


@dataclass(frozen=True)
class PartOverlap:
    """The moving part's surface points and the other parts' meshes, in their part
    frames: :meth:`check` poses them."""

    #: the moving part's index among the bodies, its name, its points (P, 3)
    mover: int
    names: tuple[str, ...]
    points: np.ndarray
    #: each body's mesh (vertices, faces) in its frame; None for the mover and for
    #: bodies that move with it (its descendants)
    meshes: tuple[tuple[np.ndarray, np.ndarray] | None, ...]

    def inside(self, poses: np.ndarray, built: list | None = None) -> np.ndarray:
        """Per body, the moving part's points inside it at ``poses`` (bodies, 4, 4);
        (bodies,). ``built``: the bodies' Warp meshes, when already built."""
        P = self.points @ poses[self.mover, :3, :3].T + poses[self.mover, :3, 3]
        out = np.zeros(len(self.meshes), dtype=np.int64)
        for k, mesh in enumerate(self.meshes):
            if mesh is None:
                continue
            R, t = poses[k, :3, :3], poses[k, :3, 3]
            local = (P - t) @ R  # (world -> part k's frame)
            lo, hi = mesh[0].min(axis=0), mesh[0].max(axis=0)
            near = np.all((local >= lo) & (local <= hi), axis=1)  # (none outside is inside)
            if near.any():
                out[k] = int(inside_mesh(local[near], built[k] if built else mesh).sum())
        return out

    def check(self, poses: np.ndarray, rest: np.ndarray, max_per_mille: float) -> None:
        """Reject the motion ``poses`` (T, bodies, 4, 4) whose moving part lies
        deeper inside another part than in the ``rest`` poses (bodies, 4, 4).

        Raises:
            Rejected: ``parts_collide``, naming the parts, the frame and the share.
        """
        if not len(self.points):
            return
        built = [None if m is None else _wp_mesh(*m) for m in self.meshes]
        base = self.inside(rest, built)
        for t in range(len(poses)):
            excess = (self.inside(poses[t], built) - base) * 1000.0 / len(self.points)
            k = int(np.argmax(excess))
            if excess[k] > max_per_mille:
                raise Rejected("parts_collide", f"{self.names[self.mover]} lies inside "
                               f"{self.names[k]} at frame {t} ({excess[k]:.0f} of 1000 "
                               "surface points beyond the rest pose)")
