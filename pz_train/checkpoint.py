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

A checkpoint may come from someone else, so reading one trusts nothing in it:
``config.json`` (at most :data:`MAX_CONFIG_BYTES`, not a link) is read by
:func:`benchmarks.jsonfile.read_json_file` (bounded nesting, 64-bit integers, no
NaN) and every key this package reads is type-checked (:func:`check_info`); the
optimizer's JSON metadata likewise; a safetensors file is parsed by safetensors,
which checks its header (length, offsets inside the file, shapes against the
bytes) before it maps any tensor. Each problem is a ``ValueError`` of one line
naming the file and the key.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from benchmarks.jsonfile import load_json_naming_key, read_json_file
from pz_dataset.errors import FormatError, UntrustedInputError
from pz_dataset.files import write_text_atomic
from pz_dataset.frames import LEGACY_FRAME, Frame, check_frame
from pz_dataset.untrusted import is_valid_id
from pz_train.config import DEFAULT_TASK

log = logging.getLogger(__name__)

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "DEFAULT_TASK", "MAX_CONFIG_BYTES",
           "Checkpoint", "CheckpointError", "check_info", "flatten_optimizer_state",
           "list_checkpoints", "load_checkpoint", "resolve_checkpoint", "save_checkpoint",
           "unflatten_optimizer_state"]

CHECKPOINT_FORMAT = "pointzero-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINTS_DIR = "checkpoints"
LATEST = "latest"
#: largest ``config.json`` read [bytes] (a run's holds a few kB)
MAX_CONFIG_BYTES = 16 << 20


class CheckpointError(FormatError, ValueError):
    """A checkpoint file that is unreadable or holds a value of the wrong type."""


def _save_tensors(tensors: dict[str, torch.Tensor], path: Path,
                  metadata: dict[str, str] | None = None) -> None:
    from safetensors.torch import save_file

    plain = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    save_file(plain, str(path), metadata=metadata)


def _load_tensors(path: Path) -> dict[str, torch.Tensor]:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(path), device="cpu")
    except (SafetensorError, OSError) as exc:  # a truncated file, a lying header
        raise CheckpointError(f"{path}: not a readable safetensors file ({exc})") from None


def _tensor_metadata(path: Path) -> dict[str, str]:
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as fh:
            return fh.metadata() or {}
    except (SafetensorError, OSError) as exc:
        raise CheckpointError(f"{path}: not a readable safetensors file ({exc})") from None


def _fail(where: str, key: str, expected: str, value: Any) -> None:
    shown = repr(value)
    shown = shown if len(shown) <= 40 else shown[:37] + "..."
    raise CheckpointError(f"{where}: {key} must be {expected}, not {shown}")


