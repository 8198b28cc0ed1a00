"""PTv3: the shared baseline suite (tests/baselines/suite.py), its space-filling curves,
serialization, pooling, patch attention and voxel-hash convolution."""

from __future__ import annotations

import itertools

import pytest
import torch
import torch.nn.functional as F

from baselines import curves
from baselines.ptv3 import (
    SPARSE_CONVS,
    Pooling,
    PTv3,
    PTv3Config,
    PTv3RunConfig,
    PTv3Task,
    SerializedLevel,
    Unpooling,
    VoxelConv,
    patch_attention,
    pool,
    serialize,
)
from baselines.rollout import ROLE_CONDITIONING, StepInput
from pz_dataset.config import ConfigError, from_dict
from pz_train.task import load_run_config
from tests.baselines.suite import ROOT, BaselineSuite, fake_batch

TINY = {"num_particles": 16, "grid_size": 0.2, "stem_kernel": 3,
        "enc_depths": [1, 1, 1], "enc_channels": [8, 16, 16], "enc_heads": [1, 2, 2],
        "enc_patch_size": [8, 8, 8], "dec_depths": [1, 1], "dec_channels": [8, 16],
        "dec_heads": [1, 2], "dec_patch_size": [8, 8]}


class TestPTv3(BaselineSuite):
    task = PTv3Task
    tiny = TINY


def tiny_model(**kw) -> PTv3:
    return PTv3(from_dict(PTv3Config, {**TINY, **kw}))


def full_grid(depth: int) -> torch.Tensor:
    side = torch.arange(1 << depth)
    return torch.cartesian_prod(side, side, side)  # (8**depth, 3) int64


# ------------------------------------------------------------------------ the curves
def naive_morton(c: torch.Tensor, depth: int) -> torch.Tensor:
    code = torch.zeros(c.shape[0], dtype=torch.long)
    for bit in range(depth):
        for axis in range(3):
            code |= ((c[:, axis] >> bit) & 1) << (3 * bit + 2 - axis)
    return code


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
@pytest.mark.parametrize("curve", ["z", "hilbert"])
def test_codes_are_a_bijection_of_the_grid(curve, depth):
    cells = full_grid(depth)
    enc, dec = ((curves.z_order_encode, curves.z_order_decode) if curve == "z"
                else (curves.hilbert_encode, curves.hilbert_decode))
    code = enc(cells, depth)
    assert torch.equal(code.sort().values, torch.arange(8 ** depth))
    assert torch.equal(dec(code, depth), cells)


@pytest.mark.parametrize("depth", [1, 2, 3, 4])
def test_consecutive_hilbert_cells_are_grid_neighbours(depth):
    path = curves.hilbert_decode(torch.arange(8 ** depth), depth)  # (8**d, 3) in curve order
    steps = (path[1:] - path[:-1]).abs().sum(-1)
    assert torch.equal(steps, torch.ones_like(steps))
    assert torch.equal(path[0], torch.zeros(3, dtype=torch.long))  # starts at the corner
    # z-order, by contrast, jumps
    z = curves.z_order_decode(torch.arange(8 ** depth), depth)
    assert depth == 1 or (z[1:] - z[:-1]).abs().sum(-1).max() > 1


def test_z_order_is_bit_interleaving_x_first():
    g = torch.Generator().manual_seed(0)
    cells = torch.randint(0, 1 << 16, (500, 3), generator=g)
    torch.testing.assert_close(curves.z_order_encode(cells, 16), naive_morton(cells, 16),
                               rtol=0, atol=0)
    assert int(curves.z_order_encode(torch.tensor([[1, 0, 0]]), 1)) == 4


@pytest.mark.parametrize("order", curves.ORDERS)
def test_codes_nest_parent_cells(order):
    """code >> 3 is the parent cell's code one level up: serialized pooling's premise."""
    for depth in (2, 3, 5, 16):
        g = torch.Generator().manual_seed(depth)
        cells = torch.randint(0, 1 << depth, (400, 3), generator=g)
        fine = curves.encode(cells, depth, order)
        assert torch.equal(fine >> 3, curves.encode(cells >> 1, depth - 1, order))
        assert int(fine.max()) < 8 ** depth and int(fine.min()) >= 0


