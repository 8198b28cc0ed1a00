"""Generators: procedural scenes, simulated, observed into episodes.

Each generator is registered in :mod:`generators.registry` and exposed as
``pz generate <name>``. Generators build on :mod:`pz_dataset` and know nothing
about files: the runner in :mod:`generators.runner` writes what they return.
"""

from generators.registry import GENERATORS, Generator, Rejected, get_generator

__all__ = ["GENERATORS", "Generator", "Rejected", "get_generator"]
