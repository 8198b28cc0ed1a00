"""Checksums of training samples for fixed seeds (tests only).

``tests/data/loader_checksums.json`` holds what :class:`pz_dataset.loader.SampleReader`
gave, for a few reader settings and sample keys, on the episodes of the ``loader_dir``
fixture (``tests.factories.LOADER_DATASET``, made by the test-scene generator, whose
episodes tests/data/generator_checksums.json pins). ``tests/pz_dataset/test_loader_checksums.py``
draws the same samples again and compares: a speed-up of the loader must leave every
checksum as it is; a change meant to alter samples re-records the file and says so in
its commit:

    OMP_NUM_THREADS=1 .venv/bin/python -m tools.checksums.loader --record

A checksum covers every key of a sample (name, dtype, shape, bytes). Float results are
those of this project's numpy and BLAS; another platform may round differently.
"""

from __future__ import annotations

import argparse
import hashlib
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from tools.checksums import emit

DATA_FILE = Path(__file__).resolve().parents[2] / "tests" / "data" / "loader_checksums.json"

#: sample keys (index, epoch, draw), draw None = index
KEYS: tuple[tuple[int, int, int | None], ...] = ((0, 0, None), (1, 2, 5), (4, 1, 3), (2, 7, 0))


def cases() -> dict[str, dict[str, Any]]:
    """Reader settings by case name (``SampleReader`` keyword arguments)."""
    from pz_dataset.loader import AugmentConfig
    from pz_dataset.observe.sensor import SensorConfig

    base = dict(num_points=256, num_frames=10, image_size=64)
    return {
        "default-augment": {**base, "augment": AugmentConfig()},
        "no-augment": dict(base),
        "world-so3": {**base, "frame": "world", "augment": AugmentConfig(rotation="so3")},
        "every-image-augment-resized-repeats": {
            **base, "num_points": 4096, "image_size": (40, 56), "seed": 11,
            "augment": AugmentConfig(image_p=1.0, salt_pepper=0.05)},
        "depth-stride-unnormalized": {
            **base, "num_frames": 5, "frame_stride": 2, "points_from": "depth",
            "normalize": False, "augment": AugmentConfig(point_noise_std=0.0)},
        "world-z-no-image": {**base, "frame": "world", "image_size": None,
                             "augment": AugmentConfig()},
        "sensor": {**base, "sensor": SensorConfig(), "augment": AugmentConfig()},
    }


def sample_digest(sample: dict[str, np.ndarray]) -> str:
    """``sha256`` over every key of a sample: name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for name in sorted(sample):
        a = np.ascontiguousarray(sample[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def run_case(path: str, kwargs: dict[str, Any]) -> list[str]:
    """Digests of the samples of :data:`KEYS` of one reader setting."""
    from pz_dataset.loader import SampleReader

    reader = SampleReader(path, **kwargs)
    return [sample_digest(reader.sample(i, e, d)) for i, e, d in KEYS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--record", action="store_true",
                        help=f"write {DATA_FILE.relative_to(Path.cwd())}")
    args = parser.parse_args()
    from tests.factories import LOADER_DATASET, make_dataset

    with tempfile.TemporaryDirectory() as tmp:
        path = str(make_dataset(Path(tmp) / "data", **LOADER_DATASET))
        table = {name: run_case(path, kw) for name, kw in cases().items()}
    emit(table, DATA_FILE, record=args.record)


if __name__ == "__main__":
    main()
