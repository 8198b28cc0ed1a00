"""GBND: the shared baseline suite (tests/baselines/suite.py) plus its graph, loss and
rigid-blend dense output."""

from __future__ import annotations

import math

import pytest
import torch

from baselines.gbnd import (
    GBND,
    GBNDConfig,
    GBNDRunConfig,
    GBNDTask,
    blend_rigid,
    gbnd_adjacency,
    rigid_fits,
)
from baselines.rollout import ParticleDynamics
from pz_dataset.config import ConfigError, from_dict
from pz_train.task import load_run_config
from tests.baselines.suite import ROOT, BaselineSuite, fake_batch


class TestGBND(BaselineSuite):
    task = GBNDTask
    tiny = {"num_particles": 16, "hidden": 32, "edge_radius": 0.6}
    overfit_steps = 60  # the graph network needs more than 30 (x0.50 at 30, x0.22 at 60)


def tiny_model(seed: int = 0, **kw) -> GBND:
    torch.manual_seed(seed)
    cfg = GBNDConfig(**{"num_particles": 16, "hidden": 32, "edge_radius": 0.6, **kw})
    return TestGBND.perturbed(GBND(cfg))


# ------------------------------------------------------------------------------ configs
@pytest.mark.parametrize("name, hidden, batch, steps", [("gbnd", 128, 8, 20000),
                                                        ("gbnd_gpu", 512, 16, 100000)])
def test_shipped_configs(name, hidden, batch, steps):
    cfg = load_run_config(file=ROOT / "baselines" / "configs" / f"{name}.toml")
    assert isinstance(cfg, GBNDRunConfig) and cfg.task == "gbnd"
    m = cfg.model
    assert (m.num_particles, m.topk, m.propagation_steps, m.history_steps) == (100, 5, 3, 2)
    assert m.hidden == hidden and m.train_sampling == "fps"
    assert (cfg.batch_size, cfg.steps, cfg.rollout.train_steps) == (batch, steps, 5)
    assert cfg.rollout.num_frames == 10 and cfg.data.num_points >= m.num_particles
    o = cfg.optim
    assert (o.lr, o.weight_decay, tuple(o.betas), o.min_lr_ratio) == (1e-3, 0.0, (0.9, 0.999),
                                                                       1.0)
    assert m.edge_radius == GBNDConfig().edge_radius  # the scaled radius of the docs
    if hidden == 512:  # the original's size
        assert 2.5e6 < sum(p.numel() for p in GBND(m).parameters()) < 3.5e6


def test_config_errors_name_the_key():
    for bad, match in [({"model": {"rigid_neighbors": 2}}, "rigid_neighbors"),
                       ({"model": {"edge_radius": 0.0}}, "edge_radius"),
                       ({"model": {"topk": 0}}, "topk"),
                       ({"model": {"edge_length_weight": -1.0}}, "edge_length_weight"),
                       ({"model": {"train_sampling": "grid"}}, "train_sampling"),
                       ({"task": "particleformer"}, "task")]:
        with pytest.raises(ConfigError, match=match):
            from_dict(GBNDRunConfig, bad)


# -------------------------------------------------------------------------------- graph
def naive_adjacency(pos, valid, tool, radius, topk):
    """The edge rule written out pair by pair."""
    B, M, _ = pos.shape
    out = torch.zeros(B, M, M, dtype=torch.bool)

    def d2(b, i, j):
        return float((pos[b, i] - pos[b, j]).square().sum())

    for b in range(B):
        objects = [j for j in range(M) if valid[b, j] and not tool[b, j]]
        for i in range(M):
            if not valid[b, i]:
                continue
            near = sorted(objects, key=lambda j: (d2(b, i, j), j))[:topk]
            for j in range(M):
                if not valid[b, j] or (tool[b, i] and tool[b, j]):
                    continue
                if d2(b, i, j) >= radius * radius:
                    continue
                if not tool[b, i] and not tool[b, j] and j not in near:
                    continue
                out[b, i, j] = True
    return out


