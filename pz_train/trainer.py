"""Training: ``Trainer(config).fit()``, single process or ``torchrun`` with DDP.

The trainer of every task (:mod:`pz_train.task`): PointZero and the learned
baselines. The config's ``task`` names the task, which builds the model and the
dataset and computes the loss of a batch; everything else is here, the same for
all of them. One step: a batch of the loader (normalized, augmented,
category-mixed), the task's loss, AdamW with linear warm-up and cosine decay,
gradient clipping, optional EMA, bf16 autocast on GPUs. Rank 0 writes
checkpoints (:mod:`pz_train.checkpoint`), TensorBoard logs and ``train.log``.

Data order is a pure function of (seed, step): epoch e draws
``steps_per_epoch * batch_size * world_size`` episodes with the category mix
(``CategoryMixSampler`` seeded by (seed, e)), and rank k takes every
world_size-th draw from the k-th. A resumed run therefore sees the same batches,
and with its noise generator and optimizer restored, the same next-step loss.

Multi-GPU: ``torchrun --nproc_per_node 8 -m pz_train.cli --config ...`` (or
``pz train``, the same command); with WORLD_SIZE > 1 the process group starts from the
environment (NCCL on GPUs, gloo on CPUs).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import Sampler

from pz_dataset.config import to_dict
from pz_train.checkpoint import (
    Checkpoint,
    list_checkpoints,
    load_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)
from pz_train.config import RunConfig
from pz_train.task import StepContext, TrainTask, get_task

log = logging.getLogger(__name__)

__all__ = ["EMA", "DistEnv", "EpochSampler", "TrainResult", "Trainer", "build_optimizer",
           "build_scheduler", "count_parameters", "init_distributed", "lr_factor", "pick_device",
           "resume_path", "setup_precision", "wrap_model"]


def count_parameters(model: torch.nn.Module, *, trainable_only: bool = False) -> int:
    """Number of parameters (of those with ``requires_grad`` when ``trainable_only``)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)


def lr_factor(step: int, *, total: int, warmup: int, min_ratio: float) -> float:
    """Learning-rate multiplier after ``step`` optimizer steps: linear warm-up to 1,
    then a cosine down to ``min_ratio`` at ``total``."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    span = max(1, total - warmup)
    progress = min(1.0, (step - warmup) / span)
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


class EMA:
    """Exponential moving average of the trainable parameters (fp32 shadow copies).

    The decay ramps up as min(decay, (1 + step) / (10 + step)), so early
    checkpoints are not dominated by the initialization.
    """

    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = decay
        named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
        self.shadow = {n: p.detach().float().clone() for n, p in named}
        self._shadows = list(self.shadow.values())
        self._params = [p for _, p in named]

    @torch.no_grad()
    def update(self, step: int) -> None:
        """Move the averages towards the model's parameters (one fused call a step)."""
        d = min(self.decay, (1 + step) / (10 + step))
        torch._foreach_lerp_(self._shadows, [p.detach().float() for p in self._params], 1.0 - d)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return self.shadow

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        missing = set(self.shadow) - set(state)
        if missing:
            raise ValueError(f"EMA state lacks {len(missing)} tensors, e.g. {sorted(missing)[0]}")
        for n in self.shadow:
            self.shadow[n].copy_(state[n])


class EpochSampler(Sampler):
    """Category-mix draws of one epoch, sharded over processes; yields (index, epoch, draw).

    ``draw`` is the position in the whole epoch's draw sequence (all ranks), so
    every draw of every rank is a distinct sample, and a resumed epoch that skips
    its first draws gives the remaining ones exactly as the uninterrupted run.

    Args:
        dataset: a :class:`pz_dataset.torch.PointTrackDataset`.
        per_rank: draws per epoch for this process.
        weights: category mix (None: the paper's).
        seed, rank, world_size: as the names say.
    """

    def __init__(self, dataset, per_rank: int, *, weights: dict[str, float] | None, seed: int,
                 rank: int = 0, world_size: int = 1):
        from pz_dataset.torch import CategoryMixSampler

        self.mix = CategoryMixSampler(dataset, weights, num_samples=per_rank * world_size,
                                      seed=seed)
        self.per_rank, self.rank, self.world = per_rank, rank, world_size
        self.skip = 0

    def set_epoch(self, epoch: int, *, skip: int = 0) -> None:
        """Draw epoch ``epoch``, leaving out its first ``skip`` draws (a resumed epoch)."""
        self.mix.set_epoch(epoch)
        self.skip = skip

    def __len__(self) -> int:
        return self.per_rank - self.skip

    def __iter__(self) -> Iterator[tuple[int, int, int]]:
        draws = list(self.mix)[self.rank::self.world]
        yield from draws[self.skip:]


