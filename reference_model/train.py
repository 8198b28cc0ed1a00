"""PointZero's training task, for the toolkit's trainer (:mod:`pz_train.trainer`).

``Trainer(TrainConfig(...)).fit()`` trains PointZero, single process or
``torchrun`` with DDP: :class:`PointZeroTask` builds the network (LoRA layers,
pre-trained or DINOv2 weights, the trainable set of a post-training recipe), the
dataset (with images; with end-effector features in post-training) and the loss
of a batch: the objective's (:mod:`reference_model.objectives`), plus the action
loss in the imitation recipe. The optimizer, schedule, EMA, bf16, DDP,
checkpoints, resume, logs and time limit are the shared trainer's, which this
module re-exports under its old names.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pz_dataset.config import to_dict
from pz_train.checkpoint import Checkpoint, load_checkpoint
from pz_train.task import StepContext, TrainTask, batch_to, point_track_dataset
from pz_train.trainer import EMA, EpochSampler, Trainer, TrainResult, lr_factor
from reference_model.build import (
    build_model,
    configure_trainable,
    effective_model_config,
    transfer_weights,
)
from reference_model.config import TrainConfig
from reference_model.model import PointZero
from reference_model.objectives import training_loss
from reference_model.posttrain import action_loss

log = logging.getLogger(__name__)

__all__ = ["EMA", "EpochSampler", "PointZeroTask", "TrainResult", "Trainer", "lr_factor"]

_INPUT_KEYS = ("points", "tracks", "cond_tracks", "cond_mask", "image", "eef", "eef_mask")


class PointZeroTask(TrainTask):
    """The PointZero reference model trained with its objective (``task = "pointzero"``)."""

    name = "pointzero"
    config_cls = TrainConfig
    loggers = ("reference_model",)
    no_decay = ("latents", "queries", "index_embed.weight", "pos_embed", "cls_token",
                "reg_token", "lora_A", "lora_B")

    def __init__(self, cfg: TrainConfig):
        super().__init__(cfg)
        self.cfg: TrainConfig = cfg
        #: the resolved network of the run (post-training recipe applied)
        self.model_cfg = effective_model_config(cfg)

    @property
    def find_unused_parameters(self) -> bool:
        return self.cfg.post.mode != "none"

    def build_model(self) -> PointZero:
        return build_model(self.model_cfg, self.cfg.post)

    def initialize(self, model: nn.Module, resumed: Checkpoint | None, *, out_dir: Path,
                   is_main: bool) -> None:
        """Pre-trained or DINOv2 weights (fresh runs), then the recipe's trainable set."""
        if resumed is None:
            new_params = self._initialize(model, out_dir, is_main)
        else:  # the new modules of a post-training run stay trainable after a resume
            self.init_report = resumed.info.get("init")
            new_params = list((self.init_report or {}).get("new", []))
        configure_trainable(model, self.cfg.post, new_params)

    def _initialize(self, model: PointZero, out_dir: Path, is_main: bool) -> list[str]:
        """Fresh weights: pre-trained ones (post-training), DINOv2 from its file, or random.

        Returns the names of parameters that no pre-trained checkpoint initialized
        (for LoRA's ``train_new_modules``)."""
        cfg = self.cfg
        if cfg.post.init_from:
            ckpt = load_checkpoint(cfg.post.init_from)
            ckpt.require_frame(cfg.data.frame, use="post.init_from (data.frame)")
            report = transfer_weights(model, ckpt.weights(ema=True))
            self.init_report = {"init_from": str(ckpt.path), "step": ckpt.step,
                                **report.as_dict()}
            if is_main:
                out_dir.mkdir(parents=True, exist_ok=True)
                (out_dir / "init_report.json").write_text(json.dumps(self.init_report, indent=1))
            return report.new
        m = self.model_cfg
        if m.visual == "dinov2":
            if m.dinov2_weights:
                from reference_model.dinov2 import load_dinov2_weights

                load_dinov2_weights(model.visual.encoder, m.dinov2_weights)
            else:
                log.warning("model.visual=dinov2 without model.dinov2_weights: the %s encoder "
                            "keeps RANDOM weights%s; pass a local weights file (see "
                            "docs/reference_model.md)", m.dinov2_variant,
                            " and is frozen" if m.freeze_encoder else "")
        return []

    def dataset(self):
        m = self.model_cfg
        image_size = m.image_size if m.visual != "none" else None
        if self.cfg.post.mode == "none":
            return point_track_dataset(self.cfg, num_frames=m.num_frames, image_size=image_size)
        from reference_model.posttrain import ActuatorTrackDataset

        return point_track_dataset(self.cfg, num_frames=m.num_frames, image_size=image_size,
                                   dataset_cls=ActuatorTrackDataset, slots=m.max_cond_tracks)

    @staticmethod
    def inputs(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
        """The model's keys of a batch on ``device``; a mask whose slots are all real is
        left out (no attention mask: flash kernels stay usable)."""
        keys = [k for k in _INPUT_KEYS
                if k in batch and not (k.endswith("_mask") and bool(batch[k].all()))]
        return batch_to(batch, keys, device)

    def loss(self, net: nn.Module, batch: dict[str, torch.Tensor],
             ctx: StepContext) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        inputs = self.inputs(batch, ctx.device)
        target = inputs["tracks"][:, 1:].permute(0, 2, 1, 3)  # (B, N, F, 3)
        r = inputs["points"].repeat(1, 1, target.shape[2])  # (B, N, 3F)
        outputs: dict[str, torch.Tensor] = {}

        def denoiser(x_t: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            outputs.update(net(inputs, x_t, t))
            return outputs["out"], r

        with ctx.autocast():
            track, _ = training_loss(denoiser, target, self.cfg.objective,
                                     generator=ctx.generator)
        parts = {"track_loss": track}
        loss = track
        post = self.cfg.post
        if post.mode == "imitation":
            eef = inputs["eef"]
            mask = inputs.get("eef_mask")
            if mask is None:
                mask = torch.ones(eef.shape[0], eef.shape[2], dtype=torch.bool,
                                  device=eef.device)
            act = action_loss(outputs["action"], eef[:, 1:], mask)
            parts["action_loss"] = act
            loss = post.track_loss_weight * track + post.action_loss_weight * act
        return loss, parts

    def checkpoint_info(self) -> dict[str, Any]:
        return {"model": to_dict(self.model_cfg)}

    def describe(self) -> str:
        return f"pointzero {self.model_cfg.size} {self.cfg.objective.kind}"
