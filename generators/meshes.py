"""Procedural triangle meshes with per-corner texture coordinates.

Each builder returns ``(vertices (V, 3) float64, faces (F, 3) int64, uv (F, 3, 2))``
with outward, counter-clockwise faces, in the object's own frame.
"""

from __future__ import annotations

import numpy as np

Mesh = tuple[np.ndarray, np.ndarray, np.ndarray]


def box(half_extent: np.ndarray, subdivisions: int = 4) -> Mesh:
    """A box of half edge lengths ``half_extent`` (3,), each face a grid of quads."""
    h = np.asarray(half_extent, dtype=np.float64)
    verts, faces, uvs = [], [], []
    n = subdivisions
    g = np.linspace(-1.0, 1.0, n + 1)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            a, b = (axis + 1) % 3, (axis + 2) % 3
            if sign < 0:
                a, b = b, a  # keep the winding outward
            base = sum(len(v) for v in verts)
            A, B = np.meshgrid(g, g, indexing="ij")
            p = np.zeros((n + 1, n + 1, 3))
            p[..., axis] = sign
            p[..., a], p[..., b] = A, B
            verts.append((p * h).reshape(-1, 3))
            uv_grid = np.stack([(A + 1) / 2, (B + 1) / 2], axis=-1).reshape(-1, 2)
            for i in range(n):
                for j in range(n):
                    q = [i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1,
                         i * (n + 1) + j + 1]
                    for tri in ((q[0], q[1], q[2]), (q[0], q[2], q[3])):
                        faces.append([base + k for k in tri])
                        uvs.append(uv_grid[list(tri)])
    return np.concatenate(verts), np.asarray(faces, dtype=np.int64), np.asarray(uvs)


def uv_sphere(radius: float, rings: int = 16, segments: int = 32) -> Mesh:
    """A latitude-longitude sphere; texture u runs around, v from pole to pole."""
    faces, uvs = [], []
    th, ph = np.meshgrid(np.linspace(0, np.pi, rings + 1),
                         np.linspace(0, 2 * np.pi, segments + 1), indexing="ij")
    verts = radius * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)],
                              axis=-1).reshape(-1, 3)

    def vid(i: int, j: int) -> int:
        return i * (segments + 1) + j

    for i in range(rings):
        for j in range(segments):
            a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
            uv = {k: (jj / segments, 1 - ii / rings) for k, (ii, jj) in
                  zip((a, b, c, d), ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)),
                      strict=True)}
            for tri in ((a, b, c), (a, c, d)):
                if len({tuple(np.round(verts[k], 12)) for k in tri}) == 3:  # skip pole slivers
                    faces.append(list(tri))
                    uvs.append([uv[k] for k in tri])
    return verts, np.asarray(faces, dtype=np.int64), np.asarray(uvs, dtype=np.float64)


def floor_quad(half_size: float, tiles: float) -> Mesh:
    """The square ``|x|, |y| <= half_size`` at z = 0, facing up; uv repeats ``tiles`` times."""
    s = half_size
    verts = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64) * tiles
    return verts, faces, uv[faces]
