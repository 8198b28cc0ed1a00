"""Deterministic split assignment from the episode seed."""

from __future__ import annotations

import hashlib

#: Default fractions of train / val / test.
DEFAULT_SPLIT_FRACTIONS: dict[str, float] = {"train": 0.9, "val": 0.05, "test": 0.05}


def split_for_seed(seed: int, fractions: dict[str, float] | None = None) -> str:
    """Split of an episode, a pure function of its seed.

    A hash of the seed, read as a number in [0, 1), falls into one of the
    cumulative fraction intervals (in the dict's order), so the same seed is
    in the same split whatever else the dataset holds.
    """
    fractions = fractions or DEFAULT_SPLIT_FRACTIONS
    total = sum(fractions.values())
    if total <= 0 or any(v < 0 for v in fractions.values()):
        raise ValueError(f"split fractions must be >= 0 and not all 0: {fractions}")
    digest = hashlib.sha256(f"pz-split:{int(seed)}".encode()).digest()
    x = int.from_bytes(digest[:8], "little") / 2**64 * total
    acc = 0.0
    name = next(iter(fractions))
    for name, frac in fractions.items():
        acc += frac
        if x < acc:
            return name
    return name
