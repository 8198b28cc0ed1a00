"""ParticleFormer (Huang et al., CoRL 2025), adapted to 3D point track completion.

A Transformer over particles with full self-attention predicts each particle's
displacement to the next frame; the model is rolled out for T - 1 steps
(:mod:`baselines.rollout`). One token per particle (object or conditioning):

    token = MLP(position) + MLP(motion / motion_scale) + role embedding
            + material embedding

- position: the particle at frame t (normalized units);
- motion: 0 for object particles, the given displacement t -> t + 1 for
  conditioning particles (the "action" of the original, here the partial tracks),
  with the last ``history_steps`` displacements appended when > 0;
- role: object point or conditioning point;
- material: the scene's category (deformable, articulated, rigid).

A pre-norm Transformer encoder (``depth`` layers of ``heads``-head self-attention
over all tokens, GELU MLPs; ``torch.nn.TransformerEncoder``), a final LayerNorm
and a linear displacement head (zero-initialized: a fresh model predicts no
motion), scaled by ``motion_scale``. Conditioning particles are put back on their
tracks every step by the rollout. Trained with ParticleFormer's hybrid loss,
Chamfer plus a soft Hausdorff distance, on every frame of the rollout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import torch
from torch import nn

from baselines.entry import BaselineEntry, make_baseline_entry
from baselines.losses import chamfer, position_mse, soft_hausdorff
from baselines.rollout import ParticleConfig, ParticleDynamics, StepInput
from baselines.task import BaselineRunConfig, BaselineTask
from pz_dataset.config import Positive, PositiveInt, between
from pz_dataset.loader import CATEGORY_INDEX

__all__ = ["ParticleFormer", "ParticleFormerConfig", "ParticleFormerRunConfig",
           "ParticleFormerTask", "make_entry"]


@dataclass
class ParticleFormerConfig(ParticleConfig):
    """The ParticleFormer network and its loss (``[model]`` of its TOML)."""

    #: object particles P (the paper: the same input as GBND, about 100)
    num_particles: int = 100
    #: token width
    width: PositiveInt = 256
    #: attention heads
    heads: PositiveInt = 8
    #: Transformer encoder layers
    depth: int = 3
    #: MLP hidden size as a multiple of the width
    mlp_ratio: Positive = 4.0
    #: dropout in the encoder layers
    dropout: Annotated[float, between(0, 1, high_open=True)] = 0.0
    #: typical per-step displacement [normalized units]: motion inputs are divided by it,
    #: the head's output multiplied
    motion_scale: float = 0.05
    #: weight of the Chamfer distance (mean nearest-neighbour distance, both directions)
    chamfer_weight: float = 1.0
    #: weight of the soft Hausdorff distance
    hausdorff_weight: float = 0.5
    #: temperature of the soft Hausdorff distance [normalized units] (smaller: closer to max)
    hausdorff_tau: float = 0.02
    #: weight of a position MSE with correspondence (0: the original's loss, no MSE)
    mse_weight: float = 0.0

    def validate(self) -> None:
        super().validate()
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not divisible by heads {self.heads}")
        if self.depth < 1 or self.motion_scale <= 0 or self.hausdorff_tau <= 0:
            raise ValueError("depth must be >= 1; motion_scale and hausdorff_tau > 0")
        if min(self.chamfer_weight, self.hausdorff_weight, self.mse_weight) < 0:
            raise ValueError("loss weights must be >= 0")


def _mlp(d_in: int, width: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, width), nn.GELU(), nn.Linear(width, width))


class ParticleFormer(ParticleDynamics):
    """Per-particle tokens -> full self-attention -> next-step displacement."""

    def __init__(self, cfg: ParticleFormerConfig):
        super().__init__(cfg)
        self.cfg: ParticleFormerConfig = cfg
        D = cfg.width
        self.pos_embed = _mlp(3, D)
        self.motion_embed = _mlp(3 * (1 + cfg.history_steps), D)
        self.role_embed = nn.Embedding(2, D)
        self.material_embed = nn.Embedding(len(CATEGORY_INDEX), D)
        layer = nn.TransformerEncoderLayer(D, cfg.heads, int(D * cfg.mlp_ratio), cfg.dropout,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(D)
        self.head = nn.Linear(D, 3)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Embedding):
                nn.init.normal_(m.weight, std=0.02)
        nn.init.zeros_(self.head.weight)  # a fresh model predicts no motion
        nn.init.zeros_(self.head.bias)

    def step(self, inp: StepInput) -> torch.Tensor:
        s = self.cfg.motion_scale
        B, M, _ = inp.pos.shape
        motion = torch.cat([inp.motion[:, :, None], inp.history], dim=2) / s  # (B, M, 1+H, 3)
        tok = (self.pos_embed(inp.pos) + self.motion_embed(motion.reshape(B, M, -1))
               + self.role_embed(inp.role) + self.material_embed(inp.category)[:, None])
        pad = None if bool(inp.valid.all()) else ~inp.valid  # (B, M): True = ignore
        h = self.encoder(tok, src_key_padding_mask=pad)  # (B, M, D)
        return self.head(self.norm(h)) * s  # (B, M, 3)

    def loss(self, pred: torch.Tensor, target: torch.Tensor,
             particles: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Chamfer + soft Hausdorff (+ optional MSE) over every rollout frame."""
        c = self.cfg
        parts = {"chamfer": chamfer(pred, target),
                 "hausdorff": soft_hausdorff(pred, target, tau=c.hausdorff_tau)}
        loss = c.chamfer_weight * parts["chamfer"] + c.hausdorff_weight * parts["hausdorff"]
        if c.mse_weight > 0:
            parts["mse"] = position_mse(pred, target)
            loss = loss + c.mse_weight * parts["mse"]
        return loss, parts


@dataclass
class ParticleFormerRunConfig(BaselineRunConfig):
    """A ParticleFormer run: ``pz train --config baselines/configs/particleformer.toml``."""

    #: run folder: checkpoints/, tb/ (TensorBoard), train.log
    out_dir: str = "runs/particleformer"
    #: the task this run trains
    task: str = "particleformer"
    #: the ParticleFormer network and loss
    model: ParticleFormerConfig = field(default_factory=ParticleFormerConfig)


class ParticleFormerTask(BaselineTask):
    """``task = "particleformer"``."""

    name = "particleformer"
    config_cls = ParticleFormerRunConfig
    model_cls = ParticleFormer
    description = ("ParticleFormer (Huang et al. 2025): Transformer over particles, "
                   "next-step displacements rolled out, Chamfer + soft Hausdorff loss; "
                   "adapted to condition on partial point tracks")
    no_decay = ("role_embed.weight", "material_embed.weight")


def make_entry() -> BaselineEntry:
    """Entry point ``particleformer``: the checkpoint of ``PZ_CHECKPOINT_PARTICLEFORMER``."""
    return make_baseline_entry(ParticleFormerTask)
