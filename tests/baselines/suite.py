"""The tests every learned baseline passes; a baseline's test file subclasses the suite.

    from baselines.pgnd import PGNDTask
    from tests.baselines.suite import BaselineSuite

    class TestPGND(BaselineSuite):
        task = PGNDTask
        tiny = {"num_particles": 16, "hidden": 16}

``tiny`` overrides the model config so that the tests run in seconds. The suite
checks output shapes, the rollout length, that the conditioning is respected,
determinism, a one-batch overfit (the loss falls by at least half), the
checkpoint round trip, ``pz train`` with the baseline's shipped TOML, and the
entry scored by the harness on the tiny generated dataset of ``loader_dir``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import torch

from baselines.entry import BaselineEntry
from baselines.rollout import ParticleDynamics, StepInput, predict_dense, rollout
from baselines.task import BaselineTask
from benchmarks.harness import run_model
from benchmarks.protocol import Scene, get_model
from pz_dataset.config import deep_merge, from_dict
from pz_dataset.io.reader import open_dataset
from pz_train.entries import checkpoint_env
from pz_train.task import StepContext, model_from_checkpoint
from pz_train.trainer import Trainer

ROOT = Path(__file__).resolve().parents[2]
T = 10


def fake_batch(B: int = 2, N: int = 64, *, T: int = T, seed: int = 1,
               tracks_real: int = 2) -> dict[str, torch.Tensor]:
    """Rigidly moving clouds in normalized units, with the loader's keys (no image).

    Each cloud turns about z and drifts; its conditioning tracks are the tracks of
    its first ``tracks_real`` points (slots beyond are padding with garbage)."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(B, N, 3, generator=g) * 0.5
    vel = torch.randn(B, 1, 3, generator=g) * 0.05
    ang = (torch.rand(B, generator=g) - 0.5) * 0.2  # per-step rotation [rad]
    frames = []
    for k in range(T):
        c, s = torch.cos(ang * k), torch.sin(ang * k)
        rot = torch.zeros(B, 3, 3)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -s, s, c
        rot[:, 2, 2] = 1.0
        frames.append(pts @ rot.transpose(1, 2) + vel * k)
    tracks = torch.stack(frames, 1)  # (B, T, N, 3)
    cond = torch.full((B, T, 3, 3), 7.0)  # padding: garbage a model must ignore
    cond[:, :, :tracks_real] = tracks[:, :, :tracks_real]
    return {"points": pts, "tracks": tracks, "cond_tracks": cond,
            "cond_mask": (torch.arange(3) < tracks_real).expand(B, 3).clone(),
            "category": torch.tensor([0, 2] * (B // 2) + [1] * (B % 2))}


def pz_train(argv: list[str]) -> int:
    """``pz train ...`` through the registered subcommand."""
    from pz_train.cli import register

    parser = argparse.ArgumentParser(prog="pz")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


class BaselineSuite:
    """Subclass as ``TestXxx`` with ``task`` and ``tiny``; pytest collects the tests."""

    #: the baseline's task class
    task: ClassVar[type[BaselineTask]]
    #: model config overrides of a tiny, fast network
    tiny: ClassVar[dict[str, Any]] = {}
    #: one-batch overfit: optimizer steps and learning rate
    overfit_steps: ClassVar[int] = 30
    overfit_lr: ClassVar[float] = 3e-3

    # ------------------------------------------------------------------ helpers
    def run_config(self, **kw: Any):
        """A tiny run config of the task (overrides merge into the sections)."""
        base: dict[str, Any] = {
            "model": dict(self.tiny), "rollout": {"num_frames": T},
            "data": {"split": "all", "num_points": 64, "num_workers": 0},
            "steps": 2, "batch_size": 2, "checkpoint_every": 100, "log_every": 1,
            "resume": None, "tensorboard": False, "optim": {"lr": 1e-3, "warmup_steps": 1}}
        return from_dict(self.task.config_cls, deep_merge(base, kw))

    def model(self, seed: int = 0) -> ParticleDynamics:
        torch.manual_seed(seed)
        return self.task(self.run_config()).build_model()

    @staticmethod
    def perturbed(model: ParticleDynamics, seed: int = 3) -> ParticleDynamics:
        """The model with every parameter moved randomly (a zero-initialized head would
        make every output trivially zero)."""
        g = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn(p.shape, generator=g) * 0.05)
        return model.eval()

    @staticmethod
    def particles_of(batch: dict[str, torch.Tensor], P: int) -> torch.Tensor:
        return batch["points"][:, :P]

    # -------------------------------------------------------------------- tests
    def test_output_shapes(self):
        model = self.perturbed(self.model())
        b = fake_batch()
        P = model.cfg.num_particles
        with torch.no_grad():
            traj = model(self.particles_of(b, P), b["cond_tracks"], b["cond_mask"],
                         b["category"], T - 1)
            dense = predict_dense(model, b["points"], b["cond_tracks"], b["cond_mask"],
                                  b["category"], T)
        assert traj.shape == (2, T, P, 3) and torch.isfinite(traj).all()
        assert dense.shape == (2, T, 64, 3) and torch.isfinite(dense).all()
        torch.testing.assert_close(dense[:, 0], b["points"], rtol=0, atol=0)
        assert not torch.equal(dense[:, -1], dense[:, 0])  # a perturbed model moves points

    @pytest.mark.parametrize("frames", [2, 4, T])
    def test_rollout_length_is_frames_minus_one(self, frames):
        model = self.perturbed(self.model())
        b = fake_batch(T=frames)
        calls = []
        step = model.step

        def counted(inp: StepInput) -> torch.Tensor:
            calls.append(inp.t)
            return step(inp)

        model.step = counted
        with torch.no_grad():
            dense = predict_dense(model, b["points"], b["cond_tracks"], b["cond_mask"],
                                  b["category"], frames)
        assert calls == list(range(frames - 1)) and dense.shape[1] == frames
        with pytest.raises(ValueError, match="conditioning frames"):
            rollout(model, self.particles_of(b, 8), b["cond_tracks"][:, :2], b["cond_mask"],
                    b["category"], 3)

    def test_conditioning_respected(self):
        """Conditioning particles sit on their tracks at every step, padded slots change
        nothing, and the dense output of a conditioning point is its track."""
        model = self.perturbed(self.model())
        b = fake_batch(tracks_real=2)
        P = model.cfg.num_particles
        seen = []
        step = model.step

        def recorded(inp: StepInput) -> torch.Tensor:
            seen.append((inp.t, inp.pos[:, P:].clone(), inp.motion[:, P:].clone(),
                         inp.valid[:, P:].clone()))
            return step(inp)

        model.step = recorded
        with torch.no_grad():
            ref = model(self.particles_of(b, P), b["cond_tracks"], b["cond_mask"],
                        b["category"], T - 1)
        real = b["cond_tracks"][:, :, :2]
        for t, pos, motion, valid in seen:
            torch.testing.assert_close(pos[:, :2], real[:, t], rtol=0, atol=0)
            torch.testing.assert_close(motion[:, :2], real[:, t + 1] - real[:, t])
            assert valid[:, :2].all() and not valid[:, 2:].any()
            assert torch.count_nonzero(pos[:, 2:]) == 0  # the garbage never reaches the model
        other = dict(b, cond_tracks=b["cond_tracks"].clone())
        other["cond_tracks"][:, :, 2:] = -3.0
        with torch.no_grad():
            again = model(self.particles_of(b, P), other["cond_tracks"], b["cond_mask"],
                          b["category"], T - 1)
            dense = predict_dense(model, b["points"], b["cond_tracks"], b["cond_mask"],
                                  b["category"], T)
        torch.testing.assert_close(again, ref, rtol=0, atol=0)
        # points 0 and 1 are the conditioning points: the dense output copies their tracks
        torch.testing.assert_close(dense[:, :, :2], real, rtol=0, atol=1e-6)

    def test_deterministic(self):
        a, b_ = self.perturbed(self.model(seed=5)), self.perturbed(self.model(seed=5))
        for (n, p), (_, q) in zip(a.state_dict().items(), b_.state_dict().items(), strict=True):
            assert torch.equal(p, q), n
        b = fake_batch()
        with torch.no_grad():
            x = predict_dense(a, b["points"], b["cond_tracks"], b["cond_mask"], b["category"], T)
            y = predict_dense(b_, b["points"], b["cond_tracks"], b["cond_mask"], b["category"], T)
        assert torch.equal(x, y)
        task = self.task(self.run_config())
        task.model = a
        la, _ = task.loss(a, b, StepContext.plain(seed=9))
        lb, _ = task.loss(a, b, StepContext.plain(seed=9))
        assert torch.equal(la, lb)
        other = self.model(seed=6).state_dict()
        assert any(not torch.equal(v, other[k]) for k, v in self.model(seed=5).state_dict()
                   .items())  # the seed matters

    def test_one_batch_overfit(self):
        torch.manual_seed(0)
        task = self.task(self.run_config())
        model = task.build_model()
        b = fake_batch()

        def evaluate() -> float:  # the same particle subset before and after
            with torch.no_grad():
                return float(task.loss(model, b, StepContext.plain(seed=11))[0])

        before = evaluate()
        opt = torch.optim.AdamW(model.parameters(), lr=self.overfit_lr, weight_decay=0.0)
        ctx = StepContext.plain(seed=0)
        for _ in range(self.overfit_steps):
            loss, _ = task.loss(model, b, ctx)
            opt.zero_grad()
            loss.backward()
            opt.step()
        after = evaluate()
        assert after < 0.5 * before, (before, after)

    # ------------------------------------------------------ real data, entries
    @pytest.fixture(scope="class")
    @classmethod
    def trained(cls, loader_dir, tmp_path_factory) -> Path:
        """The baseline's shipped TOML, tiny-fied, through ``pz train`` (3 steps, EMA on)."""
        out = tmp_path_factory.mktemp(cls.task.name) / "run"
        argv = ["train", "--config", str(ROOT / "baselines" / "configs" /
                                         f"{cls.task.name}.toml"),
                "--data", str(loader_dir), "--out", str(out), "--steps", "3", "--no-progress",
                "--set", "batch_size=2", "--set", "log_every=1", "--set", "data.num_workers=0",
                "--set", "data.num_points=64", "--set", 'data.split="all"',
                "--set", "tensorboard=false", "--set", "optim.warmup_steps=1"]
        for k, v in cls.tiny.items():
            argv += ["--set", f"model.{k}={json.dumps(v)}"]
        assert pz_train(argv) == 0
        return out

    def test_pz_train_writes_a_checkpoint_of_the_task(self, trained):
        info = json.loads((trained / "checkpoints" / "step_00000003" / "config.json")
                          .read_text())
        assert info["task"] == self.task.name and info["step"] == 3
        assert info["config"]["task"] == self.task.name
        assert info["code"] == self.task.code()
        assert (ROOT / info["code"]).is_file()
        assert (trained / "train.log").is_file()

    def test_checkpoint_round_trip(self, loader_dir, tmp_path):
        trainer = Trainer(self.run_config(out_dir=str(tmp_path / "run"), ema_decay=0.0,
                                          data={"path": str(loader_dir)}), progress=False)
        result = trainer.fit()
        assert result.step == 2 and all(np.isfinite(result.losses))
        model, cfg, ckpt = model_from_checkpoint(tmp_path / "run", task=self.task, ema=False)
        assert ckpt.task == self.task.name and cfg == trainer.cfg
        b = fake_batch()
        trainer.model.eval()
        with torch.no_grad():
            x = predict_dense(model, b["points"], b["cond_tracks"], b["cond_mask"],
                              b["category"], T)
            y = predict_dense(trainer.model, b["points"], b["cond_tracks"], b["cond_mask"],
                              b["category"], T)
        assert torch.equal(x, y)

    def test_entry_scored_by_the_harness(self, trained, loader_dir, monkeypatch):
        env = checkpoint_env(self.task.name)
        for var in (env, "POINTZERO_ENTRY_CONFIG"):
            monkeypatch.delenv(var, raising=False)
        monkeypatch.setenv("PZ_DEVICE", "cpu")
        with pytest.raises(RuntimeError, match=env):
            get_model(self.task.name)
        monkeypatch.setenv(env, str(trained))
        model = get_model(self.task.name)
        assert isinstance(model, BaselineEntry) and model.deterministic
        assert model.name == self.task.name and model.card["parameters"] > 0
        assert model.card["step"] == 3 and model.card["code"] == self.task.code()
        results = run_model(model, open_dataset(str(loader_dir)), split="all", samples=3,
                            num_points=64, progress=False)
        assert results["num_scenes"] == 5 and results["card"]["name"] == self.task.name
        for scene in results["scenes"]:
            for values in scene["errors"].values():
                assert np.isfinite(values).all() and len(set(values)) == 1

    def test_entry_frame0_conditioning_determinism(self, trained, loader_dir):
        """On a real scene whose points include the conditioning points: frame 0 is the
        observed points, those points follow their tracks exactly, samples are equal."""
        model = BaselineEntry(self.task, trained, device="cpu")
        ep = open_dataset(str(loader_dir))[0]
        tracks = np.asarray(ep.tracks)
        cond_idx = np.asarray(ep.cond_idx)
        assert (cond_idx >= 0).all()
        idx = np.unique(np.concatenate([np.arange(0, tracks.shape[1], 7), cond_idx]))
        scene = Scene(ep.episode_id, tracks[0, idx].astype(np.float32), tracks.shape[0],
                      np.asarray(ep.rgb[0]), np.asarray(ep.depth[0]), np.asarray(ep.K),
                      np.asarray(ep.cam_to_world[0]), np.asarray(ep.track_uv)[idx],
                      np.asarray(ep.cond_tracks).astype(np.float32),
                      {k: ep.meta.get(k) for k in ("category", "subtype", "fps")})
        a = model.predict(scene, 2, np.random.default_rng(0))
        b = model.predict(scene, 2, np.random.default_rng(1))
        assert a.shape == (2, *tracks[:, idx].shape) and a.dtype == np.float32
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a[0], a[1])
        np.testing.assert_array_equal(a[0, 0], scene.points)
        for j, i in enumerate(cond_idx):
            pos = int(np.searchsorted(idx, i))
            np.testing.assert_array_equal(a[0, :, pos], scene.cond_tracks[:, j])
        with pytest.raises(ValueError, match="category"):
            model.predict(Scene(**{**scene.__dict__, "meta": {"category": "fluid"}}), 1,
                          np.random.default_rng(0))
