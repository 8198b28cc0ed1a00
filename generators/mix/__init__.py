"""The paper's dataset mix: ``pz generate mix --frames 2.9M --out DIR``.

The paper's recorded training weights (``pz_dataset.loader.PAPER_MIX_WEIGHTS``)
are 0.33 each for shorts, t-shirts and towels, 1.0 for articulated objects and
0.33 for rigid objects: about 42.67 % deformable, 43.10 % articulated and
14.22 % rigid. Here the weights are shares
of *frames* (equal to shares of episodes while every generator stores the same
number of frames, 10 by default).

A :class:`MixRecipe` is plain data: the weighted parts (generator, subtype),
the mix seed, per-generator config values and the asset families held out for
zero-shot evaluation. :func:`plan_mix` turns a frame budget into episode counts
per part (largest remainder, deterministic); :func:`run_mix` makes every part
with :func:`generators.runner.generate_dataset` into one dataset folder;
:func:`estimate` prices a plan from the measured costs in
``generators/mix/costs.json`` (written by ``python -m tools.perf.scaling``).

Each part is a run of its own with a run seed derived from the mix seed and
the part's name, so its episode ids (``<generator>-s<run seed>-<index>``) differ
from every other part's, the three cloth subtypes included. Splits stay a
hash of each episode's seed, with the mix's own fractions
(``MIX_SPLIT_FRACTIONS``: 87 / 2 / 11 % train / val / test, a test split of the
paper's size) unless a part's config gives ``split_fractions``; a held-out
family's episodes all go to ``test`` (its part's config has
``split_fractions = {"test": 1.0}``).

Options a mix gives once for every generator (``--set observer.camera.height=64``)
are in :mod:`generators.mix.shared`; a generator's own key wins over them.
:mod:`generators.mix.scaling` scales a measured cost to a part's resolution, frames
and supersampling and gives its low and high figures from the measured spread.

Modules: :mod:`generators.mix.plan` (recipe, plan, run),
:mod:`generators.mix.shared` (keys for every generator),
:mod:`generators.mix.costs` (cost tables, the dry run's text),
:mod:`generators.mix.scaling` (the costs' scaling and spread) and
:mod:`generators.mix.command` (``pz generate mix``, registered by
:mod:`generators.cli`). This package exports the library, not the command.
"""

from generators.mix.costs import COSTS_FILE, estimate, format_plan, load_costs
from generators.mix.plan import (
    HELD_OUT_SPLITS,
    MIX_SPLIT_FRACTIONS,
    PAPER_PARTS,
    MixPart,
    MixRecipe,
    RecipePart,
    parse_frames,
    plan_mix,
    run_mix,
)

__all__ = ["COSTS_FILE", "HELD_OUT_SPLITS", "MIX_SPLIT_FRACTIONS", "PAPER_PARTS", "MixPart",
           "MixRecipe", "RecipePart", "estimate", "format_plan", "load_costs", "parse_frames",
           "plan_mix", "run_mix"]