def test_deep_round_trip_and_trans_orders():
    g = torch.Generator().manual_seed(1)
    cells = torch.randint(0, 1 << 16, (1000, 3), generator=g)
    assert torch.equal(curves.hilbert_decode(curves.hilbert_encode(cells, 16), 16), cells)
    swapped = cells[:, [1, 0, 2]]
    assert torch.equal(curves.encode(cells, 16, "hilbert-trans"),
                       curves.hilbert_encode(swapped, 16))
    assert torch.equal(curves.encode(cells, 16, "z-trans"), curves.z_order_encode(swapped, 16))


def test_curve_errors():
    with pytest.raises(ValueError, match="depth"):
        curves.hilbert_encode(torch.zeros(2, 3, dtype=torch.long), 17)
    with pytest.raises(ValueError, match="int64"):
        curves.z_order_encode(torch.zeros(2, 3, dtype=torch.int32), 4)
    with pytest.raises(ValueError, match="order"):
        curves.encode(torch.zeros(2, 3, dtype=torch.long), 4, "peano")


# ------------------------------------------------------- serialization and pooling
def two_scenes(n0: int = 37, n1: int = 23, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    pos = torch.randn(n0 + n1, 3, generator=g) * 0.5
    batch = torch.cat([torch.zeros(n0, dtype=torch.long), torch.ones(n1, dtype=torch.long)])
    perm = torch.randperm(n0 + n1, generator=g)  # scenes interleaved in the input
    return pos[perm], batch[perm]


def test_serialize_quantizes_per_scene_and_orders_scene_by_scene():
    pos, batch = two_scenes()
    lvl = serialize(pos, batch, 2, 0.1, curves.ORDERS)
    assert lvl.codes.shape == (4, 60) and lvl.order.shape == (4, 60)
    assert int(lvl.cells.min()) == 0 and int(lvl.cells.max()) < 1 << lvl.depth
    for s in (0, 1):
        lo = pos[batch == s].min(0).values
        assert torch.equal(lvl.cells[batch == s], ((pos[batch == s] - lo) / 0.1).floor().long())
    for o in range(4):
        ordered = lvl.batch[lvl.order[o]]
        assert torch.equal(ordered, ordered.sort().values)  # scene 0 first, contiguous
        assert torch.equal(lvl.codes[o, lvl.order[o]], lvl.codes[o].sort().values)
    assert lvl.counts.tolist() == [37, 23]
    with pytest.raises(ValueError, match="grid_size"):
        serialize(pos * 1e4, batch, 2, 1e-3, curves.ORDERS)


def test_pooling_merges_parent_cells_and_unpooling_restores_the_points():
    pos, batch = two_scenes(200, 90)
    fine = serialize(pos, batch, 2, 0.25, curves.ORDERS)
    coarse, cluster = pool(fine)
    Nc = coarse.num_points
    assert cluster.shape == (290,) and int(cluster.max()) == Nc - 1
    # one coarse point per occupied (scene, parent cell), holding its children
    parents = {(int(b), *map(int, c >> 1)) for b, c in zip(batch, fine.cells, strict=True)}
    assert Nc == len(parents) < 290
    assert torch.equal(coarse.cells[cluster], fine.cells >> 1)
    assert torch.equal(coarse.batch[cluster], batch)
    assert coarse.depth == fine.depth - 1
    assert torch.equal(coarse.codes, torch.stack([
        (coarse.batch << 3 * coarse.depth) | curves.encode(coarse.cells, coarse.depth, o)
        for o in curves.ORDERS]))
    C = 6
    x = torch.randn(290, C, generator=torch.Generator().manual_seed(2))
    down, up = Pooling(C, 8), Unpooling(8, C, 5)
    y = down(x, cluster, Nc)
    assert y.shape == (Nc, 8)
    h = down.proj(x)
    naive = torch.stack([h[cluster == i].max(0).values for i in range(Nc)])
    torch.testing.assert_close(y, down.norm(naive))
    back = up(y, x, cluster)
    assert back.shape == (290, 5)
    torch.testing.assert_close(back, up.proj_skip(x) + up.proj(y)[cluster])
    # pooling down to one cell per scene, then it stays
    lvl = fine
    for _ in range(fine.depth + 2):
        lvl, _ = pool(lvl)
    assert lvl.depth == 0 and lvl.counts.tolist() == [1, 1]


def test_conv_table_against_a_naive_lookup():
    pos, batch = two_scenes(60, 40, seed=3)
    lvl = serialize(pos, batch, 2, 0.25, curves.ORDERS)
    inv, nbr, per_cell, V, one_per_cell = lvl.conv_table(3)
    dst, src, taps = lvl.conv_pairs(3)
    assert not one_per_cell and V < len(batch)
    cells = {}
    for i, (b, c) in enumerate(zip(batch.tolist(), lvl.cells.tolist(), strict=True)):
        cells.setdefault((b, *c), set()).add(i)
    assert V == len(cells) and nbr.shape == (V, 27)
    assert sorted(per_cell.tolist()) == sorted(len(v) for v in cells.values())
    head = {}
    for i in range(len(batch)):  # the voxel index of each occupied cell
        head[(int(batch[i]), *lvl.cells[i].tolist())] = int(inv[i])
    offsets = list(itertools.product((-1, 0, 1), repeat=3))
    for key, v in head.items():
        for j, off in enumerate(offsets):
            want = head.get((key[0], key[1] + off[0], key[2] + off[1], key[3] + off[2]), V)
            assert int(nbr[v, j]) == want
    offs = [o for o, n in taps for _ in range(n)]
    pairs = {(o, int(d), int(s)) for o, d, s in zip(offs, dst, src, strict=True)}
    assert len(pairs) == len(offs)
    assert pairs == {(o, v, int(nbr[v, o])) for v in range(V) for o in range(27)
                     if int(nbr[v, o]) < V}


# ------------------------------------------------------------------ patch attention
def level_of(counts: list[int], seed: int = 0) -> SerializedLevel:
    pos, batch = two_scenes(*counts, seed=seed)
    return serialize(pos, batch, 2, 0.1, curves.ORDERS)


def qkv(n: int, heads: int = 2, d: int = 4, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(n, heads, d, generator=g) for _ in range(3)]


def test_patch_attention_with_one_patch_is_full_attention():
    lvl = level_of([9, 5])
    q, k, v = qkv(14)
    out = patch_attention(q, k, v, lvl.patches(2, 64))  # one patch per scene (one padded)
    for s in (0, 1):
        idx = (lvl.batch == s).nonzero().squeeze(1)
        full = F.scaled_dot_product_attention(*(t[idx].transpose(0, 1) for t in (q, k, v)))
        torch.testing.assert_close(out[idx], full.transpose(0, 1))


def test_patches_cover_each_point_once_in_serialized_runs():
    lvl = level_of([37, 23])
    K = 8
    for o in range(4):
        p = lvl.patches(o, K)
        assert p.index.shape == (5 + 3, K) and not p.padded and p.valid.all()
        written = p.index[p.primary]
        assert torch.equal(written.sort().values, torch.arange(60))
        # each point's writing slot holds that point, and it is a primary slot
        assert torch.equal(p.index.reshape(-1)[p.slot], torch.arange(60))
        assert p.primary.reshape(-1)[p.slot].all()
        order = lvl.order[o].tolist()
        rank = {i: r for r, i in enumerate(order)}
        for row in p.index.tolist():
            scenes = {int(lvl.batch[i]) for i in row}
            assert len(scenes) == 1  # a patch never crosses scenes
            ranks = sorted(rank[i] for i in row)
            assert ranks == list(range(ranks[0], ranks[0] + K))  # K consecutive points
        # the last patch of scene 0 (37 points) is its last 8 points
        assert sorted(rank[i] for i in p.index[4].tolist()) == list(range(29, 37))


def test_patch_attention_equals_a_loop_over_patches():
    lvl = level_of([37, 23], seed=1)
    q, k, v = qkv(60, seed=4)
    p = lvl.patches(3, 8)
    out = patch_attention(q, k, v, p)
    ref = torch.empty_like(q)
    for row, prim in zip(p.index, p.primary, strict=True):
        o = F.scaled_dot_product_attention(*(t[row].transpose(0, 1) for t in (q, k, v)))
        ref[row[prim]] = o.transpose(0, 1)[prim]
    torch.testing.assert_close(out, ref)


# ------------------------------------------------------------------------ the model
def test_shipped_configs():
    cpu = load_run_config(file=ROOT / "baselines" / "configs" / "ptv3.toml")
    gpu = load_run_config(file=ROOT / "baselines" / "configs" / "ptv3_gpu.toml")
    assert isinstance(cpu, PTv3RunConfig) and isinstance(gpu, PTv3RunConfig)
    g = gpu.model
    assert g.enc_depths == (2, 2, 2, 6, 2) and g.enc_channels == (32, 64, 128, 256, 512)
    assert g.enc_heads == (2, 4, 8, 16, 32) and g.dec_channels == (64, 64, 128, 256)
    assert g.enc_patch_size == (1024,) * 5 and g.drop_path == 0.3
    assert g.num_particles == gpu.data.num_points == 2048  # every point predicted directly
    c = cpu.model
    assert len(c.enc_depths) == 5 and c.enc_channels == tuple(x // 2 for x in g.enc_channels)
    assert c.num_particles <= cpu.data.num_points
    assert cpu.rollout.train_steps == gpu.rollout.train_steps == 5
    n_cpu = sum(p.numel() for p in PTv3(c).parameters())
    assert 4.0e6 < n_cpu < 8.0e6, n_cpu


def test_config_errors_name_the_key():
    for bad, match in [({"enc_depths": [1, 1]}, "one entry per stage"),
                       ({"dec_depths": [1]}, "dec_depths"),
                       ({"enc_heads": [3, 2, 2]}, "divisible"),
                       ({"orders": ["z", "peano"]}, "orders"),
                       ({"cpe_kernel": 4}, "odd"),
                       ({"sparse_conv": "dense"}, "sparse_conv")]:
        with pytest.raises(ConfigError, match=match):
            from_dict(PTv3Config, {**TINY, **bad})


def test_fresh_model_predicts_no_motion_and_sees_roles_and_motion():
    torch.manual_seed(0)
    model = tiny_model()
    b = fake_batch()
    x = b["points"][:, :16]
    traj = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 9)
    torch.testing.assert_close(traj, x[:, None].expand(-1, 10, -1, -1))
    seen = []
    step = model.step
    model.step = lambda inp: seen.append(inp) or step(inp)
    model(x, b["cond_tracks"], b["cond_mask"], b["category"], 1)
    inp: StepInput = seen[0]
    f = model.features(inp)  # (B, M, in_channels)
    assert f.shape == (2, 19, model.in_channels) and model.in_channels == 3 + 9 + 1 + 3
    torch.testing.assert_close(f[:, 16:, 3:6], inp.motion[:, 16:] / model.cfg.motion_scale)
    assert torch.equal(f[:, :, 12], (inp.role == ROLE_CONDITIONING).float())


def test_given_motion_changes_the_prediction():
    """The given displacement of the conditioning particles moves the object particles."""
    torch.manual_seed(0)
    model = TestPTv3.perturbed(tiny_model())
    b = fake_batch()
    x = b["points"][:, :16]
    with torch.no_grad():
        a = model(x, b["cond_tracks"], b["cond_mask"], b["category"], 2)
        cond = b["cond_tracks"].clone()
        cond[:, 1:, :2] += 0.3
        c = model(x, cond, b["cond_mask"], b["category"], 2)
    assert (a[:, 1] - c[:, 1]).abs().amax() > 1e-4


def test_points_sharing_a_cell_stay_distinct():
    torch.manual_seed(0)
    model = TestPTv3.perturbed(tiny_model(grid_size=10.0))  # every particle in one cell
    b = fake_batch()
    with torch.no_grad():
        traj = model(b["points"][:, :16], b["cond_tracks"], b["cond_mask"], b["category"], 1)
    disp = traj[:, 1] - traj[:, 0]
    assert (disp[:, 1:] - disp[:, :1]).abs().amax() > 1e-5


@pytest.mark.parametrize("impl", SPARSE_CONVS)
def test_voxel_conv_against_a_naive_loop(impl):
    """One point per cell: a submanifold convolution (sum over occupied neighbours of
    W_offset f) plus the per-point term; shared cells average their points first."""
    pos, batch = two_scenes(50, 30, seed=5)
    lvl = serialize(pos, batch, 2, 0.3, curves.ORDERS)
    torch.manual_seed(0)
    conv = VoxelConv(4, 3, 3, impl=impl)
    x = torch.randn(80, 4, generator=torch.Generator().manual_seed(6))
    with torch.no_grad():
        out = conv(x, lvl)
    key = [(int(b), *lvl.cells[i].tolist()) for i, b in enumerate(batch)]
    mean = {k: x[[i for i, kk in enumerate(key) if kk == k]].mean(0) for k in set(key)}
    assert len(mean) < 80  # some cells hold several points
    offsets = list(itertools.product((-1, 0, 1), repeat=3))
    for i, k in enumerate(key):
        want = conv.bias + x[i] @ conv.self_weight.weight.T
        for o, (dx, dy, dz) in enumerate(offsets):
            nb = (k[0], k[1] + dx, k[2] + dy, k[3] + dz)
            if nb in mean:
                want = want + mean[nb] @ conv.weight[o]
        torch.testing.assert_close(out[i], want.detach(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("grid, kernel", [(0.3, 3), (0.3, 5), (0.02, 3)])
def test_sparse_conv_ways_agree_in_values_and_gradients(grid, kernel):
    """"gather" and "offsets" compute the same sums and the same gradients, with shared
    cells (grid 0.3) and with one point per cell (grid 0.02: the index_copy path)."""
    pos, batch = two_scenes(70, 45, seed=8)
    lvl = serialize(pos, batch, 2, grid, curves.ORDERS)
    assert lvl.conv_table(kernel).one_per_cell == (grid == 0.02)
    x = torch.randn(115, 6, generator=torch.Generator().manual_seed(9))
    outs, grads = [], []
    for impl in SPARSE_CONVS:
        torch.manual_seed(1)
        conv = VoxelConv(6, 5, kernel, impl=impl)
        xi = x.clone().requires_grad_(True)
        y = conv(xi, lvl)
        (y * torch.arange(5.0)).sum().backward()
        outs.append(y.detach())
        grads.append((xi.grad, conv.weight.grad, conv.bias.grad))
    torch.testing.assert_close(outs[0], outs[1], rtol=1e-5, atol=1e-6)
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="impl must be one of"):
        VoxelConv(6, 5, 3, impl="dense")


def test_model_outputs_do_not_depend_on_the_sparse_conv_way():
    outs = []
    for impl in SPARSE_CONVS:
        torch.manual_seed(0)
        model = TestPTv3.perturbed(tiny_model(sparse_conv=impl, grid_size=0.3)).eval()
        b = fake_batch()
        with torch.no_grad():
            outs.append(model(b["points"][:, :16], b["cond_tracks"], b["cond_mask"],
                              b["category"], 3))
    torch.testing.assert_close(outs[0], outs[1], rtol=1e-4, atol=1e-5)
    assert (outs[0][:, 1:] - outs[0][:, :1]).abs().amax() > 1e-4


def test_gather_conv_gradient_is_the_flipped_gather():
    """The "gather" convolution's hand-written backward (a gather over the symmetric
    neighbour table with the flipped kernel, no scatter) against finite differences."""
    from baselines.ptv3 import _GatherConv

    pos, batch = two_scenes(30, 20, seed=11)
    lvl = serialize(pos, batch, 2, 0.3, curves.ORDERS)
    table = lvl.conv_table(3)
    g = torch.Generator().manual_seed(12)
    cell = torch.randn(table.num_cells, 3, dtype=torch.float64, generator=g, requires_grad=True)
    w = torch.randn(27, 3, 2, dtype=torch.float64, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(lambda c, k: _GatherConv.apply(c, k, table.nbr), (cell, w))
