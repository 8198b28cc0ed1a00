"""Generators: procedural scenes, simulated, observed into episodes.

Each generator follows :mod:`generators.contract` (it returns a simulated
scene), is registered in :mod:`generators.registry` and is exposed as
``pz generate <name>``. Generators build on :mod:`pz_dataset` and know nothing
about rendering or files: :mod:`generators.episodes` observes their scenes into
episodes and :mod:`generators.runner` writes those.
"""

from generators.registry import GENERATORS, Generator, Rejected, get_generator

__all__ = ["GENERATORS", "Generator", "Rejected", "get_generator"]
