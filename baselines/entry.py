"""A trained baseline checkpoint as a benchmark entry (:class:`benchmarks.protocol.Model`).

``predict`` puts the scene (world metres) into the frame the checkpoint was
trained in (its config's ``data.frame``, :attr:`pz_train.checkpoint.Checkpoint.frame`:
the frame-0 camera's, as in the paper, or the world's), normalizes it as the
loader does (frame-0 centroid, 99th-percentile radius, no augmentation;
:class:`pz_dataset.loader.InputMap`), picks the particles by farthest-point
sampling, rolls the model out for T - 1 steps with the conditioning tracks,
gives every benchmark point the motion of its nearest particles
(:meth:`baselines.rollout.ParticleDynamics.densify`), and returns world meters:

- frame 0 is ``scene.points`` exactly;
- a benchmark point that is a conditioning point (its frame-0 position within
  :data:`COND_TOL_M` of a track's start; the Scene carries the tracks, not their
  indices) follows its track exactly;
- the prediction is deterministic (``deterministic = True``: the harness scores
  it once); every one of the S samples is the same.

Each baseline's factory (``make_entry`` in its module, registered under
``pointzero.models``) is ``make_baseline_entry(TheTask)``; it finds the
checkpoint as the PointZero entries do (:mod:`pz_train.entries`):
``PZ_CHECKPOINT_<NAME>``, or the entry's table in ``POINTZERO_ENTRY_CONFIG``
(``checkpoint``, ``device``, ``ema``, ``frame``: a frame other than the
checkpoint's is refused); ``PZ_DEVICE`` picks the device.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from baselines.particles import follow_conditioning
from baselines.rollout import predict_dense
from baselines.task import BaselineTask
from benchmarks.protocol import Scene
from pz_dataset.loader import CATEGORY_INDEX, MAX_COND_TRACKS, InputMap
from pz_train.entries import DEVICE_ENV, ENTRY_CONFIG_ENV, checkpoint_env, entry_config
from pz_train.task import model_from_checkpoint
from pz_train.trainer import count_parameters

__all__ = ["COND_TOL_M", "BaselineEntry", "make_baseline_entry"]

#: a benchmark point within this distance [m] of a track's start is that conditioning point
COND_TOL_M = 1e-6


class BaselineEntry:
    """A trained baseline as a benchmark model.

    Args:
        task: the baseline's task class.
        checkpoint: checkpoint folder, ``model.safetensors`` or run folder.
        device: torch device (default: cuda when available).
        ema: use the EMA weights when the checkpoint has them.
        frame: the frame the caller expects the model to work in ("camera" or
            "world"); None takes the checkpoint's.

    Raises:
        ValueError: the checkpoint is another task's, or was trained in another
            frame than ``frame``.
    """

    deterministic = True

    def __init__(self, task: type[BaselineTask], checkpoint: str | os.PathLike[str], *,
                 device: str | None = None, ema: bool = True, frame: str | None = None):
        dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model, self.cfg, ckpt = model_from_checkpoint(str(checkpoint), task=task,
                                                           device=dev, ema=ema)
        self.device = dev
        self.name = task.name
        #: the frame the model sees its inputs in (the checkpoint's)
        self.frame = (ckpt.frame if frame is None
                      else ckpt.require_frame(frame, use=f"the entry {self.name}"))
        #: the checkpoint's config.json (step, the training config, its last metrics)
        self.checkpoint_info: dict[str, Any] = ckpt.info
        m = self.cfg.model
        self.card: dict[str, Any] = {
            "name": self.name, "parameters": count_parameters(self.model),
            "training_data": self.cfg.data.path or "unknown", "code": task.code(),
            "frame": self.frame, "checkpoint": str(ckpt.path), "step": ckpt.step,
            "ema": bool(ema and ckpt.ema_state is not None),
            "particles": m.num_particles, "training_rollout_steps": self.cfg.rollout.train_steps,
            "sampler": "none (deterministic rollout of T - 1 steps)",
            "dense_output": self.model.dense_output_description(),
            "description": task.description,
        }

    def inputs(self, scene: Scene) -> tuple[dict[str, torch.Tensor], InputMap]:
        """The scene in normalized units of the model's frame as a batch of one, and the
        map that took it there from world metres."""
        T = scene.num_frames
        points = np.asarray(scene.points, np.float64)  # (N, 3) [m]
        cond = np.asarray(scene.cond_tracks, np.float64)  # (T, k, 3) [m]
        if cond.ndim != 3 or cond.shape[0] < T or cond.shape[1] < 1:
            raise ValueError(f"{self.name}: scene {scene.episode_id} has conditioning tracks "
                             f"of shape {cond.shape}; expected (T={T}, k >= 1, 3)")
        category = scene.meta.get("category")
        if category not in CATEGORY_INDEX:
            raise ValueError(f"{self.name}: scene {scene.episode_id} has category "
                             f"{category!r}; known: {sorted(CATEGORY_INDEX)}")
        k = min(cond.shape[1], MAX_COND_TRACKS)
        imap = InputMap.of_scene(points, scene.cam_to_world, self.frame,
                                 where=f"{self.name}: scene {scene.episode_id}")

        def tensor(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a, np.float32))[None].to(self.device)

        inputs = {"points": tensor(imap.normalize(points)),
                  "cond_tracks": tensor(imap.normalize(cond[:T, :k])),
                  "cond_mask": torch.ones(1, k, dtype=torch.bool, device=self.device),
                  "category": torch.tensor([CATEGORY_INDEX[category]], device=self.device)}
        return inputs, imap

    @torch.no_grad()
    def predict(self, scene: Scene, num_samples: int, rng: np.random.Generator) -> np.ndarray:
        """S equal samples (S, T, N, 3) [m] of every point's track; frame 0 = ``scene.points``."""
        inputs, imap = self.inputs(scene)
        T = scene.num_frames
        dense = predict_dense(self.model, inputs["points"], inputs["cond_tracks"],
                              inputs["cond_mask"], inputs["category"], T)  # (1, T, N, 3)
        world = imap.denormalize(dense[0].double().cpu().numpy())  # (T, N, 3) [m]
        points = np.asarray(scene.points, np.float64)
        world[0] = points
        cond = np.asarray(scene.cond_tracks, np.float64)[:T, :MAX_COND_TRACKS]
        world = follow_conditioning(torch.from_numpy(points)[None], torch.from_numpy(world)[None],
                                    torch.from_numpy(cond)[None], tol=COND_TOL_M)[0].numpy()
        out = world.astype(np.float32)
        return np.broadcast_to(out[None], (num_samples, *out.shape)).copy()


def make_baseline_entry(task: type[BaselineTask]) -> BaselineEntry:
    """The entry of ``task`` with the checkpoint and options the environment names.

    Raises:
        RuntimeError: no checkpoint given (the message names the variables).
    """
    name = task.name
    opts = entry_config(name)
    env = checkpoint_env(name)
    ckpt = os.environ.get(env) or opts.get("checkpoint")
    if not ckpt:
        raise RuntimeError(f"{name}: no checkpoint given; set {env} to a checkpoint or run "
                           f"folder, or {ENTRY_CONFIG_ENV} to a JSON/TOML file with a [{name}] "
                           "table holding checkpoint = \"...\"")
    return BaselineEntry(task, ckpt, device=os.environ.get(DEVICE_ENV) or opts.get("device"),
                         ema=bool(opts.get("ema", True)), frame=opts.get("frame"))
