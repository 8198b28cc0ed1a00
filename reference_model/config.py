"""Config dataclasses of the reference model and its training runs.

One :class:`TrainConfig` describes a whole run (model, objective, data,
optimizer, post-training) and is saved whole, as JSON, with every checkpoint;
the fields every run shares (data, optimizer, steps, ...) are
:class:`pz_train.config.RunConfig`'s, which it inherits.
Files and ``--set key=value`` overrides go through :mod:`pz_dataset.config`
(``load_config``, ``from_dict``, ``to_dict``), as the generators' configs do.
This module imports torch only lazily and none of ``pz_dataset``'s data code,
so that the model runs where only torch is installed (the GPU perf script).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Literal

from pz_dataset.config import (
    NonNegative,
    NonNegativeInt,
    Positive,
    PositiveInt,
    Probability,
    between,
)
from pz_dataset.loader import MAX_COND_TRACKS
from pz_train.config import DataConfig, OptimConfig, RunConfig

__all__ = ["SIZES", "DataConfig", "ModelConfig", "ObjectiveConfig",
           "OptimConfig", "PostTrainConfig", "TrainConfig", "resolve_model_config"]

#: size presets: width (token dimension), attention heads, DiT layers, Perceiver
#: layers and visual tokens. "small" and "base" are the paper's sizes.
SIZES: dict[str, dict[str, int]] = {
    "tiny": {"width": 64, "heads": 2, "depth": 2, "perceiver_layers": 1, "visual_tokens": 2},
    "small": {"width": 384, "heads": 6, "depth": 6, "perceiver_layers": 3, "visual_tokens": 4},
    "base": {"width": 768, "heads": 12, "depth": 12, "perceiver_layers": 3, "visual_tokens": 4},
}


@dataclass
class ModelConfig:
    """The PointZero network; fields left None take the ``size`` preset."""

    #: size preset: tiny (tests), small (384 dims, 6 heads, 6 layers) or base (768, 12, 12)
    size: Literal["tiny", "small", "base"] = "small"
    #: token dimension d (None: from size)
    width: PositiveInt | None = None
    #: attention heads (None: from size)
    heads: PositiveInt | None = None
    #: DiT layers, each self-attention + cross-attention + MLP (None: from size)
    depth: PositiveInt | None = None
    #: MLP hidden size as a multiple of the width
    mlp_ratio: Positive = 4.0
    #: frames T per sample, frame 0 included; the model predicts T - 1
    num_frames: int = 10
    #: conditioning slots N_a (trajectories or grippers)
    max_cond_tracks: int = MAX_COND_TRACKS
    #: conditioning tokens: partial point tracks (pre-training), end-effector poses at
    #: every frame (eef), the frame-0 end-effector pose only (eef0) or none
    conditioning: Literal["tracks", "eef", "eef0", "none"] = "tracks"
    #: image encoder: DINOv2 ViT (weights from a local file), a small CNN trained
    #: from scratch (offline default), or none (no visual tokens; post-training)
    visual: Literal["dinov2", "scratch", "none"] = "scratch"
    #: square image side the encoder sees [px]; a multiple of 14 for DINOv2
    image_size: int = 224
    #: visual tokens N_V from the Perceiver-IO (None: from size)
    visual_tokens: PositiveInt | None = None
    #: Perceiver-IO layers L (None: from size)
    perceiver_layers: PositiveInt | None = None
    #: DINOv2 architecture: vits14, vitb14, test (a 2-layer toy for tests) or auto
    #: (test for widths up to 64, vits14 up to 384, else vitb14)
    dinov2_variant: Literal["auto", "vits14", "vitb14", "test"] = "auto"
    #: DINOv2 register tokens (4 for the *_reg4 checkpoints)
    dinov2_registers: NonNegativeInt = 0
    #: local DINOv2 weights (.pth / .pt / .safetensors; timm or official hub layout);
    #: read when a run starts from scratch, never downloaded
    dinov2_weights: str | None = None
    #: keep the DINOv2 encoder frozen (the scratch CNN always trains)
    freeze_encoder: bool = True
    #: channels of the scratch CNN's last stage
    scratch_channels: PositiveInt = 128
    #: imitation-learning action head (learned queries -> end-effector trajectory)
    action_head: bool = False
    #: layers of the action head
    action_layers: PositiveInt = 2

    def validate(self) -> None:
        if self.num_frames < 2:
            raise ValueError(f"num_frames must be >= 2, got {self.num_frames}")
        if not 1 <= self.max_cond_tracks <= 16:
            raise ValueError(f"max_cond_tracks must lie in 1..16, got {self.max_cond_tracks}")
        if self.visual == "dinov2" and self.image_size % 14:
            raise ValueError(f"image_size must be a multiple of 14 for DINOv2, got "
                             f"{self.image_size}")
        if self.image_size < 16:
            raise ValueError(f"image_size must be >= 16, got {self.image_size}")
        r = resolve_model_config(self)
        if r.width % r.heads:
            raise ValueError(f"width {r.width} is not divisible by heads {r.heads}")


def resolve_model_config(cfg: ModelConfig) -> ModelConfig:
    """A copy with every None field filled from the size preset and ``auto`` resolved."""
    preset = SIZES[cfg.size]
    out = dataclasses.replace(cfg)
    for key in ("width", "heads", "depth", "perceiver_layers", "visual_tokens"):
        if getattr(out, key) is None:
            setattr(out, key, preset[key])
    if out.dinov2_variant == "auto":
        out.dinov2_variant = ("test" if out.width <= 64 else
                              "vits14" if out.width <= 384 else "vitb14")
    return out


@dataclass
class ObjectiveConfig:
    """Training objective, time sampling and the sampler."""

    #: reg (regression), fm (flow matching, v-prediction) or jit (x-prediction)
    kind: Literal["reg", "fm", "jit"] = "fm"
    #: std of the source noise in normalized coordinates (the paper: 0.2)
    noise_std: float = 0.2
    #: logit-normal training times t = sigmoid(mu + sigma z): JiT's P_mean
    t_mu: float = -0.8
    #: logit-normal sigma (JiT's P_std)
    t_sigma: float = 0.8
    #: probability of t = 0 during training (the paper: 0.2)
    p_t0: Probability = 0.2
    #: lower clip of 1 - t in JiT velocities (the paper: 0.05)
    clip: float = 0.05
    #: reg and jit: the trajectory output is r_i + head, so zero init predicts no motion
    x_offset: bool = True
    #: forward-Euler steps of the sampler (the paper: 4)
    sample_steps: PositiveInt = 4
    #: logit-normal quantile time grid of the sampler: mu (the paper: -3)
    sample_mu: float = -3.0
    #: sampler grid sigma (the paper: 1)
    sample_sigma: float = 1.0

    def validate(self) -> None:
        if self.noise_std <= 0 or self.t_sigma <= 0 or self.sample_sigma <= 0:
            raise ValueError("noise_std, t_sigma and sample_sigma must be > 0")
        if not 0.0 < self.clip <= 1.0:
            raise ValueError(f"clip must lie in (0, 1], got {self.clip}")


@dataclass
class PostTrainConfig:
    """Post-training recipes (the paper's section "Post-training recipes")."""

    #: none (pre-training), eef (end-effector-conditioned dynamics) or imitation
    #: (action head + point-track regression)
    mode: Literal["none", "eef", "imitation"] = "none"
    #: pre-trained checkpoint (folder, run folder or model.safetensors) whose compatible
    #: weights initialize the model; new modules keep their fresh initialization
    init_from: str | None = None
    #: LoRA rank (0: fine-tune all trainable parameters)
    lora_rank: NonNegativeInt = 0
    #: LoRA scale alpha (the update is scaled by alpha / rank)
    lora_alpha: Positive = 16.0
    #: dropout on the LoRA branch input
    lora_dropout: Annotated[float, between(0, 1, high_open=True)] = 0.0
    #: which Linear layers get adapters: attn (self-attention), cross, mlp, perceiver
    lora_targets: list[str] = field(default_factory=lambda: ["attn", "cross", "mlp"])
    #: with LoRA, also train modules that the pre-trained checkpoint lacks (e.g. the
    #: end-effector embedding, the action head)
    train_new_modules: bool = True
    #: imitation: freeze the pre-trained point stream; train the action head only
    freeze_point_stream: bool = False
    #: imitation: weight of the point-track regression loss (0: actions only)
    track_loss_weight: NonNegative = 1.0
    #: imitation: weight of the l2,1 action loss
    action_loss_weight: NonNegative = 1.0
    #: imitation: feed the frame-0 end-effector pose as proprioception tokens
    proprio: bool = True

    def validate(self) -> None:
        bad = set(self.lora_targets) - {"attn", "cross", "mlp", "perceiver"}
        if bad:
            raise ValueError(f"unknown lora_targets {sorted(bad)}; known: attn, cross, mlp, "
                             "perceiver")


@dataclass
class TrainConfig(RunConfig):
    """A whole training run of the PointZero reference model (``pz train``).

    The shared run fields (data, optim, steps, batch size, EMA, precision, ...)
    are :class:`pz_train.config.RunConfig`'s; this adds the network, the objective
    and the post-training recipe.
    """

    #: run folder: checkpoints/, tb/ (TensorBoard), train.log
    out_dir: str = "runs/pointzero"
    #: the network
    model: ModelConfig = field(default_factory=ModelConfig)
    #: objective and sampler
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    #: post-training recipe
    post: PostTrainConfig = field(default_factory=PostTrainConfig)

    def validate(self) -> None:
        super().validate()
        if self.post.mode == "imitation" and self.objective.kind != "reg":
            raise ValueError("post.mode=imitation trains point tracks by regression: set "
                             "objective.kind=reg")
