"""The rigid generator's physics gates, on what the simulation recorded."""

from __future__ import annotations

from generators.rigid.config import RigidConfig
from generators.rigid.sim import SimResult
from pz_dataset.errors import Rejected

__all__ = ["check_simulation"]


def check_simulation(config: RigidConfig, sim: SimResult) -> None:
    """The recorded run stayed finite and no contact at a recorded frame is deeper
    than ``max_penetration_m``.

    Raises:
        Rejected: ``nan`` or ``penetration``.
    """
    if not sim.finite:
        raise Rejected("nan", "MuJoCo state became non-finite")
    if sim.max_penetration > config.max_penetration_m:
        raise Rejected("penetration", f"{sim.max_penetration * 1000:.1f} mm deep contact")
