"""The registry of generators and the protocol each one follows."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Protocol

from pz_dataset.episode import Episode
from pz_dataset.observe.observer import Rejected

__all__ = ["GENERATORS", "Generator", "Rejected", "get_generator"]


class Generator(Protocol):
    """What a generator provides.

    ``generate`` builds one episode from a config and an episode seed; every
    random draw derives from ``numpy.random.default_rng(seed)``. It raises
    :class:`Rejected` when the sampled scene fails a quality gate.
    """

    name: str
    version: str
    category: str
    config_cls: type

    def generate(self, config: Any, *, seed: int, episode_id: str) -> Episode: ...


@dataclass(frozen=True)
class _Entry:
    module: str
    attr: str


#: Generator name -> where it lives (imported on first use).
GENERATORS: dict[str, _Entry] = {
    "test-scene": _Entry("generators.test_scene", "GENERATOR"),
    "rigid": _Entry("generators.rigid", "GENERATOR"),
    "cloth": _Entry("generators.cloth", "GENERATOR"),
    "articulated": _Entry("generators.articulated", "GENERATOR"),
}


def get_generator(name: str) -> Generator:
    """The generator registered under ``name``."""
    if name not in GENERATORS:
        raise KeyError(f"unknown generator {name!r}; known: {', '.join(sorted(GENERATORS))}")
    entry = GENERATORS[name]
    return getattr(importlib.import_module(entry.module), entry.attr)
