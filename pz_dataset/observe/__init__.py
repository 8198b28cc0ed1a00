"""The observer: what turns a simulated scene into an episode's arrays.

Generators build a :class:`SceneTrajectory` and call :func:`observe`; the
pieces (camera sampling, Warp ray-cast rendering, shading, visibility,
conditioning-track selection, point order, split assignment) are importable
on their own. Nothing here imports a simulator.
"""

from pz_dataset.observe.appearance import LightingConfig, procedural_texture
from pz_dataset.observe.camera import CameraConfig, sample_camera
from pz_dataset.observe.conditioning import select_largest_displacement
from pz_dataset.observe.observer import GateConfig, Observation, ObserverConfig, observe
from pz_dataset.observe.points import shuffle_points
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.splits import DEFAULT_SPLIT_FRACTIONS, split_for_seed
from pz_dataset.observe.visibility import depth_test_visibility

__all__ = [
    "DEFAULT_SPLIT_FRACTIONS",
    "Appearance",
    "CameraConfig",
    "GateConfig",
    "LightingConfig",
    "MeshObject",
    "Observation",
    "ObserverConfig",
    "SceneTrajectory",
    "depth_test_visibility",
    "observe",
    "procedural_texture",
    "sample_camera",
    "select_largest_displacement",
    "shuffle_points",
    "split_for_seed",
]
