"""Checkpoints as plain data: safetensors for tensors, JSON for everything else.

Every task that :class:`pz_train.Trainer` trains (PointZero, the learned baselines)
writes this format; ``config.json`` names the task (``"task"``; absent in
checkpoints written before tasks existed, which are PointZero's).

A run folder holds::

    <out_dir>/
        checkpoints/
            latest                    name of the newest checkpoint folder (text)
            step_00005000/
                config.json           format, step, task, the whole run config, the
                                      task's own facts (PointZero: the resolved model
                                      config), scheduler state, last metrics
                model.safetensors     model state dict
                ema.safetensors       EMA of the trainable parameters (optional)
                optimizer.safetensors AdamW moments; hyper-parameters in its metadata
                rng.safetensors       torch CPU / CUDA / noise-generator states
        tb/                           TensorBoard events
        train.log

Every checkpoint folder is written under a temporary name and renamed into
place, and ``latest`` is replaced atomically, so a crash never leaves a half
checkpoint that ``resume`` would pick. Nothing is pickled: tensors load with
``safetensors.torch.load_file``.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pz_dataset.files import write_text_atomic
from pz_dataset.frames import LEGACY_FRAME, Frame, check_frame
from pz_train.config import DEFAULT_TASK

log = logging.getLogger(__name__)

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "DEFAULT_TASK", "Checkpoint",
           "flatten_optimizer_state", "list_checkpoints", "load_checkpoint", "resolve_checkpoint",
           "save_checkpoint", "unflatten_optimizer_state"]

CHECKPOINT_FORMAT = "pointzero-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINTS_DIR = "checkpoints"
LATEST = "latest"


def _save_tensors(tensors: dict[str, torch.Tensor], path: Path,
                  metadata: dict[str, str] | None = None) -> None:
    from safetensors.torch import save_file

    plain = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    save_file(plain, str(path), metadata=metadata)


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(path), device="cpu")


def flatten_optimizer_state(sd: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """An optimizer state dict as (tensors named ``state.<i>.<key>``, string metadata)."""
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, state in sd["state"].items():
        for key, value in state.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{idx}.{key}"] = value
            else:
                scalars.setdefault(str(idx), {})[key] = value
    meta = {"param_groups": json.dumps(sd["param_groups"]), "scalars": json.dumps(scalars)}
    return tensors, meta


def unflatten_optimizer_state(tensors: dict[str, torch.Tensor],
                              meta: dict[str, str]) -> dict[str, Any]:
    """The inverse of :func:`flatten_optimizer_state`."""
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        _, idx, key = name.split(".", 2)
        state.setdefault(int(idx), {})[key] = value
    for idx, values in json.loads(meta.get("scalars", "{}")).items():
        state.setdefault(int(idx), {}).update(values)
    groups = json.loads(meta["param_groups"])
    for g in groups:  # JSON turns tuples into lists; AdamW wants betas as a tuple
        if isinstance(g.get("betas"), list):
            g["betas"] = tuple(g["betas"])
    return {"state": state, "param_groups": groups}


def save_checkpoint(run_dir: str | Path, step: int, *, model_state: dict[str, torch.Tensor],
                    info: dict[str, Any], ema_state: dict[str, torch.Tensor] | None = None,
                    optimizer_state: dict[str, Any] | None = None,
                    rng_state: dict[str, torch.Tensor] | None = None, keep: int = 0) -> Path:
    """Write checkpoint ``step`` of a run atomically; returns its folder.

    ``info`` is JSON-ready (the config and whatever else); ``format``, ``version``
    and ``step`` are added. ``keep`` > 0 removes all but the newest ``keep``.
    """
    root = Path(run_dir) / CHECKPOINTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:08d}"
    tmp = root / f".{name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    meta = {"format": CHECKPOINT_FORMAT, "version": str(CHECKPOINT_VERSION)}
    _save_tensors(model_state, tmp / "model.safetensors", meta)
    if ema_state is not None:
        _save_tensors(ema_state, tmp / "ema.safetensors", meta)
    if optimizer_state is not None:
        tensors, ometa = flatten_optimizer_state(optimizer_state)
        _save_tensors(tensors, tmp / "optimizer.safetensors", {**meta, **ometa})
    if rng_state:
        _save_tensors(rng_state, tmp / "rng.safetensors", meta)
    full = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "step": int(step),
            **info}
    (tmp / "config.json").write_text(json.dumps(full, indent=1))
    final = root / name
    if final.exists():  # the same step written again (a resumed run's last step)
        old = root / f".{name}.old-{os.getpid()}"
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old)
    else:
        os.replace(tmp, final)
    write_text_atomic(root / LATEST, name + "\n")
    if keep > 0:
        for old in list_checkpoints(run_dir)[:-keep]:
            shutil.rmtree(old, ignore_errors=True)
    log.info("checkpoint %s", final)
    return final


def list_checkpoints(run_dir: str | Path) -> list[Path]:
    """The complete checkpoint folders of a run, oldest first."""
    root = Path(run_dir) / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir()
                  if p.is_dir() and p.name.startswith("step_") and (p / "config.json").is_file())


def resolve_checkpoint(path: str | Path) -> Path:
    """The checkpoint folder meant by ``path``: a checkpoint folder, a ``model.safetensors``
    in one, a run folder or its ``checkpoints/`` folder (their latest checkpoint).

    Raises:
        FileNotFoundError: nothing there, or a run without checkpoints.
    """
    p = Path(path)
    if p.is_file() and p.suffix == ".safetensors":
        p = p.parent
    if (p / "config.json").is_file() and (p / "model.safetensors").is_file():
        return p
    for root in (p / CHECKPOINTS_DIR, p):
        latest = root / LATEST
        if latest.is_file():
            cand = root / latest.read_text().strip()
            if (cand / "config.json").is_file():
                return cand
    found = list_checkpoints(p.parent if p.name == CHECKPOINTS_DIR else p)
    if found:
        return found[-1]
    raise FileNotFoundError(f"no checkpoint at {path} (expected a checkpoint folder "
                            "with config.json and model.safetensors, or a run folder)")


@dataclass
class Checkpoint:
    """A checkpoint read from disk (tensors on the CPU).

    Attributes:
        path: the checkpoint folder.
        info: its config.json (``step``, ``config``, ``model``, ...).
        model_state: the model state dict.
        ema_state: EMA tensors of the trainable parameters, or None.
    """

    path: Path
    info: dict[str, Any]
    model_state: dict[str, torch.Tensor]
    ema_state: dict[str, torch.Tensor] | None

    @property
    def step(self) -> int:
        return int(self.info["step"])

    @property
    def task(self) -> str:
        """The task that wrote the checkpoint (``pointzero`` when it names none)."""
        return str(self.info.get("task", DEFAULT_TASK))

    @property
    def frame(self) -> Frame:
        """The frame its model was trained in: the run config's ``data.frame``.

        A config without that key predates the option, when the loader had the
        world frame only: such a checkpoint is a world-frame one.

        Raises:
            ValueError: ``data.frame`` names no frame.
        """
        data = self.info.get("config", {}).get("data", {})
        return check_frame(data.get("frame", LEGACY_FRAME), f"{self.path}: config data.frame")

    def require_frame(self, frame: str, *, use: str) -> Frame:
        """The checkpoint's frame, when ``frame`` is it.

        Args:
            frame: the frame asked for.
            use: what the checkpoint is for, for the message ("the entry
                pointzero-fm", "resuming", ...).

        Raises:
            ValueError: ``frame`` is another frame (or none): a model sees its
                inputs in the frame it was trained in, nowhere else.
        """
        check_frame(frame, f"{use}: frame")
        if frame != self.frame:
            raise ValueError(f"{use}: {self.path} was trained in the {self.frame!r} frame "
                             f"(its config's data.frame), but the {frame!r} frame was asked "
                             f"for; a checkpoint must be used in the frame it was trained in: "
                             f"ask for frame = {self.frame!r}, or use a checkpoint trained with "
                             f"data.frame = {frame!r}")
        return self.frame

    def optimizer_state(self) -> dict[str, Any] | None:
        """The optimizer state dict, or None when the checkpoint has none."""
        f = self.path / "optimizer.safetensors"
        if not f.is_file():
            return None
        from safetensors import safe_open

        with safe_open(str(f), framework="pt") as fh:
            meta = fh.metadata() or {}
        return unflatten_optimizer_state(_load_tensors(f), meta)

    def rng_state(self) -> dict[str, torch.Tensor]:
        f = self.path / "rng.safetensors"
        return _load_tensors(f) if f.is_file() else {}

    def weights(self, *, ema: bool = True) -> dict[str, torch.Tensor]:
        """The model state dict, with the EMA tensors swapped in when ``ema`` and present."""
        if not ema or self.ema_state is None:
            return self.model_state
        return {**self.model_state, **self.ema_state}


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint (see :func:`resolve_checkpoint` for what ``path`` may be).

    Raises:
        FileNotFoundError: no checkpoint there.
        ValueError: not a PointZero-toolkit checkpoint, or a newer version.
    """
    d = resolve_checkpoint(path)
    info = json.loads((d / "config.json").read_text())
    if info.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{d}: not a PointZero-toolkit checkpoint (format {info.get('format')!r})")
    if int(info.get("version", 0)) > CHECKPOINT_VERSION:
        raise ValueError(f"{d}: checkpoint version {info['version']} is newer than this code "
                         f"({CHECKPOINT_VERSION}); update pointzero-toolkit")
    ema_file = d / "ema.safetensors"
    return Checkpoint(d, info, _load_tensors(d / "model.safetensors"),
                      _load_tensors(ema_file) if ema_file.is_file() else None)
