"""Session fixtures: small real datasets made by the test-scene generator."""

from __future__ import annotations

import os
import platform

# numpy's and scipy's OpenBLAS pick their kernels by CPU (Haswell/Zen, SkylakeX, ...), and
# float64 results (np.dot in the garment mesher, say) can differ in the last bits between
# CPU types, which the generator checksums see. One kernel set for every x86-64 host with
# AVX2 keeps them comparable; it must be set before numpy loads OpenBLAS (docs/generators.md).
if platform.machine().lower() in ("x86_64", "amd64"):
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")

import json
import shutil
from pathlib import Path

import pytest

from generators.runner import generate_dataset
from generators.test_scene import GENERATOR, TestSceneConfig
from pz_dataset.config import from_dict

#: A small, fast test-scene config (real rendering, tiny images).
SMALL = {"num_frames": 6,
         "observer": {"camera": {"height": 48, "width": 64}, "gates": {"min_points": 50}}}


def small_config(**overrides) -> TestSceneConfig:
    """SMALL with overrides; nested sections (``observer``) merge key by key."""
    data = json.loads(json.dumps(SMALL))
    _merge(data, overrides)
    return from_dict(TestSceneConfig, data)


def _merge(dst: dict, src: dict) -> None:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _merge(dst[k], v)
        else:
            dst[k] = v


def camera(**kw) -> dict:
    """Observer overrides for the camera section."""
    return {"observer": {"camera": kw}}


def make_dataset(path: Path, *, num_episodes: int = 6, seed: int = 0,
                 episodes_per_shard: int = 3, **config) -> Path:
    generate_dataset(GENERATOR, small_config(**config), str(path), num_episodes=num_episodes,
                     seed=seed, episodes_per_shard=episodes_per_shard, progress=False)
    return path


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory) -> Path:
    """Six episodes in two shards; treat as read-only."""
    return make_dataset(tmp_path_factory.mktemp("ds") / "data")


@pytest.fixture
def dataset_copy(dataset_dir, tmp_path) -> Path:
    """A private copy of :func:`dataset_dir` that a test may corrupt."""
    dst = tmp_path / "data"
    shutil.copytree(dataset_dir, dst)
    return dst


#: make_dataset's arguments for :func:`loader_dir` (tools/checksums/loader.py makes it too)
LOADER_DATASET = dict(num_episodes=5, seed=3, num_frames=10, size_m=[0.35, 0.45],
                      observer={"camera": {"height": 64, "width": 64, "distance_m": [0.8, 1.0]},
                                "gates": {"min_points": 300}})


@pytest.fixture(scope="session")
def loader_dir(tmp_path_factory) -> Path:
    """Episodes with T = 10 and enough points for 256-point samples."""
    return make_dataset(tmp_path_factory.mktemp("ld") / "data", **LOADER_DATASET)
