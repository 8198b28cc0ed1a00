"""The articulated generator's gates: colliding parts while posing, and the
moving part seen to move once observed."""

from __future__ import annotations

import numpy as np

from generators.articulated.config import ArticulatedConfig
from generators.gates import PartMovesGate, PartSeenGate
from pz_dataset.errors import Rejected

__all__ = ["check_parts_apart", "observed_gates"]


def check_parts_apart(model, data, frame: int, max_penetration_m: float) -> None:
    """After collision detection on posed ``data``: the deepest contact is at most
    ``max_penetration_m`` deep.

    Raises:
        Rejected: ``parts_collide``, naming the two bodies and the frame.
    """
    import mujoco

    if not data.ncon:
        return
    depth = -data.contact.dist[:data.ncon]
    worst = int(np.argmax(depth))
    if depth[worst] > max_penetration_m:
        a, b = (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
                for g in data.contact[worst].geom)
        raise Rejected("parts_collide", f"{a} and {b} overlap by "
                       f"{1000 * depth[worst]:.1f} mm at frame {frame}")


def observed_gates(config: ArticulatedConfig, part: int) -> tuple[PartSeenGate, PartMovesGate]:
    """The checks of the observed episode (``Simulated.gates``): enough tracked points
    on the moving ``part`` (``moving_part_hidden``), moving far enough in the image
    (``invisible_motion``)."""
    return (PartSeenGate(part, config.min_moving_points),
            PartMovesGate(part, config.min_moving_flow_px))
