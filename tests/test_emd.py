"""The certified auction EMD against brute force and scipy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

pytest.importorskip("numba")

from benchmarks.emd import emd_assignment  # noqa: E402


def _brute(x, y):
    n = len(x)
    c = np.linalg.norm(x[:, None] - y[None], axis=-1)
    return min(c[np.arange(n), list(p)].mean() for p in itertools.permutations(range(n)))


def _scipy(x, y):
    from scipy.optimize import linear_sum_assignment

    c = np.linalg.norm(x[:, None] - y[None], axis=-1)
    r, k = linear_sum_assignment(c)
    return c[r, k].mean()


@pytest.mark.parametrize("n", [2, 3, 5, 7])
def test_matches_brute_force_for_tiny_sets(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        x, y = rng.random((n, 3)), rng.random((n, 3))
        res = emd_assignment(x, y)
        best = _brute(x, y)
        assert res.lower - 1e-12 <= best <= res.value + 1e-12
        assert res.value <= best * (1 + 1e-4) + 1e-12


@pytest.mark.parametrize("kind", ["close", "unrelated", "shifted"])
def test_matches_scipy_with_a_certificate(kind):
    rng = np.random.default_rng(1)
    n = 400
    x = rng.random((n, 3))
    y = {"close": x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3)),
         "unrelated": rng.random((n, 3)),
         "shifted": rng.normal(size=(n, 3)) * 0.3 + 0.8}[kind]
    res = emd_assignment(x, y)
    ref = _scipy(x, y)
    assert sorted(res.perm.tolist()) == list(range(n))
    np.testing.assert_allclose(np.linalg.norm(x - y[res.perm], axis=1).mean(), res.value)
    assert res.lower - 1e-12 <= ref <= res.value + 1e-12
    assert res.gap <= 1e-4
    assert (res.value - ref) / ref <= 1e-4


def test_edge_cases_and_invariances():
    rng = np.random.default_rng(2)
    x = rng.random((64, 3))
    same = emd_assignment(x, x[::-1])
    assert same.value == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(same.perm, np.arange(64)[::-1])
    one = emd_assignment(np.zeros((1, 3)), np.ones((1, 3)))
    assert one.value == pytest.approx(np.sqrt(3.0)) and one.lower == one.value
    y = rng.random((64, 3))
    base = emd_assignment(x, y).value
    shift = np.array([3.0, -2.0, 5.0])
    assert emd_assignment(x + shift, y + shift).value == pytest.approx(base, rel=1e-4)
    p = rng.permutation(64)
    assert emd_assignment(x[p], y).value == pytest.approx(base, rel=1e-4)


def test_grid_knn_matches_a_kd_tree():
    from scipy.spatial import cKDTree

    from benchmarks.emd import _knn

    rng = np.random.default_rng(4)
    for y in (rng.random((500, 3)), rng.normal(size=(500, 3)) * [1.0, 0.01, 3.0]):
        x = rng.random((300, 3))
        j, d, _ = _knn(x, y, 7)
        d_ref, _ = cKDTree(y).query(x, k=7)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12)


@pytest.mark.parametrize("spread", [0.0, 0.05, 0.5, 3.0])
def test_certificate_pass_finds_the_dense_minimum(spread):
    """The grid-pruned certificate pass equals the minimum over all N^2 pairs, for
    prices of any spread (3.0: the box covers the whole grid), and lists exactly the
    objects that beat a person's current value (up to its capacity)."""
    from benchmarks.emd import _certify, _knn

    rng = np.random.default_rng(int(spread * 100))
    n = 300
    x = rng.random((n, 3)) * [1.0, 0.3, 2.0]
    y = rng.random((n, 3)) * [1.0, 0.3, 2.0] + [0.1, 0.0, -0.2]
    _, _, grid = _knn(x, y, 8)
    prices = 0.2 + rng.random(n) * spread
    assign = rng.permutation(n)
    dense = np.sqrt(((x[:, None] - y[None]) ** 2).sum(-1)) + prices[None]
    current = dense[np.arange(n), assign]
    best_v = np.empty(n)
    extra = np.empty((n, 4), dtype=np.int64)
    eps = 1e-3
    rows = np.arange(n)
    _certify(x, y, prices, current, eps, best_v, extra, rows, float(prices.min()), *grid)
    np.testing.assert_allclose(best_v, dense.min(1), rtol=1e-14, atol=0)
    for i in range(n):
        better = set(np.nonzero(dense[i] < current[i] - eps)[0].tolist())
        listed = [j for j in extra[i] if j >= 0]
        assert set(listed) <= better and len(listed) == min(len(better), extra.shape[1])
