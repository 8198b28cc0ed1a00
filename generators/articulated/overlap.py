"""Collision checks between a PartNet-Mobility object's parts, on its triangle meshes.

PartNet-Mobility parts are drawn, not collided (their meshes are neither convex nor
closed, so MuJoCo's convex-hull contacts do not apply). Instead, points spread over
the moving part's surface are tested for lying inside the other parts' meshes at
every frame, with the generalized winding number (inside where it exceeds 1/2; it
is defined for open meshes too). Parts of PartNet-Mobility objects touch and often
overlap a little as modelled (a closed drawer inside its carcass), so what counts
is the excess over the object's rest pose (every joint at the value of its range
nearest to 0, the pose the object was modelled in): a scene is rejected
(``parts_collide``) when, at some frame, more of the moving part's points lie
inside another part than in the rest pose, by more than
``partnet.max_overlap_per_mille`` of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pz_dataset.errors import Rejected

__all__ = ["PartOverlap", "surface_points", "winding_numbers"]

#: faces per block of the winding-number sum (bounds its temporary arrays)
_BLOCK = 1024


def winding_numbers(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Generalized winding number of each point (P, 3) about the mesh
    (``vertices`` (V, 3), ``faces`` (F, 3)): 1 inside a closed outward mesh, 0
    outside, between them near holes; (P,). Each triangle adds its solid angle
    (Van Oosterom and Strackee's formula) over 4 pi."""
    out = np.zeros(len(points))
    for lo in range(0, len(faces), _BLOCK):
        tri = vertices[faces[lo:lo + _BLOCK]]  # (B, 3, 3)
        r = tri[None] - points[:, None, None]  # (P, B, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("pbi,pbi->pb", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("pbi,pbi->pb", a, b) * lc
               + np.einsum("pbi,pbi->pb", b, c) * la + np.einsum("pbi,pbi->pb", c, a) * lb)
        out += 2.0 * np.arctan2(det, den).sum(axis=1)
    return out / (4.0 * np.pi)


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

    def inside(self, poses: np.ndarray) -> np.ndarray:
        """Per body, the moving part's points inside it at ``poses`` (bodies, 4, 4); (bodies,)."""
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
                out[k] = int((winding_numbers(local[near], *mesh) > 0.5).sum())
        return out

    def check(self, poses: np.ndarray, rest: np.ndarray, max_per_mille: float) -> None:
        """Reject the motion ``poses`` (T, bodies, 4, 4) whose moving part lies
        deeper inside another part than in the ``rest`` poses (bodies, 4, 4).

        Raises:
            Rejected: ``parts_collide``, naming the parts, the frame and the share.
        """
        if not len(self.points):
            return
        base = self.inside(rest)
        for t in range(len(poses)):
            excess = (self.inside(poses[t]) - base) * 1000.0 / len(self.points)
            k = int(np.argmax(excess))
            if excess[k] > max_per_mille:
                raise Rejected("parts_collide", f"{self.names[self.mover]} lies inside "
                               f"{self.names[k]} at frame {t} ({excess[k]:.0f} of 1000 "
                               "surface points beyond the rest pose)")
