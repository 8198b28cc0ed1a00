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
    # every point of both sets at one spot (no volume for the grid): still exact
    collapsed = emd_assignment(np.full((8, 3), 0.5), np.full((8, 3), 0.5))
    assert collapsed.value == 0.0 and collapsed.lower == pytest.approx(0.0, abs=1e-12)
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


def _far_pairs(n):
    """Structured clouds moved far (the benchmark's weak-entry case): an ellipsoid
    surface rotated and translated by 20-50 cm, and a sheet folded over its middle
    and lifted."""
    from tools.perf.emd_gpu import clouds

    rng = np.random.default_rng(n)
    x, y = clouds("far", n, rng)
    side = int(np.sqrt(n))
    u, v = np.meshgrid(np.linspace(0, 0.5, side), np.linspace(0, 0.4, n // side + 1))
    sheet = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)[:n]
    folded = sheet.copy()
    right = folded[:, 0] > 0.25
    folded[right, 0] = 0.5 - folded[right, 0]
    folded[right, 2] = 0.02
    folded += [0.05, 0.0, 0.15]
    return [(x.astype(np.float64), y.astype(np.float64)),
            (sheet, folded[rng.permutation(n)] + rng.normal(scale=0.002, size=(n, 3)))]


@pytest.mark.parametrize("method", ["auto", "dense", "sparse"])
@pytest.mark.parametrize("n", [64, 512])
def test_far_pairs_match_scipy_with_a_certificate(method, n):
    for x, y in _far_pairs(n):
        res = emd_assignment(x, y, method=method)
        ref = _scipy(x, y)
        assert sorted(res.perm.tolist()) == list(range(n))
        np.testing.assert_allclose(np.linalg.norm(x - y[res.perm], axis=1).mean(), res.value)
        assert res.lower - 1e-12 <= ref <= res.value + 1e-12
        assert res.gap <= 1e-4
        assert method == "auto" or res.method == method


def test_auto_takes_the_dense_path_on_far_pairs_and_the_sparse_one_on_close():
    x, y = _far_pairs(300)[0]
    assert emd_assignment(x, y).method == "dense"
    rng = np.random.default_rng(9)
    x = rng.random((300, 3))
    close = emd_assignment(x, x[rng.permutation(300)] + rng.normal(scale=0.01, size=(300, 3)))
    assert close.method == "sparse"
    with pytest.raises(ValueError, match="method"):
        emd_assignment(x, x, method="simplex")


def test_sparse_price_war_is_detected_and_handed_to_the_dense_path():
    from benchmarks.emd import _sparse_assignment

    x, y = _far_pairs(400)[1]
    assert _sparse_assignment(x, y, 1e-4, 16, 30, max_bids=2 * 400) is None  # budget spent
    res = _sparse_assignment(x, y, 1e-4, 16, 30, max_bids=None)
    assert res is not None and res.gap <= 1e-4 and res.bids > 2 * 400


def test_real_far_pairs_from_generated_episodes(loader_dir):
    """Frame 0 against the final frame (the ``static`` entry) and the other analytic
    entries' predictions, on the session's generated episodes (rigid motions)."""
    from benchmarks.harness import benchmark_scenes, model_samples
    from benchmarks.protocol import get_model
    from pz_dataset import open_dataset

    ds = open_dataset(str(loader_dir))
    checked = 0
    for scene, gt in benchmark_scenes(ds, list(ds.entries)[:3], 512, progress=False):
        for name in ("static", "nearest-track", "rigid-fit"):
            pred = model_samples(get_model(name), scene, gt.shape, 1, 0)[0, -1]
            x, y = pred.astype(np.float64), gt[-1]
            ref = _scipy(x, y)
            for method in ("auto", "dense"):
                res = emd_assignment(x, y, method=method)
                assert res.lower - 1e-12 <= ref <= res.value + 1e-12, (scene.episode_id, name)
                assert res.gap <= 1e-4
            checked += 1
    assert checked == 9


@pytest.mark.parametrize("n", [2, 3, 6])
def test_dense_path_matches_brute_force_and_handles_identical_sets(n):
    rng = np.random.default_rng(20 + n)
    for _ in range(4):
        x, y = rng.random((n, 3)), rng.random((n, 3))
        res = emd_assignment(x, y, method="dense")
        best = _brute(x, y)
        assert res.lower - 1e-12 <= best <= res.value + 1e-12
        assert res.value <= best * (1 + 1e-4) + 1e-12
    x = rng.random((40, 3))
    same = emd_assignment(x, x[::-1], method="dense")
    assert same.value == 0.0 and same.lower == 0.0 and same.rounds < 5
    np.testing.assert_array_equal(same.perm, np.arange(40)[::-1])
