"""Doc tables computed from the code: parameter counts per size, the config keys.

``python -m tools.docs.reference_model --write docs/reference_model.md`` writes them into
the reference model's page (``make docs``).
"""

from __future__ import annotations

import torch

from pz_train.trainer import count_parameters
from reference_model.config import ModelConfig, resolve_model_config
from reference_model.model import PointZero

__all__ = ["config_table", "parameter_breakdown", "parameter_table"]


def parameter_breakdown(size: str, visual: str) -> dict[str, int]:
    """Parameters of one model by part: encoder, perceiver, DiT (blocks + embeddings + head)."""
    with torch.device("meta"):  # shapes only: no memory, no initialization cost
        model = PointZero(ModelConfig(size=size, visual=visual))
    parts = {"total": count_parameters(model), "encoder": 0, "perceiver": 0}
    if model.visual is not None:
        parts["encoder"] = count_parameters(model.visual.encoder)
        parts["perceiver"] = count_parameters(model.visual.perceiver)
    parts["dit"] = parts["total"] - parts["encoder"] - parts["perceiver"]
    return parts


def parameter_table() -> str:
    """Markdown table of parameter counts (millions) for every size and encoder."""
    rows = ["| size | width / heads / layers | encoder | encoder params | Perceiver-IO | "
            "DiT + tokens | total |", "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    from reference_model.config import SIZES

    for size, p in SIZES.items():
        for visual in ("dinov2", "scratch", "none"):
            b = parameter_breakdown(size, visual)
            variant = resolve_model_config(ModelConfig(size=size)).dinov2_variant
            name = {"dinov2": "DINOv2 " + {"vits14": "ViT-S/14", "vitb14": "ViT-B/14",
                                           "test": "test toy"}[variant],
                    "scratch": "scratch CNN", "none": "none"}[visual]
            rows.append(f"| {size} | {p['width']} / {p['heads']} / {p['depth']} | {name} | "
                        f"{b['encoder'] / 1e6:.2f}M | {b['perceiver'] / 1e6:.2f}M | "
                        f"{b['dit'] / 1e6:.2f}M | {b['total'] / 1e6:.2f}M |")
    return "\n".join(rows)


def config_table() -> str:
    """Markdown table of every TrainConfig key (dotted), its default and its help."""
    from pz_dataset.config import describe
    from reference_model.config import TrainConfig

    rows = ["| key | default | meaning |", "| --- | --- | --- |"]
    for key, default, help_ in describe(TrainConfig):
        rows.append(f"| `{key}` | `{default}` | {help_.replace('|', '/')} |")
    return "\n".join(rows)
