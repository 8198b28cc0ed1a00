"""The articulated generator's config: which objects, how far a joint moves, the gates."""

from __future__ import annotations

from dataclasses import dataclass

from generators.articulated.families import FAMILIES
from generators.contract import GeneratorConfig
from pz_dataset.config import (
    Fraction,
    NonNegative,
    NonNegativeInt,
    PositiveRange,
    Probability,
)

__all__ = ["ArticulatedConfig"]


@dataclass
class ArticulatedConfig(GeneratorConfig):
    """One joint of a procedural articulated object moves. Ranges are ``[low, high]``."""

    #: families to draw from
    families: tuple[str, ...] = tuple(FAMILIES)
    #: uniform scale of the whole object
    scale: PositiveRange = (0.85, 1.15)
    #: smallest joint motion, as a fraction of the joint's range
    min_motion_fraction: Fraction = 0.3
    #: camera distance as multiples of the object's bounding radius
    camera_distance_radii: PositiveRange = (2.2, 3.4)
    #: the camera's azimuth stays within this angle of the object's front (+x) [deg]
    view_cone_deg: float = 75.0
    #: PartNet-Mobility folder (<id>/mobility.urdf); "" = procedural families only
    partnet_root: str = ""
    #: probability of a PartNet-Mobility object instead of a family, when partnet_root is set
    partnet_probability: Probability = 1.0
    #: up axis of the PartNet-Mobility files ("y" or "z")
    partnet_up: str = "y"
    #: height PartNet-Mobility objects are scaled to [m]
    partnet_height_m: PositiveRange = (0.4, 1.6)
    #: fewest tracked points on the moving part (else rejected: moving_part_hidden)
    min_moving_points: NonNegativeInt = 100
    #: smallest mean 2D motion of the moving part's points [px] (else: invisible_motion)
    min_moving_flow_px: NonNegative = 3.0
    #: deepest overlap of two parts' collision geometry, or of a part's and the floor's,
    #: at any frame [m] (else rejected: parts_collide)
    max_penetration_m: NonNegative = 0.002

    def validate(self) -> None:
        super().validate()
        bad = set(self.families) - set(FAMILIES)
        if bad or not self.families:
            raise ValueError(f"families must be a non-empty subset of {sorted(FAMILIES)}, got "
                             f"{list(self.families)}")
        if not 0 <= self.view_cone_deg <= 180:
            raise ValueError(f"view_cone_deg must lie in [0, 180], got {self.view_cone_deg}")
        if self.partnet_up not in ("y", "z"):
            raise ValueError(f"partnet_up must be 'y' or 'z', got {self.partnet_up!r}")
