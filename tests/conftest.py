"""Session fixtures: small real datasets, made by :mod:`tests.factories`."""

from __future__ import annotations

import os
import platform

# numpy's and scipy's OpenBLAS pick their kernels by CPU (Haswell/Zen, SkylakeX, ...), and
# float64 results (np.dot in the garment mesher, say) can differ in the last bits between
# CPU types, which the generator checksums see. One kernel set for every x86-64 host with
# AVX2 keeps them comparable; it must be set before numpy loads OpenBLAS (docs/generators.md).
if platform.machine().lower() in ("x86_64", "amd64"):
    os.environ.setdefault("OPENBLAS_CORETYPE", "Haswell")

import shutil
from pathlib import Path

import pytest

from tests.factories import LOADER_DATASET, make_dataset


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


@pytest.fixture(scope="session")
def loader_dir(tmp_path_factory) -> Path:
    """Episodes with T = 10 and enough points for 256-point samples."""
    return make_dataset(tmp_path_factory.mktemp("ld") / "data", **LOADER_DATASET)