def test_adjacency_matches_a_naive_loop():
    g = torch.Generator().manual_seed(0)
    B, P, K = 3, 37, 3
    pos = torch.rand(B, P + K, 3, generator=g) * 2 - 1
    tool = torch.zeros(B, P + K, dtype=torch.bool)
    tool[:, P:] = True
    valid = torch.ones(B, P + K, dtype=torch.bool)
    valid[1, P + 2] = False
    valid[2, P + 1:] = False
    pos[~valid] = 0.0
    for radius, topk in [(0.6, 5), (0.35, 3), (5.0, 1)]:
        adj = gbnd_adjacency(pos, valid, tool, radius=radius, topk=topk)
        ref = naive_adjacency(pos, valid, tool, radius, topk)
        assert torch.equal(adj, ref), (radius, topk)
    adj = gbnd_adjacency(pos, valid, tool, radius=0.6, topk=5)
    obj = adj[:, :P, :P]
    assert obj.diagonal(dim1=1, dim2=2).all()  # every object particle has its self-edge
    assert obj.sum(dim=2).max() == 5 and obj.sum(dim=2).min() >= 1
    assert not adj[:, P:, P:].any()  # no tool-tool edges
    assert not adj[1, :, P + 2].any() and not adj[1, P + 2].any()  # padding: no edges
    near = (pos[:, :, None] - pos[:, None]).norm(dim=-1) < 0.6
    # both rules bind: top-k cuts pairs within the radius, the radius cuts top-k pairs
    assert (near[:, :P, :P] & ~obj).any()
    assert (gbnd_adjacency(pos, valid, tool, radius=0.1, topk=5)[:, :P, :P].sum(2) < 5).any()
    # a tool joins every valid object particle within the radius, both ways, beyond top-k
    tool_edges = adj[0, :P, P]
    assert torch.equal(tool_edges, near[0, :P, P]) and torch.equal(adj[0, P, :P], tool_edges)


def test_model_is_translation_invariant_and_permutation_equivariant():
    model = tiny_model()
    b = fake_batch()
    x = b["points"][:, :16]
    shift = torch.tensor([0.3, -0.2, 0.5])
    with torch.no_grad():
        a = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 6)
        moved = model(x + shift, b["cond_tracks"] + shift, b["cond_mask"], b["category"], 6)
        perm = torch.randperm(16, generator=torch.Generator().manual_seed(1))
        c = model(x[:, perm], b["cond_tracks"], b["cond_mask"], b["category"], 6)
    torch.testing.assert_close(moved, a + shift, rtol=0, atol=2e-5)
    torch.testing.assert_close(c, a[:, :, perm], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(a[:, -1], a[:, 0])


def test_conditioning_acts_through_edges_only():
    """A conditioning particle within the radius drives its neighbours; one beyond the
    radius of every particle has no edge and changes nothing."""
    model = tiny_model()
    b = fake_batch(tracks_real=2)
    x = b["points"][:, :16]
    with torch.no_grad():
        ref = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 4)
        far = b["cond_tracks"].clone()
        far[:, :, 2] = b["cond_tracks"][:, :, 0] + 50.0  # valid, moving, far from everything
        mask = b["cond_mask"].clone()
        mask[:, 2] = True
        again = model(x, far, mask, b["category"], 4)
        still = b["cond_tracks"].clone()
        still[:, :, 0] = still[:, :1, 0]  # the first track does not move
        other = model(x, still, b["cond_mask"], b["category"], 4)
    torch.testing.assert_close(again, ref, rtol=0, atol=0)
    assert (other - ref).abs().amax() > 1e-4


def test_fresh_model_predicts_no_motion():
    torch.manual_seed(0)
    model = GBND(GBNDConfig(num_particles=8, hidden=16))
    b = fake_batch()
    traj = model(b["points"][:, :8], b["cond_tracks"], b["cond_mask"], b["category"], 9)
    torch.testing.assert_close(traj, b["points"][:, None, :8].expand(-1, 10, -1, -1))


# --------------------------------------------------------------------------------- loss
def test_loss_is_mse_plus_edge_length():
    model = GBND(GBNDConfig(num_particles=2, hidden=8, edge_radius=0.5, edge_length_weight=0.3))
    particles = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]])  # (1, 2, 3)
    pred = torch.tensor([[[[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]],
                          [[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]]]])  # (1, 2 steps, 2, 3)
    target = particles[:, None].expand(-1, 2, -1, -1)
    loss, parts = model.loss(pred, target, particles)
    # edge lengths 0.2 and 0.1 against 0.1 at rest, over 2 edges (both directions) x 2 steps
    torch.testing.assert_close(parts["edge_length"], torch.tensor(0.01 / 2))
    torch.testing.assert_close(parts["mse"], torch.tensor((0.01 + 0.02) / 4))
    torch.testing.assert_close(loss, parts["mse"] + 0.3 * parts["edge_length"])
    # a rigid motion keeps every edge length; beyond the radius there is no edge
    rot = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    turned = (particles @ rot.T + 0.3)[:, None]
    assert float(model.edge_length_loss(turned, particles)) < 1e-10
    apart = particles * 10
    assert float(model.edge_length_loss(apart[:, None] * 2, apart)) == 0.0
    pred.requires_grad_(True)
    model.loss(pred, target, particles)[0].backward()
    assert torch.isfinite(pred.grad).all()


