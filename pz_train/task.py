"""Tasks: what :class:`pz_train.trainer.Trainer` needs to know about one kind of model.

A task is a :class:`TrainTask` subclass: its name (the config's ``task`` key), its
config dataclass (a :class:`pz_train.config.RunConfig` subclass), and how to build
the model, the training dataset and the loss of a batch. The trainer owns the
rest (optimizer, schedule, EMA, bf16, DDP, checkpoints, resume, logs, time
limit), the same for every task.

Tasks are found by name through the entry-point group ``pointzero.tasks`` (a
package registers its task class in its ``pyproject.toml``), so that this
package never imports the model packages that build on it::

    [project.entry-points."pointzero.tasks"]
    pointzero = "reference_model.train:PointZeroTask"
    particleformer = "baselines.particleformer:ParticleFormerTask"
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import nn

from pz_dataset.config import ConfigError, did_you_mean, from_dict, load_config_data
from pz_train.checkpoint import Checkpoint, load_checkpoint
from pz_train.config import DEFAULT_TASK, TASK_GROUP, RunConfig

__all__ = ["TASK_GROUP", "StepContext", "TrainTask", "available_tasks", "batch_to", "get_task",
           "load_run_config", "model_from_checkpoint", "point_track_dataset"]



@dataclass
class StepContext:
    """What a task's :meth:`TrainTask.loss` may use besides the network and the batch.

    Attributes:
        device: the training device.
        generator: the run's seeded generator on that device (restored on resume):
            every random draw of a loss (noise, times, particle subsets) comes from it.
        autocast: a context manager factory, bf16 autocast on GPUs when the run uses
            it, else a no-op; wrap the forward pass in it.
        step: optimizer steps done before this one.
    """

    device: torch.device
    generator: torch.Generator
    autocast: Callable[[], AbstractContextManager]
    step: int = 0

    @classmethod
    def plain(cls, device: torch.device | str = "cpu", seed: int = 0) -> StepContext:
        """A context outside the trainer (tests, scripts): fp32, a generator seeded ``seed``."""
        dev = torch.device(device)
        return cls(dev, torch.Generator(device=dev).manual_seed(seed), contextlib.nullcontext)


class TrainTask(ABC):
    """One kind of model for :class:`pz_train.trainer.Trainer`; subclass and register it.

    Class attributes:
        name: the registry name, the value of the config's ``task`` key.
        config_cls: the run config dataclass (inherits :class:`RunConfig`).
        loggers: names of the loggers whose records also go to the run's train.log.
        no_decay: parameter-name endings kept out of weight decay, besides every
            tensor of fewer than 2 dimensions (biases, norms).
        find_unused_parameters: DDP's flag (True when some parameters get no gradient).

    Args:
        cfg: the run's config, an instance of ``config_cls``.
    """

    name: ClassVar[str]
    config_cls: ClassVar[type[RunConfig]]
    loggers: ClassVar[tuple[str, ...]] = ()
    no_decay: ClassVar[tuple[str, ...]] = ()

    def __init__(self, cfg: RunConfig):
        if not isinstance(cfg, self.config_cls):
            raise TypeError(f"task {self.name!r} trains a {self.config_cls.__name__}, got a "
                            f"{type(cfg).__name__}")
        self.cfg = cfg
        #: what initialized the weights when not random (saved as the checkpoint's "init")
        self.init_report: dict[str, Any] | None = None

    @property
    def find_unused_parameters(self) -> bool:
        return False

    @abstractmethod
    def build_model(self) -> nn.Module:
        """A freshly initialized model of ``self.cfg`` (the trainer seeds torch first)."""

    def initialize(self, model: nn.Module, resumed: Checkpoint | None, *, out_dir: Path,
                   is_main: bool) -> None:
        """Before training: load pre-trained weights, choose the trainable parameters.

        ``resumed`` is the checkpoint the run resumes from (its weights are loaded
        afterwards by the trainer), or None for a fresh run. Default: nothing (random
        initialization, every parameter trainable)."""
        return None

    @abstractmethod
    def dataset(self) -> torch.utils.data.Dataset:
        """The training dataset: batches of keys (index, epoch, draw), and ``entries``
        (the manifest entries the category mix draws from); usually
        :func:`point_track_dataset`."""

    @abstractmethod
    def loss(self, net: nn.Module, batch: dict[str, torch.Tensor],
             ctx: StepContext) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The loss of one batch (no backward) and its named parts.

        ``net`` is the model as trained (compiled, DDP-wrapped): call it once per
        step, forward only (DDP reduces the gradients of one forward call).
        ``batch`` is the loader's, on the CPU; move what you use with
        :func:`batch_to`."""

    def checkpoint_info(self) -> dict[str, Any]:
        """Task facts saved in every checkpoint's config.json beside the whole config."""
        return {}

    def describe(self) -> str:
        """One line for the log and the progress bar."""
        return self.name


