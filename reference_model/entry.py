"""Benchmark entries ``pointzero-reg``, ``pointzero-fm``, ``pointzero-jit``.

Each factory takes no argument (the ``pointzero.models`` entry-point contract of
:mod:`benchmarks.protocol`) and finds its checkpoint, in this order:

1. ``PZ_CHECKPOINT_REG`` / ``PZ_CHECKPOINT_FM`` / ``PZ_CHECKPOINT_JIT``;
2. ``POINTZERO_CHECKPOINT`` (any objective; the entry checks it matches);
3. ``POINTZERO_ENTRY_CONFIG``: a JSON or TOML file whose table named after the
   entry (or whose top level) holds ``checkpoint`` and optionally ``device``,
   ``ema``, ``batch_samples``, ``precision``, ``frame``;
4. ``pointzero-reg`` only: the checkpoint packaged with the toolkit
   (:data:`PACKAGED`, written by ``python -m tools.package_checkpoint``; its
   ``card.json`` names the data and budget it came from), so that ``pz bench run
   DATA --model pointzero-reg`` works on a fresh install.

A checkpoint folder's ``card.json``, where there is one, is the ``card`` key of the
entry's card (and so of every results JSON).

``PZ_DEVICE`` picks the device (default: cuda when available). A checkpoint
path may be a checkpoint folder, its ``model.safetensors`` or a run folder.

``predict`` puts the scene (world metres) into the frame the checkpoint was
trained in (its config's ``data.frame``: the frame-0 camera's, as in the paper,
or the world's; :attr:`pz_train.checkpoint.Checkpoint.frame`), normalizes it as
the loader does (frame-0 centroid, 99th-percentile radius;
:class:`pz_dataset.loader.InputMap`), runs the model, and maps the prediction
back to world metres; frame 0 of every sample is the observed points. A
``frame`` option other than the checkpoint's is refused. Sample k of a scene
starts from noise drawn by ``default_rng([base, k])``, with ``base`` drawn once
from the harness's generator, so it is the same whatever S is.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.protocol import Scene
from pz_dataset.loader import MAX_COND_TRACKS, InputMap
from pz_train.entries import ENTRY_CONFIG_ENV, entry_config
from pz_train.trainer import count_parameters
from reference_model.build import model_from_checkpoint
from reference_model.objectives import sample, trajectory_from_output

log = logging.getLogger(__name__)

__all__ = ["ENTRY_CONFIG_ENV", "GENERIC_ENV", "PACKAGED", "PointZeroEntry", "make_fm",
           "make_jit", "make_reg"]

GENERIC_ENV = "POINTZERO_CHECKPOINT"
#: the regression checkpoint that ships with the toolkit (package data)
PACKAGED = Path(__file__).resolve().parent / "checkpoints" / "pointzero-reg"
#: largest card.json read [bytes]
MAX_CARD_BYTES = 1 << 20
_ENV = {"reg": "PZ_CHECKPOINT_REG", "fm": "PZ_CHECKPOINT_FM", "jit": "PZ_CHECKPOINT_JIT"}


class PointZeroEntry:
    """A trained PointZero checkpoint as a benchmark model (:class:`benchmarks.protocol.Model`).

    Args:
        checkpoint: checkpoint folder, ``model.safetensors`` or run folder.
        objective: the expected objective (reg, fm, jit); None accepts any.
        device: torch device (default: cuda when available).
        ema: use the EMA weights when the checkpoint has them.
        batch_samples: samples per forward pass (memory bound; default all S).
        precision: auto (bf16 autocast on GPUs), bf16 or fp32.
        frame: the frame the caller expects the model to work in ("camera" or
            "world"); None takes the checkpoint's.

    Raises:
        ValueError: another objective, a post-training checkpoint, or a ``frame``
            that is not the checkpoint's.
    """

    def __init__(self, checkpoint: str | os.PathLike[str], *, objective: str | None = None,
                 device: str | None = None, ema: bool = True, batch_samples: int | None = None,
                 precision: str = "auto", frame: str | None = None):
        dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model, self.objective, ckpt = model_from_checkpoint(str(checkpoint), device=dev,
                                                                 ema=ema)
        kind = self.objective.kind
        if objective is not None and kind != objective:
            raise ValueError(f"{ckpt.path} was trained with objective {kind!r}, not "
                             f"{objective!r}; use the entry pointzero-{kind}")
        cfg = self.model.cfg
        if cfg.conditioning != "tracks" or cfg.action_head:
            raise ValueError(f"{ckpt.path} is a post-training checkpoint (conditioning "
                             f"{cfg.conditioning!r}); benchmark entries need a track-"
                             "conditioned one")
        self.device = dev
        self.batch_samples = batch_samples
        self.use_bf16 = dev.type == "cuda" and (
            precision == "bf16" or (precision == "auto" and torch.cuda.is_bf16_supported()))
        self.name = f"pointzero-{kind}"
        self.deterministic = kind == "reg"
        #: the frame the model sees its inputs in (the checkpoint's)
        self.frame = (ckpt.frame if frame is None
                      else ckpt.require_frame(frame, use=f"the entry {self.name}"))
        #: the checkpoint's config.json (step, the training config, its last metrics)
        self.checkpoint_info: dict[str, Any] = ckpt.info
        train = ckpt.info.get("config", {})
        self.card: dict[str, Any] = {
            "name": self.name, "parameters": count_parameters(self.model),
            "training_data": train.get("data", {}).get("path", "unknown"),
            "code": "reference_model/", "objective": kind, "size": cfg.size,
            "visual": cfg.visual, "frame": self.frame, "checkpoint": str(ckpt.path),
            "step": ckpt.step,
            "ema": bool(ema and ckpt.ema_state is not None),
            "sampler": ("none (deterministic)" if kind == "reg" else
                        f"{self.objective.sample_steps} Euler steps, logit-normal quantile "
                        f"grid mu={self.objective.sample_mu}, sigma={self.objective.sample_sigma}"),
            "description": "PointZero reference model (3D point track completion)",
        }
        card_file = Path(ckpt.path) / "card.json"
        if card_file.is_file():
            from benchmarks.jsonfile import read_json_file

            self.card["card"] = read_json_file(card_file, MAX_CARD_BYTES, "checkpoint card")

    def input_map(self, scene: Scene) -> InputMap:
        """The map of the scene's world positions to this model's normalized inputs."""
        return InputMap.of_scene(scene.points, scene.cam_to_world, self.frame,
                                 where=f"{self.name}: scene {scene.episode_id}")

    def _inputs(self, scene: Scene) -> tuple[dict[str, torch.Tensor], InputMap]:
        cfg = self.model.cfg
        T = cfg.num_frames
        if scene.num_frames != T:
            raise ValueError(f"{self.name}: scene {scene.episode_id} has {scene.num_frames} "
                             f"frames; this checkpoint predicts T = {T}")
        imap = self.input_map(scene)
        cond = np.asarray(scene.cond_tracks, np.float64)[:T]  # (T, k, 3) [m, world]
        k = min(cond.shape[1], MAX_COND_TRACKS, cfg.max_cond_tracks)
        padded = np.zeros((T, cfg.max_cond_tracks, 3), np.float32)
        padded[:, :k] = imap.normalize(cond[:, :k])
        dev = self.device
        inputs = {"points": torch.from_numpy(imap.normalize(scene.points)
                                             .astype(np.float32))[None].to(dev),
                  "cond_tracks": torch.from_numpy(padded)[None].to(dev)}
        if k < cfg.max_cond_tracks:
            inputs["cond_mask"] = (torch.arange(cfg.max_cond_tracks) < k)[None].to(dev)
        if cfg.visual != "none":
            inputs["image"] = self._image(scene.rgb, cfg.image_size)[None].to(dev)
        return inputs, imap

    @staticmethod
    def _image(rgb: np.ndarray, size: int) -> torch.Tensor:
        """Frame-0 RGB (H, W, 3) uint8 -> (3, size, size) uint8, resized as the loader does."""
        if rgb.shape[:2] != (size, size):
            from PIL import Image

            rgb = np.asarray(Image.fromarray(rgb).resize((size, size), Image.BILINEAR))
        return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))

    @torch.no_grad()
    def predict_normalized(self, inputs: dict[str, torch.Tensor], num_samples: int,
                           rng: np.random.Generator) -> torch.Tensor:
        """S future trajectories (S, N, F, 3) in normalized coordinates for one scene."""
        def scope():
            return (torch.autocast("cuda", dtype=torch.bfloat16) if self.use_bf16
                    else contextlib.nullcontext())

        with scope():
            ctx = self.model.encode(inputs)  # batch 1, shared by every sample and step
        N, F = inputs["points"].shape[1], self.model.future

        def net(x_t: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            with scope():
                out, _ = self.model.denoise(ctx, x_t, t)
            return out, ctx.r.expand(x_t.shape[0], -1, -1)

        if self.deterministic:
            zeros = torch.zeros(1, N, F, 3, device=self.device)
            out, r = net(zeros, torch.zeros(1, device=self.device))
            x = trajectory_from_output(out.float(), r.float(), self.objective)
            return x.expand(num_samples, -1, -1, -1)
        base = int(rng.integers(0, 2**63 - 1))
        chunk = self.batch_samples or num_samples
        outs = []
        for start in range(0, num_samples, chunk):
            ks = range(start, min(start + chunk, num_samples))
            noise = np.stack([np.random.default_rng([base, k]).standard_normal((N, F, 3),
                                                                               np.float32)
                              for k in ks]) * np.float32(self.objective.noise_std)
            x0 = torch.from_numpy(noise).to(self.device)
            outs.append(sample(net, x0, self.objective))
        return torch.cat(outs)

    def predict(self, scene: Scene, num_samples: int, rng: np.random.Generator) -> np.ndarray:
        """S samples (S, T, N, 3) [m] of every point's track; frame 0 = ``scene.points``."""
        inputs, imap = self._inputs(scene)
        x = self.predict_normalized(inputs, num_samples, rng)  # (S, N, F, 3)
        fut = imap.denormalize(x.permute(0, 2, 1, 3).double().cpu().numpy())  # (S, F, N, 3) [m]
        first = np.broadcast_to(np.asarray(scene.points, np.float64)[None, None],
                                (num_samples, 1, *fut.shape[2:]))
        return np.concatenate([first, fut], axis=1).astype(np.float32)


