"""Visual tokens: an image encoder followed by a Perceiver-IO that keeps N_V tokens.

Encoders: :class:`reference_model.dinov2.DinoV2` (as in the paper; frozen by
default, weights from a local file) or :class:`ScratchEncoder`, a small CNN that
trains from scratch with the rest of the model (the offline default).
"""

from __future__ import annotations

import torch
from torch import nn

from reference_model.config import ModelConfig
from reference_model.dinov2 import DinoV2
from reference_model.layers import Block, init_weights

__all__ = ["PerceiverIO", "ScratchEncoder", "VisualTokenizer", "build_encoder"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _grid_encoding(h: int, w: int, dim: int, device: torch.device) -> torch.Tensor:
    """Fixed 2D sinusoidal position encoding of an h x w grid -> (h * w, dim)."""
    quarter = dim // 4
    freqs = 1.0 / (100.0 ** (torch.arange(quarter, device=device, dtype=torch.float32) / quarter))
    ys = torch.arange(h, device=device, dtype=torch.float32)[:, None] * freqs  # (h, q)
    xs = torch.arange(w, device=device, dtype=torch.float32)[:, None] * freqs  # (w, q)
    ey = torch.cat([ys.sin(), ys.cos()], dim=-1)[:, None].expand(h, w, 2 * quarter)
    ex = torch.cat([xs.sin(), xs.cos()], dim=-1)[None].expand(h, w, 2 * quarter)
    enc = torch.cat([ey, ex], dim=-1).reshape(h * w, 4 * quarter)
    return nn.functional.pad(enc, (0, dim - 4 * quarter))


class ScratchEncoder(nn.Module):
    """Four stride-2 conv stages (stride 16): (B, 3, H, W) -> (B, H/16 * W/16, C).

    Adds a fixed 2D sinusoidal position encoding, so any image size works.
    """

    def __init__(self, channels: int = 128):
        super().__init__()
        c = channels
        widths = [3, c // 4, c // 2, c, c]
        layers: list[nn.Module] = []
        for i in range(4):
            k = 7 if i == 0 else 3
            layers += [nn.Conv2d(widths[i], widths[i + 1], k, stride=2, padding=k // 2),
                       nn.GroupNorm(min(8, widths[i + 1]), widths[i + 1]), nn.GELU()]
        self.stages = nn.Sequential(*layers)
        self.width = c

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.stages(x)  # (B, C, h, w)
        B, C, h, w = f.shape
        tokens = f.flatten(2).transpose(1, 2)  # (B, h * w, C)
        return tokens + _grid_encoding(h, w, C, x.device).to(tokens.dtype)


class PerceiverIO(nn.Module):
    """Learned latents Z (N_V, D) cross-attend to features and self-attend, L layers.

    features (B, L_f, C) -> tokens (B, N_V, D).
    """

    def __init__(self, in_dim: int, dim: int, heads: int, num_latents: int, layers: int,
                 mlp_ratio: float = 4.0):
        super().__init__()
        self.in_proj = nn.Linear(in_dim, dim)
        self.latents = nn.Parameter(torch.zeros(num_latents, dim))
        self.blocks = nn.ModuleList(Block(dim, heads, mlp_ratio, cross_first=True)
                                    for _ in range(layers))
        self.norm = nn.LayerNorm(dim)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        ctx = self.in_proj(feats)  # (B, L_f, D)
        z = self.latents[None].expand(feats.shape[0], -1, -1)  # (B, N_V, D)
        for blk in self.blocks:
            z = blk(z, ctx)
        return self.norm(z)


def build_encoder(cfg: ModelConfig) -> nn.Module:
    """The image encoder of a resolved config (random weights; see :mod:`.dinov2`)."""
    if cfg.visual == "dinov2":
        return DinoV2.from_variant(cfg.dinov2_variant, img_size=cfg.image_size,
                                   reg_tokens=cfg.dinov2_registers)
    if cfg.visual == "scratch":
        return ScratchEncoder(cfg.scratch_channels)
    raise ValueError(f"no encoder for visual={cfg.visual!r}")


class VisualTokenizer(nn.Module):
    """Image (B, 3, H, W), uint8 0..255 or float 0..1 -> visual tokens X_V (B, N_V, D)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.encoder = build_encoder(cfg)
        self.frozen = cfg.visual == "dinov2" and cfg.freeze_encoder
        if self.frozen:
            self.encoder.requires_grad_(False)
        self.perceiver = PerceiverIO(self.encoder.width, cfg.width, cfg.heads, cfg.visual_tokens,
                                     cfg.perceiver_layers, cfg.mlp_ratio)
        init_weights(self.perceiver)
        nn.init.normal_(self.perceiver.latents, std=0.02)
        if isinstance(self.encoder, ScratchEncoder):
            for m in self.encoder.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                    nn.init.zeros_(m.bias)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1),
                             persistent=False)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = image.float() / 255.0 if image.dtype == torch.uint8 else image.float()
        x = (x - self.mean) / self.std  # (B, 3, H, W), ImageNet-normalized
        if self.frozen:
            with torch.no_grad():
                feats = self.encoder(x)  # (B, L_f, C)
        else:
            feats = self.encoder(x)
        return self.perceiver(feats)  # (B, N_V, D)
