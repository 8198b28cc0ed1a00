"""Pieces every generator shares: the textured floor, the episode's meta, versions."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

import pz_dataset
from generators.meshes import floor_quad
from pz_dataset.config import to_dict
from pz_dataset.observe import split_for_seed
from pz_dataset.observe.appearance import procedural_texture
from pz_dataset.observe.scene import Appearance, MeshObject


def floor_object(half_size: float, num_frames: int, rng: np.random.Generator,
                 tiles: tuple[float, float] = (3.0, 12.0)) -> MeshObject:
    """The support: a static textured square at z = 0 (instance 0)."""
    v, f, uv = floor_quad(half_size, tiles=float(rng.uniform(*tiles)))
    return MeshObject("floor", f, v, np.tile(np.eye(4), (num_frames, 1, 1)), instance=0,
                      appearance=Appearance(texture=procedural_texture(rng), uv=uv))


def package_versions(*modules: str) -> dict[str, str]:
    """Versions of pz, numpy and the given modules, for ``meta["versions"]``."""
    out = {"pz": pz_dataset.__version__, "numpy": np.__version__}
    for name in modules:
        out[name] = str(getattr(importlib.import_module(name), "__version__", "unknown"))
    return out


def episode_meta(generator: Any, config: Any, *, seed: int, episode_id: str, subtype: str,
                 physics: dict[str, Any], stats: dict[str, Any],
                 versions: dict[str, str]) -> dict[str, Any]:
    """The ``meta`` of an episode made by ``generator`` (see docs/format.md)."""
    return {
        "episode_id": episode_id,
        "category": generator.category,
        "subtype": subtype,
        "split": split_for_seed(seed, config.split_fractions),
        "seed": int(seed),
        "fps": float(config.fps),
        "generator": generator.name,
        "generator_version": generator.version,
        "config": to_dict(config),
        "versions": versions,
        "physics": physics,
        "stats": stats,
    }
