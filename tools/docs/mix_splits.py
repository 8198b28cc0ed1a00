"""How many episodes of a planned mix each split gets, counted from the seeds.

    python -m tools.docs.mix_splits [--frames 2.9M] [--seed 0]

Every part's first-attempt episode seeds (``generators.loops.derive_seed`` of its run
seed and the episode index, attempt 0) go through ``split_for_seed`` with the part's
split fractions; a run whose gates reject an attempt redraws that episode's seed, so
a made dataset differs from these counts by the binomial spread. docs/generators.md
(the mix's splits) quotes the paper-size figures.
"""

from __future__ import annotations

import argparse
from collections import Counter


def split_counts(frames: int, seed: int = 0) -> dict[str, Counter]:
    """Episodes per split, per part of ``plan_mix(frames)`` with mix seed ``seed``."""
    from generators.loops import derive_seed
    from generators.mix import MixRecipe, plan_mix
    from pz_dataset.observe.splits import split_for_seed

    out = {}
    for p in plan_mix(frames, MixRecipe(seed=seed)):
        out[p.name] = Counter(split_for_seed(derive_seed(p.seed, i, 0, generator=p.generator),
                                             p.config.split_fractions)
                              for i in range(p.num_episodes))
    return out


def main() -> None:
    from generators.mix import parse_frames

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="2.9M")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    counts = split_counts(parse_frames(args.frames), args.seed)
    total = sum(counts.values(), Counter())
    n = sum(total.values())
    print("| part | episodes | train | val | test |")
    print("| --- | --- | --- | --- | --- |")
    for name, c in [*counts.items(), ("all", total)]:
        print(f"| {name} | {sum(c.values()):,} | {c['train']:,} | {c['val']:,} | "
              f"{c['test']:,} |")
    print(f"\ntest {100 * total['test'] / n:.2f} %, val {100 * total['val'] / n:.2f} % of {n:,}")


if __name__ == "__main__":
    main()
