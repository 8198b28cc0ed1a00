"""The PointZero reference model: shapes, objectives, sampler, checkpoints, training,
post-training recipes, benchmark entries (tiny size, CPU)."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import torch

from benchmarks.harness import run_model
from pz_dataset.config import deep_merge, from_dict
from pz_dataset.io.reader import open_dataset
from pz_train.checkpoint import (
    flatten_optimizer_state,
    load_checkpoint,
    resolve_checkpoint,
    unflatten_optimizer_state,
)
from reference_model import ModelConfig, ObjectiveConfig, PointZero, TrainConfig
from reference_model.build import model_from_checkpoint
from reference_model.config import MAX_COND_TRACKS, resolve_model_config
from reference_model.lora import apply_lora, lora_parameters, lora_trainable, merge_lora
from reference_model.objectives import (
    frame_weights,
    sample,
    sample_times,
    time_grid,
    training_loss,
    weighted_mse,
)
from reference_model.train import Trainer, lr_factor

T = 10


def fake_batch(B: int = 2, N: int = 48, *, seed: int = 1, image: int = 28,
               tracks_real: int = 2) -> dict[str, torch.Tensor]:
    """Rigidly moving random clouds in normalized units, as the loader's keys."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(B, N, 3, generator=g) * 0.5
    vel = torch.randn(B, 1, 3, generator=g) * 0.1
    tracks = torch.stack([pts + vel * k + 0.02 * k * torch.sin(3 * pts) for k in range(T)], 1)
    cond = torch.zeros(B, T, 3, 3)
    cond[:, :, :tracks_real] = tracks[:, :, :tracks_real]
    return {"points": pts, "tracks": tracks, "cond_tracks": cond,
            "cond_mask": (torch.arange(3) < tracks_real).expand(B, 3).clone(),
            "image": torch.randint(0, 256, (B, 3, image, image), dtype=torch.uint8, generator=g)}


def tiny(**kw) -> ModelConfig:
    return ModelConfig(size="tiny", image_size=kw.pop("image_size", 28), **kw)


def denoiser(model: PointZero, batch: dict[str, torch.Tensor]):
    r = batch["points"].repeat(1, 1, T - 1)
    return lambda x_t, t: (model(batch, x_t, t)["out"], r)


def target_of(batch: dict[str, torch.Tensor]) -> torch.Tensor:
    return batch["tracks"][:, 1:].permute(0, 2, 1, 3)


# ------------------------------------------------------------------ model shapes


@pytest.mark.parametrize("visual", ["none", "scratch", "dinov2"])
def test_forward_shapes(visual):
    torch.manual_seed(0)
    model = PointZero(tiny(visual=visual))
    b = fake_batch()
    ctx = model.encode(b)
    nv = resolve_model_config(model.cfg).visual_tokens if visual != "none" else 0
    assert ctx.tokens.shape == (2, 48 + T * 3 + nv, 64)
    assert ctx.mask is not None and ctx.mask.sum(1).tolist() == [48 + T * 2 + nv] * 2
    out = model(b, torch.zeros(2, 48, T - 1, 3), torch.rand(2))["out"]
    assert out.shape == (2, 48, T - 1, 3)
    assert torch.count_nonzero(out) == 0  # zero-initialized head


def test_padded_condition_slots_are_ignored():
    torch.manual_seed(0)
    model = PointZero(tiny(visual="none"))
    torch.nn.init.normal_(model.head.weight, std=0.1)
    b = fake_batch(tracks_real=1)
    x, t = torch.randn(2, 48, T - 1, 3), torch.rand(2)
    ref = model(b, x, t)["out"]
    b2 = dict(b, cond_tracks=b["cond_tracks"].clone())
    b2["cond_tracks"][:, :, 1:] = 5.0  # garbage in the masked slots
    torch.testing.assert_close(model(b2, x, t)["out"], ref)


