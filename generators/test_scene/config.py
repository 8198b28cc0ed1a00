"""Config of the test-scene generator."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from generators.contract import GeneratorConfig
from pz_dataset.config import ORDERED, NonNegativeRange, Positive, PositiveRange


@dataclass
class TestSceneConfig(GeneratorConfig):
    """Textured boxes and spheres moving rigidly over a textured floor.

    Ranges are ``[low, high]`` and sampled uniformly per episode.
    """

    #: number of moving objects [min, max]
    num_objects: Annotated[tuple[int, int], ORDERED] = (1, 2)
    #: shapes to draw from
    shapes: tuple[str, ...] = ("box", "sphere")
    #: object size (box edge, sphere diameter) [m]
    size_m: PositiveRange = (0.2, 0.45)
    #: box aspect: each edge is size times a factor in this range
    box_aspect: PositiveRange = (0.5, 1.0)
    #: translation speed [m/s]
    speed_mps: NonNegativeRange = (0.1, 0.6)
    #: spin rate about a random axis [rad/s]
    spin_radps: NonNegativeRange = (0.0, 3.0)
    #: half side of the square floor [m]; rays beyond it see the backdrop (depth 0)
    floor_half_m: Positive = 2.5

    def validate(self) -> None:
        super().validate()
        if not 1 <= self.num_objects[0] <= self.num_objects[1] <= 8:
            raise ValueError(f"num_objects must lie in 1..8, got {list(self.num_objects)}")
        bad = set(self.shapes) - {"box", "sphere"}
        if bad or not self.shapes:
            raise ValueError(f"shapes must be a non-empty subset of ['box', 'sphere'], got "
                             f"{list(self.shapes)}")
