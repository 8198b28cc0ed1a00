"""LoRA: low-rank adapters on Linear layers, written for this model (no peft).

A :class:`LoRALinear` is an ``nn.Linear`` (same ``weight`` and ``bias`` names, so
a pre-trained state dict loads into it unchanged) plus ``lora_A`` (r, in) and
``lora_B`` (out, r): y = x W^T + b + (alpha / r) (dropout(x) A^T) B^T. B starts
at zero, so an adapted model starts as the pre-trained one.

:func:`apply_lora` swaps the attention and MLP Linear layers of the DiT blocks
(and optionally of the Perceiver) for LoRA layers; :func:`lora_trainable` then
leaves only the adapters (and named new modules) trainable.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

import torch
import torch.nn.functional as F
from torch import nn

log = logging.getLogger(__name__)

__all__ = ["LoRALinear", "apply_lora", "lora_parameters", "lora_trainable", "merge_lora"]

#: target name -> (module-path prefix, Linear names inside it)
_TARGETS = {
    "attn": (("blocks.",), ("self_attn.qkv", "self_attn.proj")),
    "cross": (("blocks.",), ("cross_attn.q", "cross_attn.kv", "cross_attn.proj")),
    "mlp": (("blocks.",), ("mlp.fc1", "mlp.fc2")),
    "perceiver": (("visual.perceiver.blocks.",),
                  ("self_attn.qkv", "self_attn.proj", "cross_attn.q", "cross_attn.kv",
                   "cross_attn.proj", "mlp.fc1", "mlp.fc2")),
}


class LoRALinear(nn.Linear):
    """nn.Linear with a low-rank update: (..., in) -> (..., out)."""

    def __init__(self, in_features: int, out_features: int, bias: bool = True, *, rank: int = 8,
                 alpha: float = 16.0, dropout: float = 0.0, device=None, dtype=None):
        super().__init__(in_features, out_features, bias, device=device, dtype=dtype)
        if rank < 1:
            raise ValueError(f"LoRA rank must be >= 1, got {rank}")
        self.rank = rank
        self.scaling = alpha / rank
        self.lora_A = nn.Parameter(torch.empty(rank, in_features, device=device, dtype=dtype))
        self.lora_B = nn.Parameter(torch.zeros(out_features, rank, device=device, dtype=dtype))
        nn.init.kaiming_uniform_(self.lora_A, a=math.sqrt(5))
        self.lora_dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    @classmethod
    def from_linear(cls, lin: nn.Linear, *, rank: int, alpha: float,
                    dropout: float = 0.0) -> LoRALinear:
        """A LoRA layer sharing ``lin``'s weight and bias tensors."""
        new = cls(lin.in_features, lin.out_features, lin.bias is not None, rank=rank,
                  alpha=alpha, dropout=dropout, device=lin.weight.device, dtype=lin.weight.dtype)
        new.weight = lin.weight
        if lin.bias is not None:
            new.bias = lin.bias
        return new

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        base = F.linear(x, self.weight, self.bias)
        update = F.linear(F.linear(self.lora_dropout(x), self.lora_A), self.lora_B)
        return base + self.scaling * update

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, rank={self.rank}, scaling={self.scaling:g}"


def _matches(name: str, targets: Iterable[str]) -> bool:
    for t in targets:
        prefixes, leaves = _TARGETS[t]
        if name.startswith(prefixes) and name.endswith(leaves):
            return True
    return False


def apply_lora(model: nn.Module, *, rank: int, alpha: float = 16.0, dropout: float = 0.0,
               targets: Iterable[str] = ("attn", "cross", "mlp")) -> list[str]:
    """Replace the targeted Linear layers of ``model`` by :class:`LoRALinear`, in place.

    Targets: ``attn`` (DiT self-attention), ``cross`` (DiT cross-attention), ``mlp``
    (DiT MLPs), ``perceiver`` (every Linear of the Perceiver blocks). Returns the
    names of the wrapped layers.
    """
    targets = list(targets)
    unknown = set(targets) - set(_TARGETS)
    if unknown:
        raise ValueError(f"unknown LoRA targets {sorted(unknown)}; known: {sorted(_TARGETS)}")
    wrapped = []
    for name, module in list(model.named_modules()):
        if type(module) is nn.Linear and _matches(name, targets):
            parent_name, _, leaf = name.rpartition(".")
            parent = model.get_submodule(parent_name) if parent_name else model
            setattr(parent, leaf, LoRALinear.from_linear(module, rank=rank, alpha=alpha,
                                                         dropout=dropout))
            wrapped.append(name)
    if not wrapped:
        raise ValueError(f"no Linear layer matches LoRA targets {targets}")
    log.info("LoRA rank %d on %d Linear layers", rank, len(wrapped))
    return wrapped


def lora_parameters(model: nn.Module) -> list[tuple[str, nn.Parameter]]:
    """The adapter parameters (``lora_A``, ``lora_B``) of ``model``."""
    return [(n, p) for n, p in model.named_parameters()
            if n.endswith((".lora_A", ".lora_B"))]


def lora_trainable(model: nn.Module, *, extra: Iterable[str] = ()) -> int:
    """Freeze everything but the adapters and the parameters named in ``extra``.

    ``extra`` holds full parameter names (e.g. the new modules of a post-training
    recipe). Returns the number of trainable parameters.
    """
    extra = set(extra)
    count = 0
    for n, p in model.named_parameters():
        keep = n.endswith((".lora_A", ".lora_B")) or n in extra
        p.requires_grad_(keep)
        count += p.numel() if keep else 0
    return count


@torch.no_grad()
def merge_lora(model: nn.Module) -> int:
    """Fold every adapter into its weight and swap the layer back to nn.Linear; returns count."""
    merged = 0
    for name, module in list(model.named_modules()):
        if isinstance(module, LoRALinear):
            lin = nn.Linear(module.in_features, module.out_features, module.bias is not None,
                            device=module.weight.device, dtype=module.weight.dtype)
            lin.weight.copy_(module.weight + module.scaling * module.lora_B @ module.lora_A)
            if module.bias is not None:
                lin.bias.copy_(module.bias)
            parent_name, _, leaf = name.rpartition(".")
            setattr(model.get_submodule(parent_name) if parent_name else model, leaf, lin)
            merged += 1
    return merged