def _int(info: dict[str, Any], key: str, where: str, low: int) -> None:
    value = info[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        _fail(where, key, f"an integer >= {low}", value)


def check_info(info: Any, where: str) -> dict[str, Any]:
    """``info`` (a checkpoint's parsed ``config.json``) if every key this package reads
    has its type: ``format`` the toolkit's, ``version`` an integer no newer than
    :data:`CHECKPOINT_VERSION`, ``step`` an integer >= 0, ``task`` a string,
    ``config`` and its ``data`` objects with a string ``data.frame``, ``model``,
    ``metrics`` and ``init`` objects, ``init.new`` a list of strings,
    ``world_size`` an integer >= 1 (each but ``format`` and ``step`` optional).

    Raises:
        CheckpointError: the first problem, naming ``where`` and the key.
    """
    if not isinstance(info, dict):
        raise CheckpointError(f"{where}: not a checkpoint config (a JSON object is expected)")
    if info.get("format") != CHECKPOINT_FORMAT:
        shown = repr(info.get("format"))[:40]
        raise CheckpointError(f"{where}: not a PointZero-toolkit checkpoint (format {shown})")
    info.setdefault("version", 0)
    _int(info, "version", where, 0)
    if info["version"] > CHECKPOINT_VERSION:
        raise CheckpointError(f"{where}: checkpoint version {info['version']} is newer than "
                              f"this code ({CHECKPOINT_VERSION}); update pointzero-toolkit")
    if "step" not in info:
        raise CheckpointError(f"{where}: no 'step' key")
    _int(info, "step", where, 0)
    if "world_size" in info:
        _int(info, "world_size", where, 1)
    if "task" in info and not isinstance(info["task"], str):
        _fail(where, "task", "a string", info["task"])
    if "config" in info and not isinstance(info["config"], dict):
        _fail(where, "config", "an object", info["config"])
    for key in ("model", "metrics", "init"):
        if info.get(key) is not None and not isinstance(info[key], dict):
            _fail(where, key, "an object or null", info[key])
    data = info.get("config", {}).get("data")
    if "data" in info.get("config", {}) and not isinstance(data, dict):
        _fail(where, "config.data", "an object", data)
    if isinstance(data, dict) and "frame" in data and not isinstance(data["frame"], str):
        _fail(where, "config.data.frame", "a string", data["frame"])
    new = (info.get("init") or {}).get("new")
    if new is not None and not (isinstance(new, list) and all(isinstance(n, str) for n in new)):
        _fail(where, "init.new", "a list of parameter names", new)
    return info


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


def _param_index(text: str, where: str) -> int:
    if not text.isdigit() or len(text) > 9:
        raise CheckpointError(f"{where}: parameter index {text[:40]!r} is not an integer")
    return int(text)


def unflatten_optimizer_state(tensors: dict[str, torch.Tensor], meta: dict[str, str], *,
                              where: str = "optimizer state") -> dict[str, Any]:
    """The inverse of :func:`flatten_optimizer_state`.

    Raises:
        CheckpointError: a tensor name not ``state.<i>.<key>``, metadata that is not
            the JSON this module writes, or values of the wrong type (``where``
            names the file).
    """
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        parts = name.split(".", 2)
        if len(parts) != 3 or parts[0] != "state":
            raise CheckpointError(f"{where}: tensor {name[:60]!r} is not named "
                                  "state.<index>.<key>")
        state.setdefault(_param_index(parts[1], where), {})[parts[2]] = value
    if "param_groups" not in meta:
        raise CheckpointError(f"{where}: metadata has no 'param_groups'")
    try:
        scalars = load_json_naming_key(meta.get("scalars", "{}"), f"{where}: metadata scalars")
        groups = load_json_naming_key(meta["param_groups"], f"{where}: metadata param_groups")
    except UntrustedInputError as exc:
        raise CheckpointError(str(exc)) from None
    if not isinstance(scalars, dict) or not all(isinstance(v, dict) for v in scalars.values()):
        _fail(where, "metadata scalars", "an object of objects", scalars)
    for idx, values in scalars.items():
        state.setdefault(_param_index(idx, where), {}).update(values)
    if not isinstance(groups, list) or not all(isinstance(g, dict) for g in groups):
        _fail(where, "metadata param_groups", "a list of objects", groups)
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
    # JSON has no NaN: a diverged run's loss is written as null, so that it still loads
    (tmp / "config.json").write_text(json.dumps(_finite(full), indent=1, allow_nan=False))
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


def _finite(value: Any) -> Any:
    """``value`` with every NaN or infinite float (at any depth) replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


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
            cand = root / _latest_name(latest)
            if (cand / "config.json").is_file():
                return cand
    found = list_checkpoints(p.parent if p.name == CHECKPOINTS_DIR else p)
    if found:
        return found[-1]
    raise FileNotFoundError(f"no checkpoint at {path} (expected a checkpoint folder "
                            "with config.json and model.safetensors, or a run folder)")


def _latest_name(latest: Path) -> str:
    """The checkpoint folder a ``latest`` file names: a plain name, never a path."""
    try:
        with open(latest, "rb") as f:
            raw = f.read(257)
    except OSError as exc:
        raise CheckpointError(f"{latest}: cannot read ({exc.strerror})") from None
    name = raw.decode("utf-8", "replace").strip()
    if len(raw) > 256 or not is_valid_id(name):
        raise CheckpointError(f"{latest}: does not name a checkpoint folder of its own "
                              f"folder (step_<n>), but {name[:40]!r}")
    return name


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
        return unflatten_optimizer_state(_load_tensors(f), _tensor_metadata(f), where=str(f))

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
        CheckpointError: (a ValueError) not a PointZero-toolkit checkpoint, a newer
            version, a ``config.json`` that is not JSON or holds a key of the wrong
            type (:func:`check_info`), or a safetensors file that safetensors refuses;
            the message names the file (and the key).
    """
    d = resolve_checkpoint(path)
    where = str(d / "config.json")
    try:
        info = read_json_file(where, MAX_CONFIG_BYTES, "checkpoint config")
    except UntrustedInputError as exc:
        raise CheckpointError(str(exc)) from None
    check_info(info, where)
    ema_file = d / "ema.safetensors"
    return Checkpoint(d, info, _load_tensors(d / "model.safetensors"),
                      _load_tensors(ema_file) if ema_file.is_file() else None)
