"""PGND: the shared baseline suite (tests/baselines/suite.py) plus its grid pieces against
naive references."""

from __future__ import annotations

import itertools

import pytest
import torch

from baselines.pgnd import (
    PGND,
    PGNDConfig,
    PGNDRunConfig,
    PGNDTask,
    average_features,
    bspline_weights,
    near_conditioning,
    override_velocities,
    positional_encoding,
    stencil,
    touched_cells,
    wall_velocities,
)
from baselines.rollout import ROLE_CONDITIONING, ROLE_OBJECT, StepInput
from pz_dataset.config import ConfigError, from_dict
from pz_train.task import load_run_config
from tests.baselines.suite import ROOT, BaselineSuite, fake_batch

TINY = {"num_particles": 16, "stn_width": 32, "feature_dim": 16, "hidden": 16}


class TestPGND(BaselineSuite):
    task = PGNDTask
    tiny = TINY


def tiny_model(**kw) -> PGND:
    torch.manual_seed(0)
    return PGND(PGNDConfig(**{**TINY, **kw}))


def step_input(pos: torch.Tensor, P: int, *, motion: torch.Tensor | None = None,
               history: torch.Tensor | None = None, valid: torch.Tensor | None = None,
               H: int = 3) -> StepInput:
    """A StepInput of particles pos (B, M, 3) whose first P are object particles."""
    B, M, _ = pos.shape
    role = torch.full((B, M), ROLE_OBJECT)
    role[:, P:] = ROLE_CONDITIONING
    return StepInput(pos=pos, motion=torch.zeros_like(pos) if motion is None else motion,
                     history=torch.zeros(B, M, H, 3) if history is None else history,
                     role=role, valid=torch.ones(B, M, dtype=torch.bool) if valid is None
                     else valid, category=torch.zeros(B, dtype=torch.long), t=0, num_object=P)


# ------------------------------------------------------------------ configs
def test_shipped_configs_cpu_default_and_the_originals_numbers_for_gpus():
    cpu = load_run_config(file=ROOT / "baselines" / "configs" / "pgnd.toml")
    gpu = load_run_config(file=ROOT / "baselines" / "configs" / "pgnd_gpu.toml")
    for cfg in (cpu, gpu):
        assert isinstance(cfg, PGNDRunConfig) and cfg.task == "pgnd"
        m, o = cfg.model, cfg.optim
        assert (m.grid_size, m.dx, m.radius, m.dt, m.history_steps) == (50, 0.02, 0.2, 0.1, 3)
        assert (m.hidden, m.decoder_layers, m.feature_dim, m.stn_width) == (64, 2, 64, 1024)
        assert (m.input_scale, m.loss_weight, m.cond_radius, m.pe_frequencies) == (
            2.0, 100.0, 0.04, 5)
        assert (o.lr, o.weight_decay, tuple(o.betas), o.grad_clip) == (1e-4, 0.0, (0.9, 0.999),
                                                                         0.1)
        assert (o.warmup_steps, o.min_lr_ratio, cfg.ema_decay) == (0, 0.0, 0.0)
        assert cfg.rollout.train_steps == 9 and cfg.data.num_points >= m.num_particles
        assert m.train_sampling == "random"
    assert (gpu.model.num_particles, gpu.batch_size, gpu.steps) == (1000, 32, 100_000)
    assert (cpu.model.num_particles, cpu.batch_size) == (256, 8)
    model = PGND(gpu.model)
    n = sum(p.numel() for p in model.parameters())
    assert n == sum(p.numel() for p in PGND(cpu.model).parameters()) == 834_956  # the docs' count
    assert sum(p.numel() for p in model.encoder.stn.parameters()) == 804_041
    assert sum(p.numel() for p in model.decoder.parameters()) == 12_611


def test_config_errors_name_the_key():
    for bad, match in [({"model": {"history_steps": 0}}, "history_steps"),
                       ({"model": {"decoder_layers": 6}}, "decoder_layers"),
                       ({"model": {"num_particles": 4000}}, "num_points"),
                       ({"batch_size": 1}, "batch norm"),
                       ({"model": {"clip_cells": 30}}, "clip_cells")]:
        with pytest.raises(ConfigError, match=match):
            from_dict(PGNDRunConfig, bad)