@dataclass
class TrainResult:
    """What :meth:`Trainer.fit` did: the final step, each step's loss, the last checkpoint."""

    step: int
    losses: list[float] = field(default_factory=list)
    checkpoint: Path | None = None
    #: True when ``cfg.time_limit_s`` ended the run before ``cfg.steps``
    stopped_early: bool = False
    #: seconds of the steps run here (from the first batch request to the last step)
    wall_s: float = 0.0
    #: of those, seconds spent waiting for the loader's next batch (a stalled device)
    data_wait_s: float = 0.0
    #: (step, seconds since the first batch request, data_wait_s so far) at every log
    #: point: the steady-state rate is the slope between two of them
    timeline: list[tuple[int, float, float]] = field(default_factory=list)
    #: this process's peak allocated GPU memory [GiB] (None on CPUs)
    peak_memory_gib: float | None = None

    @property
    def data_wait_fraction(self) -> float:
        """The share of the run's wall time spent waiting for data (0 when none ran)."""
        return self.data_wait_s / self.wall_s if self.wall_s > 0 else 0.0


@dataclass(frozen=True)
class DistEnv:
    """This process's place in a ``torchrun`` job (one process: rank 0 of 1)."""

    rank: int = 0
    local_rank: int = 0
    world: int = 1

    @classmethod
    def from_environ(cls) -> DistEnv:
        return cls(int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")),
                   int(os.environ.get("WORLD_SIZE", "1")))

    @property
    def distributed(self) -> bool:
        return self.world > 1


# ------------------------------------------------------------ build functions
# Each piece of a run is built by one small function of its inputs, so that a
# tool (a perf script, a test, a notebook) can build one piece without the rest;
# Trainer.__init__ only calls them in order.

def pick_device(want: str, local_rank: int = 0) -> torch.device:
    """The device of ``cfg.device`` ("auto": this rank's GPU when there is one)."""
    if want == "auto":
        want = "cuda" if torch.cuda.is_available() else "cpu"
    if want == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
        return dev
    return torch.device(want)


def init_distributed(env: DistEnv, device: torch.device) -> None:
    """Start the process group from the environment (NCCL on GPUs, gloo on CPUs)."""
    if env.distributed and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo",
                                init_method="env://")


def setup_precision(precision: str, device: torch.device) -> bool:
    """Whether to train under bf16 autocast; turns TF32 matmuls on for GPUs."""
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    elif precision == "bf16":
        log.warning("precision=bf16 needs a GPU; training in fp32 on %s", device)
    return device.type == "cuda" and (
        precision == "bf16" or (precision == "auto" and torch.cuda.is_bf16_supported()))


def _param_groups(model: torch.nn.Module, weight_decay: float,
                  no_decay_names: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """AdamW groups: decay on matrices, none on tensors of < 2 dims (biases, norms) and on
    the parameters whose names end with one of ``no_decay_names``."""
    decay, no_decay = [], []
    for n, p in model.named_parameters():
        if not p.requires_grad:
            continue
        (no_decay if p.ndim < 2 or n.endswith(no_decay_names) else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay},
            {"params": no_decay, "weight_decay": 0.0}]


def build_optimizer(model: torch.nn.Module, optim: Any, device: torch.device,
                    no_decay_names: tuple[str, ...] = ()) -> torch.optim.AdamW:
    """AdamW over the trainable parameters (fused kernels on GPUs)."""
    return torch.optim.AdamW(_param_groups(model, optim.weight_decay, no_decay_names),
                             lr=optim.lr, betas=tuple(optim.betas),
                             fused=device.type == "cuda")


