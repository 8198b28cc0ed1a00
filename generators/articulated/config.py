"""The articulated generator's config: which objects, how far a joint moves, the gates.

Objects come from one of two sources (``source``): ``procedural`` (the families of
``families.py``, the offline default) or ``partnet`` (a local copy of
PartNet-Mobility, the paper's source, settings in the ``partnet`` group). The flat
keys of earlier releases (``partnet_root``, ``partnet_probability``, ``partnet_up``,
``partnet_height_m``) still work as aliases of that group (:meth:`ArticulatedConfig.
partnet_settings`); a config that gives both is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from generators.articulated.families import FAMILIES
from generators.contract import GeneratorConfig
from pz_dataset.config import (
    OMIT_DEFAULT,
    Fraction,
    NonNegative,
    NonNegativeInt,
    PositiveRange,
    Probability,
)

__all__ = ["ArticulatedConfig", "PartnetConfig"]

#: the flat keys of earlier releases and the ``partnet`` group's field each stands for
PARTNET_ALIASES = {"partnet_root": "root", "partnet_probability": "probability",
                   "partnet_up": "up", "partnet_height_m": "height_m"}


@dataclass
class PartnetConfig:
    """Where the PartNet-Mobility objects are and how they are placed (``partnet.*``)."""

    #: PartNet-Mobility folder (<id>/mobility.urdf); needed with source = "partnet"
    root: str = ""
    #: probability of a PartNet-Mobility object instead of a procedural family
    probability: Probability = 1.0
    #: up axis of the PartNet-Mobility files ("y" or "z")
    up: str = "y"
    #: height PartNet-Mobility objects are scaled to [m]
    height_m: PositiveRange = (0.4, 1.6)
    #: a moving part's surface points (per 1000 sampled) that may lie inside another
    #: part beyond those inside it in the object's rest pose, at any frame (else
    #: rejected: parts_collide)
    max_overlap_per_mille: NonNegative = 20.0
    #: surface points sampled on the moving part for that check
    overlap_points: NonNegativeInt = 400

    def validate(self) -> None:
        if self.up not in ("y", "z"):
            raise ValueError(f"partnet.up must be 'y' or 'z', got {self.up!r}")


@dataclass
class ArticulatedConfig(GeneratorConfig):
    """One joint of an articulated object moves. Ranges are ``[low, high]``."""

    #: where objects come from: "procedural" (the families, offline) or "partnet" (a
    #: local PartNet-Mobility copy, partnet.root)
    source: Literal["procedural", "partnet"] = field(default="procedural",
                                                      metadata=OMIT_DEFAULT)
    #: PartNet-Mobility settings (source = "partnet")
    partnet: PartnetConfig = field(default_factory=PartnetConfig, metadata=OMIT_DEFAULT)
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
    #: old name of partnet.root (setting it alone means source = "partnet")
    partnet_root: str = ""
    #: old name of partnet.probability
    partnet_probability: Probability = 1.0
    #: old name of partnet.up
    partnet_up: str = "y"
    #: old name of partnet.height_m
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
        self.partnet.validate()
        old = [k for k, f in PARTNET_ALIASES.items()
               if getattr(self, k) != getattr(ArticulatedConfig, k)]
        new = [f for f in PARTNET_ALIASES.values()
               if getattr(self.partnet, f) != getattr(PartnetConfig, f)]
        if old and new:
            raise ValueError(f"{old[0]} is the old name of partnet.{PARTNET_ALIASES[old[0]]}: "
                             f"give the partnet.* keys alone (partnet.{new[0]} is set too)")
        if self.source == "partnet" and not self.partnet_settings().root:
            raise ValueError('source = "partnet" needs partnet.root, the folder of a local '
                             "PartNet-Mobility copy (<id>/mobility.urdf)")
        root = (self.partnet_settings() or self.partnet).root
        if root and not Path(root).is_dir():
            key = "partnet_root" if self.partnet_root else "partnet.root"
            raise ValueError(f"{key} {root} is not a folder (a local PartNet-Mobility copy, "
                             "<id>/mobility.urdf)")

    def partnet_settings(self) -> PartnetConfig | None:
        """The PartNet-Mobility settings in force: the ``partnet`` group with
        ``source = "partnet"``, the old flat keys where ``partnet_root`` is set (they
        have always meant a PartNet-Mobility source), else None (procedural only)."""
        if self.partnet_root:
            return PartnetConfig(self.partnet_root, self.partnet_probability, self.partnet_up,
                                 self.partnet_height_m, self.partnet.max_overlap_per_mille,
                                 self.partnet.overlap_points)
        return self.partnet if self.source == "partnet" else None
