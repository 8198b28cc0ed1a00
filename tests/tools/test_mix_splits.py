"""tools/docs/mix_splits: the split counts of a planned mix, from its seeds."""

from generators.loops import derive_seed
from generators.mix import MixRecipe, plan_mix
from pz_dataset.observe.splits import split_for_seed
from tools.docs.mix_splits import split_counts


def test_split_counts_follow_every_part_and_its_seeds():
    counts = split_counts(20_000, seed=1)
    plan = plan_mix(20_000)
    assert set(counts) == {p.name for p in plan}
    for p in plan_mix(20_000, MixRecipe(seed=1)):
        c = counts[p.name]
        assert sum(c.values()) == p.num_episodes
        first = split_for_seed(derive_seed(p.seed, 0, 0, generator=p.generator),
                               p.config.split_fractions)
        assert c[first] >= 1
    total = sum(sum(c.values()) for c in counts.values())
    test = sum(c["test"] for c in counts.values())
    assert 0.09 < test / total < 0.13  # 11 % of 2,000 episodes (the spread: 0.7 %)