def build_scheduler(optimizer: torch.optim.Optimizer, optim: Any, total_steps: int,
                    start_step: int = 0) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up and cosine decay (:func:`lr_factor`) of ``optim.lr``, positioned
    at ``start_step``: the learning rate of every group is set to the schedule's value
    there. The schedule is always the current config's, so a resumed run may extend
    ``steps`` or change ``lr``."""
    for g in optimizer.param_groups:  # LambdaLR scales each group's initial_lr
        g["initial_lr"] = optim.lr

    def factor(s: int) -> float:
        return lr_factor(s, total=total_steps, warmup=optim.warmup_steps,
                         min_ratio=optim.min_lr_ratio)

    # last_epoch = start_step - 1: the constructor takes one step, to start_step
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor, last_epoch=start_step - 1)


def wrap_model(model: torch.nn.Module, *, compile: bool, env: DistEnv,
               device: torch.device, find_unused_parameters: bool = False) -> torch.nn.Module:
    """The module the steps call: ``torch.compile`` when asked, then DDP with several
    processes (the unwrapped ``model`` keeps the weights that checkpoints save)."""
    net: torch.nn.Module = torch.compile(model) if compile else model
    if env.distributed:
        from torch.nn.parallel import DistributedDataParallel as DDP

        ids = [device.index] if device.type == "cuda" else None
        net = DDP(net, device_ids=ids, find_unused_parameters=find_unused_parameters)
    return net


def resume_path(resume: str | None, out_dir: Path) -> Path | None:
    """The checkpoint ``cfg.resume`` names: None/"" for none, "auto" for the newest
    in ``out_dir`` (None when it has none), else a run folder or checkpoint."""
    if resume is None or resume == "":
        return None
    if resume == "auto":
        return resolve_checkpoint(out_dir) if list_checkpoints(out_dir) else None
    return resolve_checkpoint(resume)


class Trainer:
    """Builds a task's model and data, the optimizer, and trains it.

    Args:
        cfg: the run's config (a task's :class:`RunConfig` subclass).
        task: the task; None builds the one named by ``cfg.task`` (entry points
            ``pointzero.tasks``).
        progress: show a tqdm bar (rank 0).
    """

    def __init__(self, cfg: RunConfig, *, task: TrainTask | None = None,
                 progress: bool = True):
        self.cfg = cfg
        self.task = task if task is not None else get_task(cfg.task)(cfg)
        self.env = DistEnv.from_environ()
        self.rank, self.local_rank, self.world = self.env.rank, self.env.local_rank, self.env.world
        self.distributed = self.env.distributed
        self.device = pick_device(cfg.device, self.local_rank)
        init_distributed(self.env, self.device)
        self.is_main = self.rank == 0
        self.progress = progress and self.is_main
        self.out_dir = Path(cfg.out_dir)
        self.use_bf16 = setup_precision(cfg.precision, self.device)

        torch.manual_seed(cfg.seed)
        self.model: torch.nn.Module = self.task.build_model()
        self.resume_from = resume_path(cfg.resume, self.out_dir)
        resumed = load_checkpoint(self.resume_from) if self.resume_from is not None else None
        if resumed is not None and resumed.task != self.task.name:
            raise ValueError(f"cannot resume task {self.task.name!r} from {resumed.path}, a "
                             f"checkpoint of task {resumed.task!r}")
        if resumed is not None:
            resumed.require_frame(cfg.data.frame, use="resuming (data.frame)")
        self.task.initialize(self.model, resumed, out_dir=self.out_dir, is_main=self.is_main)
        self.model.to(self.device)
        self.params_total = count_parameters(self.model)
        self.params_trainable = count_parameters(self.model, trainable_only=True)
        self.optimizer = build_optimizer(self.model, cfg.optim, self.device, self.task.no_decay)
        self.ema = EMA(self.model, cfg.ema_decay) if cfg.ema_decay > 0 else None
        self._trainable = [p for p in self.model.parameters() if p.requires_grad]
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed * 7919 + self.rank + 1)
        self.step = 0
        if resumed is not None:
            self._load_resume(resumed)
        self.scheduler = build_scheduler(self.optimizer, cfg.optim, cfg.steps, self.step)
        self.net = wrap_model(self.model, compile=cfg.compile, env=self.env, device=self.device,
                              find_unused_parameters=self.task.find_unused_parameters)
        self.dataset = None
        self.loader = None

    @property
    def init_report(self) -> dict[str, Any] | None:
        """What initialized the weights when not random (the task's report), or None."""
        return self.task.init_report

    def _load_resume(self, ckpt: Checkpoint) -> None:
        """Weights, optimizer moments, EMA, noise generators and the step of ``ckpt``
        (the scheduler is built afterwards at that step, from the current config)."""
        self.model.load_state_dict(ckpt.model_state, strict=True)
        opt = ckpt.optimizer_state()
        if opt is not None:
            fused = self.optimizer.param_groups[0].get("fused")
            for g in opt["param_groups"]:  # a GPU run may resume on a CPU and back
                g["fused"] = fused
            self.optimizer.load_state_dict(opt)
        if self.ema is not None and ckpt.ema_state is not None:
            self.ema.load_state_dict({k: v.to(self.device) for k, v in ckpt.ema_state.items()})
        rng = ckpt.rng_state()
        key = f"generator.{self.rank}"
        if key in rng:
            self.generator.set_state(rng[key])
        if "torch_cpu" in rng:
            torch.set_rng_state(rng["torch_cpu"])
        self.step = ckpt.step
        if int(ckpt.info.get("world_size", 1)) != self.world:
            log.warning("resuming a run of %s processes with %d: the data order changes",
                        ckpt.info.get("world_size"), self.world)
        log.info("resumed from %s at step %d", ckpt.path, self.step)

    def build_data(self) -> None:
        """The task's dataset, the sharded epoch sampler and the DataLoader."""
        from pz_dataset.torch import make_loader

        d = self.cfg.data
        self.dataset = self.task.dataset()
        per_epoch = d.samples_per_epoch or len(self.dataset)
        self.steps_per_epoch = max(1, per_epoch // (self.cfg.batch_size * self.world))
        self.sampler = EpochSampler(self.dataset, self.steps_per_epoch * self.cfg.batch_size,
                                    weights=d.mix_weights, seed=self.cfg.seed, rank=self.rank,
                                    world_size=self.world)
        self.loader = make_loader(self.dataset, self.cfg.batch_size, sampler=self.sampler,
                                  num_workers=d.num_workers, drop_last=True,
                                  pin_memory=self.device.type == "cuda",
                                  persistent_workers=d.num_workers > 0)

    # --------------------------------------------------------------- training
    def _autocast(self):
        if self.use_bf16:
            return torch.autocast(device_type="cuda", dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss of one batch (no backward) and its parts."""
        ctx = StepContext(self.device, self.generator, self._autocast, self.step)
        loss, parts = self.task.loss(self.net, batch, ctx)
        return loss, {k: float(v.detach()) for k, v in parts.items()}

    def train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One optimizer step; returns loss, lr, grad_norm (and the loss parts)."""
        self.net.train()
        loss, parts = self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.cfg.optim.grad_clip
        gnorm = torch.nn.utils.clip_grad_norm_(self._trainable, clip if clip > 0 else float("inf"))
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        if self.ema is not None:
            self.ema.update(self.step)
        return {"loss": float(loss.detach()), "lr": self.optimizer.param_groups[0]["lr"],
                "grad_norm": float(gnorm), **parts}

    def save(self, metrics: dict[str, float] | None = None) -> Path | None:
        """Write a checkpoint of the current step (rank 0); returns its folder."""
        if not self.is_main:
            return None
        rng = {"torch_cpu": torch.get_rng_state()}
        rng[f"generator.{self.rank}"] = self.generator.get_state()
        sched = {k: v for k, v in self.scheduler.state_dict().items() if k != "lr_lambdas"}
        info = {"task": self.task.name, "config": to_dict(self.cfg),
                **self.task.checkpoint_info(),
                "scheduler": sched, "metrics": metrics or {}, "world_size": self.world,
                "parameters": {"total": self.params_total, "trainable": self.params_trainable},
                "torch_version": torch.__version__, "time": time.time(),
                "init": self.task.init_report}
        return save_checkpoint(self.out_dir, self.step, model_state=self.model.state_dict(),
                               info=info,
                               ema_state=self.ema.state_dict() if self.ema else None,
                               optimizer_state=self.optimizer.state_dict(), rng_state=rng,
                               keep=self.cfg.keep_checkpoints)

    def _writer(self):
        if not (self.is_main and self.cfg.tensorboard):
            return None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            log.warning("tensorboard is not installed: no TensorBoard logs (pip install "
                        "tensorboard)")
            return None
        return SummaryWriter(log_dir=str(self.out_dir / "tb"), purge_step=self.step or None)

    def fit(self) -> TrainResult:
        """Train to ``cfg.steps``; returns the losses of the steps run here."""
        from tqdm import tqdm

        cfg = self.cfg
        if self.loader is None:
            self.build_data()
        handler = None
        loggers = [logging.getLogger(n) for n in ("pz_train", *self.task.loggers)]
        if self.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            handler = logging.FileHandler(self.out_dir / "train.log")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
            for lg in loggers:
                lg.addHandler(handler)
        if self.is_main:
            log.info("%s: %d parameters (%d trainable), %d processes, %s%s",
                     self.task.describe(), self.params_total, self.params_trainable,
                     self.world, self.device, ", bf16" if self.use_bf16 else "")
        writer = self._writer()
        result = TrainResult(self.step)
        bar = tqdm(total=cfg.steps, initial=self.step, disable=not self.progress, unit="step",
                   desc=f"train {self.task.describe()}")
        last_ckpt: Path | None = None
        t0, seen = time.perf_counter(), 0
        metrics: dict[str, float] = {}
        asked = t0  # when the next batch was asked for (epoch ends count as waiting)
        try:
            while self.step < cfg.steps and not result.stopped_early:
                epoch, offset = divmod(self.step, self.steps_per_epoch)
                self.sampler.set_epoch(epoch, skip=offset * cfg.batch_size)
                for batch in self.loader:
                    result.data_wait_s += time.perf_counter() - asked
                    metrics = self.train_step(batch)
                    result.losses.append(metrics["loss"])
                    seen += cfg.batch_size * self.world
                    bar.update(1)
                    bar.set_postfix(loss=f"{metrics['loss']:.4f}")
                    if self.step % cfg.log_every == 0 or self.step == cfg.steps:
                        elapsed = max(time.perf_counter() - t0, 1e-9)
                        result.timeline.append((self.step, elapsed, result.data_wait_s))
                        self._log({**metrics, "data_wait_frac": result.data_wait_s / elapsed},
                                  writer, seen / elapsed)
                    out_of_time = self.step < cfg.steps and self._out_of_time(t0)
                    if (self.step % cfg.checkpoint_every == 0 or self.step == cfg.steps
                            or out_of_time):
                        last_ckpt = self.save(metrics) or last_ckpt
                        if self.distributed:
                            dist.barrier()
                    if out_of_time:
                        result.stopped_early = True
                        if self.is_main:
                            log.warning("time limit of %.0f s reached at step %d of %d: "
                                        "stopped with a checkpoint", cfg.time_limit_s,
                                        self.step, cfg.steps)
                    if self.step >= cfg.steps or out_of_time:
                        break
                    asked = time.perf_counter()  # the wait for the next batch starts
        finally:
            bar.close()
            if writer is not None:
                writer.close()
            if handler is not None:
                for lg in loggers:
                    lg.removeHandler(handler)
                handler.close()
        result.step = self.step
        result.wall_s = time.perf_counter() - t0
        if self.device.type == "cuda":
            result.peak_memory_gib = torch.cuda.max_memory_allocated(self.device) / 2**30
        result.checkpoint = last_ckpt
        return result

    def _out_of_time(self, t0: float) -> bool:
        """Whether ``cfg.time_limit_s`` has passed since ``t0``; with several processes
        rank 0's clock decides, checked every ``log_every`` steps so all stop together."""
        limit = self.cfg.time_limit_s
        if limit <= 0:
            return False
        if not self.distributed:
            return time.perf_counter() - t0 >= limit
        if self.step % self.cfg.log_every:
            return False
        flag = torch.tensor([float(time.perf_counter() - t0 >= limit)], device=self.device)
        dist.broadcast(flag, src=0)
        return bool(flag.item())

    def _log(self, metrics: dict[str, float], writer, samples_per_s: float) -> None:
        values = dict(metrics)
        if self.distributed:
            keys = sorted(k for k in values if k.endswith("loss"))
            t = torch.tensor([values[k] for k in keys], device=self.device)
            dist.all_reduce(t)
            values.update({k: float(v) / self.world for k, v in zip(keys, t, strict=True)})
        if not self.is_main:
            return
        log.info("step %d  %s  %.1f samples/s", self.step,
                 "  ".join(f"{k} {v:.4g}" for k, v in sorted(values.items())), samples_per_s)
        if writer is not None:
            for k, v in values.items():
                writer.add_scalar(f"train/{k}", v, self.step)
            writer.add_scalar("train/samples_per_s", samples_per_s, self.step)

    def close(self) -> None:
        """Shut down the process group this trainer started."""
        if self.distributed and dist.is_initialized():
            dist.destroy_process_group()
