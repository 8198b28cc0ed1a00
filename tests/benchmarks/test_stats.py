"""Sample statistics: first, mean, pointwise medoid, oracle, pooled median."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.stats import KIND, STATISTICS, pointwise_medoid, summarize


def test_pointwise_medoid_picks_the_central_sample_per_point():
    # three samples of two points; the outlier differs per point
    s = np.array([
        [[0.0, 0, 0], [5.0, 0, 0]],
        [[1.0, 0, 0], [1.0, 0, 0]],
        [[9.0, 0, 0], [2.0, 0, 0]],
    ])
    m = pointwise_medoid(s)
    np.testing.assert_array_equal(m, [[1.0, 0, 0], [2.0, 0, 0]])
    # every point comes from one of its samples, points from different samples
    rng = np.random.default_rng(0)
    s = rng.normal(size=(10, 4, 50, 3))
    m = pointwise_medoid(s, chunk=37)
    assert m.shape == (4, 50, 3)
    hit = (np.abs(s - m[None]).max(axis=-1) == 0).any(axis=0)
    assert hit.all()
    # brute force on one point
    p = s[:, 1, 7]
    cost = [sum(np.linalg.norm(p[a] - p[b]) for b in range(10)) for a in range(10)]
    np.testing.assert_array_equal(m[1, 7], p[int(np.argmin(cost))])
    with pytest.raises(ValueError, match="S, ..., N, 3"):
        pointwise_medoid(np.zeros((3, 2)))


def test_summarize_follows_the_definitions():
    errors = {"mde": np.array([[1.0, 4.0, 2.0, 8.0],
                               [3.0, 2.0, 6.0, 4.0],
                               [2.0, 6.0, 4.0, 6.0]])}
    medoid = {"mde": np.array([1.5, 3.0, 3.0, 5.0])}
    groups = ["rigid", "rigid", "deformable", "deformable"]
    out = summarize(errors, medoid, groups, ["drop", "drop", "towel", "shorts"])
    assert set(out) == set(STATISTICS) == set(KIND)
    # without subtypes there is no sub-dataset, so no pooled median per sub-dataset
    assert set(summarize(errors, medoid, groups)) == set(STATISTICS) - {
        "pooled_median_subdataset"}
    assert out["first"]["mde"] == {"deformable": 5.0, "rigid": 2.5, "overall": 3.75}
    assert out["mean"]["mde"]["rigid"] == pytest.approx((2.0 + 4.0) / 2)
    assert out["oracle"]["mde"]["deformable"] == pytest.approx((2.0 + 4.0) / 2)
    assert out["medoid"]["mde"]["overall"] == pytest.approx(3.125)
    # pooled: the median of all 6 scene-sample pairs per group, then their mean
    assert out["pooled_median"]["mde"]["rigid"] == pytest.approx(np.median([1, 4, 3, 2, 2, 6]))
    assert out["pooled_median"]["mde"]["overall"] == pytest.approx(
        (np.median([1, 4, 3, 2, 2, 6]) + np.median([2, 8, 6, 4, 4, 6])) / 2)
    assert KIND["oracle"] != KIND["mean"] != KIND["pooled_median"]
    with pytest.raises(ValueError, match="shape"):
        summarize({"mde": np.zeros((3, 5))}, medoid, groups)