# ------------------------------------------------------------- grid pieces
def quadratic_bspline(r: torch.Tensor) -> torch.Tensor:
    """The quadratic B-spline kernel N(r) (mpm.graphics, eq. 123)."""
    a = r.abs()
    return torch.where(a < 0.5, 0.75 - a ** 2,
                       torch.where(a < 1.5, 0.5 * (1.5 - a) ** 2, torch.zeros_like(a)))


def test_bspline_weights_are_the_kernel_sum_to_one_and_reproduce_linear_fields():
    g = torch.Generator().manual_seed(0)
    p = 1.5 + 45 * torch.rand(200, 3, generator=g, dtype=torch.float64)  # cell units
    base, w = bspline_weights(p)
    assert base.dtype == torch.long and w.shape == (200, 3, 3)
    nodes = base[..., None] + torch.arange(3)  # (200, 3, 3)
    torch.testing.assert_close(w, quadratic_bspline(p[..., None] - nodes))
    torch.testing.assert_close(w.sum(-1), torch.ones(200, 3, dtype=torch.float64))
    torch.testing.assert_close((w * nodes).sum(-1), p)
    idx, weight = stencil(base, w)  # (200, 27, 3), (200, 27)
    assert idx.shape == (200, 27, 3) and (weight >= 0).all()
    torch.testing.assert_close(weight.sum(-1), torch.ones(200, dtype=torch.float64))
    A = torch.randn(3, 3, generator=g, dtype=torch.float64)
    b = torch.randn(3, generator=g, dtype=torch.float64)
    field = idx.double() @ A.T + b  # a linear velocity field at the nodes
    torch.testing.assert_close((weight[..., None] * field).sum(1), p @ A.T + b)
    # the nodes are the 27 around the particle, with no node farther than 1.5 cells
    assert ((idx - p[:, None]).abs() <= 1.5).all()
    assert len({tuple(r) for r in idx[0].tolist()}) == 27


def test_touched_cells_against_a_naive_set():
    g = torch.Generator().manual_seed(1)
    n = 12
    idx = torch.randint(0, n, (3, 7, 27, 3), generator=g)
    idx[2] = 5  # a row touching a single cell
    cells, valid, slot = touched_cells(idx, n)
    for b in range(3):
        want = sorted({tuple(c) for c in idx[b].reshape(-1, 3).tolist()})
        got = [tuple(c) for c in cells[b][valid[b]].tolist()]
        assert got == want
        assert not valid[b, len(want):].any() and (cells[b][~valid[b]] == 0).all()
        torch.testing.assert_close(cells[b][slot[b]], idx[b], rtol=0, atol=0)


def test_average_features_against_a_naive_loop():
    g = torch.Generator().manual_seed(2)
    B, G, M, C, r = 2, 9, 11, 4, 0.5
    cell_pos = torch.rand(B, G, 3, generator=g)
    pos = torch.rand(B, M, 3, generator=g)
    feat = torch.randn(B, M, C, generator=g)
    valid = torch.rand(B, M, generator=g) > 0.3
    cell_valid = torch.rand(B, G, generator=g) > 0.2
    got = average_features(cell_pos, cell_valid, pos, valid, feat, r)
    want = torch.zeros(B, G, C)
    for b, i in itertools.product(range(B), range(G)):
        near = [j for j in range(M) if valid[b, j] and cell_valid[b, i]
                and float(((cell_pos[b, i] - pos[b, j]) ** 2).sum().sqrt()) < r]
        if near:
            want[b, i] = sum(feat[b, j] for j in near) / (len(near) + 1e-5)
    torch.testing.assert_close(got, want)
    assert (got[~cell_valid] == 0).all()


def test_walls_remove_velocity_into_the_faces_only():
    n, wall = 50, 3
    cells = torch.tensor([[[0, 25, 49], [2, 3, 47], [48, 25, 25]]])  # (1, 3, 3)
    v = torch.tensor([[[-1.0, -1.0, 1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, -1.0]]])
    out = wall_velocities(v, cells, n, wall)
    want = torch.tensor([[[0.0, -1.0, 0.0], [0.0, -1.0, 1.0], [0.0, -1.0, -1.0]]])
    torch.testing.assert_close(out, want, rtol=0, atol=0)
    away = wall_velocities(-v, cells, n, wall)  # moving away from the faces: kept
    torch.testing.assert_close(away[0, 0], -v[0, 0])


