"""Randomized single-view cameras."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pz_dataset.config import NonNegative, PositiveRange, Range
from pz_dataset.geometry import intrinsics_from_fov, look_at


@dataclass
class CameraConfig:
    """A static camera on a spherical shell around the scene center.

    Ranges are ``[low, high]``, sampled uniformly per episode.
    """

    #: image height [px]; 224 is the model's input, so the loader need not resample
    height: int = 224
    #: image width [px]
    width: int = 224
    #: distance from the look-at point [m]
    distance_m: PositiveRange = (0.9, 1.5)
    #: elevation above the floor plane [deg]
    elevation_deg: Range = (20.0, 60.0)
    #: azimuth around the vertical axis [deg]
    azimuth_deg: Range = (0.0, 360.0)
    #: look-at point jitter around the scene center, per axis [m]
    look_at_jitter_m: NonNegative = 0.05
    #: vertical field of view [deg]
    fov_deg: Range = (40.0, 60.0)
    #: principal point offset from the image center, per axis [px]
    principal_jitter_px: NonNegative = 4.0

    def validate(self) -> None:
        if self.height < 8 or self.width < 8:
            raise ValueError(f"image must be at least 8x8, got {self.height}x{self.width}")
        if not (0 < self.fov_deg[0] and self.fov_deg[1] < 170):
            raise ValueError(f"fov_deg must lie in (0, 170), got {list(self.fov_deg)}")
        if not -90 <= self.elevation_deg[0] <= self.elevation_deg[1] <= 90:
            raise ValueError(f"elevation_deg must lie in [-90, 90], got "
                             f"{list(self.elevation_deg)}")


def sample_camera(config: CameraConfig, center: np.ndarray,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``K`` (3, 3) and a camera-to-world pose (4, 4), both float64."""
    dist = rng.uniform(*config.distance_m)
    elev = np.deg2rad(rng.uniform(*config.elevation_deg))
    azim = np.deg2rad(rng.uniform(*config.azimuth_deg))
    target = np.asarray(center, dtype=np.float64) + rng.uniform(-1, 1, 3) * config.look_at_jitter_m
    eye = target + dist * np.array([np.cos(elev) * np.cos(azim),
                                    np.cos(elev) * np.sin(azim), np.sin(elev)])
    cam = look_at(eye, target)
    fov = np.deg2rad(rng.uniform(*config.fov_deg))
    offset = rng.uniform(-1, 1, 2) * config.principal_jitter_px
    K = intrinsics_from_fov(fov, config.height, config.width, (float(offset[0]), float(offset[1])))
    return K, cam
