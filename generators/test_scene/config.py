"""Config of the test-scene generator."""

from __future__ import annotations

from dataclasses import dataclass

from generators.contract import GeneratorConfig
from pz_dataset.config import check_ranges


@dataclass
class TestSceneConfig(GeneratorConfig):
    """Textured boxes and spheres moving rigidly over a textured floor.

    Ranges are ``[low, high]`` and sampled uniformly per episode.
    """

    #: number of moving objects [min, max]
    num_objects: tuple[int, int] = (1, 2)
    #: shapes to draw from
    shapes: tuple[str, ...] = ("box", "sphere")
    #: object size (box edge, sphere diameter) [m]
    size_m: tuple[float, float] = (0.2, 0.45)
    #: box aspect: each edge is size times a factor in this range
    box_aspect: tuple[float, float] = (0.5, 1.0)
    #: translation speed [m/s]
    speed_mps: tuple[float, float] = (0.1, 0.6)
    #: spin rate about a random axis [rad/s]
    spin_radps: tuple[float, float] = (0.0, 3.0)
    #: half side of the square floor [m]; rays beyond it see the backdrop (depth 0)
    floor_half_m: float = 2.5

    def validate(self) -> None:
        super().validate()
        check_ranges(self, "num_objects", "size_m", "box_aspect", "speed_mps", "spin_radps")
        if not 1 <= self.num_objects[0] <= self.num_objects[1] <= 8:
            raise ValueError(f"num_objects must lie in 1..8, got {list(self.num_objects)}")
        bad = set(self.shapes) - {"box", "sphere"}
        if bad or not self.shapes:
            raise ValueError(f"shapes must be a non-empty subset of ['box', 'sphere'], got "
                             f"{list(self.shapes)}")
        if self.size_m[0] <= 0:
            raise ValueError("size_m must be positive")
