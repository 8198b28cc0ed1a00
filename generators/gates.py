"""Declarative gates on an observed episode (``Simulated.gates``).

A generator lists the checks its scene must pass once observed; the shared path
(:func:`generators.episodes.make_episode`) runs them in order on the observation's
arrays and puts their figures into ``meta["stats"]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pz_dataset.errors import Rejected
from pz_dataset.geometry import project

__all__ = ["PartMovesGate", "PartSeenGate"]


@dataclass(frozen=True)
class PartSeenGate:
    """At least ``min_points`` tracked points lie on rigid part ``part``
    (else ``moving_part_hidden``). Figure: ``moving_points``."""

    part: int
    min_points: int

    def check(self, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        n = int((arrays["point_part"] == self.part).sum())
        if n < self.min_points:
            raise Rejected("moving_part_hidden", f"{n} points on the moving part")
        return {"moving_points": n}


@dataclass(frozen=True)
class PartMovesGate:
    """The points of rigid part ``part`` move at least ``min_flow_px`` pixels on
    average between frame 0 and the last frame, in the image of the last frame's
    camera (else ``invisible_motion``). Figure: ``moving_flow_px``."""

    part: int
    min_flow_px: float

    def check(self, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        moving = arrays["point_part"] == self.part
        uv_last, _ = project(arrays["tracks"][-1, moving], arrays["K"],
                             arrays["cam_to_world"][-1])
        flow = float(np.linalg.norm(uv_last - arrays["track_uv"][moving], axis=-1).mean())
        if flow < self.min_flow_px:
            raise Rejected("invisible_motion", f"moving part moves {flow:.1f} px")
        return {"moving_flow_px": flow}
