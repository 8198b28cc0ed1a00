"""The fused Triton rounds of the batched EMD, run on the CPU by Triton's interpreter.

The kernels are the GPU path of ``benchmarks.emd_torch``; ``TRITON_INTERPRET=1``
(which must be set before triton is imported, hence a subprocess) runs them one
program after another on CPU tensors, so their logic (bids, atomics, the queue,
the float64 certificate pass) is checked against scipy on every CI run, far-apart
clouds (the benchmark's weak-entry pairs) included.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
if importlib.util.find_spec("triton") is None:
    pytest.skip("triton is not installed (the dev extra installs it on Linux x86-64)",
                allow_module_level=True)

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import json, sys
import numpy as np, torch
from scipy.optimize import linear_sum_assignment
import benchmarks.emd_torch as et
from tools.perf.emd_gpu import clouds

assert et._interpreting() and et.triton_available("cpu")
rng = np.random.default_rng(5)
out = []
for n in (1, 2, 7, 24):
    xs, ys = [], []
    for kind in range(5):
        x = rng.random((n, 3))
        y = {0: x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3)),
             1: rng.random((n, 3)), 2: x[rng.permutation(n)],
             3: np.round(x * 3) / 3, 4: np.repeat(rng.random((1, 3)), n, axis=0)}[kind]
        xs.append(x.astype(np.float32)); ys.append(y.astype(np.float32))
    x, y = clouds("far", n, rng)  # moved far as a whole: the price-war case
    xs.append(x); ys.append(y)
    x, y = torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))
    tri = et.emd_batched(x, y, kernel="triton", return_result=True, check_every=4)
    ref_torch = et.emd_batched(x, y, kernel="torch", return_result=True)
    for b in range(len(xs)):
        c = np.linalg.norm(xs[b][:, None].astype(np.float64) - ys[b][None], axis=-1)
        r, k = linear_sum_assignment(c)
        perm = tri.perm[b].numpy()
        out.append({"n": n, "kind": b, "scipy": float(c[r, k].mean()),
                    "value": float(tri.value[b]), "lower": float(tri.lower[b]),
                    "perm_value": float(c[np.arange(n), perm].mean()),
                    "is_perm": sorted(perm.tolist()) == list(range(n)),
                    "gap": float(tri.gap[b]), "torch_value": float(ref_torch.value[b])})
json.dump(out, sys.stdout)
"""


@pytest.fixture(scope="module")
def interpreted():
    env = {**os.environ, "TRITON_INTERPRET": "1", "PYTHONPATH": str(ROOT),
           "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def test_triton_rounds_are_certified_against_scipy(interpreted):
    assert len(interpreted) == 24
    for r in interpreted:
        where = f"N = {r['n']}, problem {r['kind']}"
        assert r["is_perm"], where
        assert r["value"] == pytest.approx(r["perm_value"], rel=1e-12, abs=1e-15), where
        assert r["lower"] <= r["scipy"] * (1 + 1e-12) + 1e-15, where
        assert r["scipy"] <= r["value"] * (1 + 1e-12) + 1e-15, where
        assert r["gap"] <= 1e-4, where


def test_triton_and_torch_rounds_agree_within_the_tolerance(interpreted):
    for r in interpreted:
        assert r["value"] == pytest.approx(r["torch_value"], rel=2e-4, abs=1e-12)
