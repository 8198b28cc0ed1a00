"""Sensor realism for the observation a model sees, never for the ground truth.

:func:`apply_sensor_noise` turns an episode's exact RGB-D frames into what a
commodity RGB-D camera (active stereo or structured light) would give:

- depth noise proportional to disparity: the depth ``z`` becomes
  ``f * b / (f * b / z + e)`` with disparity error ``e ~ N(0, sigma)`` [px] and
  sub-pixel disparity quantization, so the error grows with ``z ** 2``;
- missing depth (0) at depth edges (a band around every jump), on dark pixels
  (too little returned light), on bright, saturated pixels (specular
  highlights), in random speckles and outside the sensor's range;
- RGB blur (Gaussian) and noise (read plus shot noise, in linear light).

It is pure numpy and draws everything from the ``rng`` it is given, so one
seed gives one noisy observation. The episode's exact ``depth``, ``rgb`` and
``tracks`` stay as they are: the loader calls this on the arrays it hands a
model (``SampleReader(sensor=...)``, ``data.sensor_noise`` of ``pz train``; see
docs/loading.md, "Sensor noise").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np

from pz_dataset.config import (
    NON_NEGATIVE,
    ORDERED,
    NonNegative,
    NonNegativeRange,
    Positive,
    PositiveRange,
    Probability,
    ProbabilityRange,
    check_values,
)
from pz_dataset.observe.appearance import encode_srgb8, srgb_to_linear


@dataclass
class SensorConfig:
    """A commodity RGB-D camera's imperfections; ranges ``[low, high]`` are drawn per call."""

    #: stereo baseline of the depth camera [m]
    baseline_m: PositiveRange = (0.04, 0.06)
    #: standard deviation of the disparity error [px]
    disparity_noise_px: NonNegativeRange = (0.05, 0.2)
    #: disparity quantization step [px] (0 = none)
    disparity_step_px: NonNegative = 0.125
    #: nearest and farthest measured depth [m]; outside is missing (0)
    depth_range_m: NonNegativeRange = (0.2, 6.0)
    #: relative depth jump between neighbouring pixels that makes a depth edge
    edge_jump: Positive = 0.04
    #: width of the missing band around depth edges [px] (low, high)
    edge_width_px: Annotated[tuple[int, int], ORDERED, NON_NEGATIVE] = (1, 2)
    #: luminance (linear) below which a pixel is dark
    dark_threshold: NonNegative = 0.01
    #: chance that a dark pixel loses its depth
    dark_dropout: Probability = 0.7
    #: luminance (linear) above which a pixel is saturated
    bright_threshold: NonNegative = 0.9
    #: chance that a saturated pixel loses its depth
    bright_dropout: Probability = 0.8
    #: fraction of pixels lost in random speckles
    speckle_fraction: ProbabilityRange = (0.0, 0.01)
    #: standard deviation of the RGB blur [px]
    blur_px: NonNegativeRange = (0.0, 0.8)
    #: RGB read noise, standard deviation in linear light
    read_noise: NonNegativeRange = (0.001, 0.006)
    #: RGB shot noise: variance per unit of linear light
    shot_noise: NonNegativeRange = (0.0, 0.004)

    def validate(self) -> None:
        """Raise :class:`pz_dataset.config.ConfigError` (a ValueError) naming the first
        value that breaks the rule of its type (a negative noise level, a dropout outside
        [0, 1], a range with low > high)."""
        check_values(self, where="sensor")


