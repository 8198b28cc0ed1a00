"""Training objectives (regression, flow matching, JiT), loss weights, the Euler sampler.

Notation (normalized coordinates): p (B, N, F, 3) the future trajectory of every
point (frames 2..T of the paper), r its frame-0 position repeated, eps ~ N(0,
noise_std^2 I) the source, p_t = (1 - t) eps + t p for t in [0, 1] (t = 1 clean).

- ``reg``: the network's trajectory x_hat = g(x_t = 0, t = 0) is compared with p.
- ``fm`` (v-prediction): the output v_hat is compared with v = p - eps.
- ``jit`` (x-prediction): the output is a trajectory x_hat; the implied velocity
  (x_hat - p_t) / max(1 - t, clip) is compared with (p - p_t) / max(1 - t, clip).

With ``x_offset`` (default) the trajectory outputs of reg and jit are r + head,
so a zero-initialized head starts from "nothing moves".

Every squared error is weighted over the future frames tau = 2..T by
w_tau = 0.1 + 0.9 ((tau - 1) / T)^2 and averaged over coordinates, points and
examples (:func:`weighted_mse`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from statistics import NormalDist

import torch

from reference_model.config import ObjectiveConfig

__all__ = ["frame_weights", "sample", "sample_times", "time_grid", "trajectory_from_output",
           "training_loss", "weighted_mse"]


def frame_weights(num_frames: int, *, device: torch.device | str = "cpu") -> torch.Tensor:
    """w_tau = 0.1 + 0.9 ((tau - 1) / T)^2 for tau = 2..T -> (T - 1,) float32."""
    tau = torch.arange(2, num_frames + 1, dtype=torch.float32, device=device)
    return 0.1 + 0.9 * ((tau - 1) / num_frames) ** 2


def weighted_mse(u: torch.Tensor, weights: torch.Tensor,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """The paper's ||u||_w^2 = 1/(3F) sum_tau w_tau ||u_tau||^2, averaged over points and batch.

    u (B, N, F, 3), weights (F,), optional point mask (B, N) -> scalar.
    """
    per_point = (u.float().square().sum(-1) * weights).sum(-1) / (3 * u.shape[2])  # (B, N)
    if mask is None:
        return per_point.mean()
    m = mask.float()
    return (per_point * m).sum() / m.sum().clamp_min(1.0)


def sample_times(batch: int, cfg: ObjectiveConfig, *, generator: torch.Generator | None,
                 device: torch.device | str) -> torch.Tensor:
    """Training times (B,): sigmoid(mu + sigma z), and exactly 0 with probability p_t0."""
    z = torch.randn(batch, generator=generator, device=device)
    t = torch.sigmoid(cfg.t_mu + cfg.t_sigma * z)
    zero = torch.rand(batch, generator=generator, device=device) < cfg.p_t0
    return torch.where(zero, torch.zeros_like(t), t)


def trajectory_from_output(out: torch.Tensor, r: torch.Tensor, cfg: ObjectiveConfig
                           ) -> torch.Tensor:
    """The trajectory of a reg/jit head output (B, N, F, 3), adding r (B, N, 3F) with x_offset."""
    if not cfg.x_offset:
        return out
    return out + r.reshape(out.shape)


Denoiser = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def training_loss(net: Denoiser, target: torch.Tensor, cfg: ObjectiveConfig, *,
                  generator: torch.Generator | None = None
                  ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The objective's loss for one batch.

    Args:
        net: ``net(x_t (B, N, F, 3), t (B,)) -> (head output (B, N, F, 3), r (B, N, 3F))``.
        target: the ground-truth future trajectories p (B, N, F, 3), normalized.
        cfg: the objective.
        generator: draws of t and eps (for reproducible steps).

    Returns:
        The scalar loss and extras (``t``; ``pred``: the predicted trajectory for
        reg/jit, the predicted velocity for fm).
    """
    B, N, F, _ = target.shape
    w = frame_weights(F + 1, device=target.device)
    if cfg.kind == "reg":
        t = torch.zeros(B, device=target.device)
        out, r = net(torch.zeros_like(target), t)
        x_hat = trajectory_from_output(out.float(), r.float(), cfg)
        return weighted_mse(x_hat - target, w), {"t": t, "pred": x_hat}
    t = sample_times(B, cfg, generator=generator, device=target.device)
    eps = torch.randn(target.shape, generator=generator, device=target.device) * cfg.noise_std
    tb = t.view(B, 1, 1, 1)
    p_t = (1 - tb) * eps + tb * target  # (B, N, F, 3)
    out, r = net(p_t, t)
    out = out.float()
    if cfg.kind == "fm":
        return weighted_mse(out - (target - eps), w), {"t": t, "pred": out}
    if cfg.kind == "jit":
        x_hat = trajectory_from_output(out, r.float(), cfg)
        denom = (1 - tb).clamp_min(cfg.clip)
        v_hat = (x_hat - p_t) / denom
        v = (target - p_t) / denom
        return weighted_mse(v_hat - v, w), {"t": t, "pred": x_hat}
    raise ValueError(f"unknown objective {cfg.kind!r}")


def time_grid(steps: int, mu: float, sigma: float) -> list[float]:
    """Deterministic logit-normal quantile grid 0 = t_0 < ... < t_K = 1 (K = steps).

    t_k = sigmoid(mu + sigma * Phi^-1(k / K)) for 0 < k < K; the end points are
    the quantiles 0 and 1. With mu = -3, sigma = 1, K = 4: 0, 0.025, 0.047, 0.089, 1.
    """
    nd = NormalDist()
    inner = [1.0 / (1.0 + math.exp(-(mu + sigma * nd.inv_cdf(k / steps))))
             for k in range(1, steps)]
    return [0.0, *inner, 1.0]


@torch.no_grad()
def sample(net: Denoiser, x0: torch.Tensor, cfg: ObjectiveConfig) -> torch.Tensor:
    """Forward-Euler integration of the flow from the source x0 (B, N, F, 3) to t = 1.

    ``cfg.kind`` "fm" integrates the predicted velocity; "jit" the velocity implied
    by the predicted trajectory, (x_hat - x_t) / max(1 - t, clip). Returns the
    trajectories (B, N, F, 3), normalized.
    """
    if cfg.kind not in ("fm", "jit"):
        raise ValueError(f"sampling needs objective fm or jit, got {cfg.kind!r}")
    grid = time_grid(cfg.sample_steps, cfg.sample_mu, cfg.sample_sigma)
    x = x0.float()
    B = x.shape[0]
    for t0, t1 in zip(grid[:-1], grid[1:], strict=True):
        t = torch.full((B,), t0, device=x.device)
        out, r = net(x, t)
        out = out.float()
        if cfg.kind == "fm":
            v = out
        else:
            v = (trajectory_from_output(out, r.float(), cfg) - x) / max(1.0 - t0, cfg.clip)
        x = x + (t1 - t0) * v
    return x