def _make(kind: str) -> PointZeroEntry:
    name = f"pointzero-{kind}"
    opts = entry_config(name)
    ckpt = os.environ.get(_ENV[kind]) or os.environ.get(GENERIC_ENV) or opts.get("checkpoint")
    if not ckpt and kind == "reg" and (PACKAGED / "model.safetensors").is_file():
        log.info("%s: no checkpoint given; using the packaged one, %s (its card.json says "
                 "what it was trained on)", name, PACKAGED)
        ckpt = str(PACKAGED)
    if not ckpt:
        raise RuntimeError(f"{name}: no checkpoint given; set {_ENV[kind]} (or {GENERIC_ENV}) "
                           f"to a checkpoint or run folder, or {ENTRY_CONFIG_ENV} to a JSON/TOML "
                           f"file with a [{name}] table holding checkpoint = \"...\"")
    return PointZeroEntry(ckpt, objective=kind, device=os.environ.get("PZ_DEVICE") or
                          opts.get("device"), ema=bool(opts.get("ema", True)),
                          batch_samples=opts.get("batch_samples"),
                          precision=str(opts.get("precision", "auto")), frame=opts.get("frame"))


def make_reg() -> PointZeroEntry:
    """Entry point ``pointzero-reg``: a regression checkpoint (deterministic)."""
    return _make("reg")


def make_fm() -> PointZeroEntry:
    """Entry point ``pointzero-fm``: a flow-matching checkpoint (4 Euler steps)."""
    return _make("fm")


def make_jit() -> PointZeroEntry:
    """Entry point ``pointzero-jit``: a JiT (x-prediction) checkpoint (4 Euler steps)."""
    return _make("jit")