def apply_sensor_noise(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray,
                       rng: np.random.Generator, config: SensorConfig | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """A noisy copy of RGB-D frames; the inputs are not modified.

    Args:
        rgb: sRGB frames, uint8, shape (H, W, 3) or (T, H, W, 3).
        depth: exact z-depth [m] (0 = nothing), float, shape (H, W) or (T, H, W).
        K: pinhole intrinsics [px], shape (3, 3) (its ``fx`` turns depth into disparity).
        rng: the generator every random draw comes from.
        config: noise levels; None = the defaults.

    Returns:
        ``(rgb, depth)``: uint8 of rgb's shape, float32 of depth's shape, missing
        depth as 0.
    """
    config = SensorConfig() if config is None else config
    config.validate()
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float64)
    if rgb.dtype != np.uint8 or rgb.shape[-1] != 3 or rgb.shape[:-1] != depth.shape:
        raise ValueError(f"apply_sensor_noise: rgb must be uint8 (..., H, W, 3) matching depth "
                         f"(..., H, W); got {rgb.dtype} {rgb.shape} and {depth.shape}")
    if depth.ndim not in (2, 3):
        raise ValueError(f"apply_sensor_noise: depth must be (H, W) or (T, H, W), got "
                         f"{depth.shape}")
    fx = float(np.asarray(K)[0, 0])
    u = _draws(rng, config)
    linear = srgb_to_linear(rgb / 255.0)
    lum = linear @ np.array([0.2126, 0.7152, 0.0722])

    # depth: disparity noise and quantization
    valid = depth > 0
    fb = fx * u["baseline"]
    disp = np.where(valid, fb / np.where(valid, depth, 1.0), 0.0)
    disp = disp + rng.normal(0.0, u["disp_sigma"], depth.shape)
    if config.disparity_step_px > 0:
        disp = np.round(disp / config.disparity_step_px) * config.disparity_step_px
    ok = valid & (disp > 0)
    out = np.where(ok, fb / np.where(ok, disp, 1.0), 0.0)
    # dropout: range, edges, dark and bright pixels, speckles
    lo, hi = config.depth_range_m
    ok &= (out >= lo) & (out <= hi)
    ok &= ~_dilate(depth_edges(depth, config.edge_jump), u["edge_width"])
    ok &= ~((lum < config.dark_threshold) & (rng.random(depth.shape) < config.dark_dropout))
    ok &= ~((lum > config.bright_threshold) & (rng.random(depth.shape) < config.bright_dropout))
    ok &= rng.random(depth.shape) >= u["speckle"]
    noisy_depth = np.where(ok, out, 0.0).astype(np.float32)

    # RGB: blur, then read and shot noise in linear light
    if u["blur"] > 0:
        linear = gaussian_blur(linear, u["blur"])
    var = u["read"] ** 2 + u["shot"] * np.clip(linear, 0.0, None)
    linear = linear + rng.standard_normal(linear.shape) * np.sqrt(var)
    return encode_srgb8(linear), noisy_depth


def _draws(rng: np.random.Generator, c: SensorConfig) -> dict[str, float]:
    """This call's noise levels, drawn in a fixed order."""
    return {"baseline": rng.uniform(*c.baseline_m),
            "disp_sigma": rng.uniform(*c.disparity_noise_px),
            "edge_width": int(rng.integers(c.edge_width_px[0], c.edge_width_px[1] + 1)),
            "speckle": rng.uniform(*c.speckle_fraction),
            "blur": rng.uniform(*c.blur_px),
            "read": rng.uniform(*c.read_noise),
            "shot": rng.uniform(*c.shot_noise)}


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Pixels next to a depth jump larger than ``jump`` times the nearer depth, or next
    to missing depth (0), shape of ``depth`` (last two axes are the image), bool."""
    z = np.asarray(depth, dtype=np.float64)
    edge = np.zeros(z.shape, dtype=bool)
    for axis in (-1, -2):
        a = np.moveaxis(z, axis, -1)
        d0, d1 = a[..., :-1], a[..., 1:]
        near = np.minimum(d0, d1)
        e = (np.abs(d1 - d0) > jump * np.maximum(near, 1e-6)) | ((d0 > 0) != (d1 > 0))
        m = np.moveaxis(edge, axis, -1)  # a view: writes land in edge
        m[..., :-1] |= e
        m[..., 1:] |= e
    return edge


def _dilate(mask: np.ndarray, width: int) -> np.ndarray:
    """Grow a mask over the image axes (last two) by ``width`` pixels (square)."""
    out = mask.copy()
    for _ in range(max(width - 1, 0)):
        grown = out.copy()
        grown[..., 1:, :] |= out[..., :-1, :]
        grown[..., :-1, :] |= out[..., 1:, :]
        grown[..., :, 1:] |= out[..., :, :-1]
        grown[..., :, :-1] |= out[..., :, 1:]
        out = grown
    return out


def gaussian_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur over the image axes of (..., H, W, C), edges clamped."""
    r = max(int(np.ceil(3 * sigma)), 1)
    taps = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    taps /= taps.sum()
    out = np.asarray(img, dtype=np.float64)
    for axis in (-3, -2):
        n = out.shape[axis]
        acc = np.zeros_like(out)
        for shift, w in zip(range(-r, r + 1), taps, strict=True):
            acc += w * np.take(out, np.clip(np.arange(n) + shift, 0, n - 1), axis=axis)
        out = acc
    return out
