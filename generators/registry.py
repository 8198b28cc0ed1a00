"""The registry of generators (the contract they follow: :mod:`generators.contract`)."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from generators.contract import Generator
from pz_dataset.errors import Rejected

__all__ = ["GENERATORS", "Generator", "Rejected", "get_generator"]


@dataclass(frozen=True)
class _Entry:
    module: str
    attr: str
    #: the one-line help of ``pz generate NAME`` (known without importing the module)
    summary: str = ""


#: Generator name -> where it lives (imported on first use).
GENERATORS: dict[str, _Entry] = {
    "test-scene": _Entry("generators.test_scene", "GENERATOR",
                         "textured boxes and spheres moving rigidly (no simulator)"),
    "rigid": _Entry("generators.rigid", "GENERATOR",
                    "objects dropped or thrown onto a floor (MuJoCo)"),
    "cloth": _Entry("generators.cloth", "GENERATOR",
                    "garments on a table, grasped and folded, lifted, dropped or pushed "
                    "(Newton)"),
    "articulated": _Entry("generators.articulated", "GENERATOR",
                          "one joint of a procedural articulated object moves (MuJoCo)"),
}


def get_generator(name: str) -> Generator:
    """The generator registered under ``name``."""
    if name not in GENERATORS:
        raise KeyError(f"unknown generator {name!r}; known: {', '.join(sorted(GENERATORS))}")
    entry = GENERATORS[name]
    return getattr(importlib.import_module(entry.module), entry.attr)