def test_override_takes_the_nearest_valid_conditioning_velocity():
    cell_pos = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0], [0.45, 0, 0], [5.0, 0, 0]]])
    cond_pos = torch.tensor([[[0.1, 0, 0], [0.9, 0, 0], [5.0, 0, 0]]])
    cond_vel = torch.tensor([[[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]]])
    cond_valid = torch.tensor([[True, True, False]])
    v = torch.full((1, 4, 3), -7.0)
    out = override_velocities(v, cell_pos, cond_pos, cond_vel, cond_valid, 0.5)
    want = torch.tensor([[[1.0, 0, 0], [2.0, 0, 0], [1.0, 0, 0], [-7.0, -7, -7]]])
    torch.testing.assert_close(out, want, rtol=0, atol=0)  # the invalid slot overrides nothing
    hit, nearest = near_conditioning(cell_pos, cond_pos, torch.zeros(1, 3, dtype=torch.bool),
                                     0.5)
    assert not hit.any() and (nearest == 0).all()


def test_positional_encoding_matches_its_definition():
    x = torch.randn(5, 3)
    pe = positional_encoding(x, 2)
    assert pe.shape == (5, 15)
    want = torch.cat([x, torch.sin(x), torch.cos(x), torch.sin(2 * x), torch.cos(2 * x)], -1)
    torch.testing.assert_close(pe, want)
    assert PGNDConfig(dx=0.02).pe_frequencies == 5 and PGNDConfig(dx=0.01).pe_frequencies == 6


# -------------------------------------------------------------- the model
def test_inputs_velocity_and_history_channels():
    """Objects: velocity from the last displacement, history frames newest first;
    conditioning particles: velocity from the given motion."""
    model = tiny_model()
    c = model.cfg
    s, dt, k = c.box_scale, c.dt, c.input_scale
    pos = torch.tensor([[[0.1, 0.2, 0.3], [0.5, -0.5, 0.0]]])
    hist = torch.tensor([[[[0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]],
                          [[0, 0.04, 0], [0, 0.05, 0], [0, 0.06, 0]]]])  # oldest first
    motion = torch.tensor([[[0.0, 0, 0], [0, 0, 0.07]]])
    inp = step_input(pos, 1, motion=motion, history=hist)
    u = model.to_box(pos)
    x, center = model.inputs(inp, u)
    assert x.shape == (1, 2, 18)
    torch.testing.assert_close(center, u.mean(1, keepdim=True))
    o, q = x[0, 0], x[0, 1]
    torch.testing.assert_close(o[:3], u[0, 0] - center[0, 0])
    torch.testing.assert_close(o[3:6], torch.tensor([0.03, 0, 0]) * s / dt * k)
    torch.testing.assert_close(o[6:9], u[0, 0] - center[0, 0] - torch.tensor([0.03, 0, 0]) * s)
    torch.testing.assert_close(o[9:12], u[0, 0] - center[0, 0] - torch.tensor([0.05, 0, 0]) * s)
    torch.testing.assert_close(o[12:15], torch.tensor([0.02, 0, 0]) * s / dt * k)
    torch.testing.assert_close(o[15:18], torch.tensor([0.01, 0, 0]) * s / dt * k)
    torch.testing.assert_close(q[3:6], torch.tensor([0, 0, 0.07]) * s / dt * k)
    torch.testing.assert_close(q[12:15], torch.tensor([0, 0.06, 0]) * s / dt * k)
    torch.testing.assert_close(q[15:18], torch.tensor([0, 0.05, 0]) * s / dt * k)
    invalid = step_input(pos, 1, valid=torch.tensor([[True, False]]))
    x, center = model.inputs(invalid, u)
    assert (x[0, 1] == 0).all()
    torch.testing.assert_close(center[0, 0], u[0, 0])


def test_a_fresh_model_moves_nothing_away_from_the_conditioning():
    model = tiny_model().eval()
    b = fake_batch()
    far = b["cond_tracks"].clone()
    far[:, :, :2] = far[:, :, :2] + 10.0  # conditioning far outside the object
    traj = model(b["points"][:, 2:18], far, b["cond_mask"], b["category"], 9)
    torch.testing.assert_close(traj, b["points"][:, None, 2:18].expand(-1, 10, -1, -1))


