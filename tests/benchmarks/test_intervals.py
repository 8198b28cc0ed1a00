"""Paired bootstrap over scenes and shared ranks, checked against hand computations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from benchmarks.intervals import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    SceneMismatchError,
    align_scenes,
    bootstrap_ci,
    group_bootstrap,
    paired_bootstrap,
    resample_indices,
    result_intervals,
    scene_table,
    shared_ranks,
)


def _percentile(sorted_values, q):
    """Linear-interpolation percentile written out (numpy's default method)."""
    pos = q / 100 * (len(sorted_values) - 1)
    k = int(pos)
    if k + 1 >= len(sorted_values):
        return sorted_values[-1]
    return sorted_values[k] + (pos - k) * (sorted_values[k + 1] - sorted_values[k])


def test_paired_bootstrap_matches_a_hand_computation_with_a_fixed_index_matrix():
    # three scenes, four resamples: rows of indices into the sorted ids s1, s2, s3
    a = {"s1": 1.0, "s2": 2.0, "s3": 6.0}
    b = {"s3": 2.0, "s1": 2.0, "s2": 2.0}  # order of a file's scenes does not matter
    idx = np.array([[0, 0, 0], [0, 1, 2], [2, 2, 1], [1, 1, 1]])
    pb = paired_bootstrap({"A": a, "B": b}, indices=idx)
    # A's resample means: 1, 3, 14/3, 2 -> sorted 1, 2, 3, 14/3; 2.5 % sits at
    # position 0.075 and 97.5 % at 2.925 of 0..3
    assert pb.scenes == ("s1", "s2", "s3")
    assert pb.mean == {"A": 3.0, "B": 2.0}
    assert pb.ci95["A"] == pytest.approx((1.075, 3 + 0.925 * (14 / 3 - 3)))
    assert pb.ci95["B"] == pytest.approx((2.0, 2.0))
    # A - B under the same resamples: -1, 1, 8/3, 0 -> sorted -1, 0, 1, 8/3
    assert pb.diff[("A", "B")] == pytest.approx(1.0)
    assert pb.diff_ci95[("A", "B")] == pytest.approx((-0.925, 1 + 0.925 * (8 / 3 - 1)))
    assert pb.diff_ci95[("B", "A")] == pytest.approx((-(1 + 0.925 * 5 / 3), 0.925))
    assert pb.indistinct("A", "B") and pb.indistinct("A", "A")
    assert pb.resamples is None and pb.seed is None  # an injected matrix is no seeded draw


def test_every_resample_of_three_scenes_against_a_loop():
    # the exact bootstrap distribution: all 3^3 = 27 resamples, equally likely
    a = {"x": 0.5, "y": 1.5, "z": 4.0}
    b = {"x": 1.0, "y": 1.0, "z": 1.0}
    rows = list(itertools.product(range(3), repeat=3))
    pb = paired_bootstrap({"a": a, "b": b}, indices=np.array(rows))
    va, vb = [0.5, 1.5, 4.0], [1.0, 1.0, 1.0]
    means = sorted(sum(va[i] for i in r) / 3 for r in rows)
    diffs = sorted(sum(va[i] - vb[i] for i in r) / 3 for r in rows)
    assert pb.ci95["a"] == pytest.approx((_percentile(means, 2.5), _percentile(means, 97.5)))
    assert pb.diff_ci95[("a", "b")] == pytest.approx(
        (_percentile(diffs, 2.5), _percentile(diffs, 97.5)))
    # smallest resample mean 0.5 and largest 4.0 bracket the interval
    assert 0.5 <= pb.ci95["a"][0] < 2.0 < pb.ci95["a"][1] <= 4.0


def test_constant_interval_and_self_difference():
    rng = np.random.default_rng(3)
    vals = {f"e{i:02d}": float(v) for i, v in enumerate(rng.normal(size=12))}
    pb = paired_bootstrap({"c": {k: 2.5 for k in vals}, "v": vals, "v2": dict(vals)})
    assert pb.ci95["c"] == (2.5, 2.5)
    assert pb.diff[("v", "v2")] == 0.0 and pb.diff_ci95[("v", "v2")] == (0.0, 0.0)
    assert pb.resamples == BOOTSTRAP_RESAMPLES and pb.seed == BOOTSTRAP_SEED
    lo, hi = pb.ci95["v"]
    assert lo < pb.mean["v"] < hi
    # paired: v - c is v shifted by 2.5, under the same resamples
    assert pb.diff_ci95[("v", "c")] == pytest.approx((lo - 2.5, hi - 2.5))
    # one entry alone gets the interval it gets beside others, and bootstrap_ci agrees
    alone = paired_bootstrap({"v": vals})
    assert alone.ci95["v"] == pb.ci95["v"]
    assert bootstrap_ci([vals[k] for k in sorted(vals)]) == pb.ci95["v"]
    # fixed seed: the same numbers twice, other numbers for another seed
    assert paired_bootstrap({"v": vals}).ci95 == alone.ci95
    assert paired_bootstrap({"v": vals}, seed=1).ci95 != alone.ci95


def test_resample_indices_are_the_seeded_draw():
    idx = resample_indices(5, resamples=7, seed=0)
    np.testing.assert_array_equal(idx, np.random.default_rng(0).integers(0, 5, (7, 5)))
    with pytest.raises(ValueError, match="cannot resample 0 scenes"):
        resample_indices(0)
    with pytest.raises(ValueError, match="indices must be"):
        paired_bootstrap({"a": {"s": 1.0}}, indices=np.array([[0, 1]]))


def test_different_scene_sets_name_the_missing_ids():
    ids = [f"ep{i:03d}" for i in range(20)]
    a = dict.fromkeys(ids, 1.0)
    b = dict.fromkeys(ids[:9], 1.0)
    with pytest.raises(SceneMismatchError) as err:
        align_scenes({"A": a, "B": b, "C": dict(a, extra=2.0)}, where="mean mde rigid")
    msg = str(err.value)
    assert msg.startswith("mean mde rigid: entries were scored on different scenes")
    assert "B lacks 12 of the 21 scenes (ep009, ep010" in msg and "and 4 more" in msg
    assert "A lacks 1 of the 21 scenes (extra)" in msg


def test_shared_ranks_hand_example():
    # means 1, 1.5, 3, 3 (lower is better): positions 1, 2, 3, 3
    # indistinct pairs: A-B, B-C, C-D
    same = {frozenset(p) for p in [(0, 1), (1, 2), (2, 3)]}
    ranks = shared_ranks([1.0, 1.5, 3.0, 3.0], lambda i, j: frozenset((i, j)) in same)
    # A 1; B shares A's 1; C: best indistinct is B (position 2); D: only C (position 3)
    assert ranks == [1, 1, 2, 3]
    # all distinct: competition ranks; none distinct: everyone first; None unranked
    assert shared_ranks([2.0, 1.0, 2.0], lambda i, j: False) == [2, 1, 2]
    assert shared_ranks([2.0, 1.0, None], lambda i, j: True) == [1, 1, None]
    # higher is better flips the order
    assert shared_ranks([0.2, 0.9, 0.5], lambda i, j: {i, j} == {1, 2},
                        higher_is_better=True) == [3, 1, 1]


def _scene(eid, cat, mde):
    return {"episode_id": eid, "category": cat, "errors": {"mde": mde},
            "medoid": {"mde": float(np.median(mde))}}


def test_group_bootstrap_and_result_intervals_per_category():
    scenes = [_scene("r1", "rigid", [0.1, 0.3]), _scene("r2", "rigid", [0.2, 0.2]),
              _scene("a1", "articulated", [0.5, 0.7])]
    t = scene_table(scenes, "mean", "mde", where="x.json")
    assert t == {"overall": {"r1": 0.2, "r2": 0.2, "a1": 0.6},
                 "rigid": {"r1": 0.2, "r2": 0.2}, "articulated": {"a1": 0.6}}
    assert scene_table(scenes, "oracle", "mde")["rigid"] == {"r1": 0.1, "r2": 0.2}
    per = group_bootstrap({"m": t, "n": scene_table(scenes, "first", "mde")})
    assert per["rigid"].ci95["m"] == (0.2, 0.2)
    assert per["articulated"].ci95["m"] == pytest.approx((0.6, 0.6))
    assert per["rigid"].diff[("n", "m")] == pytest.approx(-0.05)
    out = result_intervals(scenes, ["mde"])
    assert out["resamples"] == BOOTSTRAP_RESAMPLES and out["seed"] == BOOTSTRAP_SEED
    assert out["ci95"]["mean"]["mde"]["rigid"] == [0.2, 0.2]
    assert out["ci95"]["mean"]["mde"]["overall"] == list(per["overall"].ci95["m"])
    assert set(out["ci95"]) == {"first", "mean", "medoid", "oracle", "oracle_mde"}
    with pytest.raises(ValueError, match=r"x.json: scenes\[1\] \(r1\) has no 'emd'"):
        scene_table([scenes[1] | {"errors": {"emd": [0.1]}}, scenes[0]], "mean", "emd",
                    where="x.json")
    with pytest.raises(ValueError, match="episode 'r1' appears twice"):
        scene_table([scenes[0], scenes[0]], "mean", "mde", where="x.json")
