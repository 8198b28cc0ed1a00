"""Transformer building blocks: MLPs, attention through SDPA, pre-norm blocks.

Every attention goes through :func:`torch.nn.functional.scaled_dot_product_attention`,
so PyTorch picks its flash or memory-efficient kernels on GPUs (flash when no
mask is passed and the inputs are bf16/fp16).

Module names matter: :mod:`reference_model.lora` finds the Linear layers to adapt
by them (``self_attn.qkv``, ``self_attn.proj``, ``cross_attn.q``, ``cross_attn.kv``,
``cross_attn.proj``, ``mlp.fc1``, ``mlp.fc2``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["MLP", "Block", "CrossAttention", "SelfAttention", "TimestepEmbedder",
           "attention", "init_weights", "sinusoidal"]


class MLP(nn.Module):
    """Two Linear layers with a GELU between: (..., in) -> (..., out)."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int,
              mask: torch.Tensor | None = None) -> torch.Tensor:
    """Multi-head attention of q (B, Nq, D) over k, v (B, Nk, D) -> (B, Nq, D).

    ``mask`` (B, Nk) bool marks the keys to attend to (True) or None for all;
    with a mask PyTorch uses its memory-efficient kernel instead of flash.
    """
    B, Nq, D = q.shape
    Nk = k.shape[1]
    hd = D // heads
    q = q.view(B, Nq, heads, hd).transpose(1, 2)  # (B, h, Nq, hd)
    k = k.view(B, Nk, heads, hd).transpose(1, 2)  # (B, h, Nk, hd)
    v = v.view(B, Nk, heads, hd).transpose(1, 2)
    m = None if mask is None else mask[:, None, None, :]  # (B, 1, 1, Nk)
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=m)  # (B, h, Nq, hd)
    return out.transpose(1, 2).reshape(B, Nq, D)


class SelfAttention(nn.Module):
    """Self-attention with a fused qkv projection: (B, N, D) -> (B, N, D)."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        q, k, v = self.qkv(x).chunk(3, dim=-1)  # 3 x (B, N, D)
        return self.proj(attention(q, k, v, self.heads))


class CrossAttention(nn.Module):
    """Queries x (B, Nq, D) attend to a context (Bc, Nk, D) -> (B, Nq, D).

    ``Bc`` is B or 1; a context of batch 1 serves every query batch element
    (S samples of one scene share one context), and its keys and values are
    computed once.
    """

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        B = x.shape[0]
        k, v = self.kv(ctx).chunk(2, dim=-1)  # 2 x (Bc, Nk, D)
        if k.shape[0] != B:
            k, v = k.expand(B, -1, -1), v.expand(B, -1, -1)
            mask = None if mask is None else mask.expand(B, -1)
        return self.proj(attention(self.q(x), k.contiguous(), v.contiguous(), self.heads, mask))


class Block(nn.Module):
    """Pre-norm block: self-attention, cross-attention to a context, MLP (residual each).

    ``cross_first`` runs the cross-attention before the self-attention (Perceiver
    latents, which carry no data before their first cross-attention).
    """

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0, *, cross_first: bool = False):
        super().__init__()
        self.cross_first = cross_first
        self.norm1 = nn.LayerNorm(dim)
        self.self_attn = SelfAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.norm_ctx = nn.LayerNorm(dim)
        self.cross_attn = CrossAttention(dim, heads)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp = MLP(dim, int(dim * mlp_ratio), dim)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, Nq, D), context (B or 1, Nk, D), mask (B or 1, Nk) -> (B, Nq, D)."""
        if self.cross_first:
            x = x + self.cross_attn(self.norm2(x), self.norm_ctx(ctx), mask)
            x = x + self.self_attn(self.norm1(x))
        else:
            x = x + self.self_attn(self.norm1(x))
            x = x + self.cross_attn(self.norm2(x), self.norm_ctx(ctx), mask)
        return x + self.mlp(self.norm3(x))


def sinusoidal(t: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal features of scalars t (B,) -> (B, dim) float32."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device,
                                                           dtype=torch.float32) / half)
    ang = t.float()[:, None] * freqs[None]  # (B, half)
    return torch.cat([torch.cos(ang), torch.sin(ang)], dim=-1)


class TimestepEmbedder(nn.Module):
    """Learned embedding of the diffusion time t in [0, 1]: (B,) -> (B, D)."""

    def __init__(self, dim: int, freq_dim: int = 256):
        super().__init__()
        self.freq_dim = freq_dim
        self.mlp = MLP(freq_dim, dim, dim)

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(sinusoidal(t * 1000.0, self.freq_dim))


def init_weights(module: nn.Module) -> None:
    """Truncated-normal (std 0.02) Linear weights, zero biases, unit LayerNorms."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.LayerNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)