def test_size_presets_and_loader_constants():
    from pz_dataset.loader import MAX_COND_TRACKS as LOADER_MAX

    assert MAX_COND_TRACKS == LOADER_MAX
    s, b = resolve_model_config(ModelConfig(size="small")), resolve_model_config(ModelConfig(
        size="base"))
    assert (s.width, s.heads, s.depth, b.width, b.heads, b.depth) == (384, 6, 6, 768, 12, 12)
    assert (b.perceiver_layers, b.visual_tokens, s.dinov2_variant, b.dinov2_variant) == (
        3, 4, "vits14", "vitb14")
    from reference_model.params import parameter_breakdown, parameter_table

    small = parameter_breakdown("small", "dinov2")
    assert 40e6 < small["total"] < 48e6  # the paper's Small: 45M (docs explain the gap)
    assert "| base | 768 / 12 / 12 |" in parameter_table()


# ------------------------------------------------------------ objectives, sampler


def test_frame_weights_and_weighted_mse():
    w = frame_weights(T)
    tau = np.arange(2, T + 1)
    np.testing.assert_allclose(w.numpy(), 0.1 + 0.9 * ((tau - 1) / T) ** 2, rtol=1e-6)
    u = torch.zeros(1, 2, T - 1, 3)
    u[0, 0, -1] = torch.tensor([1.0, 2.0, 2.0])  # |u|^2 = 9 at tau = T, point 0 only
    expect = (w[-1] * 9 / (3 * (T - 1))) / 2  # mean over the 2 points
    assert math.isclose(float(weighted_mse(u, w)), float(expect), rel_tol=1e-6)


def test_time_sampling_and_grid():
    cfg = ObjectiveConfig(t_mu=-0.8, t_sigma=0.8, p_t0=0.2)
    t = sample_times(20000, cfg, generator=torch.Generator().manual_seed(0), device="cpu")
    assert abs(float((t == 0).float().mean()) - 0.2) < 0.015
    pos = t[t > 0]
    assert abs(float(pos.median()) - 1 / (1 + math.exp(0.8))) < 0.01  # sigmoid(mu)
    g = time_grid(4, -3.0, 1.0)
    assert g[0] == 0.0 and g[-1] == 1.0 and len(g) == 5
    assert all(a < b for a, b in zip(g[:-1], g[1:], strict=True))
    assert math.isclose(g[2], 1 / (1 + math.exp(3.0)), rel_tol=1e-9)  # median = sigmoid(mu)


