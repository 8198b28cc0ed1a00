"""The PointZero network: point, conditioning and visual tokens into a diffusion transformer.

Shapes: B batch, N points, T frames (frame 0 observed), F = T - 1 future frames,
N_a conditioning slots, N_V visual tokens, D width. Coordinates are the
loader's normalized ones (frame-0 centroid, 99th-percentile radius).

- Point tokens X_P = E_P(r_i), where r_i (3F) is point i's frame-0 position
  repeated over the F future frames.
- Conditioning tokens (X_A)_{tau,j} = E_A(A_{tau,j}) + e_t(tau) + e_a(j) for every
  frame tau and slot j, flattened to T * N_a tokens; padded slots are masked out.
  Post-training swaps E_A for E_EEF on end-effector states (position, 6D rotation,
  closure; 10 values).
- Visual tokens X_V: image encoder + Perceiver-IO (:mod:`reference_model.vision`).
- DiT: each point's query X_Q,i = E_Q(concat(p_i,t, r_i)) + emb(t); ``depth``
  layers of [self-attention over the N point queries, cross-attention to the keys
  and values concat(X_P, X_A, X_V), MLP]; a linear head maps each query to 3F
  values (velocity or trajectory, see :mod:`reference_model.objectives`).

The context (X_P, X_A, X_V) does not depend on the noisy trajectory or t, so
:meth:`PointZero.encode` computes it once and :meth:`PointZero.denoise` reuses
it for every sampler step and every sample of a scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from reference_model.config import ModelConfig, resolve_model_config
from reference_model.layers import MLP, Block, TimestepEmbedder, init_weights
from reference_model.vision import VisualTokenizer

__all__ = ["EEF_DIM", "ActionHead", "CondTokenizer", "Context", "PointZero"]

#: end-effector state per gripper and frame: position (3), rotation as the first two
#: columns of its matrix (6), closure (1)
EEF_DIM = 10


@dataclass
class Context:
    """Keys and values of the DiT's cross-attention, shared by all sampler steps.

    Attributes:
        tokens: concat(X_P, X_A, X_V), shape (B, L, D), L = N + T * N_a + N_V.
        mask: (B, L) bool, True for real tokens, or None when all are real.
        r: each point's frame-0 position repeated over the future frames, (B, N, 3F).
    """

    tokens: torch.Tensor
    mask: torch.Tensor | None
    r: torch.Tensor


class CondTokenizer(nn.Module):
    """Conditioning tokens: values (B, T', N_a, C) -> tokens (B, T' * N_a, D).

    ``kind`` "tracks" embeds 3D positions with ``coord_embed`` (E_A); "eef" embeds
    end-effector states (C = 10) with ``eef_embed`` (E_EEF). The time embedding
    e_t (an MLP of the frame's scalar time in [0, 1]) and the slot table e_a are
    shared by both, so a pre-trained checkpoint initializes them.
    """

    def __init__(self, dim: int, num_frames: int, slots: int, kind: str):
        super().__init__()
        self.kind = kind
        self.num_frames = num_frames
        if kind == "tracks":
            self.coord_embed = MLP(3, dim, dim)
        else:
            self.eef_embed = MLP(EEF_DIM, dim, dim)
        self.time_embed = MLP(1, dim, dim)
        self.index_embed = nn.Embedding(slots, dim)

    def forward(self, values: torch.Tensor, mask: torch.Tensor | None
                ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """values (B, T', N_a, C) for frames 0..T'-1, mask (B, N_a) or None ->
        tokens (B, T' * N_a, D), token mask (B, T' * N_a) or None."""
        B, Tc, Na, _ = values.shape
        embed = self.coord_embed if self.kind == "tracks" else self.eef_embed
        x = embed(values)  # (B, T', N_a, D)
        tau = torch.arange(Tc, device=values.device, dtype=x.dtype) / (self.num_frames - 1)
        x = x + self.time_embed(tau[:, None])[None, :, None]  # + e_t: (1, T', 1, D)
        x = x + self.index_embed.weight[:Na][None, None]  # + e_a: (1, 1, N_a, D)
        tokens = x.reshape(B, Tc * Na, -1)
        if mask is None:
            return tokens, None
        return tokens, mask[:, None, :].expand(B, Tc, Na).reshape(B, Tc * Na)


class ActionHead(nn.Module):
    """Learned queries, one per future frame, read the point stream -> actions (B, F, G, 10).

    memory (B, L, D): the DiT's final point features followed by its context tokens.
    """

    def __init__(self, dim: int, heads: int, steps: int, slots: int, layers: int,
                 mlp_ratio: float = 4.0):
        super().__init__()
        self.slots = slots
        self.queries = nn.Parameter(torch.zeros(steps, dim))
        self.blocks = nn.ModuleList(Block(dim, heads, mlp_ratio, cross_first=True)
                                    for _ in range(layers))
        self.norm = nn.LayerNorm(dim)
        self.out = nn.Linear(dim, slots * EEF_DIM)

    def forward(self, memory: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        B = memory.shape[0]
        q = self.queries[None].expand(B, -1, -1)  # (B, F, D)
        for blk in self.blocks:
            q = blk(q, memory, mask)
        out = self.out(self.norm(q))  # (B, F, G * 10)
        return out.view(B, q.shape[1], self.slots, EEF_DIM)


class PointZero(nn.Module):
    """The PointZero model of a :class:`ModelConfig` (see the module docstring).

    ``forward(inputs, x_t, t)`` takes a dict with ``points`` (B, N, 3) and, as
    the config needs them, ``cond_tracks`` (B, T, N_a, 3) + ``cond_mask`` (B, N_a),
    ``eef`` (B, T, N_a, 10) + ``eef_mask`` (B, N_a), ``image`` (B, 3, H, W); the
    noisy future trajectories x_t (B, N, F, 3) and diffusion times t (B,). It
    returns ``{"out": (B, N, F, 3)}``, plus ``"action": (B, F, N_a, 10)`` with an
    action head. A mask may be None (every slot real).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        cfg = resolve_model_config(cfg)
        self.cfg = cfg
        D, F = cfg.width, cfg.num_frames - 1
        self.future = F
        self.point_embed = MLP(3 * F, D, D)  # E_P
        self.cond = (None if cfg.conditioning == "none" else
                     CondTokenizer(D, cfg.num_frames, cfg.max_cond_tracks,
                                   "tracks" if cfg.conditioning == "tracks" else "eef"))
        self.query_embed = MLP(6 * F, D, D)  # E_Q
        self.time_embed = TimestepEmbedder(D)
        self.blocks = nn.ModuleList(Block(D, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth))
        self.norm_out = nn.LayerNorm(D)
        self.head = nn.Linear(D, 3 * F)
        self.action = (ActionHead(D, cfg.heads, F, cfg.max_cond_tracks, cfg.action_layers,
                                  cfg.mlp_ratio) if cfg.action_head else None)
        init_weights(self)  # the visual tokenizer re-initializes its own parts below
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        if self.action is not None:
            nn.init.normal_(self.action.queries, std=0.02)
            nn.init.zeros_(self.action.out.weight)
            nn.init.zeros_(self.action.out.bias)
        self.visual = VisualTokenizer(cfg) if cfg.visual != "none" else None

    def encode(self, inputs: dict[str, torch.Tensor]) -> Context:
        """The cross-attention context of a batch (see :class:`Context`)."""
        points = inputs["points"]  # (B, N, 3)
        B, N, _ = points.shape
        r = points.repeat(1, 1, self.future)  # (B, N, 3F): xyz repeated per future frame
        parts = [self.point_embed(r)]  # X_P: (B, N, D)
        masks: list[torch.Tensor | None] = [None]
        if self.cond is not None:
            if self.cfg.conditioning == "tracks":
                values, mask = inputs["cond_tracks"], inputs.get("cond_mask")
            else:
                values, mask = inputs["eef"], inputs.get("eef_mask")
                if self.cfg.conditioning == "eef0":
                    values = values[:, :1]  # proprioception: frame 0 only
            values = values[:, :, :self.cfg.max_cond_tracks]
            if mask is not None:
                mask = mask[:, :self.cfg.max_cond_tracks]
            tokens, tmask = self.cond(values, mask)  # X_A: (B, T * N_a, D)
            parts.append(tokens)
            masks.append(tmask)
        if self.visual is not None:
            parts.append(self.visual(inputs["image"]))  # X_V: (B, N_V, D)
            masks.append(None)
        tokens = torch.cat(parts, dim=1)  # (B, L, D)
        if all(m is None for m in masks):
            return Context(tokens, None, r)
        full = [torch.ones(B, p.shape[1], dtype=torch.bool, device=points.device) if m is None
                else m for p, m in zip(parts, masks, strict=True)]
        return Context(tokens, torch.cat(full, dim=1), r)

    def denoise(self, ctx: Context, x_t: torch.Tensor, t: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Head output (B, N, F, 3) and final point features (B, N, D).

        x_t (B, N, F, 3), t (B,); the context has batch B or 1 (shared by all).
        """
        B, N = x_t.shape[:2]
        r = ctx.r if ctx.r.shape[0] == B else ctx.r.expand(B, -1, -1)
        q = self.query_embed(torch.cat([x_t.reshape(B, N, -1), r], dim=-1))  # (B, N, D)
        q = q + self.time_embed(t)[:, None]  # + diffusion-time embedding
        for blk in self.blocks:
            q = blk(q, ctx.tokens, ctx.mask)  # self over points, cross to context
        h = self.norm_out(q)  # (B, N, D)
        return self.head(h).view(B, N, self.future, 3), h

    def forward(self, inputs: dict[str, torch.Tensor], x_t: torch.Tensor,
                t: torch.Tensor) -> dict[str, torch.Tensor]:
        ctx = self.encode(inputs)
        out, h = self.denoise(ctx, x_t, t)
        result = {"out": out}
        if self.action is not None:
            memory = torch.cat([h, ctx.tokens], dim=1)  # (B, N + L, D)
            mask = None
            if ctx.mask is not None:
                mask = torch.cat([torch.ones(h.shape[:2], dtype=torch.bool, device=h.device),
                                  ctx.mask], dim=1)
            result["action"] = self.action(memory, mask)  # (B, F, N_a, 10)
        return result