@pytest.mark.parametrize("forcing", [False, True])
def test_conditioning_overrides_carry_nearby_particles(forcing):
    """With every cell within cond_radius of the conditioning particle, every object
    particle moves with it (overridden grid velocities, B-spline weights summing to 1);
    with particle forcing, a particle within cond_radius does so whatever the grid."""
    torch.manual_seed(0)
    pos = torch.randn(2, 9, 3) * 0.2
    motion = torch.zeros(2, 9, 3)
    motion[:, 8] = torch.tensor([0.05, -0.02, 0.01])
    radius = 0.01 if forcing else 0.5  # box units: 0.5 covers the whole box
    model = TestPGND.perturbed(tiny_model(cond_radius=radius, particle_forcing=forcing))
    pos[:, 0] = pos[:, 8] + 0.001  # object particle 0 sits on the conditioning particle
    with torch.no_grad():
        disp = model.step(step_input(pos, 8, motion=motion))
    moved = slice(0, 1) if forcing else slice(0, 8)
    want = motion[:, 8:9].expand(-1, moved.stop, -1)
    torch.testing.assert_close(disp[:, moved], want, rtol=0, atol=1e-5)
    assert (disp[:, 8] == 0).all()  # conditioning rows are the rollout's
    if forcing:  # the others follow the perturbed grid, not the conditioning
        assert not torch.allclose(disp[:, 1:8], motion[:, 8:9].expand(-1, 7, -1), atol=1e-4)


def test_particles_stay_inside_the_box():
    model = TestPGND.perturbed(tiny_model())
    with torch.no_grad():
        for p in model.decoder.net[-1].parameters():
            p.fill_(5.0)  # large velocities push every particle into the walls
        pos = torch.randn(2, 12, 3)
        pos[0, 0] = torch.tensor([40.0, 0.0, 0.0])  # far outside: put onto the wall
        disp = model.step(step_input(pos, 11))
    c = model.cfg
    new = model.to_box(pos[:, :11] + disp[:, :11])
    lo, hi = c.clip_cells * c.dx, c.grid_size * c.dx - c.clip_cells * c.dx
    assert (new >= lo - 1e-5).all() and (new <= hi + 1e-5).all()
    assert torch.isfinite(disp).all()


def test_global_feature_variant():
    model = TestPGND.perturbed(tiny_model(radius=0.0))
    assert model.encoder.global_feat
    b = fake_batch()
    with torch.no_grad():
        traj = model(b["points"][:, :16], b["cond_tracks"], b["cond_mask"], b["category"], 3)
    assert traj.shape == (2, 4, 16, 3) and torch.isfinite(traj).all()


def test_object_particles_are_permutation_equivariant():
    model = TestPGND.perturbed(tiny_model())
    b = fake_batch()
    x = b["points"][:, 4:16]
    perm = torch.randperm(12, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        a = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 4)
        c = model(x[:, perm], b["cond_tracks"], b["cond_mask"], b["category"], 4)
    torch.testing.assert_close(c, a[:, :, perm], rtol=1e-5, atol=1e-6)


def test_padded_rows_do_not_enter_batch_norm_statistics():
    """In training mode the batch norms see the valid particles only: two padded slots
    holding garbage give what one padded slot of zeros gives."""
    model = TestPGND.perturbed(tiny_model()).train()
    pos = torch.randn(2, 10, 3) * 0.3
    pos[:, 8:] = 7.0
    valid = torch.ones(2, 10, dtype=torch.bool)
    valid[:, 8:] = False
    a = model.step(step_input(pos, 8, valid=valid))
    zeros = pos[:, :9].clone()
    zeros[:, 8] = 0.0
    b = model.step(step_input(zeros, 8, valid=valid[:, :9]))
    torch.testing.assert_close(a[:, :8], b[:, :8])
    assert a[:, :8].abs().amax() > 1e-4  # the perturbed model moves the particles


def test_loss_is_100_times_the_box_mse_summed_over_steps():
    model = tiny_model()
    g = torch.Generator().manual_seed(0)
    pred, target = torch.randn(2, 3, 8, 3, generator=g), torch.randn(2, 3, 8, 3, generator=g)
    loss, parts = model.loss(pred, target, pred[:, 0])
    s = model.cfg.box_scale
    per_step = [torch.nn.functional.mse_loss(s * pred[:, k], s * target[:, k]) for k in range(3)]
    torch.testing.assert_close(loss, 100.0 * sum(per_step))
    torch.testing.assert_close(parts["mse"], ((pred - target) ** 2).sum(-1).mean())
