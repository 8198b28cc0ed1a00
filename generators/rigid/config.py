"""The rigid generator's config: how many objects, their shapes and materials, the
release, the integrator and the gates."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from generators.contract import GeneratorConfig
from generators.rigid.shapes import FAMILIES
from pz_dataset.config import (
    DISTRIBUTION,
    NonNegative,
    NonNegativeRange,
    Positive,
    PositiveRange,
    Probability,
)

__all__ = ["RigidConfig"]


@dataclass
class RigidConfig(GeneratorConfig):
    """Objects dropped or thrown onto a floor. Ranges are ``[low, high]``, uniform.

    The recording, ``num_frames / fps``, covers the fall, the impacts and the settling.
    """

    #: probability of 1, 2 and 3 objects
    num_objects_probs: Annotated[tuple[float, float, float], DISTRIBUTION] = (0.4, 0.35, 0.25)
    #: shape families to draw from (box, cylinder, capsule, ellipsoid, hull, superquadric,
    #: compound)
    families: tuple[str, ...] = FAMILIES
    #: folder of OBJ/STL/GLB meshes to draw from as well ("" = none)
    mesh_folder: str = ""
    #: probability of a user mesh instead of a procedural shape, when mesh_folder is set
    mesh_probability: Probability = 0.5
    #: object extent [m]
    size_m: PositiveRange = (0.12, 0.35)
    #: density [kg/m^3]
    density: PositiveRange = (200.0, 2000.0)
    #: sliding friction coefficient (objects)
    friction: NonNegativeRange = (0.3, 1.0)
    #: sliding friction coefficient (floor)
    floor_friction: NonNegativeRange = (0.4, 1.0)
    #: contact damping ratio (MuJoCo solref); lower bounces more (restitution)
    damping_ratio: PositiveRange = (0.3, 1.0)
    #: height of the lowest point above the floor at release [m]
    drop_height_m: NonNegativeRange = (0.05, 0.5)
    #: probability that an object is thrown rather than dropped
    throw_probability: Probability = 0.5
    #: horizontal throw speed towards the scene center [m/s]
    throw_speed_mps: NonNegativeRange = (0.3, 1.5)
    #: upward throw speed [m/s]
    throw_up_mps: NonNegativeRange = (0.0, 1.5)
    #: spin of thrown objects [rad/s]
    spin_radps: NonNegativeRange = (0.0, 8.0)
    #: release positions lie within this radius of the center, horizontally [m]
    spawn_radius_m: NonNegative = 0.3
    #: MuJoCo time step [s]; contacts use a time constant of two steps
    timestep_s: float = 0.001
    #: deepest interpenetration allowed at a recorded frame [m] (soft contacts dip about
    #: impact speed x two time constants during an impact)
    max_penetration_m: NonNegative = 0.01
    #: half side of the floor square [m]
    floor_half_m: Positive = 3.0

    def validate(self) -> None:
        super().validate()
        bad = set(self.families) - set(FAMILIES)
        if bad or (not self.families and not self.mesh_folder):
            raise ValueError(f"families must be a subset of {list(FAMILIES)}, got "
                             f"{list(self.families)}")
        if not 0 < self.timestep_s <= 0.01:
            raise ValueError(f"timestep_s must lie in (0, 0.01], got {self.timestep_s}")
        if abs(round(1 / (self.fps * self.timestep_s)) * self.fps * self.timestep_s - 1) > 1e-6:
            raise ValueError("1 / (fps * timestep_s) must be a whole number of steps")
