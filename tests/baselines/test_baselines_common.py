"""The shared pieces of the learned baselines (particles, losses) and of the trainer
(tasks, run configs, resume) that every baseline builds on."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.losses import chamfer, position_mse, soft_hausdorff
from baselines.particleformer import ParticleFormerRunConfig, ParticleFormerTask
from baselines.particles import (
    farthest_point_sample,
    follow_conditioning,
    gather_points,
    idw_interpolate,
    random_subset,
    select_particles,
)
from pz_dataset.config import ConfigError, describe, from_dict
from pz_train.checkpoint import load_checkpoint
from pz_train.task import available_tasks, get_task, load_run_config, model_from_checkpoint
from pz_train.trainer import Trainer
from reference_model.config import TrainConfig

# ------------------------------------------------------------------ particles


def naive_fps(x: np.ndarray, k: int, start: int = 0) -> list[int]:
    picked = [start]
    for _ in range(k - 1):
        d = np.min([((x - x[j]) ** 2).sum(1) for j in picked], axis=0)
        picked.append(int(np.argmax(d)))
    return picked


def test_farthest_point_sample_matches_a_naive_loop():
    x = torch.randn(3, 50, 3, generator=torch.Generator().manual_seed(0))
    idx = farthest_point_sample(x, 12)
    for b in range(3):
        assert idx[b].tolist() == naive_fps(x[b].numpy().astype(np.float64), 12)
    starts = torch.tensor([5, 0, 49])
    idx = farthest_point_sample(x, 7, start=starts)
    for b in range(3):
        assert idx[b].tolist() == naive_fps(x[b].numpy().astype(np.float64), 7,
                                            int(starts[b]))
    assert farthest_point_sample(x, 50).sort(dim=1).values.tolist() == [list(range(50))] * 3
    with pytest.raises(ValueError, match="51 particles out of 50"):
        farthest_point_sample(x, 51)


def test_random_subsets_are_distinct_uniform_and_seeded():
    def draw(seed):
        return random_subset(40, 10, batch=500, generator=torch.Generator().manual_seed(seed))

    a, b, c = draw(0), draw(0), draw(1)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert all(len(set(row.tolist())) == 10 for row in a)
    counts = torch.bincount(a.flatten(), minlength=40).float()  # expected 125 each
    assert counts.min() > 80 and counts.max() < 170
    with pytest.raises(ValueError, match="cannot draw"):
        random_subset(5, 6, batch=1, generator=torch.Generator())


def test_select_particles_modes():
    x = torch.randn(2, 30, 3, generator=torch.Generator().manual_seed(2))
    assert torch.equal(select_particles(x, 5, "fps"), farthest_point_sample(x, 5))
    g = torch.Generator().manual_seed(3)
    seeded = select_particles(x, 5, "fps", generator=g)
    assert seeded.shape == (2, 5)
    assert select_particles(x, 5, "random", generator=g).shape == (2, 5)
    with pytest.raises(ValueError, match="generator"):
        select_particles(x, 5, "random")
    with pytest.raises(ValueError, match="'random' or 'fps'"):
        select_particles(x, 5, "grid")


def test_gather_points():
    x = torch.arange(2 * 4 * 5 * 3, dtype=torch.float32).reshape(2, 4, 5, 3)
    idx = torch.tensor([[4, 0], [1, 1]])
    assert torch.equal(gather_points(x, idx), torch.stack([x[0][:, [4, 0]], x[1][:, [1, 1]]]))
    assert torch.equal(gather_points(x[:, 0], idx), torch.stack([x[0, 0, [4, 0]],
                                                                 x[1, 0, [1, 1]]]))
    with pytest.raises(ValueError, match="expected"):
        gather_points(x[0, 0], idx)


def test_idw_interpolation():
    g = torch.Generator().manual_seed(4)
    src = torch.randn(1, 6, 3, generator=g)
    traj = src[:, None] + torch.randn(1, 5, 6, 3, generator=g) * 0.1
    traj[:, 0] = src
    q = torch.cat([src[:, :2], torch.randn(1, 3, 3, generator=g)], dim=1)  # 2 on sources
    out = idw_interpolate(q, src, traj, k=3, power=2.0)
    assert out.shape == (1, 5, 5, 3)
    torch.testing.assert_close(out[:, :, :2], traj[:, :, :2], rtol=0, atol=1e-6)
    torch.testing.assert_close(out[:, 0], q)
    # a naive weighted blend of the 3 nearest
    for i in range(2, 5):
        d = (src[0] - q[0, i]).norm(dim=1)
        near = d.argsort()[:3]
        w = 1 / d[near] ** 2
        w = w / w.sum()
        expect = q[0, i] + ((traj[0][:, near] - src[0, near]) * w[None, :, None]).sum(1)
        torch.testing.assert_close(out[0, :, i], expect, rtol=1e-5, atol=1e-6)
    # a common translation moves every point exactly by it
    shift = torch.tensor([0.3, -0.2, 0.1])
    moved = idw_interpolate(q, src, torch.stack([src, src + shift], 1), k=4)
    torch.testing.assert_close(moved[:, 1], q + shift)
    # invalid sources are never used
    valid = torch.tensor([[True, True, True, False, False, False]])
    far = traj.clone()
    far[:, :, 3:] += 100.0
    torch.testing.assert_close(idw_interpolate(q, src, far, k=3, source_valid=valid),
                               idw_interpolate(q[:, :], src[:, :3], traj[:, :, :3], k=3))


def test_follow_conditioning():
    pts = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]])
    tracks = torch.zeros(1, 3, 3, 3)
    cond = torch.tensor([[[[1.0, 0, 0], [9, 9, 9]]]]).repeat(1, 3, 1, 1)
    cond[:, :, 0, 2] = torch.tensor([0.0, 0.5, 1.0])
    out = follow_conditioning(pts, tracks, cond, torch.tensor([[True, True]]), tol=1e-6)
    assert torch.equal(out[0, :, 1], cond[0, :, 0]) and torch.count_nonzero(out[0, :, [0, 2]]) == 0
    cond2 = cond.clone()
    cond2[:, :, 1] = cond2[:, :, 0]  # a masked slot at the same place is ignored
    cond2[:, :, 1, 2] = 5.0
    out2 = follow_conditioning(pts, tracks, cond2, torch.tensor([[True, False]]), tol=1e-6)
    assert torch.equal(out2, out)
    assert torch.equal(follow_conditioning(pts + 1e-3, tracks, cond, tol=1e-6), tracks)


# --------------------------------------------------------------------- losses


def test_chamfer_against_a_naive_loop():
    g = torch.Generator().manual_seed(5)
    a, b = torch.randn(2, 3, 7, 3, generator=g), torch.randn(2, 3, 9, 3, generator=g)
    total = []
    for i in range(2):
        for s in range(3):
            d = np.linalg.norm(a[i, s].numpy()[:, None] - b[i, s].numpy()[None], axis=-1)
            total.append(0.5 * d.min(1).mean() + 0.5 * d.min(0).mean())
    assert chamfer(a, b).item() == pytest.approx(np.mean(total), rel=1e-5)
    sq = [0.5 * (np.linalg.norm(a[i, s].numpy()[:, None] - b[i, s].numpy()[None], axis=-1)
                 ** 2).min(1).mean() + 0.5 * (np.linalg.norm(
                     a[i, s].numpy()[:, None] - b[i, s].numpy()[None], axis=-1) ** 2).min(
                     0).mean() for i in range(2) for s in range(3)]
    assert chamfer(a, b, squared=True).item() == pytest.approx(np.mean(sq), rel=1e-5)
    with pytest.raises(ValueError, match="shapes differ"):
        chamfer(a, b[:1])


def test_soft_hausdorff_bounds_and_limit():
    g = torch.Generator().manual_seed(6)
    a, b = torch.randn(1, 20, 3, generator=g), torch.randn(1, 15, 3, generator=g)
    d = torch.cdist(a[0], b[0])
    ab, ba = d.min(1).values, d.min(0).values
    hard = 0.5 * (ab.max() + ba.max())
    mean = 0.5 * (ab.mean() + ba.mean())
    for tau in (1.0, 0.1):
        h = soft_hausdorff(a, b, tau=tau)
        assert mean - 1e-6 <= h <= hard + 1e-6
    assert soft_hausdorff(a, b, tau=1e-3).item() == pytest.approx(hard.item(), abs=0.01)
    assert soft_hausdorff(a, a, tau=0.05).item() == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(ValueError, match="tau"):
        soft_hausdorff(a, b, tau=0.0)


def test_losses_have_finite_gradients_at_a_perfect_fit():
    x = torch.randn(2, 4, 8, 3, generator=torch.Generator().manual_seed(7))
    p = x.clone().requires_grad_(True)
    loss = chamfer(p, x) + soft_hausdorff(p, x, tau=0.02) + position_mse(p, x)
    loss.backward()
    assert torch.isfinite(p.grad).all() and float(loss.detach()) < 1e-5


# ---------------------------------------------------- tasks and run configs


def test_tasks_are_registered_and_configs_pick_their_class(tmp_path):
    assert {"pointzero", "particleformer"} <= set(available_tasks())
    assert get_task("particleformer") is ParticleFormerTask
    f = tmp_path / "pf.toml"
    f.write_text('task = "particleformer"\nsteps = 7\n[model]\nwidth = 64\nheads = 4\n')
    cfg = load_run_config(file=f, overrides=["model.depth=2"])
    assert isinstance(cfg, ParticleFormerRunConfig)
    assert (cfg.steps, cfg.model.width, cfg.model.depth) == (7, 64, 2)
    assert isinstance(load_run_config(overrides=["steps=3"]), TrainConfig)  # no task: PointZero
    with pytest.raises(ConfigError, match="unknown task 'nope'.*particleformer"):
        load_run_config(overrides=["task=nope"])
    with pytest.raises(ConfigError, match="objective"):  # a key of another task's config
        load_run_config(file=f, overrides=["objective.kind=fm"])
    with pytest.raises(ConfigError, match="config of task 'pointzero'"):
        from_dict(TrainConfig, {"task": "particleformer"})
    with pytest.raises(KeyError, match="unknown task"):
        get_task("nope")


def test_inherited_fields_keep_their_help():
    helps = {k: h for k, _, h in describe(ParticleFormerRunConfig)}
    assert helps["steps"] == "optimizer steps"  # a RunConfig field
    assert helps["model.num_particles"].startswith("object particles P")  # ParticleConfig's
    assert helps["model.heads"] == "attention heads"
    assert {k for k, _, _ in describe(TrainConfig)} >= {"objective.kind", "data.path", "task"}


def baseline_run(data, out, **kw) -> ParticleFormerRunConfig:
    base = {"out_dir": str(out), "model": {"num_particles": 16, "width": 32, "heads": 2,
                                           "depth": 1},
            "data": {"path": str(data), "split": "all", "num_points": 48, "num_workers": 0},
            "steps": 4, "batch_size": 2, "checkpoint_every": 2, "log_every": 1,
            "resume": None, "tensorboard": False, "optim": {"lr": 1e-3, "warmup_steps": 1}}
    base.update(kw)
    return from_dict(ParticleFormerRunConfig, base)


def test_baseline_resume_continues_with_identical_loss(loader_dir, tmp_path):
    straight = Trainer(baseline_run(loader_dir, tmp_path / "a"), progress=False).fit()
    Trainer(baseline_run(loader_dir, tmp_path / "b", steps=2), progress=False).fit()
    resumed = Trainer(baseline_run(loader_dir, tmp_path / "b", resume="auto"), progress=False)
    assert resumed.step == 2
    result = resumed.fit()
    assert result.step == 4 and result.losses == straight.losses[2:]
    assert len(set(straight.losses)) == 4  # the particles and batches change every step



def test_fit_reports_the_time_spent_waiting_for_data(loader_dir, tmp_path):
    import time

    trainer = Trainer(baseline_run(loader_dir, tmp_path / "w", steps=3, checkpoint_every=10),
                      progress=False)
    trainer.build_data()
    real = trainer.loader

    class SlowLoader:  # the real loader, 0.2 s late with every batch
        def __iter__(self):
            for batch in real:
                time.sleep(0.2)
                yield batch

    trainer.loader = SlowLoader()
    result = trainer.fit()
    assert result.step == 3
    assert result.data_wait_s >= 3 * 0.2
    assert result.data_wait_s < result.wall_s and 0 < result.data_wait_fraction < 1


def test_checkpoints_know_their_task(loader_dir, tmp_path):
    from baselines.entry import BaselineEntry
    from reference_model.build import model_from_checkpoint as pointzero_from_checkpoint

    Trainer(baseline_run(loader_dir, tmp_path / "pf", steps=1), progress=False).fit()
    pz_cfg = from_dict(TrainConfig, {
        "out_dir": str(tmp_path / "pz"), "model": {"size": "tiny", "visual": "none"},
        "objective": {"kind": "reg"}, "steps": 1, "batch_size": 2, "resume": None,
        "tensorboard": False,
        "data": {"path": str(loader_dir), "split": "all", "num_points": 32, "num_workers": 0}})
    Trainer(pz_cfg, progress=False).fit()
    assert load_checkpoint(tmp_path / "pf").task == "particleformer"
    pz = load_checkpoint(tmp_path / "pz")
    assert pz.task == "pointzero" and pz.info["model"]["width"] == 64
    with pytest.raises(ValueError, match="task 'particleformer', not PointZero"):
        pointzero_from_checkpoint(tmp_path / "pf")
    with pytest.raises(ValueError, match="task 'pointzero', not 'particleformer'"):
        BaselineEntry(ParticleFormerTask, tmp_path / "pz", device="cpu")
    with pytest.raises(ValueError, match="cannot resume task 'particleformer'"):
        Trainer(baseline_run(loader_dir, tmp_path / "x", resume=str(tmp_path / "pz")),
                progress=False)
    model, cfg, _ = model_from_checkpoint(tmp_path / "pf")  # the task from the checkpoint
    assert isinstance(cfg, ParticleFormerRunConfig) and not model.training
    # a checkpoint written before tasks existed (no "task" key) is PointZero's
    info_file = pz.path / "config.json"
    info = json.loads(info_file.read_text())
    del info["task"]
    info_file.write_text(json.dumps(info))
    old, _, _ = pointzero_from_checkpoint(tmp_path / "pz")
    assert load_checkpoint(tmp_path / "pz").task == "pointzero" and old.cfg.width == 64


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None,
                    reason="torchrun is not installed beside this Python")
def test_baseline_trains_with_torchrun_two_processes(loader_dir, tmp_path):
    """DDP over gloo: the whole rollout is one forward call, so gradients reduce once."""
    root = Path(__file__).resolve().parents[2]
    torchrun = str(Path(sys.executable).parent / "torchrun")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get(
        "PYTHONPATH", "")]), "OMP_NUM_THREADS": "1"}
    sets = ["steps=2", "batch_size=2", "log_every=1", "tensorboard=false",
            'data.split="all"', "data.num_points=32", "data.num_workers=0",
            "model.num_particles=8", "model.width=32", "model.heads=2", "model.depth=1"]
    argv = [torchrun, "--standalone", "--nproc_per_node", "2", "-m", "pz_train.cli",
            "--config", str(root / "baselines" / "configs" / "particleformer.toml"),
            "--data", str(loader_dir), "--out", str(tmp_path / "run"), "--no-progress"]
    for item in sets:
        argv += ["--set", item]
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=240, cwd=root)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    info = json.loads((Path(summary["checkpoint"]) / "config.json").read_text())
    assert info["world_size"] == 2 and info["step"] == 2 and info["task"] == "particleformer"
