"""The config every training run shares: :class:`RunConfig` with its data and optimizer.

A task's config (PointZero's :class:`reference_model.config.TrainConfig`, each
baseline's) is a dataclass that inherits :class:`RunConfig` and adds its own
sections (``model``, ``objective``, ...). ``task`` names the task that trains it,
so one TOML file says which model it is; files and ``--set key=value`` overrides
go through :mod:`pz_dataset.config`, and the whole config is saved, as JSON,
with every checkpoint. Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from pz_dataset.config import (
    NON_NEGATIVE,
    Fraction,
    NonNegative,
    NonNegativeInt,
    PositiveInt,
    between,
    check_values,
)
from pz_dataset.frames import DEFAULT_FRAME, Frame
from pz_dataset.loader import AugmentConfig
from pz_dataset.observe.sensor import SensorConfig

__all__ = ["DEFAULT_TASK", "TASK_GROUP", "DataConfig", "OptimConfig", "RunConfig"]

#: the entry-point group of training tasks (:mod:`pz_train.task`)
TASK_GROUP = "pointzero.tasks"

#: the task of a config or checkpoint that names none: PointZero
DEFAULT_TASK = "pointzero"


@dataclass
class DataConfig:
    """Training data: a dataset folder read by :class:`pz_dataset.torch.PointTrackDataset`."""

    #: dataset folder or fsspec URL
    path: str = ""
    #: split to train on (train, val, test) or "all"
    split: str = "train"
    #: only these categories (None: all)
    category: list[str] | None = None
    #: only these subtypes (None: all)
    subtype: list[str] | None = None
    #: points per sample
    num_points: PositiveInt = 2048
    #: step between stored frames
    frame_stride: PositiveInt = 1
    #: coordinates the model sees: camera (frame-0 camera, as in the paper) or world (z up);
    #: saved with every checkpoint, whose entries and resumes then use the same frame
    frame: Frame = DEFAULT_FRAME
    #: category mix weights (None: the paper's, pz_dataset.loader.PAPER_MIX_WEIGHTS)
    mix_weights: Annotated[dict[str, float], NON_NEGATIVE] | None = None
    #: draws per epoch over all processes (None: the dataset's length)
    samples_per_epoch: PositiveInt | None = None
    #: augmentations (augment_enabled=false switches all of them off)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    #: apply the augmentations
    augment_enabled: bool = True
    #: show the model what a commodity RGB-D camera would give (noisy depth and RGB,
    #: lost depth; docs/loading.md "Sensor noise"); targets stay exact
    sensor_noise: bool = False
    #: the sensor's noise levels, used with sensor_noise
    sensor: SensorConfig = field(default_factory=SensorConfig)
    #: DataLoader worker processes per training process
    num_workers: NonNegativeInt = 4


@dataclass
class OptimConfig:
    """AdamW with linear warm-up and cosine decay."""

    #: peak learning rate (per run, not scaled by the number of GPUs)
    lr: NonNegative = 1e-4
    #: decoupled weight decay (not applied to biases, norms and embeddings)
    weight_decay: NonNegative = 0.05
    #: AdamW betas
    betas: Annotated[tuple[float, float], between(0, 1, high_open=True)] = (0.9, 0.95)
    #: linear warm-up steps
    warmup_steps: NonNegativeInt = 1000
    #: final learning rate as a fraction of lr at the end of the cosine
    min_lr_ratio: Fraction = 0.01
    #: clip the global gradient norm to this (0: off)
    grad_clip: NonNegative = 1.0


@dataclass
class RunConfig:
    """What every run of :class:`pz_train.Trainer` has; a task's config inherits it."""

    #: run folder: checkpoints/, tb/ (TensorBoard), train.log
    out_dir: str = "runs/run"
    #: the task (model) this run trains: pointzero or a baseline (pz_train.available_tasks)
    task: str = DEFAULT_TASK
    #: training data
    data: DataConfig = field(default_factory=DataConfig)
    #: optimizer and schedule
    optim: OptimConfig = field(default_factory=OptimConfig)
    #: optimizer steps
    steps: PositiveInt = 100_000
    #: samples per step and process (global batch = batch_size x processes)
    batch_size: PositiveInt = 32
    #: base seed of data order, augmentations, noise and initialization
    seed: NonNegativeInt = 0
    #: EMA decay of the weights (0: no EMA)
    ema_decay: Annotated[float, between(0, 1, high_open=True)] = 0.9999
    #: auto (bf16 autocast on GPUs that support it, else fp32), bf16 or fp32
    precision: Literal["auto", "bf16", "fp32"] = "auto"
    #: device: auto (cuda:LOCAL_RANK when available, else cpu), cpu, cuda
    device: str = "auto"
    #: log every this many steps
    log_every: PositiveInt = 50
    #: write a checkpoint every this many steps (and at the end)
    checkpoint_every: PositiveInt = 5000
    #: checkpoints to keep (oldest removed first; 0: keep all)
    keep_checkpoints: NonNegativeInt = 3
    #: resume from this checkpoint ("auto": the run folder's latest, if any)
    resume: str | None = "auto"
    #: write TensorBoard logs (skipped with a warning when tensorboard is missing)
    tensorboard: bool = True
    #: torch.compile the model
    compile: bool = False
    #: stop after this many seconds of training (0: no limit), with a checkpoint;
    #: the schedule stays the one of ``steps``, so a resumed run finishes it
    time_limit_s: NonNegative = 0.0

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad value: the rules of the fields' types
        (:func:`pz_dataset.config.check_values`: counts >= 1, noise levels >= 0,
        probabilities in [0, 1], ... in every section), then the task."""
        check_values(self)
        own = type(self).__dataclass_fields__["task"].default
        if self.task != own:
            raise ValueError(f"task is {self.task!r}, but {type(self).__name__} is the config of "
                             f"task {own!r}")
