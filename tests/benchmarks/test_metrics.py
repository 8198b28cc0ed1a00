"""The benchmark metrics against naive loops, across numpy and torch."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.metrics import MetricInputError, chamfer, curves, emd, mde, mse


def _naive(p, g):
    n = len(p)
    sq = sum(float(np.sum((p[i] - g[i]) ** 2)) for i in range(n)) / n
    md = sum(float(np.sqrt(np.sum((p[i] - g[i]) ** 2))) for i in range(n)) / n
    pg = sum(min(float(np.linalg.norm(p[i] - g[j])) for j in range(n)) for i in range(n))
    gp = sum(min(float(np.linalg.norm(g[j] - p[i])) for i in range(n)) for j in range(n))
    return sq, md, (pg + gp) / (2 * n)


def test_metrics_match_naive_loops_and_batch_over_leading_axes():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(2, 3, 40, 3))
    g = p + rng.normal(scale=0.1, size=p.shape)
    m, d, c = mse(p, g), mde(p, g), chamfer(p, g)
    assert m.shape == d.shape == c.shape == (2, 3)
    for a in range(2):
        for b in range(3):
            sq, md, cd = _naive(p[a, b], g[a, b])
            assert m[a, b] == pytest.approx(sq, rel=1e-12)
            assert d[a, b] == pytest.approx(md, rel=1e-12)
            assert c[a, b] == pytest.approx(cd, rel=1e-12)
    # EMD lies between Chamfer (a relaxation) and MDE (one particular matching)
    e = emd(p, g)
    assert (c <= e + 1e-9).all() and (e <= d + 1e-9).all()


def test_invariances_and_edge_cases():
    rng = np.random.default_rng(1)
    p, g = rng.random((50, 3)), rng.random((50, 3))
    perm = rng.permutation(50)
    shift = np.array([1.0, -2.0, 0.5])
    for f in (mse, mde, chamfer, emd):  # a shared permutation and translation change nothing
        assert f(p[perm] + shift, g[perm] + shift) == pytest.approx(f(p, g), rel=1e-6)
    for f in (chamfer, emd):  # these ignore correspondence
        assert f(p[perm], g) == pytest.approx(f(p, g), rel=1e-6)
    for f in (mse, mde, chamfer, emd):
        assert f(p, p) == pytest.approx(0.0, abs=1e-12)
    one_p, one_g = np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0]])
    assert mse(one_p, one_g) == pytest.approx(25.0)
    for f in (mde, chamfer, emd):
        assert f(one_p, one_g) == pytest.approx(5.0)


@pytest.mark.parametrize("f", [mse, mde, chamfer, emd])
def test_bad_input_is_refused(f):
    p = np.zeros((10, 3))
    with pytest.raises(MetricInputError, match="differ in shape"):
        f(p, np.zeros((11, 3)))
    with pytest.raises(MetricInputError, match="N, 3"):
        f(np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(MetricInputError, match="no points"):
        f(np.zeros((0, 3)), np.zeros((0, 3)))
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(MetricInputError, match="pred holds NaN"):
        f(bad, p)
    with pytest.raises(MetricInputError, match="gt holds NaN"):
        f(p, bad)


def test_torch_matches_numpy():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(2)
    p = rng.normal(size=(4, 64, 3)).astype(np.float32)
    g = (p + rng.normal(scale=0.05, size=p.shape)).astype(np.float32)
    tp, tg = torch.from_numpy(p), torch.from_numpy(g)
    for f in (mse, mde, chamfer, emd):
        out = f(tp, tg)
        assert isinstance(out, torch.Tensor) and out.shape == (4,) and out.dtype == torch.float32
        np.testing.assert_allclose(out.numpy(), f(p, g), rtol=1e-5)
    with pytest.raises(MetricInputError, match="both"):
        mse(tp, g)


def test_curves_give_one_value_per_timestep():
    rng = np.random.default_rng(3)
    gt = rng.random((2, 5, 30, 3))
    pred = gt + np.linspace(0, 0.4, 5)[None, :, None, None]
    for name in ("mse", "mde", "chamfer", "emd"):
        c = curves(name, pred, gt)
        assert c.shape == (2, 5)
        assert c[:, 0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(curves("mde", pred, gt)[0], np.linspace(0, 0.4, 5) * np.sqrt(3))
    value, lower = emd(pred[0, -1], gt[0, -1], return_bound=True)
    assert lower <= value
    with pytest.raises(MetricInputError, match="T, N, 3"):
        curves("mse", gt[0, 0], gt[0, 0])
