"""The one instance palette of every viewer: ``pz show``'s instance panel and the MCAP,
Rerun and USD exports color instance ids from it.

Id 0 (background, support) takes a gray level, each id k >= 1 the palette's entry
``(k - 1) % 12``: the seven Okabe-Ito colors (distinguishable with the common color
vision deficiencies) first, then five more. Colors are sRGB, 8 bits per channel.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BACKGROUND_GRAY", "INSTANCE_PALETTE", "instance_color", "instance_colors"]

#: sRGB (12, 3) uint8; instance id k >= 1 takes entry (k - 1) % 12
INSTANCE_PALETTE = np.array([
    (230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66), (0, 114, 178),
    (213, 94, 0), (204, 121, 167), (120, 190, 70), (160, 110, 60), (150, 150, 230),
    (250, 190, 150), (70, 70, 160)], dtype=np.uint8)
INSTANCE_PALETTE.setflags(write=False)
#: gray level of id 0 among points (the exporters); ``pz show``'s mask panel uses 0, black
BACKGROUND_GRAY = 128


def instance_color(k: int) -> tuple[int, int, int]:
    """sRGB color (0..255 each) of instance id ``k`` >= 1, also the color of the k-th
    of any other numbered set (conditioning tracks, legend swatches)."""
    return tuple(int(c) for c in INSTANCE_PALETTE[(int(k) - 1) % len(INSTANCE_PALETTE)])


def instance_colors(instance: np.ndarray, *, background: int = BACKGROUND_GRAY) -> np.ndarray:
    """sRGB (..., 3) uint8 of instance ids (...) (any integer dtype): id 0 the gray level
    ``background`` (0..255), id k >= 1 :data:`INSTANCE_PALETTE` entry (k - 1) % 12."""
    ids = np.asarray(instance).astype(np.int64)
    out = INSTANCE_PALETTE[(ids - 1) % len(INSTANCE_PALETTE)]  # fancy indexing: a copy
    out[ids == 0] = background
    return out