# ------------------------------------------------------------------------ dense output
def rotation(axis: torch.Tensor, angle: float) -> torch.Tensor:
    """Rodrigues' rotation matrix (float64)."""
    a = axis.double() / axis.double().norm()
    k = torch.tensor([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]],
                     dtype=torch.float64)
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def rigid_scene(*, planar: bool, seed: int = 0, T: int = 8):
    """Particles, their rigid-motion tracks, conditioning tracks (two real, one padded
    slot of garbage) and dense points, with the true dense tracks."""
    g = torch.Generator().manual_seed(seed)
    B, P, N = 2, 40, 300
    particles = torch.rand(B, P, 3, generator=g, dtype=torch.float64) * 2 - 1
    points = torch.rand(B, N, 3, generator=g, dtype=torch.float64) * 2 - 1
    if planar:  # a sheet: every neighbourhood has rank 2
        particles[..., 2] = 0.0
        points[..., 2] = 0.0
    axes = torch.randn(B, 3, generator=g)
    speed = torch.randn(B, 3, generator=g, dtype=torch.float64) * 0.05

    def rot_at(t: int) -> torch.Tensor:  # (B, 3, 3): frame 0 -> frame t
        return torch.stack([rotation(axes[b], 0.15 * t) for b in range(B)])

    def move(x: torch.Tensor) -> torch.Tensor:  # (B, n, 3) -> (B, T, n, 3)
        return torch.stack([x @ rot_at(t).transpose(1, 2) + speed[:, None] * t
                            for t in range(T)], dim=1)

    tracks = move(particles)
    cond = torch.full((B, T, 3, 3), 7.0, dtype=torch.float64)
    cond[:, :, :2] = move(points[:, :2])
    mask = torch.tensor([[True, True, False]] * B)
    return particles, tracks, cond, mask, points, move(points), rot_at


@pytest.mark.parametrize("planar", [False, True])
def test_rigid_blend_reproduces_a_rigid_motion_for_every_point(planar):
    particles, tracks, cond, mask, points, truth, _ = rigid_scene(planar=planar)
    model = GBND(GBNDConfig(num_particles=40, hidden=8))
    dense = model.densify(points.float(), particles.float(), tracks.float(), cond.float(), mask)
    assert dense.shape == truth.shape and dense.dtype == torch.float32
    torch.testing.assert_close(dense.double(), truth, rtol=0, atol=2e-5)
    exact = model.densify(points, particles, tracks, cond, mask)  # float64 in, float64 out
    torch.testing.assert_close(exact, truth, rtol=0, atol=1e-10)
    # the shared blend of displacements is not exact under rotation: the test can fail
    idw = ParticleDynamics.densify(model, points, particles, tracks, cond, mask)
    assert (idw.double() - truth).norm(dim=-1).amax() > 1e-3


def test_rigid_fits_and_blend():
    particles, tracks, _, _, points, truth, rot_at = rigid_scene(planar=False)
    valid = torch.ones(particles.shape[:2], dtype=torch.bool)
    rot = rigid_fits(tracks[:, 0], tracks[:, 3], valid, k=5)
    true_rot = rot_at(3)  # (B, 3, 3)
    torch.testing.assert_close(rot, true_rot[:, None].expand_as(rot), rtol=0, atol=1e-10)
    torch.testing.assert_close(torch.linalg.det(rot), torch.ones(rot.shape[:2],
                                                                 dtype=torch.float64))
    moved = blend_rigid(points, tracks[:, 0], tracks[:, 3], rot, valid, k=4, power=2.0)
    torch.testing.assert_close(moved, truth[:, 3], rtol=0, atol=1e-10)
    # a point on a particle takes that particle's transform: it lands on the particle
    on = blend_rigid(tracks[:, 0, :5], tracks[:, 0], tracks[:, 3], rot, valid, k=4, power=2.0)
    torch.testing.assert_close(on, tracks[:, 3, :5], rtol=0, atol=1e-10)
    # collinear neighbourhoods leave the rotation undetermined: the identity
    line = torch.linspace(0, 1, 6, dtype=torch.float64)[None, :, None] * torch.tensor(
        [1.0, 2.0, 0.5], dtype=torch.float64)
    eye = rigid_fits(line, line @ true_rot[0].T, torch.ones(1, 6, dtype=torch.bool), k=5)
    torch.testing.assert_close(eye, torch.eye(3, dtype=torch.float64).expand(1, 6, 3, 3))


def test_dense_output_is_described_for_the_card():
    model = GBND(GBNDConfig(num_particles=8, hidden=8))
    assert "rigid" in model.dense_output_description()
    assert "rigid" not in ParticleDynamics.dense_output_description(model)
