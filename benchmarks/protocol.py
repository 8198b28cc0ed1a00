"""The model protocol: what a benchmark entry receives and returns, and the registry.

A model gets a :class:`Scene` (the observed points at frame 0, the RGB-D frame,
the camera, the conditioning tracks and the episode's metadata) and returns S
samples of the future tracks of every observed point, in world units (meters),
shape (S, T, N, 3). Sample s must depend only on the scene and the
``numpy.random.Generator`` it is handed, so that runs are reproducible.

Models are found by name in :func:`get_model`: every Python entry point of the
group ``pointzero.models`` (a factory taking no argument and returning a model).
The toolkit's own entries register there too, the analytic ones
(``baselines.analytic``: ``static``, ``nearest-track``, ``rigid-fit``) included,
so this module imports no model package, and an external package plugs in with
one line in its ``pyproject.toml``::

    [project.entry-points."pointzero.models"]
    my-model = "my_package.entry:make_model"
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol

import numpy as np

__all__ = ["ENTRY_POINT_GROUP", "Model", "Scene", "available_models", "get_model"]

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


def available_models() -> list[str]:
    """Names of the installed ``pointzero.models`` entries."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def get_model(name: str) -> Model:
    """The model the ``pointzero.models`` entry point ``name`` makes.

    Raises:
        KeyError: no entry point of that name (the message lists the known ones).
        TypeError: the factory returned an object without ``name`` or ``predict``.
    """
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            model = ep.load()()
            for attr in ("name", "predict"):
                if not hasattr(model, attr):
                    raise TypeError(f"entry point {ep.value} returned an object without "
                                    f"{attr!r}; see benchmarks.protocol.Model")
            return model
    raise KeyError(f"unknown model {name!r}; known: {', '.join(available_models())}")
