"""Config of the analytic test-scene generator."""

from __future__ import annotations

from dataclasses import dataclass, field

from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS


@dataclass
class TestSceneConfig:
    """Textured boxes and spheres moving rigidly over a checkered floor.

    Ranges are ``[low, high]`` and sampled uniformly per episode.
    """

    __test__ = False  # not a pytest test class despite its name

    #: number of stored frames T
    num_frames: int = 10
    #: frame rate of the stored frames [1/s]
    fps: float = 10.0
    #: image height [px]; 224 matches the model input, so the loader need not resample
    height: int = 224
    #: image width [px]
    width: int = 224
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
    #: camera distance from the look-at point [m]
    cam_distance_m: tuple[float, float] = (0.9, 1.5)
    #: camera elevation above the floor plane [deg]
    cam_elevation_deg: tuple[float, float] = (20.0, 60.0)
    #: camera azimuth [deg]
    cam_azimuth_deg: tuple[float, float] = (0.0, 360.0)
    #: look-at point jitter around the scene center, per axis [m]
    look_at_jitter_m: float = 0.05
    #: vertical field of view [deg]
    fov_deg: tuple[float, float] = (40.0, 60.0)
    #: principal point offset from the image center, per axis [px]
    principal_jitter_px: float = 4.0
    #: half side of the square floor [m]; rays beyond it see background (depth 0)
    floor_half_m: float = 2.5
    #: ambient light fraction
    ambient: tuple[float, float] = (0.25, 0.5)
    #: number of conditioning tracks [min, max] (schema allows 1..3)
    num_cond_tracks: tuple[int, int] = (1, 3)
    #: reject a scene with fewer tracked points than this
    min_points: int = 200
    #: split fractions, assigned from the episode seed
    split_fractions: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_SPLIT_FRACTIONS))

    def validate(self) -> None:
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if self.height < 8 or self.width < 8:
            raise ValueError(f"image must be at least 8x8, got {self.height}x{self.width}")
        if self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        for name in ("num_objects", "size_m", "box_aspect", "speed_mps", "spin_radps",
                     "cam_distance_m", "cam_elevation_deg", "cam_azimuth_deg", "fov_deg",
                     "ambient", "num_cond_tracks"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: low {lo} > high {hi}")
        if not 1 <= self.num_objects[0] <= self.num_objects[1] <= 8:
            raise ValueError(f"num_objects must lie in 1..8, got {list(self.num_objects)}")
        if not 1 <= self.num_cond_tracks[0] <= self.num_cond_tracks[1] <= 3:
            raise ValueError(f"num_cond_tracks must lie in 1..3, got {list(self.num_cond_tracks)}")
        bad = set(self.shapes) - {"box", "sphere"}
        if bad or not self.shapes:
            raise ValueError(f"shapes must be a non-empty subset of ['box', 'sphere'], got "
                             f"{list(self.shapes)}")
        if self.size_m[0] <= 0 or self.cam_distance_m[0] <= 0:
            raise ValueError("size_m and cam_distance_m must be positive")
        if not (0 < self.fov_deg[0] and self.fov_deg[1] < 170):
            raise ValueError(f"fov_deg must lie in (0, 170), got {list(self.fov_deg)}")
