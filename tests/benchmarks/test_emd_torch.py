"""The batched torch EMD (torch rounds, on the CPU) against brute force and scipy."""

from __future__ import annotations

import itertools
import logging

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from benchmarks.emd_torch import emd_batched  # noqa: E402
from benchmarks.metrics import MetricInputError, emd  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """The rounds are many small operations: on a busy 2-core machine, torch's thread
    pool only adds waiting."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _cost(x, y):
    return np.linalg.norm(x[:, None].astype(np.float64) - y[None].astype(np.float64), axis=-1)


def _scipy(x, y):
    from scipy.optimize import linear_sum_assignment

    c = _cost(x, y)
    r, k = linear_sum_assignment(c)
    return c[r, k].mean()


def _brute(x, y):
    c = _cost(x, y)
    n = len(x)
    return min(c[np.arange(n), list(p)].mean() for p in itertools.permutations(range(n)))


def _pair(kind, n, rng):
    x = rng.random((n, 3))
    if kind == "close":
        return x, x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3))
    if kind == "unrelated":
        return x, rng.random((n, 3))
    if kind == "shifted":
        return x, rng.normal(size=(n, 3)) * 0.3 + 0.8
    raise ValueError(kind)


def _solve(xs, ys, **kw):
    res = emd_batched(torch.tensor(np.stack(xs)), torch.tensor(np.stack(ys)), kernel="torch",
                      return_result=True, **kw)
    return res


def _assert_certified(res, xs, ys, refs, rel_tol=1e-4):
    for b, (x, y, ref) in enumerate(zip(xs, ys, refs, strict=True)):
        v, lo = float(res.value[b]), float(res.lower[b])
        perm = res.perm[b].numpy()
        assert sorted(perm.tolist()) == list(range(len(x)))  # a real permutation ...
        assert v == pytest.approx(_cost(x, y)[np.arange(len(x)), perm].mean(), rel=1e-12)
        assert lo <= ref * (1 + 1e-12) + 1e-15  # ... whose value the bound brackets
        assert ref <= v * (1 + 1e-12) + 1e-15
        assert v - lo <= rel_tol * v + 1e-15
        assert float(res.gap[b]) <= rel_tol


@pytest.mark.parametrize("n", [2, 3, 5, 6])
def test_matches_brute_force_for_tiny_sets(n):
    rng = np.random.default_rng(n)
    pairs = [_pair(k, n, rng) for k in ("close", "unrelated", "shifted", "unrelated")]
    xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    res = _solve(xs, ys)
    _assert_certified(res, xs, ys, [_brute(x, y) for x, y in pairs])


@pytest.mark.parametrize("n", [1, 7, 64, 300])
def test_mixed_batches_match_scipy_with_a_certificate(n):
    rng = np.random.default_rng(10 + n)
    kinds = ["close", "unrelated", "shifted", "close", "unrelated"]
    pairs = [_pair(k, n, rng) for k in kinds]
    xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    res = _solve(xs, ys)
    _assert_certified(res, xs, ys, [_scipy(x, y) for x, y in pairs])
    if n > 1:  # easy problems certify in fewer phases than hard ones
        assert res.phases[0] <= res.phases[1]


def test_chunks_and_float32_input_give_the_same_certificates():
    rng = np.random.default_rng(3)
    pairs = [_pair(k, 50, rng) for k in ("close", "unrelated", "shifted")]
    x = torch.tensor(np.stack([p[0] for p in pairs]), dtype=torch.float32)
    y = torch.tensor(np.stack([p[1] for p in pairs]), dtype=torch.float32)
    whole = emd_batched(x, y, kernel="torch", return_result=True)
    parts = emd_batched(x, y, kernel="torch", batch_chunk=2, return_result=True)
    for b in range(3):
        ref = _scipy(x[b].numpy(), y[b].numpy())  # float32 points, float64 costs
        for res in (whole, parts):
            assert float(res.lower[b]) <= ref * (1 + 1e-12) <= float(res.value[b]) * (1 + 2e-12)
            assert float(res.gap[b]) <= 1e-4


def test_identical_sets_and_duplicate_points():
    rng = np.random.default_rng(4)
    x = rng.random((40, 3))
    dup = np.repeat(rng.random((10, 3)), 4, axis=0)  # 10 points, each 4 times
    one = np.repeat(rng.random((1, 3)), 40, axis=0)  # a single point, 40 times
    xs = [x, dup, dup, one, x]
    ys = [x[rng.permutation(40)], dup[rng.permutation(40)], dup + [0.01, 0.0, 0.0],
          one, one]
    res = _solve(xs, ys)
    for b in (0, 1, 3):  # identical sets: exactly 0, bound 0
        assert float(res.value[b]) == 0.0 and float(res.lower[b]) == 0.0
    assert float(res.value[2]) == pytest.approx(0.01, rel=1e-9)
    assert float(res.value[4]) == pytest.approx(np.linalg.norm(x - one[0], axis=1).mean(),
                                                rel=1e-12)
    _assert_certified(res, xs, ys, [_scipy(a, b) for a, b in zip(xs, ys, strict=True)])


def test_invariant_to_permutations_and_a_shared_shift():
    rng = np.random.default_rng(5)
    x, y = _pair("unrelated", 80, rng)
    far = np.array([1000.0, -2000.0, 500.0])  # float32 costs stay exact: points centred
    xs = [x, x[rng.permutation(80)], x, x + far]
    ys = [y, y, y[rng.permutation(80)], y + far]
    res = _solve(xs, ys)
    ref = _scipy(x, y)
    for b in range(4):
        assert float(res.lower[b]) <= ref * (1 + 1e-12) <= float(res.value[b]) * (1 + 2e-12)
        assert float(res.value[b]) == pytest.approx(ref, rel=1e-4)


def test_uncertified_problems_say_so(caplog):
    rng = np.random.default_rng(6)
    pairs = [_pair("unrelated", 120, rng) for _ in range(2)]
    xs, ys = [p[0] for p in pairs], [p[1] for p in pairs]
    refs = [_scipy(x, y) for x, y in pairs]
    for kw in ({"max_phases": 1}, {"max_rounds": 3}):
        with caplog.at_level(logging.WARNING, logger="benchmarks.emd_torch"):
            caplog.clear()
            res = _solve(xs, ys, **kw)
        assert "not certified" in caplog.text
        assert (res.gap > 1e-4).all()  # the gap tells
        for b in range(2):  # still a real permutation and a valid bound
            perm = res.perm[b].numpy()
            assert sorted(perm.tolist()) == list(range(120))
            assert float(res.value[b]) == pytest.approx(
                _cost(xs[b], ys[b])[np.arange(120), perm].mean(), rel=1e-12)
            assert float(res.lower[b]) <= refs[b] <= float(res.value[b])


def test_bad_input_is_refused():
    x = torch.zeros(2, 5, 3)
    with pytest.raises(MetricInputError, match="differ in shape"):
        emd_batched(x, torch.zeros(2, 6, 3))
    with pytest.raises(MetricInputError, match=r"\(B, N, 3\)"):
        emd_batched(torch.zeros(5, 3), torch.zeros(5, 3))
    with pytest.raises(MetricInputError, match=r"\(B, N, 3\)"):
        emd_batched(torch.zeros(2, 5, 2), torch.zeros(2, 5, 2))
    with pytest.raises(MetricInputError, match="no points"):
        emd_batched(torch.zeros(2, 0, 3), torch.zeros(2, 0, 3))
    with pytest.raises(MetricInputError, match="floating"):
        emd_batched(torch.zeros(2, 5, 3, dtype=torch.int64), torch.zeros(2, 5, 3))
    bad = x.clone()
    bad[1, 2, 0] = float("nan")
    with pytest.raises(MetricInputError, match="y holds NaN"):
        emd_batched(x, bad)
    bad[1, 2, 0] = float("inf")
    with pytest.raises(MetricInputError, match="x holds NaN or infinite"):
        emd_batched(bad, x)
    with pytest.raises(ValueError, match="rel_tol"):
        emd_batched(x, x, rel_tol=0.0)
    with pytest.raises(ValueError, match="kernel"):
        emd_batched(x, x, kernel="cuda")


def test_metrics_emd_torch_backend_matches_the_cpu_solver():
    rng = np.random.default_rng(7)
    p = rng.random((2, 3, 30, 3))
    g = p + rng.normal(scale=0.05, size=p.shape)
    v_cpu, l_cpu = emd(p, g, return_bound=True, backend="cpu")
    v_t, l_t = emd(p, g, return_bound=True, backend="torch")  # numpy in, numpy out
    assert v_t.shape == (2, 3) and isinstance(v_t, np.ndarray) and v_t.dtype == np.float64
    assert (l_t <= v_cpu * (1 + 1e-12)).all() and (l_cpu <= v_t * (1 + 1e-12)).all()
    np.testing.assert_allclose(v_t, v_cpu, rtol=2e-4)
    tp = torch.tensor(p, dtype=torch.float32)
    tg = torch.tensor(g, dtype=torch.float32)
    out = emd(tp, tg, backend="torch")
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == (2, 3)
    np.testing.assert_allclose(out.numpy(), v_cpu, rtol=2e-4)
    with pytest.raises(ValueError, match="backend"):
        emd(p, g, backend="gpu")


def test_auto_falls_back_to_torch_rounds_when_triton_fails(monkeypatch, caplog):
    import benchmarks.emd_torch as et

    def broken(self):
        raise RuntimeError("no such kernel")

    monkeypatch.setattr(et, "triton_available", lambda device: True)
    monkeypatch.setattr(et._Auction, "_round_triton", broken)
    monkeypatch.setattr(et._Auction, "_row_min", _torch_row_min(et._Auction._row_min))
    rng = np.random.default_rng(8)
    pairs = [_pair(k, 40, rng) for k in ("close", "unrelated", "shifted")]
    x = torch.tensor(np.stack([p[0] for p in pairs]))
    y = torch.tensor(np.stack([p[1] for p in pairs]))
    with caplog.at_level(logging.WARNING, logger="benchmarks.emd_torch"):
        value, lower = emd_batched(x, y, batch_chunk=2)
    assert "Triton rounds failed" in caplog.text
    for b, (xb, yb) in enumerate(pairs):
        ref = _scipy(xb, yb)
        assert float(lower[b]) <= ref * (1 + 1e-12) <= float(value[b]) * (1 + 2e-12)
    with pytest.raises(RuntimeError, match="no such kernel"):  # asked for: no fallback
        emd_batched(x, y, kernel="triton")


def _torch_row_min(orig):
    """The certificate's dense pass through torch even where the auction is set up
    for Triton (so that only the rounds fail)."""

    def row_min(self, probs, p):
        use, self.use_triton = self.use_triton, False
        try:
            return orig(self, probs, p)
        finally:
            self.use_triton = use

    return row_min


@pytest.mark.parametrize("n", [48, 160])
def test_far_pairs_are_certified_against_scipy(n):
    """Structured clouds moved far as a whole (what ``static`` and weak entries are
    scored on), batched with a close pair: every problem certified, none stalls."""
    from tools.perf.emd_gpu import clouds

    rng = np.random.default_rng(30 + n)
    pairs = [clouds("far", n, rng) for _ in range(3)] + [clouds("close", n, rng)]
    xs = [p[0].astype(np.float64) for p in pairs]
    ys = [p[1].astype(np.float64) for p in pairs]
    res = _solve(xs, ys)
    _assert_certified(res, xs, ys, [_scipy(x, y) for x, y in zip(xs, ys, strict=True)])
