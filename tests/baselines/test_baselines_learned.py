"""ParticleFormer: the shared baseline suite (tests/baselines/suite.py) plus its own checks."""

from __future__ import annotations

import torch

from baselines.particleformer import (
    ParticleFormer,
    ParticleFormerConfig,
    ParticleFormerRunConfig,
    ParticleFormerTask,
)
from baselines.rollout import ROLE_CONDITIONING, ROLE_OBJECT, StepInput
from pz_dataset.config import ConfigError, from_dict
from pz_train.task import load_run_config
from tests.baselines.suite import ROOT, BaselineSuite, fake_batch


class TestParticleFormer(BaselineSuite):
    task = ParticleFormerTask
    tiny = {"num_particles": 16, "width": 32, "heads": 2, "depth": 1}


def test_shipped_config_is_the_paper_sized_model():
    cfg = load_run_config(file=ROOT / "baselines" / "configs" / "particleformer.toml")
    assert isinstance(cfg, ParticleFormerRunConfig) and cfg.task == "particleformer"
    m = cfg.model
    assert (m.width, m.heads, m.depth, m.num_particles) == (256, 8, 3, 100)
    assert cfg.rollout.train_steps == 9 and cfg.data.num_points >= m.num_particles
    model = ParticleFormer(m)
    assert len(model.encoder.layers) == 3
    assert model.encoder.layers[0].self_attn.num_heads == 8
    assert 2.0e6 < sum(p.numel() for p in model.parameters()) < 3.0e6


def test_config_errors_name_the_key():
    for bad, match in [({"model": {"width": 30, "heads": 4}}, "divisible"),
                       ({"model": {"num_particles": 4000}}, "num_points"),
                       ({"rollout": {"num_frames": 10, "steps": 10}}, "steps"),
                       ({"task": "pointzero"}, "task")]:
        try:
            from_dict(ParticleFormerRunConfig, bad)
        except ConfigError as exc:
            assert match in str(exc), (bad, exc)
        else:
            raise AssertionError(f"{bad} was accepted")


def test_fresh_model_predicts_no_motion_and_tokens_carry_the_roles():
    torch.manual_seed(0)
    model = ParticleFormer(ParticleFormerConfig(num_particles=8, width=32, heads=2, depth=1))
    b = fake_batch()
    traj = model(b["points"][:, :8], b["cond_tracks"], b["cond_mask"], b["category"], 9)
    torch.testing.assert_close(traj, b["points"][:, None, :8].expand(-1, 10, -1, -1))
    seen = []
    step = model.step
    model.step = lambda inp: seen.append(inp) or step(inp)
    model(b["points"][:, :8], b["cond_tracks"], b["cond_mask"], b["category"], 1)
    inp: StepInput = seen[0]
    assert inp.role[:, :8].eq(ROLE_OBJECT).all() and inp.role[:, 8:].eq(ROLE_CONDITIONING).all()
    assert torch.count_nonzero(inp.motion[:, :8]) == 0  # object particles: no given motion


def test_object_particles_are_permutation_equivariant():
    torch.manual_seed(0)
    model = TestParticleFormer.perturbed(ParticleFormer(ParticleFormerConfig(
        num_particles=12, width=32, heads=2, depth=2)))
    b = fake_batch()
    x = b["points"][:, :12]
    perm = torch.randperm(12, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        a = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 4)
        c = model(x[:, perm], b["cond_tracks"], b["cond_mask"], b["category"], 4)
    torch.testing.assert_close(c, a[:, :, perm], rtol=1e-5, atol=1e-6)


def test_loss_is_chamfer_plus_soft_hausdorff():
    cfg = ParticleFormerConfig(num_particles=8, width=32, heads=2, depth=1,
                               hausdorff_weight=0.25, mse_weight=2.0)
    model = ParticleFormer(cfg)
    g = torch.Generator().manual_seed(0)
    pred, target = torch.randn(2, 3, 8, 3, generator=g), torch.randn(2, 3, 8, 3, generator=g)
    loss, parts = model.loss(pred, target, pred[:, 0])
    assert set(parts) == {"chamfer", "hausdorff", "mse"}
    torch.testing.assert_close(loss, parts["chamfer"] + 0.25 * parts["hausdorff"]
                               + 2.0 * parts["mse"])
    shuffled = target[:, :, torch.randperm(8, generator=g)]  # Chamfer ignores the order
    _, again = model.loss(pred, shuffled, pred[:, 0])
    torch.testing.assert_close(again["chamfer"], parts["chamfer"])
    torch.testing.assert_close(again["hausdorff"], parts["hausdorff"])
