"""The observer: what turns a simulated scene into an episode's arrays.

This release holds the pieces every generator shares: per-frame visibility by a
depth test, conditioning-track selection, the stored point order and the
deterministic split assignment.
"""

from pz_dataset.observe.conditioning import select_largest_displacement
from pz_dataset.observe.points import shuffle_points
from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS, split_for_seed
from pz_dataset.observe.visibility import depth_test_visibility

__all__ = [
    "DEFAULT_SPLIT_FRACTIONS",
    "depth_test_visibility",
    "select_largest_displacement",
    "shuffle_points",
    "split_for_seed",
]
