"""Small math the generators share: range draws, smooth paths, MJCF number strings.

Rotations and quaternions live in :mod:`pz_dataset.geometry`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fmt_floats", "log_uniform", "smoothstep", "smoothstep_rate", "uniform"]


def uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One draw, uniform in the config range ``[low, high]``."""
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    """One draw, log-uniform in ``[low, high]`` (both > 0)."""
    return float(np.exp(rng.uniform(np.log(lo_hi[0]), np.log(lo_hi[1]))))


def smoothstep(s: np.ndarray | float) -> np.ndarray:
    """``3 s^2 - 2 s^3`` of ``s`` clipped to [0, 1]: 0 -> 0 and 1 -> 1, zero slope at both."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def smoothstep_rate(s: np.ndarray | float) -> np.ndarray:
    """d smoothstep / ds, 0 outside [0, 1]'s interior."""
    s = np.clip(s, 0.0, 1.0)
    return 6.0 * s * (1.0 - s)


def fmt_floats(x) -> str:
    """Numbers as one space-separated string of 9 significant digits (MJCF attributes)."""
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))
