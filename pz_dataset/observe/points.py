"""The stored order of tracked points."""

from __future__ import annotations

import numpy as np


def shuffle_points(num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Seeded permutation that orders an episode's points on disk.

    Episodes store their N points in a random order so that every contiguous
    range of points, a chunk in particular, is a uniform random subset: the
    loader reads one range instead of gathering scattered points.

    Returns:
        int64 permutation of ``range(num_points)``; apply it to every per-point
        array (``track_uv``, ``tracks[:, perm]``, ``visible[:, perm]``, ...).
    """
    return rng.permutation(num_points)
