"""How a measured cost follows a part's config, and how far the measured episodes spread.

A cost entry of ``generators/mix/costs.json`` is measured at one config (its
``measured_at``; an entry without one at its generator's default config). A part of a
mix that renders another resolution, stores another number of frames or supersamples
otherwise gets the entry's figures scaled (docs/generators.md, "Dry run"):

- bytes per episode = fixed + (pixels + points) x (H W / H0 W0)^a x T / T0, with
  a = :data:`AREA_EXPONENT`: the image arrays (``rgb``, ``depth``, ``instance``:
  T x H x W) grow with the pixels and frames, the per-point arrays (``tracks``,
  ``visible``, ``track_uv``, ...: N or T x N) with the points and frames, and N, every
  foreground pixel of frame 0, grows with H W (the same cameras see the same share of
  object); compressed, a larger image costs less per pixel, hence a < 1. The rest
  (meta, ``K``, ``cam_to_world``, the conditioning tracks, the arrays' metadata) stays.
  The entry's ``bytes_parts`` (bytes of each kind per episode) weigh the three; an
  entry without them scales all of its bytes like the first two.
- seconds per episode = rendering x (H W T s²) / (H0 W0 T0 s0²) (s: the observer's
  ``supersample``) + tracking x (H W T) / (H0 W0 T0) + writing x the bytes' factor +
  the rest (simulation, sampling, gates) x T / T0. The entry's ``step_s_per_episode``
  (``render_s``, ``track_s``, ``write_s``) give the shares; an entry without them scales
  its time with T alone.

The spread: ``s_per_episode_spread`` and ``bytes_per_episode_spread`` are the
``min``, ``median`` and ``max`` over the ``episodes`` measured; a plan's low and high
figures put every episode at the cheapest and the dearest measured one (scaled like the
mean), an envelope, not a confidence interval. An entry without them (cost files before
issue 34) gives a single figure, and the dry run says the spread is unknown.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pz_dataset.schema import FIELDS

__all__ = ["AREA_EXPONENT", "BYTE_PARTS", "MODELED_KEYS", "Dims", "Scaled", "array_part",
           "scale_entry", "spread_of", "spread_summary"]

#: The kinds of an episode's bytes: image arrays, per-point arrays, the rest.
BYTE_PARTS = ("pixels", "points", "fixed")
#: The config keys whose changes the scaling follows (dotted).
MODELED_KEYS = ("observer.camera.height", "observer.camera.width", "num_frames",
                "observer.supersample")
#: How the compressed bytes of the image and per-point arrays follow the image area:
#: (H W / H0 W0) ** AREA_EXPONENT. Measured on 2026-12-24: the tiny mix of test scenes and
#: rigid drops of tests/generators/test_mix.py's byte check (mix seed 2, 5 frames), made at
#: 64², 128² and 224², stored its image bytes with an exponent of 0.88 between each pair
#: (a larger image compresses better per pixel); cloth and articulated scenes were not
#: measured.
AREA_EXPONENT = 0.88
#: The steps of ``step_s_per_episode`` that scale with the pixels (and the bytes).
_PIXEL_STEPS = ("render_s", "track_s")


def array_part(name: str) -> str:
    """The kind of an episode array's bytes: ``pixels`` (its shape has H), ``points``
    (it has N), else ``fixed``."""
    spec = FIELDS.get(name)
    if spec is None:
        return "fixed"
    return "pixels" if "H" in spec.shape else "points" if "N" in spec.shape else "fixed"


@dataclass(frozen=True)
class Dims:
    """What the scaling reads of a config: image height and width [px], stored frames,
    color rays per pixel side."""

    H: int
    W: int
    T: int
    supersample: int = 1

    @classmethod
    def of_config(cls, config: Any) -> Dims:
        cam = config.observer.camera
        return cls(int(cam.height), int(cam.width), int(config.num_frames),
                   int(getattr(config.observer, "supersample", 1)))

    @classmethod
    def of_entry(cls, entry: dict[str, Any], default: Dims) -> Dims:
        """An entry's ``measured_at`` (H, W, T, supersample), else ``default``."""
        m = entry.get("measured_at") or {}
        try:
            return cls(int(m["H"]), int(m["W"]), int(m["T"]), int(m.get("supersample", 1)))
        except (KeyError, TypeError, ValueError):
            return default

    def text(self) -> str:
        ss = f", supersample {self.supersample}" if self.supersample != 1 else ""
        return f"{self.H}x{self.W}, {self.T} frames{ss}"


@dataclass(frozen=True)
class Scaled:
    """The factors a part's config puts on an entry's figures, and what they rest on."""

    #: bytes per episode / the measured bytes per episode
    bytes: float
    #: seconds per episode / the measured seconds per episode
    time: float
    #: whether the entry records its bytes' kinds (``bytes_parts``) and its time's steps
    #: (``step_s_per_episode`` with ``render_s``)
    bytes_split: bool
    time_split: bool


def scale_entry(measured: Dims, planned: Dims, *, bytes_parts: dict[str, Any] | None,
                steps: dict[str, Any] | None, s_per_episode: float | None) -> Scaled:
    """The factors of :mod:`generators.mix.scaling`'s model for a part at ``planned``
    from an entry measured at ``measured``."""
    area = (planned.H * planned.W) / (measured.H * measured.W)
    frames = planned.T / measured.T
    px = area * frames  # pixels (and points) x frames: rendering and tracking time
    stored = area ** AREA_EXPONENT * frames  # their compressed bytes
    rays = (planned.supersample / measured.supersample) ** 2
    parts = {k: float((bytes_parts or {}).get(k) or 0.0) for k in BYTE_PARTS}
    total = sum(parts.values())
    if total > 0:
        b = ((parts["pixels"] + parts["points"]) * stored + parts["fixed"]) / total
    else:
        b = stored
    steps = {k: float(v) for k, v in (steps or {}).items() if isinstance(v, int | float)}
    s = float(s_per_episode or 0.0)
    if s > 0 and steps.get("render_s"):
        render, track = steps.get("render_s", 0.0), steps.get("track_s", 0.0)
        write = steps.get("write_s", 0.0)
        rest = max(0.0, s - render - track - write)
        t = (render * px * rays + track * px + write * b + rest * frames) / s
        return Scaled(b, t, total > 0, True)
    return Scaled(b, frames, total > 0, False)


def spread_summary(samples: list[float]) -> dict[str, Any] | None:
    """``{"min", "median", "max", "episodes"}`` of per-episode samples (a cost entry's
    ``<figure>_spread``); None for no samples."""
    if not samples:
        return None
    xs = sorted(float(x) for x in samples)
    n = len(xs)
    median = xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2
    return {"min": xs[0], "median": median, "max": xs[-1], "episodes": n}


def spread_of(entry: dict[str, Any], key: str) -> tuple[float, float] | None:
    """``(min, max)`` / the entry's figure ``key`` (``s_per_episode``,
    ``bytes_per_episode``) from its ``<key>_spread``; None where none is recorded (or
    it does not make sense)."""
    spread, value = entry.get(f"{key}_spread"), entry.get(key)
    if not isinstance(spread, dict) or not isinstance(value, int | float) or value <= 0:
        return None
    lo, hi = spread.get("min"), spread.get("max")
    if not all(isinstance(x, int | float) for x in (lo, hi)) or not 0 <= lo <= hi:
        return None
    return lo / value, hi / value
