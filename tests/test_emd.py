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
        j, d = _knn(x, y, 7)
        d_ref, _ = cKDTree(y).query(x, k=7)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12)
