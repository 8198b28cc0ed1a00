"""The model protocol: what a benchmark entry receives and returns, and the registry.

A model gets a :class:`Scene` (the observed points at frame 0, the RGB-D frame,
the camera, the conditioning tracks and the episode's metadata) and returns S
samples of the future tracks of every observed point, in world units (meters),
shape (S, T, N, 3). Sample s must depend only on the scene and the
``numpy.random.Generator`` it is handed, so that runs are reproducible.

Models are found by name in :func:`get_model`: the built-in analytic entries
(``static``, ``nearest-track``, ``rigid-fit``) and every Python entry point of
the group ``pointzero.models`` (a factory taking no argument and returning a
model), so that an external package plugs in with one line in its
``pyproject.toml``::

    [project.entry-points."pointzero.models"]
    my-model = "my_package.entry:make_model"
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol

import numpy as np

__all__ = ["ENTRY_POINT_GROUP", "AnalyticModel", "Model", "Scene", "available_models",
           "get_model"]

ENTRY_POINT_GROUP = "pointzero.models"


@dataclass
class Scene:
    """One benchmark scene as a model sees it.

    Attributes:
        episode_id: the episode.
        points: observed points at frame 0 [m], shape (N, 3), float32; the scene's
            benchmark points (a fixed, seeded subset of the episode's tracks).
        num_frames: T, the number of frames to predict (frame 0 included).
        rgb: frame-0 image, shape (H, W, 3), uint8.
        depth: frame-0 depth [m], shape (H, W), float32 (0 = no surface).
        K: camera intrinsics, shape (3, 3); cam_to_world: shape (4, 4).
        point_uv: pixel of each point in frame 0, shape (N, 2).
        cond_tracks: conditioning tracks [m], shape (T, k, 3), 1 <= k <= 3.
        meta: category, subtype and fps of the episode.
    """

    episode_id: str
    points: np.ndarray
    num_frames: int
    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    cam_to_world: np.ndarray
    point_uv: np.ndarray
    cond_tracks: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


class Model(Protocol):
    """A benchmark entry.

    Attributes:
        name: the entry's name on the leaderboard.
        deterministic: True when every sample is the same prediction (the harness
            then scores one and copies its errors).
        card: model card (parameters, training data, code link), JSON-ready.
    """

    name: str
    deterministic: bool
    card: dict[str, Any]

    def predict(self, scene: Scene, num_samples: int,
                rng: np.random.Generator) -> np.ndarray: ...


class AnalyticModel:
    """Wraps an analytic baseline ``f(points (N, 3), cond (T, k, 3)) -> (T, N, 3)``."""

    deterministic = True

    def __init__(self, name: str, fn: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 doc: str):
        self.name = name
        self.fn = fn
        self.card = {"name": name, "parameters": 0, "training_data": "none",
                     "code": "baselines/analytic.py", "description": doc}

    def predict(self, scene: Scene, num_samples: int,
                rng: np.random.Generator) -> np.ndarray:
        out = self.fn(scene.points, scene.cond_tracks).astype(np.float32)
        return np.repeat(out[None], num_samples, axis=0)


def _builtin() -> dict[str, Callable[[], Any]]:
    from baselines.analytic import BASELINES

    docs = {"static": "nothing moves",
            "nearest-track": "each point follows its nearest conditioning track",
            "rigid-fit": "the rigid motion that best explains the conditioning tracks"}
    return {name: (lambda name=name, fn=fn: AnalyticModel(name, fn, docs[name]))
            for name, fn in BASELINES.items()}


def available_models() -> list[str]:
    """Names of the built-in entries and of the installed ``pointzero.models`` plugins."""
    names = set(_builtin())
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def get_model(name: str) -> Model:
    """The model registered as ``name`` (built-in first, then entry points)."""
    builtin = _builtin()
    if name in builtin:
        return builtin[name]()
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            model = ep.load()()
            for attr in ("name", "predict"):
                if not hasattr(model, attr):
                    raise TypeError(f"entry point {ep.value} returned an object without "
                                    f"{attr!r}; see benchmarks.protocol.Model")
            return model
    raise KeyError(f"unknown model {name!r}; known: {', '.join(available_models())}")
