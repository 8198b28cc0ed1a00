"""Config of the test-scene generator."""

from __future__ import annotations

from dataclasses import dataclass, field

from pz_dataset.config import check_ranges
from pz_dataset.observe.observer import ObserverConfig
from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS


@dataclass
class TestSceneConfig:
    """Textured boxes and spheres moving rigidly over a textured floor.

    Ranges are ``[low, high]`` and sampled uniformly per episode.
    """

    __test__ = False  # not a pytest test class despite its name

    #: number of stored frames T
    num_frames: int = 10
    #: frame rate of the stored frames [1/s]
    fps: float = 10.0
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
    #: camera, lighting, quality gates and conditioning (shared by all generators)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    #: split fractions, assigned from the episode seed
    split_fractions: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SPLIT_FRACTIONS))

    def validate(self) -> None:
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        check_ranges(self, "num_objects", "size_m", "box_aspect", "speed_mps", "spin_radps")
        if not 1 <= self.num_objects[0] <= self.num_objects[1] <= 8:
            raise ValueError(f"num_objects must lie in 1..8, got {list(self.num_objects)}")
        bad = set(self.shapes) - {"box", "sphere"}
        if bad or not self.shapes:
            raise ValueError(f"shapes must be a non-empty subset of ['box', 'sphere'], got "
                             f"{list(self.shapes)}")
        if self.size_m[0] <= 0:
            raise ValueError("size_m must be positive")
        self.observer.validate()