def batch_to(batch: dict[str, torch.Tensor], keys: Iterable[str],
             device: torch.device) -> dict[str, torch.Tensor]:
    """The ``keys`` of ``batch`` present in it, on ``device`` (non-blocking)."""
    return {k: batch[k].to(device, non_blocking=True) for k in keys if k in batch}


def point_track_dataset(cfg: RunConfig, *, num_frames: int, image_size: int | None,
                        dataset_cls: type | None = None, **kwargs: Any):
    """The training :class:`pz_dataset.torch.PointTrackDataset` of ``cfg.data``.

    Args:
        cfg: the run config (``data`` and ``seed`` are read).
        num_frames: frames per sample.
        image_size: square image side, or None for samples without an image.
        dataset_cls: a PointTrackDataset subclass to build instead.
        **kwargs: more arguments of the dataset class.

    Raises:
        ValueError: no ``data.path``, or no episode in the split.
    """
    from pz_dataset.torch import PointTrackDataset

    d = cfg.data
    if not d.path:
        raise ValueError("data.path is empty: set it in the config or pass --data")
    ds = (dataset_cls or PointTrackDataset)(
        d.path, num_points=d.num_points, num_frames=num_frames, frame_stride=d.frame_stride,
        image_size=image_size, augment=d.augment if d.augment_enabled else None,
        frame=d.frame, sensor=d.sensor if d.sensor_noise else None, seed=cfg.seed,
        category=d.category, subtype=d.subtype,
        split=None if d.split == "all" else d.split, **kwargs)
    if len(ds) == 0:
        from pz_dataset import open_dataset
        from pz_dataset.summary import empty_selection_message

        what = ", ".join(f"{k} {v!r}" for k, v in (("split", d.split), ("category", d.category),
                                                   ("subtype", d.subtype)) if v)
        raise ValueError(empty_selection_message(
            d.path, what or "the dataset", open_dataset(d.path).entries,
            fix="set data.split (train, val, test or all), data.category or data.subtype "
            "to what the dataset has"))
    return ds


def available_tasks() -> list[str]:
    """Names of the installed tasks (entry points ``pointzero.tasks``)."""
    return sorted({ep.name for ep in entry_points(group=TASK_GROUP)})


def get_task(name: str) -> type[TrainTask]:
    """The task class registered as ``name``.

    Raises:
        KeyError: no such task (the message lists the installed ones).
        TypeError: the entry point is not a TrainTask subclass.
    """
    for ep in entry_points(group=TASK_GROUP):
        if ep.name == name:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, TrainTask)):
                raise TypeError(f"entry point {ep.value} ({TASK_GROUP}) is not a TrainTask "
                                "subclass; see pz_train.task")
            return cls
    tasks = available_tasks()
    known = ", ".join(tasks) or "none (is the package installed?)"
    raise KeyError(f"unknown task {name!r}{did_you_mean(name, tasks)}; installed tasks: {known}")


def load_run_config(*, file: str | Path | None = None,
                    overrides: list[str] | None = None) -> RunConfig:
    """A run config from a file and ``key=value`` overrides; its ``task`` key (default
    ``pointzero``) picks the config class.

    Raises:
        ConfigError: unknown task or key, wrong type, unreadable file.
    """
    data = load_config_data(file=file, overrides=overrides)
    name = data.get("task", DEFAULT_TASK)
    if not isinstance(name, str):
        raise ConfigError(f"task: expected a string, got {name!r}")
    try:
        task = get_task(name)
    except KeyError as exc:
        raise ConfigError(f"task: {exc.args[0]}") from exc
    return from_dict(task.config_cls, data)


def model_from_checkpoint(path_or_ckpt: str | Path | Checkpoint, *,
                          task: type[TrainTask] | None = None,
                          device: torch.device | str = "cpu", ema: bool = True
                          ) -> tuple[nn.Module, RunConfig, Checkpoint]:
    """The model (eval mode, weights loaded strictly), run config and checkpoint of a run.

    Args:
        path_or_ckpt: a checkpoint, or a path :func:`load_checkpoint` accepts.
        task: the task expected; None takes the checkpoint's.
        device: where the model goes.
        ema: the EMA weights when the checkpoint has them.

    Raises:
        ValueError: the checkpoint was written by another task than ``task``.
    """
    ckpt = (path_or_ckpt if isinstance(path_or_ckpt, Checkpoint)
            else load_checkpoint(path_or_ckpt))
    if task is None:
        task = get_task(ckpt.task)
    elif ckpt.task != task.name:
        raise ValueError(f"{ckpt.path} is a checkpoint of task {ckpt.task!r}, not "
                         f"{task.name!r}")
    cfg = from_dict(task.config_cls, ckpt.info["config"])
    model = task(cfg).build_model()
    model.load_state_dict(ckpt.weights(ema=ema), strict=True)
    model.to(device).eval()
    return model, cfg, ckpt
