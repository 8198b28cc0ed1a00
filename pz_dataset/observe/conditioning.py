"""Conditioning tracks for articulated and rigid scenes: the k largest displacements."""

from __future__ import annotations

import numpy as np


def select_largest_displacement(tracks: np.ndarray, k: int, *, candidates: float = 0.05,
                                spread: bool = True) -> np.ndarray:
    """Indices of ``k`` points with the largest displacement over the episode.

    Displacement is each point's largest distance from its frame-0 position.
    With ``spread``, the points are taken greedily from the top ``candidates``
    fraction (at least ``4 k`` points) so that each next point is the farthest
    from those already chosen, which keeps the tracks apart on the object.

    Args:
        tracks: world positions [m], shape (T, N, 3).
        k: number of points, 1 <= k <= N.

    Returns:
        int32 indices into N, shape (k,), the largest-displacement point first.
    """
    T, N, _ = tracks.shape
    if not 1 <= k <= N:
        raise ValueError(f"k={k} must be in 1..N={N}")
    disp = np.linalg.norm(tracks - tracks[:1], axis=-1).max(axis=0)  # (N,)
    order = np.argsort(-disp, kind="stable")
    if not spread or k == 1:
        return order[:k].astype(np.int32)
    pool = order[: max(4 * k, int(np.ceil(candidates * N)))]
    p0 = tracks[0, pool]  # (M, 3)
    chosen = [0]
    dist = np.linalg.norm(p0 - p0[0], axis=-1)
    for _ in range(1, k):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(p0 - p0[nxt], axis=-1))
    return pool[chosen].astype(np.int32)