@pytest.mark.parametrize("kind", ["reg", "fm", "jit"])
def test_overfit_one_batch(kind):
    torch.manual_seed(0)
    model = PointZero(tiny(visual="none"))
    cfg = ObjectiveConfig(kind=kind)
    b = fake_batch()
    net, tgt = denoiser(model, b), target_of(b)

    def evaluate() -> float:  # the same t and noise draws before and after
        g = torch.Generator().manual_seed(5)
        with torch.no_grad():
            return sum(float(training_loss(net, tgt, cfg, generator=g)[0]) for _ in range(6)) / 6

    before = evaluate()
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    for _ in range(50):
        loss, _ = training_loss(net, tgt, cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = evaluate()
    assert after < 0.5 * before, (before, after)


def test_jit_velocity_clip_and_fm_target():
    b = fake_batch(B=1, N=8)
    tgt = target_of(b)
    seen = {}

    def net(x_t, t):
        seen["x_t"], seen["t"] = x_t, t
        return tgt.clone(), b["points"].repeat(1, 1, T - 1)  # a perfect x / v guess

    jit = ObjectiveConfig(kind="jit", x_offset=False, p_t0=0.0)
    loss, _ = training_loss(net, tgt, jit, generator=torch.Generator().manual_seed(0))
    assert float(loss) == 0.0
    fm = ObjectiveConfig(kind="fm", p_t0=1.0)  # t = 0: x_t is the pure source noise
    loss, _ = training_loss(net, tgt, fm, generator=torch.Generator().manual_seed(0))
    eps = seen["x_t"]
    assert torch.all(seen["t"] == 0)
    w = frame_weights(T)
    torch.testing.assert_close(loss, weighted_mse(tgt - (tgt - eps), w))


def test_euler_sampler_integrates_a_known_flow():
    target = torch.randn(2, 5, T - 1, 3)

    def exact_x(x_t, t):  # JiT with a perfect x prediction reaches the target
        return target, torch.zeros(2, 5, 3 * (T - 1))

    out = sample(exact_x, torch.randn(2, 5, T - 1, 3) * 0.2,
                 ObjectiveConfig(kind="jit", x_offset=False))
    torch.testing.assert_close(out, target)


# ---------------------------------------------------------------------- LoRA


def test_lora_trains_only_adapters():
    torch.manual_seed(0)
    model = PointZero(tiny(visual="none"))
    torch.nn.init.normal_(model.head.weight, std=0.05)
    wrapped = apply_lora(model, rank=4, alpha=8.0)
    assert "blocks.0.self_attn.qkv" in wrapped and "blocks.1.mlp.fc2" in wrapped
    n = lora_trainable(model)
    names = {k for k, p in model.named_parameters() if p.requires_grad}
    assert names == {k for k, _ in lora_parameters(model)} and n == sum(
        p.numel() for _, p in lora_parameters(model))
    base = {k: v.clone() for k, v in model.state_dict().items() if "lora_" not in k}
    b = fake_batch()
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    for _ in range(3):
        loss, _ = training_loss(denoiser(model, b), target_of(b), ObjectiveConfig(kind="reg"))
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = model.state_dict()
    assert all(torch.equal(after[k], v) for k, v in base.items())
    assert any(torch.count_nonzero(p) for k, p in lora_parameters(model) if k.endswith("lora_B"))
    x, t = torch.randn(2, 48, T - 1, 3), torch.rand(2)
    with torch.no_grad():
        ref = model(b, x, t)["out"]
        assert merge_lora(model) == len(wrapped)
        torch.testing.assert_close(model(b, x, t)["out"], ref, atol=1e-5, rtol=1e-4)


# ----------------------------------------------------------- checkpoints, schedule


def test_optimizer_state_round_trip():
    p = torch.nn.Parameter(torch.randn(3, 2))
    opt = torch.optim.AdamW([p], lr=0.1, betas=(0.8, 0.9))
    p.grad = torch.randn(3, 2)
    opt.step()
    tensors, meta = flatten_optimizer_state(opt.state_dict())
    back = unflatten_optimizer_state(tensors, meta)
    assert back["param_groups"][0]["betas"] == (0.8, 0.9)
    assert torch.equal(back["state"][0]["exp_avg"], opt.state_dict()["state"][0]["exp_avg"])


def test_lr_schedule():
    f = [lr_factor(s, total=100, warmup=10, min_ratio=0.1) for s in range(101)]
    assert math.isclose(f[0], 0.1) and math.isclose(f[9], 1.0) and math.isclose(f[10], 1.0)
    assert math.isclose(f[100], 0.1) and all(a >= b for a, b in zip(f[10:], f[11:], strict=False))



def test_scheduler_built_at_a_step_continues_the_schedule():
    from types import SimpleNamespace

    from pz_train.trainer import build_optimizer, build_scheduler

    optim = SimpleNamespace(lr=1e-3, betas=(0.9, 0.99), weight_decay=0.01, warmup_steps=3,
                            min_lr_ratio=0.1)
    model = torch.nn.Linear(3, 2)
    a = build_optimizer(model, optim, torch.device("cpu"))
    sa = build_scheduler(a, optim, total_steps=10)
    for _ in range(4):
        a.step()
        sa.step()
    b = build_optimizer(model, optim, torch.device("cpu"))
    sb = build_scheduler(b, optim, total_steps=10, start_step=4)
    want = 1e-3 * lr_factor(4, total=10, warmup=3, min_ratio=0.1)
    assert [g["lr"] for g in b.param_groups] == pytest.approx([want, want])
    assert sb.get_last_lr() == pytest.approx(sa.get_last_lr())
    b.step()
    sb.step()
    a.step()
    sa.step()
    assert sb.get_last_lr() == pytest.approx(sa.get_last_lr()) and sb.last_epoch == 5


# ------------------------------------------------------------- runs on real data


def train_config(data, out, **kw) -> TrainConfig:
    base = {"out_dir": str(out), "model": {"size": "tiny", "image_size": 28},
            "objective": {"kind": "fm"},
            "data": {"path": str(data), "split": "all", "num_points": 64, "num_workers": 0},
            "steps": 3, "batch_size": 2, "checkpoint_every": 100, "log_every": 1,
            "resume": None, "tensorboard": False, "optim": {"lr": 1e-3, "warmup_steps": 1}}
    return from_dict(TrainConfig, deep_merge(base, kw))


def pz_train(argv: list[str]) -> int:
    """``pz train ...`` through the subcommand this package registers."""
    from pz_train.cli import register

    parser = argparse.ArgumentParser(prog="pz")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def tiny_run(loader_dir, tmp_path_factory, kind: str, steps: int):
    """A tiny ``pz train`` run of objective ``kind`` on loader_dir (EMA on): its folder."""
    out = tmp_path_factory.mktemp(kind) / "run"
    cfg = tmp_path_factory.mktemp("cfg") / "train.toml"
    cfg.write_text(f'steps = {steps}\nbatch_size = 2\nlog_every = 1\ntensorboard = true\n'
                   '[model]\nsize = "tiny"\nimage_size = 28\n'
                   f'[objective]\nkind = "{kind}"\n'
                   '[data]\nsplit = "all"\nnum_points = 64\nnum_workers = 0\n'
                   '[optim]\nwarmup_steps = 1\nlr = 1e-3\n')
    rc = pz_train(["train", "--config", str(cfg), "--data", str(loader_dir), "--out", str(out),
                   "--no-progress"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def fm_run(loader_dir, tmp_path_factory):
    """A tiny flow-matching run of ``pz train`` (3 steps, EMA on)."""
    return tiny_run(loader_dir, tmp_path_factory, "fm", 3)


def test_pz_train_writes_checkpoint(fm_run):
    ckpt = load_checkpoint(fm_run)
    assert ckpt.step == 3 and ckpt.path == resolve_checkpoint(fm_run / "checkpoints")
    assert ckpt.info["config"]["objective"]["kind"] == "fm"
    assert ckpt.info["model"]["width"] == 64  # the resolved model config is saved whole
    assert ckpt.ema_state is not None and ckpt.optimizer_state() is not None
    assert (fm_run / "train.log").is_file() and any((fm_run / "tb").iterdir())
    files = {p.name for p in ckpt.path.iterdir()}
    assert {"model.safetensors", "optimizer.safetensors", "rng.safetensors",
            "config.json"} <= files and not any(f.endswith((".pt", ".pkl")) for f in files)


def test_checkpoint_round_trip(loader_dir, tmp_path):
    trainer = Trainer(train_config(loader_dir, tmp_path / "run", steps=2, ema_decay=0.0),
                      progress=False)
    trainer.fit()
    model, objective, _ = model_from_checkpoint(tmp_path / "run", ema=False)
    assert objective.kind == "fm"
    b = fake_batch()
    x, t = torch.randn(2, 48, T - 1, 3), torch.rand(2)
    trainer.model.eval()
    with torch.no_grad():
        assert torch.equal(model(b, x, t)["out"], trainer.model(b, x, t)["out"])


def test_resume_continues_with_identical_loss(loader_dir, tmp_path):
    kw = {"objective": {"kind": "jit"}, "steps": 4, "checkpoint_every": 2}
    straight = Trainer(train_config(loader_dir, tmp_path / "a", **kw), progress=False).fit()
    Trainer(train_config(loader_dir, tmp_path / "b", **{**kw, "steps": 2}),
            progress=False).fit()
    resumed = Trainer(train_config(loader_dir, tmp_path / "b", **{**kw, "resume": "auto"}),
                      progress=False)
    assert resumed.step == 2
    result = resumed.fit()
    assert result.step == 4 and len(result.losses) == 2
    assert result.losses == straight.losses[2:]


def test_time_limit_stops_with_a_checkpoint_and_resumes(loader_dir, tmp_path):
    # a limit far below one step's time stops after the first step, saved
    cfg = train_config(loader_dir, tmp_path / "run", steps=50, time_limit_s=1e-9,
                       ema_decay=0.0)
    result = Trainer(cfg, progress=False).fit()
    assert result.stopped_early and result.step == 1 and len(result.losses) == 1
    assert load_checkpoint(tmp_path / "run").step == 1
    resumed = Trainer(train_config(loader_dir, tmp_path / "run", steps=3, resume="auto"),
                      progress=False)
    assert resumed.step == 1
    done = resumed.fit()
    assert not done.stopped_early and done.step == 3
    with pytest.raises(ValueError, match="time_limit_s"):
        train_config(loader_dir, tmp_path / "x", time_limit_s=-1.0).validate()


# ------------------------------------------------------------------ entries


@pytest.fixture
def no_entry_env(monkeypatch):
    for var in ("PZ_CHECKPOINT_REG", "PZ_CHECKPOINT_FM", "PZ_CHECKPOINT_JIT",
                "POINTZERO_CHECKPOINT", "POINTZERO_ENTRY_CONFIG", "PZ_DEVICE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("PZ_DEVICE", "cpu")
    return monkeypatch


def test_entry_scores_with_the_harness(fm_run, loader_dir, no_entry_env):
    from reference_model.entry import make_fm, make_jit

    with pytest.raises(RuntimeError, match="PZ_CHECKPOINT_FM"):
        make_fm()
    no_entry_env.setenv("PZ_CHECKPOINT_FM", str(fm_run))
    model = make_fm()
    assert model.name == "pointzero-fm" and not model.deterministic
    assert model.card["parameters"] > 0 and model.card["step"] == 3
    results = run_model(model, open_dataset(str(loader_dir)), split="all", samples=3,
                        num_points=64, progress=False)
    assert results["num_scenes"] == 5
    for scene in results["scenes"]:
        assert all(np.isfinite(v).all() for v in scene["errors"].values())
    no_entry_env.setenv("POINTZERO_CHECKPOINT", str(fm_run))
    with pytest.raises(ValueError, match="objective 'fm'"):
        make_jit()


def test_entry_sampler_is_seeded(fm_run, loader_dir, no_entry_env, tmp_path):
    from benchmarks.harness import benchmark_scenes, select_entries
    from reference_model.entry import make_fm

    cfg = tmp_path / "entries.json"
    cfg.write_text(json.dumps({"pointzero-fm": {"checkpoint": str(fm_run), "ema": False}}))
    no_entry_env.setenv("POINTZERO_ENTRY_CONFIG", str(cfg))
    model = make_fm()
    assert model.card["ema"] is False
    view, entries = select_entries(open_dataset(str(loader_dir)), "all", limit=1)
    scene, gt = next(benchmark_scenes(view, entries, 64, progress=False))
    a = model.predict(scene, 3, np.random.default_rng(7))
    b = model.predict(scene, 3, np.random.default_rng(7))
    c = model.predict(scene, 3, np.random.default_rng(8))
    first2 = model.predict(scene, 2, np.random.default_rng(7))
    assert a.shape == (3, *gt.shape) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    # sample k starts from the same noise whatever S is (batched matmuls may round apart)
    np.testing.assert_allclose(a[:2], first2, rtol=0, atol=1e-6)
    assert not np.array_equal(a, c) and not np.array_equal(a[0], a[1])
    np.testing.assert_array_equal(a[:, 0], np.broadcast_to(scene.points, a[:, 0].shape))


def test_regression_entry_is_deterministic(loader_dir, tmp_path, no_entry_env):
    from reference_model.entry import make_reg

    Trainer(train_config(loader_dir, tmp_path / "reg", objective={"kind": "reg"}, steps=1,
                         model={"visual": "none"}), progress=False).fit()
    no_entry_env.setenv("PZ_CHECKPOINT_REG", str(tmp_path / "reg"))
    model = make_reg()
    assert model.deterministic and model.name == "pointzero-reg"
    results = run_model(model, open_dataset(str(loader_dir)), split="all", samples=2,
                        num_points=32, limit=2, progress=False)
    assert results["num_scenes"] == 2


# --------------------------------------------------------------- post-training


@pytest.fixture(scope="module")
def actuator_dir(loader_dir, tmp_path_factory):
    """loader_dir's episodes with one actuator following the first conditioning track."""
    from pz_dataset import DatasetWriter, Episode

    out = tmp_path_factory.mktemp("act") / "data"
    src = open_dataset(str(loader_dir))
    with DatasetWriter(str(out), episodes_per_shard=8) as w:
        for ep in src:
            arrays = ep.arrays()
            Tn = arrays["tracks"].shape[0]
            ang = np.linspace(0, 0.5, Tn)
            act = np.zeros((Tn, 1, 8), np.float32)
            act[:, 0, :3] = arrays["cond_tracks"][:, 0]
            act[:, 0, 3], act[:, 0, 6] = np.cos(ang / 2), np.sin(ang / 2)  # about z
            act[:, 0, 7] = np.linspace(0, 1, Tn)
            arrays["actuators"] = act
            w.write(Episode.from_arrays(ep.meta, **arrays))
    return out


def test_eef_features_identity():
    from reference_model.posttrain import eef_features

    act = np.array([[[1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.5]]])
    f = eef_features(act, np.array([1.0, 0.0, 3.0]), 2.0, np.eye(3))
    np.testing.assert_allclose(f[0, 0], [0, 1, 0, 1, 0, 0, 0, 1, 0, 0.5], atol=1e-7)
    rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # augmentation: 90 deg about z
    f = eef_features(act, np.zeros(3), 1.0, rz)
    np.testing.assert_allclose(f[0, 0, :9], [-2, 1, 3, 0, 1, 0, -1, 0, 0], atol=1e-7)


def test_eef_post_training_with_lora(fm_run, actuator_dir, tmp_path):
    pre = load_checkpoint(fm_run)
    cfg = train_config(actuator_dir, tmp_path / "eef", steps=2, objective={"kind": "jit"},
                       model={"visual": "none"},
                       post={"mode": "eef", "init_from": str(fm_run), "lora_rank": 4})
    trainer = Trainer(cfg, progress=False)
    rep = trainer.init_report
    assert "blocks.0.cross_attn.kv.weight" in rep["copied"]
    assert "cond.time_embed.fc1.weight" in rep["copied"]
    assert "cond.index_embed.weight" in rep["copied"]
    assert "cond.eef_embed.fc1.weight" in rep["new"]
    assert "cond.coord_embed.fc1.weight" in rep["unused"]
    assert any(k.startswith("visual.") for k in rep["unused"])
    trainable = {k for k, p in trainer.model.named_parameters() if p.requires_grad}
    assert trainable == ({k for k, _ in lora_parameters(trainer.model)}
                         | {k for k in rep["new"] if k.startswith("cond.eef_embed.")})
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    weights = pre.weights(ema=True)
    for k in rep["copied"]:
        assert torch.equal(before[k], weights[k])
    trainer.fit()
    after = trainer.model.state_dict()
    for k in rep["copied"]:  # LoRA: the pre-trained weights never move
        assert torch.equal(after[k], weights[k]), k
    assert not torch.equal(after["cond.eef_embed.fc2.weight"], before["cond.eef_embed.fc2.weight"])
    model, _, ckpt = model_from_checkpoint(tmp_path / "eef")  # LoRA layers rebuilt from config
    assert ckpt.step == 2 and model.cfg.conditioning == "eef"


def test_imitation_head_with_frozen_point_stream(fm_run, actuator_dir, tmp_path):
    cfg = train_config(actuator_dir, tmp_path / "il", steps=2, objective={"kind": "reg"},
                       model={"visual": "none"},
                       post={"mode": "imitation", "init_from": str(fm_run),
                             "freeze_point_stream": True, "track_loss_weight": 0.0})
    trainer = Trainer(cfg, progress=False)
    rep = trainer.init_report
    assert "action.queries" in rep["new"] and "blocks.1.mlp.fc1.weight" in rep["copied"]
    trainable = {k for k, p in trainer.model.named_parameters() if p.requires_grad}
    assert trainable and all(k.startswith(("action.", "cond.eef_embed.")) for k in trainable)
    before = {k: v.clone() for k, v in trainer.model.state_dict().items()}
    trainer.build_data()
    batch = next(iter(trainer.loader))
    assert batch["eef"].shape == (2, T, MAX_COND_TRACKS, 10)
    result = trainer.fit()
    assert len(result.losses) == 2 and all(math.isfinite(v) for v in result.losses)
    after = trainer.model.state_dict()
    assert torch.equal(after["blocks.0.self_attn.qkv.weight"],
                       before["blocks.0.self_attn.qkv.weight"])
    assert not torch.equal(after["action.queries"], before["action.queries"])
    out = trainer.model({k: v for k, v in batch.items()}, torch.zeros(2, 64, T - 1, 3),
                        torch.zeros(2))
    assert out["action"].shape == (2, T - 1, MAX_COND_TRACKS, 10)


def test_example_configs_parse():
    from pathlib import Path

    from pz_dataset.config import load_config

    files = sorted((Path(__file__).parents[2] / "reference_model" / "configs").glob("*.toml"))
    assert len(files) >= 5
    for f in files:
        cfg = load_config(TrainConfig, file=f)
        assert cfg.model.size in ("small", "base")
