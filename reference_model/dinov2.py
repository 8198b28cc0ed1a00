"""DINOv2 ViT/14 image encoder whose weights load from timm or official hub files.

The module tree and parameter names follow timm's ``vit_small_patch14_dinov2``
and ``vit_base_patch14_dinov2`` (``*_reg4_*`` with register tokens), so a timm
state dict loads as is::

    cls_token (1, 1, D)            reg_token (1, R, D)          (register models only)
    pos_embed (1, [1 +] g*g, D)    patch_embed.proj.{weight,bias}
    blocks.{i}.norm1.* / attn.qkv.* / attn.proj.* / ls1.gamma
    blocks.{i}.norm2.* / mlp.fc1.* / mlp.fc2.* / ls2.gamma     norm.{weight,bias}

The official facebookresearch hub checkpoints (``dinov2_vits14_pretrain.pth``,
``dinov2_vitb14_reg4_pretrain.pth``, ...) are converted on load: ``mask_token`` is
dropped, chunked ``blocks.c.i.`` names are flattened, and register models move
the class token's position embedding into ``cls_token`` (timm's
``no_embed_class`` layout: position embeddings cover the patches only).

Weights are only ever read from a local file the user supplies
(:func:`load_dinov2_weights`): ``torch.load(..., weights_only=True)`` or
safetensors, never pickle, never a download. Position embeddings are resized
bicubically (with antialiasing, as timm does) to the model's grid on load, and
again on the fly for an input of another size.
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from pz_dataset.errors import FormatError
from reference_model.layers import MLP, SelfAttention

log = logging.getLogger(__name__)

__all__ = ["DINOV2_VARIANTS", "DinoV2", "DinoV2WeightsError", "convert_dinov2_state_dict",
           "load_dinov2_weights", "read_state_dict", "resample_pos_embed"]

#: architecture of each variant: token width, blocks, heads (patch 14, MLP ratio 4)
DINOV2_VARIANTS: dict[str, dict[str, int]] = {
    "vits14": {"width": 384, "depth": 12, "heads": 6},
    "vitb14": {"width": 768, "depth": 12, "heads": 12},
    "test": {"width": 32, "depth": 2, "heads": 2},
}
PATCH = 14


class DinoV2WeightsError(FormatError, ValueError):
    """A DINOv2 weights file does not fit the model; the message lists every key."""


class LayerScale(nn.Module):
    """Per-channel scale ``gamma`` (timm's LayerScale): (..., D) -> (..., D)."""

    def __init__(self, dim: int, init: float = 1e-5):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class ViTBlock(nn.Module):
    """timm's ViT block with LayerScale: x + ls1(attn(norm1 x)); x + ls2(mlp(norm2 x))."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = SelfAttention(dim, heads)
        self.ls1 = LayerScale(dim)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = MLP(dim, int(dim * mlp_ratio), dim)
        self.ls2 = LayerScale(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class PatchEmbed(nn.Module):
    """14 x 14 patches -> tokens: (B, 3, H, W) -> (B, H // 14, W // 14, D)."""

    def __init__(self, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=PATCH, stride=PATCH)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).permute(0, 2, 3, 1)


def resample_pos_embed(pos: torch.Tensor, grid: tuple[int, int], prefix: int,
                       old_grid: tuple[int, int] | None = None) -> torch.Tensor:
    """Resize position embeddings (1, prefix + g0 * g1, D) to ``grid`` -> (1, prefix + h * w, D).

    The first ``prefix`` rows (class token) are kept; the patch rows are
    interpolated bicubically with antialiasing. ``old_grid`` defaults to a square.
    """
    n = pos.shape[1] - prefix
    if old_grid is None:
        side = math.isqrt(n)
        if side * side != n:
            raise DinoV2WeightsError(f"pos_embed has {n} patch positions, not a square grid")
        old_grid = (side, side)
    if tuple(old_grid) == tuple(grid):
        return pos
    head, body = pos[:, :prefix], pos[:, prefix:]
    D = pos.shape[-1]
    img = body.reshape(1, old_grid[0], old_grid[1], D).permute(0, 3, 1, 2).float()
    img = F.interpolate(img, size=grid, mode="bicubic", antialias=True)
    body = img.permute(0, 2, 3, 1).reshape(1, grid[0] * grid[1], D).to(pos.dtype)
    return torch.cat([head, body], dim=1)


class DinoV2(nn.Module):
    """DINOv2 ViT/14 (timm layout): images (B, 3, H, W), ImageNet-normalized ->
    patch features (B, H // 14 * W // 14, D) after the final norm.

    Args:
        width, depth, heads: the architecture (see :data:`DINOV2_VARIANTS`).
        img_size: side [px] the position embeddings are built for; other sizes
            interpolate them on the fly.
        reg_tokens: register tokens (timm ``reg_token``); with registers the
            position embeddings do not cover the class token (``no_embed_class``).
    """

    def __init__(self, width: int, depth: int, heads: int, *, img_size: int = 224,
                 reg_tokens: int = 0, mlp_ratio: float = 4.0):
        super().__init__()
        self.width = width
        self.grid = (img_size // PATCH, img_size // PATCH)
        self.no_embed_class = reg_tokens > 0
        self.patch_embed = PatchEmbed(width)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, width))
        self.reg_token = nn.Parameter(torch.zeros(1, reg_tokens, width)) if reg_tokens else None
        n_pos = self.grid[0] * self.grid[1] + (0 if self.no_embed_class else 1)
        self.pos_embed = nn.Parameter(torch.zeros(1, n_pos, width))
        self.blocks = nn.ModuleList(ViTBlock(width, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(width, eps=1e-6)
        self._init()

    @classmethod
    def from_variant(cls, variant: str, *, img_size: int = 224, reg_tokens: int = 0) -> DinoV2:
        if variant not in DINOV2_VARIANTS:
            raise ValueError(f"unknown DINOv2 variant {variant!r}; known: "
                             f"{', '.join(DINOV2_VARIANTS)}")
        return cls(**DINOV2_VARIANTS[variant], img_size=img_size, reg_tokens=reg_tokens)

    def _init(self) -> None:
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)
        if self.reg_token is not None:
            nn.init.normal_(self.reg_token, std=1e-6)
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)

    @property
    def num_prefix(self) -> int:
        """Class and register tokens in front of the patch tokens."""
        return 1 + (0 if self.reg_token is None else self.reg_token.shape[1])

    def forward_tokens(self, x: torch.Tensor) -> torch.Tensor:
        """All tokens after the final norm: (B, 3, H, W) -> (B, 1 + R + h * w, D).

        Order: class token, register tokens, patches (row-major), as timm.
        """
        p = self.patch_embed(x)  # (B, h, w, D)
        B, h, w, D = p.shape
        pos = resample_pos_embed(self.pos_embed, (h, w), 0 if self.no_embed_class else 1,
                                 old_grid=self.grid)
        p = p.reshape(B, h * w, D)
        prefix = [self.cls_token.expand(B, -1, -1)]
        if self.reg_token is not None:
            prefix.append(self.reg_token.expand(B, -1, -1))
        if self.no_embed_class:
            tokens = torch.cat(prefix + [p + pos], dim=1)
        else:
            tokens = torch.cat(prefix + [p], dim=1) + pos
        for blk in self.blocks:
            tokens = blk(tokens)
        return self.norm(tokens)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Patch features (B, h * w, D) of ImageNet-normalized images (B, 3, H, W)."""
        return self.forward_tokens(x)[:, self.num_prefix:]


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Tensors of a .safetensors file, or of a torch file read with ``weights_only=True``.

    A torch file may hold the state dict itself or wrap it under ``model``,
    ``state_dict`` or ``teacher``; a prefix shared by every key (``module.``,
    ``backbone.``) is removed.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"DINOv2 weights file {path} does not exist; download it once "
                                "(see docs/reference_model.md) and pass its local path")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        sd = load_file(str(path))
    else:
        try:
            sd = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise DinoV2WeightsError(f"{path}: not a weights-only torch file ({exc})") from exc
        for key in ("model", "state_dict", "teacher"):
            if isinstance(sd, dict) and key in sd and isinstance(sd[key], dict):
                sd = sd[key]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise DinoV2WeightsError(f"{path}: expected a dict of tensors")
    for prefix in ("module.", "backbone.", "encoder."):
        if sd and all(k.startswith(prefix) for k in sd):
            sd = {k[len(prefix):]: v for k, v in sd.items()}
    return sd


def convert_dinov2_state_dict(sd: dict[str, torch.Tensor], model: DinoV2
                              ) -> dict[str, torch.Tensor]:
    """A timm or official-hub DINOv2 state dict in this module's layout, resized to its grid.

    Drops ``mask_token`` (official, used only in DINOv2's own training) and a
    classifier ``head.*``; flattens ``blocks.c.i.``; converts official register
    checkpoints (``register_tokens``) to timm's layout; resizes ``pos_embed``.
    """
    out: dict[str, torch.Tensor] = {}
    sd = dict(sd)
    sd.pop("mask_token", None)
    if "register_tokens" in sd:  # official register model: position 0 belongs to cls
        out["reg_token"] = sd.pop("register_tokens")
        pos = sd.pop("pos_embed")
        out["cls_token"] = sd.pop("cls_token") + pos[:, :1]
        out["pos_embed"] = pos[:, 1:]
    chunked = re.compile(r"^blocks\.\d+\.(\d+)\.(.*)$")
    for k, v in sd.items():
        if k.startswith("head.") or k in ("head", "fc_norm.weight", "fc_norm.bias"):
            continue
        m = chunked.match(k)
        out[f"blocks.{m.group(1)}.{m.group(2)}" if m else k] = v
    if "pos_embed" in out:
        prefix = 0 if model.no_embed_class else 1
        n_ckpt = out["pos_embed"].shape[1] - prefix
        if n_ckpt != model.grid[0] * model.grid[1]:
            old = math.isqrt(n_ckpt)
            log.info("DINOv2: resizing position embeddings from %dx%d to %dx%d", old, old,
                     *model.grid)
            out["pos_embed"] = resample_pos_embed(out["pos_embed"], model.grid, prefix)
    return out


def load_dinov2_weights(model: DinoV2, path: str | Path) -> None:
    """Load a local DINOv2 weights file into ``model`` with strict key checking.

    Raises:
        FileNotFoundError: no such file.
        DinoV2WeightsError: missing, unexpected or wrongly shaped keys (all listed).
    """
    sd = convert_dinov2_state_dict(read_state_dict(path), model)
    own = model.state_dict()
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    shapes = sorted(f"{k}: file {tuple(sd[k].shape)}, model {tuple(own[k].shape)}"
                    for k in set(sd) & set(own) if sd[k].shape != own[k].shape)
    if missing or unexpected or shapes:
        parts = [f"{path} does not fit this DINOv2 (width {model.width}, "
                 f"{len(model.blocks)} blocks, {model.num_prefix - 1} registers)"]
        if missing:
            parts.append(f"missing keys ({len(missing)}): {', '.join(missing)}")
        if unexpected:
            parts.append(f"unexpected keys ({len(unexpected)}): {', '.join(unexpected)}")
        if shapes:
            parts.append(f"shape mismatches ({len(shapes)}): {'; '.join(shapes)}")
        raise DinoV2WeightsError("\n".join(parts))
    with torch.no_grad():
        for k, v in sd.items():
            own[k].copy_(v.to(own[k].dtype))
    log.info("DINOv2: loaded %d tensors from %s", len(sd), path)
