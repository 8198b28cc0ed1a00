"""Doc tables computed from the code: parameter counts per size, the config keys.

    python -m reference_model.params                      # print both Markdown tables
    python -m reference_model.params --write docs/reference_model.md

``--write`` replaces the blocks between ``<!-- params:begin -->`` and
``<!-- params:end -->`` (parameter counts) and ``<!-- config:begin -->`` and
``<!-- config:end -->`` (every ``TrainConfig`` key) in the given file.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", metavar="FILE", help="replace the table blocks of FILE")
    args = parser.parse_args(argv)
    tables = {"params": parameter_table(), "config": config_table()}
    if not args.write:
        print("\n\n".join(tables.values()))
        return 0
    path = Path(args.write)
    text = path.read_text()
    for name, table in tables.items():
        begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
        pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
        if not pattern.search(text):
            print(f"{path}: no {begin} ... {end} block", file=sys.stderr)
            return 1
        text = pattern.sub(lambda _, b=begin, e=end, t=table: f"{b}\n{t}\n{e}", text)
    path.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
