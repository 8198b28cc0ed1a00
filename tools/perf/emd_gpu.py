"""Batched certified EMD on the GPU: EMDs per second at N = 2048.

Usage: ``python -m tools.perf.emd_gpu [--n 2048] [--batch 4096] [--device cuda]``
(``--device cpu --batch 4 --n 256`` for a smoke run; ``--out-json FILE`` keeps the
figures, ``--from-json FILE`` writes the section from figures measured elsewhere).

Clouds, ~0.5 m across like the benchmark's scenes: X is N points on the surface of
a random ellipsoid (semi-axes 0.12 to 0.25 m) and

- ``close``: Y is a shuffled copy of X plus Gaussian noise (sigma 5 mm);
- ``prediction-like``: Y = X displaced by a smooth random field (four random
  Fourier modes of wavelengths 0.4 to 1.2 m, scaled to an RMS displacement drawn
  from 5 to 20 cm per problem) plus 5 mm noise, shuffled: what a model's prediction
  against the ground truth looks like;
- ``unrelated``: Y is an independent cloud of another random ellipsoid, offset by
  up to 10 cm;
- ``far``: Y = X moved as a whole, rotated by up to 30 degrees about a random axis
  and translated by 20 to 50 cm, plus 2 mm noise, shuffled: what a weak entry
  (``static`` on a moving object, any model early in training) is scored on, the
  case where auctions price-war longest.

One timed call of :func:`benchmarks.emd_torch.emd_batched` per kind on ``--batch``
problems, after a warm-up call on a few (Triton compilation); the certified gap is
that of every problem, and a handful of problems of each kind are also solved by
scipy's ``linear_sum_assignment`` on the CPU (float64 dense costs) to check that
``lower <= scipy <= value``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tools.perf.report import machine, table, write_section

KINDS = ("close", "prediction-like", "unrelated", "far")
#: EMDs the benchmark scores: 30k scenes x 10 samples
FULL = 300_000


def _ellipsoid(rng: np.random.Generator, n: int) -> np.ndarray:
    """N points on the surface of a random ellipsoid [m], shape (N, 3)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    axes = rng.uniform(0.12, 0.25, size=3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return (d * axes) @ q.T


def clouds(kind: str, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One problem of the given kind: X, Y, shape (N, 3) each, float32 [m]."""
    x = _ellipsoid(rng, n)
    if kind == "close":
        y = x + rng.normal(scale=0.005, size=(n, 3))
    elif kind == "prediction-like":
        k = rng.normal(size=(4, 3))
        k *= (2 * np.pi / rng.uniform(0.4, 1.2, size=4) / np.linalg.norm(k, axis=1))[:, None]
        field = sum(rng.normal(size=3) * np.sin(x @ k[m] + rng.uniform(0, 2 * np.pi))[:, None]
                    for m in range(4))
        rms = np.sqrt((field ** 2).sum(1).mean())
        y = x + field * (rng.uniform(0.05, 0.20) / rms) + rng.normal(scale=0.005, size=(n, 3))
    elif kind == "unrelated":
        y = _ellipsoid(rng, n) + rng.uniform(-0.1, 0.1, size=3)
    elif kind == "far":
        axis = rng.normal(size=3)
        axis *= np.radians(rng.uniform(0, 30)) / np.linalg.norm(axis)
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        theta = np.linalg.norm(axis)
        rot = np.eye(3) + (np.sin(theta) / max(theta, 1e-12)) * k + (
            (1 - np.cos(theta)) / max(theta, 1e-12) ** 2) * (k @ k)  # Rodrigues
        t = rng.normal(size=3)
        t *= rng.uniform(0.2, 0.5) / np.linalg.norm(t)
        y = x @ rot.T + t + rng.normal(scale=0.002, size=(n, 3))
    else:
        raise ValueError(f"unknown kind {kind!r}")
    return x.astype(np.float32), y[rng.permutation(n)].astype(np.float32)


def batch(kind: str, b: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """B problems of a kind, shape (B, N, 3) each, float32 [m]."""
    rng = np.random.default_rng(seed)
    pairs = [clouds(kind, n, rng) for _ in range(b)]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def _scipy_emd(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    c = cdist(x.astype(np.float64), y.astype(np.float64))
    r, k = linear_sum_assignment(c)
    return float(c[r, k].mean())


def selftest(dev, kernel: str, rel_tol: float) -> dict:
    """Small mixed problems (N = 2 to 1000; close, unrelated, identical, duplicated
    points, far) solved on ``dev`` and by scipy: counts those whose certificate or
    permutation is wrong."""
    import torch

    from benchmarks.emd_torch import emd_batched

    rng = np.random.default_rng(99)
    problems = failures = 0
    for n in (2, 7, 64, 300, 1000):
        xs, ys = [], []
        for kind in range(6):
            x = rng.random((n, 3))
            y = {0: x[rng.permutation(n)] + rng.normal(scale=0.01, size=(n, 3)),
                 1: rng.random((n, 3)), 2: x[rng.permutation(n)],
                 3: np.repeat(rng.random((1, 3)), n, axis=0),
                 4: np.round(x * 3) / 3, 5: x + 100.0}[kind]
            if kind == 5:
                x = x[rng.permutation(n)] + 100.0 + rng.normal(scale=0.01, size=(n, 3))
            xs.append(x.astype(np.float32))
            ys.append(y.astype(np.float32))
        xf, yf = clouds("far", n, rng)  # a structured cloud moved far: the price-war case
        xs.append(xf)
        ys.append(yf)
        res = emd_batched(torch.from_numpy(np.stack(xs)).to(dev),
                          torch.from_numpy(np.stack(ys)).to(dev), rel_tol=rel_tol,
                          kernel=kernel, return_result=True)
        for b in range(len(xs)):
            ref = _scipy_emd(xs[b], ys[b])
            v, lo = float(res.value[b]), float(res.lower[b])
            perm = res.perm[b].cpu().numpy()
            ok = (lo <= ref * (1 + 1e-12) + 1e-15 and ref <= v * (1 + 1e-12) + 1e-15
                  and v - lo <= rel_tol * v + 1e-15
                  and bool((np.sort(perm) == np.arange(n)).all()))
            problems += 1
            failures += not ok
    print(f"self-test: {problems} problems, {failures} failures", flush=True)
    return {"problems": problems, "failures": failures}


def measure(args: argparse.Namespace) -> dict:
    """Time every kind; returns the figures as a JSON-ready dict."""
    import torch

    from benchmarks.emd_torch import emd_batched, triton_available

    dev = torch.device(args.device)
    kernel = args.kernel
    if kernel == "auto":
        kernel = "triton" if triton_available(dev) else "torch"
    gpu = torch.cuda.get_device_name(dev) if dev.type == "cuda" else "none (CPU)"
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    out: dict = {"n": args.n, "batch": args.batch, "device": str(dev), "gpu": gpu,
                 "kernel": kernel, "rel_tol": args.rel_tol, "torch": torch.__version__,
                 "host": machine(), "date": time.strftime("%Y-%m-%d"), "kinds": {}}
    out["selftest"] = selftest(dev, kernel, args.rel_tol) if args.selftest else None
    for ki, kind in enumerate(KINDS):
        x, y = batch(kind, args.batch, args.n, seed=1000 * ki + 1)
        tx, ty = torch.from_numpy(x).to(dev), torch.from_numpy(y).to(dev)
        emd_batched(tx[:2], ty[:2], rel_tol=args.rel_tol, kernel=kernel)  # warm-up
        sync()
        t = time.perf_counter()
        res = emd_batched(tx, ty, rel_tol=args.rel_tol, kernel=kernel, return_result=True)
        sync()
        dt = time.perf_counter() - t
        gap = res.gap.cpu().numpy()
        value, lower = res.value.cpu().numpy(), res.lower.cpu().numpy()
        checks = []
        for i in range(min(args.scipy, args.batch)):
            ref = _scipy_emd(x[i], y[i])
            checks.append({"scipy": ref, "value": float(value[i]), "lower": float(lower[i]),
                           "ok": bool(lower[i] <= ref * (1 + 1e-12) and
                                      ref <= value[i] * (1 + 1e-12))})
        perm = res.perm.cpu().numpy()
        perms_ok = bool((np.sort(perm, axis=1) == np.arange(args.n)).all())
        out["kinds"][kind] = {
            "seconds": dt, "emd_per_s": args.batch / dt, "rounds": res.rounds,
            "mean_value": float(value.mean()), "max_gap": float(gap.max()),
            "uncertified": int((gap > args.rel_tol).sum()),
            "phases_mean": float(res.phases.double().mean()), "perms_ok": perms_ok,
            "scipy": checks,
        }
        print(f"{kind}: {args.batch / dt:.1f} EMD/s, {res.rounds} rounds, max gap "
              f"{gap.max():.2e}, scipy ok {sum(c['ok'] for c in checks)}/{len(checks)}",
              flush=True)
        if args.out_json:  # after each kind, so that a run cut short keeps what it did
            args.out_json.write_text(json.dumps(out, indent=1))
    return out


def render(fig: dict) -> str:
    """The Markdown body of the section for figures from :func:`measure`."""
    rows = []
    for kind, k in fig["kinds"].items():
        ok = sum(c["ok"] for c in k["scipy"])
        dev = max((abs(c["value"] - c["scipy"]) / c["scipy"] for c in k["scipy"]
                   if c["scipy"] > 0), default=0.0)
        rows.append([kind, f"{k['mean_value'] * 100:.2f}", f"{k['emd_per_s']:.0f}",
                     f"{k['seconds']:.1f}", f"{FULL / k['emd_per_s'] / 60:.1f}",
                     f"{k['max_gap']:.1e}", str(k["uncertified"]), f"{k['phases_mean']:.1f}",
                     str(k["rounds"]), f"{ok}/{len(k['scipy'])}", f"{dev:.1e}"])
    st = fig.get("selftest")
    test = (f" Self-test on this device: {st['failures']} of {st['problems']} small mixed "
            "problems (N = 2 to 1000) off scipy or uncertified." if st else "")
    text = table(["clouds", "mean EMD [cm]", "EMDs / s", "batch time [s]",
                  "300k EMDs [min]", "max certified gap", "uncertified", "phases",
                  "rounds", "lower <= scipy <= value", "value - scipy (rel., max)"], rows)
    return (f"`benchmarks.emd_torch.emd_batched`, {fig['kernel']} rounds, on "
            f"{fig['gpu']} (torch {fig['torch']}): one batch of {fig['batch']} problems "
            f"of N = {fig['n']} points per kind, rel_tol {fig['rel_tol']:g}, after a "
            "warm-up call. '300k EMDs' extrapolates the batch rate to the benchmark's "
            "30k scenes x 10 samples; the scipy check (CPU, float64) covers the first "
            f"{len(next(iter(fig['kinds'].values()))['scipy'])} problems of each kind."
            f"{test}\n\n{text}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--kernel", default="auto", choices=["auto", "triton", "torch"])
    ap.add_argument("--rel-tol", type=float, default=1e-4)
    ap.add_argument("--scipy", type=int, default=4, help="problems per kind checked by scipy")
    ap.add_argument("--no-selftest", dest="selftest", action="store_false",
                    help="skip the small-problem check against scipy before timing")
    ap.add_argument("--out-json", type=Path, help="also write the figures here")
    ap.add_argument("--from-json", type=Path,
                    help="write the section from these figures, measuring nothing")
    ap.add_argument("--no-write", action="store_true",
                    help="leave docs/performance.md alone (always so off CUDA)")
    args = ap.parse_args()
    if args.from_json:
        fig = json.loads(args.from_json.read_text())
    else:
        fig = measure(args)
    body = render(fig)
    print(body)
    if not args.no_write and fig["device"].startswith("cuda"):
        print("wrote", write_section("emd_gpu", "Exact EMD on the GPU", body,
                                     measured_on=f"{fig['gpu']} (host {fig['host']})",
                                     date=fig["date"]))


if __name__ == "__main__":
    main()
