"""PointTrackDataset: shapes, determinism, normalization, augmentations, mixing."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, default_collate

import pz_dataset
from pz_dataset import batchpool
from pz_dataset.frames import from_frame, to_frame
from pz_dataset.io.fastread import ChunkCache
from pz_dataset.io.layout import Location
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.loader import AugmentConfig, mix_probabilities, normalization, normalize
from pz_dataset.schema import FIELD_NAMES
from pz_dataset.torch import (
    BatchSample,
    CategoryMixSampler,
    PointTrackDataset,
    batch_tensors,
    collate,
    denormalize,
    make_loader,
)

NP = 256


def _ds(path, **kw):
    kw.setdefault("num_points", NP)
    kw.setdefault("image_size", 64)
    return PointTrackDataset(str(path), **kw)


def test_split_all_is_every_split(loader_dir):
    """``split="all"`` in Python, as ``--split all`` on the command line."""
    every = _ds(loader_dir)
    assert _ds(loader_dir, split="all").entries == every.entries
    splits = {e.split for e in every.entries}
    one = sorted(splits)[0]
    assert len(_ds(loader_dir, split=one)) == sum(e.split == one for e in every.entries)
    with pytest.raises(ValueError, match="unknown split 'al'"):
        _ds(loader_dir, split="al")


def test_sample_shapes_and_types(loader_dir):
    ds = _ds(loader_dir, augment=AugmentConfig())
    s = ds[0]
    assert s["points"].shape == (NP, 3) and s["points"].dtype == torch.float32
    assert s["tracks"].shape == (10, NP, 3)
    assert s["visible"].shape == (10, NP) and s["visible"].dtype == torch.bool
    assert s["cond_tracks"].shape == (10, 3, 3) and s["cond_mask"].shape == (3,)
    assert s["image"].shape == (3, 64, 64) and s["image"].dtype == torch.uint8
    assert s["category"].item() == 2 and s["index"].item() == 0
    assert s["point_idx"].shape == (NP,)


@pytest.mark.parametrize("frame", ["camera", "world"])
def test_sample_matches_episode_without_augmentation(loader_dir, frame):
    ds = _ds(loader_dir, augment=None, frame=frame)
    ep = pz_dataset.open(loader_dir)[1]
    s = {k: v.numpy() for k, v in ds[(1, 3)].items()}
    idx = s["point_idx"]
    world = denormalize(torch.from_numpy(s["tracks"]), {k: torch.from_numpy(v) for k, v
                                                      in s.items()}).numpy()
    np.testing.assert_allclose(world, ep.tracks[:, idx], atol=1e-5)
    np.testing.assert_array_equal(s["visible"], ep.visible[:, idx])
    np.testing.assert_allclose(s["points"], s["tracks"][0])
    pose = np.asarray(ep.cam_to_world[0], np.float64) if frame == "camera" else np.eye(4)
    np.testing.assert_array_equal(s["to_world"], pose.astype(np.float32))
    c, r = normalization(to_frame(ep.tracks[0, idx], pose))
    np.testing.assert_allclose(s["center"], c, rtol=1e-6, atol=1e-6)
    # the normalized cloud has its 99th-percentile radius at 1
    radius = np.linalg.norm(s["points"] - s["points"].mean(0), axis=-1)
    assert abs(np.percentile(radius, 99, method="nearest") - 1.0) < 1e-4
    na = ep.dims["Na"]
    np.testing.assert_array_equal(s["cond_mask"], np.arange(3) < na)
    cond_world = from_frame(s["cond_tracks"][:, :na] * s["scale"] + s["center"], pose)
    np.testing.assert_allclose(cond_world, ep.cond_tracks, atol=1e-5)
    np.testing.assert_array_equal(s["image"], ep.rgb[0].transpose(2, 0, 1))


def test_points_from_depth_agree_with_tracks(loader_dir):
    a = _ds(loader_dir, points_from="depth")[(2, 0)]
    b = _ds(loader_dir, points_from="tracks")[(2, 0)]
    world_a = a["points"] * a["scale"] + a["center"]
    world_b = b["points"] * b["scale"] + b["center"]
    assert (world_a - world_b).abs().max() < 1e-3


def test_deterministic_per_seed_epoch_index(loader_dir):
    ds = _ds(loader_dir, augment=AugmentConfig(image_p=1.0), seed=7)
    a, b = ds[(3, 2)], ds[(3, 2)]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    c = ds[(3, 5)]
    assert not torch.equal(a["points"], c["points"])
    other = _ds(loader_dir, augment=AugmentConfig(image_p=1.0), seed=8)[(3, 2)]
    assert not torch.equal(a["tracks"], other["tracks"])


def test_same_samples_with_dataloader_workers(loader_dir):
    ds = _ds(loader_dir, augment=AugmentConfig(image_p=1.0), seed=1)
    sampler = CategoryMixSampler(ds, num_samples=12, seed=4)
    sampler.set_epoch(2)
    keys = list(sampler)
    assert all(e == 2 for _, e, _ in keys)
    assert [d for _, _, d in keys] == list(range(12))
    ref = [ds[k] for k in keys]
    for loader in (DataLoader(ds, batch_size=4, sampler=sampler, num_workers=2),
                   make_loader(ds, 4, sampler=sampler, num_workers=2),
                   make_loader(ds, 4, sampler=sampler, num_workers=0)):
        got = [b for b in loader]
        for i, key in enumerate(keys):
            batch = got[i // 4]
            for k, v in ref[i].items():
                assert torch.equal(batch[k][i % 4], v), (key, k)


def test_rotation_keeps_distances(loader_dir):
    aug = AugmentConfig(rotation="so3", point_noise_std=0, cond_noise_std=0, image_p=0)
    ds = _ds(loader_dir, augment=aug)
    s = ds[(0, 1)]
    plain = _ds(loader_dir, augment=None)[(0, 1)]
    assert torch.equal(s["point_idx"], plain["point_idx"])
    R = s["rotation"]
    assert torch.allclose(R @ R.T, torch.eye(3), atol=1e-5)
    assert not torch.allclose(R, torch.eye(3))
    def pairwise(x):
        x = x[:200].double()
        return (x[:, None] - x[None]).norm(dim=-1)

    assert torch.allclose(pairwise(s["tracks"][-1]), pairwise(plain["tracks"][-1]), atol=1e-5)
    world = denormalize(s["tracks"], s)
    world_plain = denormalize(plain["tracks"], plain)
    assert torch.allclose(world, world_plain, atol=1e-5)
    z = _ds(loader_dir, frame="world", augment=AugmentConfig(
        rotation="z", point_noise_std=0, cond_noise_std=0, image_p=0))[(0, 1)]
    assert torch.allclose(z["rotation"][2], torch.tensor([0.0, 0.0, 1.0]))


def test_noise_touches_inputs_only(loader_dir):
    aug = AugmentConfig(rotation="none", point_noise_std=0.05, cond_noise_std=0.05, image_p=0)
    s = _ds(loader_dir, augment=aug)[(2, 0)]
    plain = _ds(loader_dir, augment=None)[(2, 0)]
    assert torch.equal(s["tracks"], plain["tracks"])
    assert 0.03 < (s["points"] - plain["points"]).std() < 0.07
    m = s["cond_mask"]
    assert (s["cond_tracks"][:, m] - plain["cond_tracks"][:, m]).abs().max() > 0
    assert (s["cond_tracks"][:, ~m] == 0).all()


def test_image_augmentations(loader_dir):
    plain = _ds(loader_dir, augment=None)[(0, 0)]["image"].float()
    bright = AugmentConfig.off()
    bright.image_p, bright.brightness = 1.0, 0.3
    b = _ds(loader_dir, augment=bright)[(0, 0)]["image"].float()
    assert abs((b - plain).mean()) > 1.0 and (b - plain).std() < 20
    noisy = AugmentConfig.off()
    noisy.image_p, noisy.image_noise_std = 1.0, 0.05
    n = _ds(loader_dir, augment=noisy)[(0, 0)]["image"].float()
    assert 5 < (n - plain).std() < 20
    sp = AugmentConfig.off()
    sp.image_p, sp.salt_pepper = 1.0, 0.2
    x = _ds(loader_dir, augment=sp)[(0, 0)]["image"]
    changed = (x.float() != plain).any(dim=0)
    assert changed.any() and ((x[:, changed] == 0) | (x[:, changed] == 255)).all()


def _reference_image(reader, rgb, rng):
    """The image augmentations written plainly, (h, w, 3) in float32 with the noise bank
    as one stream: what SampleReader._image must give, byte for byte."""
    aug, (h, w) = reader.augment, rgb.shape[:2]
    u = rng.random(4)
    gain, offset = 1.0, 0.0
    if aug.brightness > 0 and u[0] < aug.image_p:
        offset = 255.0 * rng.uniform(-aug.brightness, aug.brightness)
    if aug.contrast > 0 and u[1] < aug.image_p:
        m = float(rgb[::4, ::4].mean())
        gain = rng.uniform(1 - aug.contrast, 1 + aug.contrast)
        offset += m * (1.0 - gain)
    noise = aug.image_noise_std > 0 and u[2] < aug.image_p
    img = rgb.copy()
    if gain != 1.0 or offset != 0.0 or noise:
        f = rgb * np.float32(gain)
        if noise:
            bank = reader._noise_bank()
            start = int(rng.integers(0, len(bank) - f.size))
            f += bank[start:start + f.size].reshape(f.shape)
        if offset != 0.0:
            f += np.float32(offset)
        img = np.clip(f, 0.0, 255.0).astype(np.uint8)
    out = img.transpose(2, 0, 1).copy()
    if aug.salt_pepper > 0 and u[3] < aug.image_p:
        k = int(rng.uniform(0, aug.salt_pepper) * h * w)
        rows, cols = np.divmod(rng.integers(0, h * w, k), w)
        out[:, rows, cols] = rng.integers(0, 2, k).astype(np.uint8) * 255
    return out


@pytest.mark.parametrize("image_p", [0.5, 1.0])
def test_image_augmentations_equal_the_plain_formula(loader_dir, image_p):
    reader = _ds(loader_dir, augment=AugmentConfig(image_p=image_p, salt_pepper=0.05)).reader
    rgb = pz_dataset.open(loader_dir)[0].rgb[0]
    out = np.empty((3, *rgb.shape[:2]), np.uint8)
    for seed in range(40):
        reader._image(rgb, np.random.default_rng(seed), out=out)
        np.testing.assert_array_equal(
            out, _reference_image(reader, rgb, np.random.default_rng(seed)), err_msg=seed)


def test_image_resize(loader_dir):
    s = _ds(loader_dir, image_size=(40, 30))[(0, 0)]
    assert s["image"].shape == (3, 40, 30)
    assert "image" not in _ds(loader_dir, image_size=None)[0]


def test_few_points_repeat(loader_dir):
    ds = _ds(loader_dir, num_points=50_000)
    s = ds[0]
    n = ds.entries[0]["N"]
    assert s["tracks"].shape == (10, 50_000, 3)
    assert set(s["point_idx"].tolist()) == set(range(n))


def test_frame_stride(loader_dir):
    ds = _ds(loader_dir, num_frames=4, frame_stride=3, augment=None)
    s = ds[(0, 0)]
    ep = pz_dataset.open(loader_dir)[0]
    world = denormalize(s["tracks"], s).numpy()
    np.testing.assert_allclose(world, ep.tracks[[0, 3, 6, 9]][:, s["point_idx"].numpy()],
                               atol=1e-5)
    with pytest.raises(ValueError, match="fewer than 13 frames"):
        _ds(loader_dir, num_frames=5, frame_stride=3)


def _entry(episode_id: str, category: str, subtype: str) -> ManifestEntry:
    return ManifestEntry(episode_id=episode_id, shard="w0-000000.zarr", category=category,
                         subtype=subtype, split="train", seed=0, T=6, H=4, W=4, N=10, Na=1,
                         G=0, nbytes=1, checksum="")


def test_mix_probabilities():
    entries = ([_entry(f"t{i}", "deformable", "towel") for i in range(10)]
               + [_entry(f"s{i}", "deformable", "shorts") for i in range(2)]
               + [_entry(f"a{i}", "articulated", "cabinet") for i in range(5)]
               + [_entry(f"r{i}", "rigid", "kubric") for i in range(3)])
    from pz_dataset.loader import PAPER_MIX_WEIGHTS

    p = mix_probabilities(entries, PAPER_MIX_WEIGHTS)
    assert abs(p.sum() - 1) < 1e-12
    total = 0.33 * 3 + 1.0
    np.testing.assert_allclose(p[:10].sum(), 0.33 / total)
    np.testing.assert_allclose(p[10:12].sum(), 0.33 / total)
    np.testing.assert_allclose(p[12:17].sum(), 1.0 / total)
    np.testing.assert_allclose(p[17:].sum(), 0.33 / total)
    assert len(set(p[:10])) == 1
    with pytest.raises(ValueError, match="no mix weight"):
        mix_probabilities(entries, {"towel": 1.0})


def test_sampler_follows_weights(loader_dir):
    ds = _ds(loader_dir)
    weights = {"rigid": 1.0}
    sampler = CategoryMixSampler(ds, weights=weights, num_samples=5000, seed=0)
    counts = np.bincount([i for i, _, _ in sampler], minlength=len(ds))
    assert (np.abs(counts / 5000 - 1 / len(ds)) < 5 * np.sqrt(0.2 * 0.8 / 5000)).all()
    a, b = list(sampler), list(sampler)
    assert a == b
    sampler.set_epoch(1)
    assert list(sampler) != a


def test_fast_reader_equals_zarr(loader_dir, tmp_path):
    ds = pz_dataset.open(loader_dir)
    cache = ChunkCache(Location(str(loader_dir)))
    rng = np.random.default_rng(0)
    for e in ds.entries[:2]:
        ep = ds[e["episode_id"]]
        base = f"shards/{e['shard']}/episodes/{e['episode_id']}"
        for name in FIELD_NAMES:
            ref = getattr(ep, name)
            np.testing.assert_array_equal(cache.read(f"{base}/{name}"), ref, err_msg=name)
            if ref.size and ref.ndim and ref.shape[-1] > 1:
                sel = []
                for n in ref.shape:
                    a = int(rng.integers(0, n))
                    sel.append(slice(a, int(rng.integers(a, n + 1))))
                np.testing.assert_array_equal(cache.read(f"{base}/{name}", *sel),
                                              ref[tuple(sel)], err_msg=name)
                # into a given array, a strided view too: the same values, nothing else
                # written
                box = np.full((*ref[tuple(sel)].shape[:-1], 2 * ref.shape[-1]), 7, ref.dtype)
                view = box[..., ::2][..., :ref[tuple(sel)].shape[-1]]
                assert cache.read(f"{base}/{name}", *sel, out=view) is view
                np.testing.assert_array_equal(view, ref[tuple(sel)], err_msg=name)
                assert (box[..., 1::2] == 7).all()
                with pytest.raises(ValueError, match="out has shape"):
                    cache.read(f"{base}/{name}", *sel, out=box)
    # the writer writes every chunk, all-zero ones included; a missing chunk is an error
    e = ds.entries[0]
    vis = loader_dir / "shards" / e["shard"] / "episodes" / e["episode_id"] / "visible"
    assert len([p for p in (vis / "c").rglob("*") if p.is_file()]) == -(-e["N"] // 1024)
    import shutil

    shutil.copytree(loader_dir, tmp_path / "copy")
    victim = tmp_path / "copy" / vis.relative_to(loader_dir) / "c" / "0" / "0"
    victim.unlink()
    with pytest.raises(pz_dataset.ShardError, match=f"{e['episode_id']}.*missing"):
        PointTrackDataset(str(tmp_path / "copy"), num_points=100_000, image_size=None)[(0, 0)]


def test_example_script_runs(loader_dir):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "load_batches.py"
    spec = importlib.util.spec_from_file_location("load_batches", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main([str(loader_dir), "--batches", "2", "--batch-size", "3", "--workers", "0"])
    assert out["samples"] == 6 and 0 < out["motion_m"] < 5


def test_every_point_is_sampled_equally_often(loader_dir):
    from pz_dataset.loader import SampleReader

    r = SampleReader(str(loader_dir), num_points=NP, image_size=None)
    N = r.entries[0]["N"]
    counts = np.zeros(N)
    S = 600
    for epoch in range(S):
        counts[r.sample(0, epoch)["point_idx"]] += 1
    expected = S * NP / N
    # with a window that does not wrap, the first and last points are rarely drawn
    head, middle = counts[: N // 10].mean(), counts[N // 3: 2 * N // 3].mean()
    assert abs(head / expected - 1) < 0.25 and abs(middle / expected - 1) < 0.25
    assert counts.min() > 0


def test_batched_denormalize(loader_dir):
    ds = _ds(loader_dir, augment=AugmentConfig(rotation="so3", point_noise_std=0,
                                               cond_noise_std=0, image_p=0))
    batch = ds[[(0, 1), (1, 1), (2, 1)]]
    world = denormalize(batch["tracks"], batch)
    for b in range(3):
        one = ds[(b, 1)]
        assert torch.allclose(world[b], denormalize(one["tracks"], one), atol=1e-6)
    ep = pz_dataset.open(loader_dir)[2]
    np.testing.assert_allclose(world[2].numpy(), ep.tracks[:, batch["point_idx"][2].numpy()],
                               atol=1e-5)


def test_sampler_mixes_groups(loader_dir, tmp_path):
    """Episodes relabeled into four groups, drawn by the paper's weights."""
    from pz_dataset import DatasetWriter
    from pz_dataset.loader import PAPER_MIX_WEIGHTS

    labels = [("deformable", "towel"), ("deformable", "towel"), ("deformable", "shorts"),
              ("articulated", "cabinet"), ("rigid", "test_scene")]
    src = pz_dataset.open(loader_dir)
    out = tmp_path / "mix"
    with DatasetWriter(out) as w:
        for ep, (cat, sub) in zip(src, labels, strict=True):
            w.write(pz_dataset.Episode.from_arrays({**ep.meta, "category": cat, "subtype": sub},
                                                   **ep.arrays()))
    ds = _ds(out)
    sampler = CategoryMixSampler(ds, num_samples=20_000, seed=1)
    draws = np.bincount([i for i, _, _ in sampler], minlength=5) / 20_000
    p = mix_probabilities(ds.entries, PAPER_MIX_WEIGHTS)
    total = 0.33 * 2 + 1.0 + 0.33
    np.testing.assert_allclose(p, [0.165 / total, 0.165 / total, 0.33 / total, 1.0 / total,
                                   0.33 / total])
    assert np.abs(draws - p).max() < 0.015
    assert ds[(3, 0)]["category"].item() == 1


@pytest.fixture(scope="module")
def cond_count_dir(loader_dir, tmp_path_factory):
    """Episodes of loader_dir rewritten with 1, 2 and 3 conditioning tracks, far apart."""
    from pz_dataset import DatasetWriter

    out = tmp_path_factory.mktemp("cond") / "data"
    src = pz_dataset.open(loader_dir)
    with DatasetWriter(out) as w:
        for k, ep in zip((1, 2, 3, 2, 3), src, strict=True):
            arrays = ep.arrays()
            disp = np.linalg.norm(ep.tracks[-1] - ep.tracks[0], axis=-1)
            idx = np.argsort(-disp)[: 10 * k : 10].astype(np.int32)  # moving, spread
            arrays["cond_idx"] = idx
            arrays["cond_tracks"] = ep.tracks[:, idx]
            w.write(pz_dataset.Episode.from_arrays(ep.meta, **arrays))
    return out


@pytest.mark.parametrize("frame", ["camera", "world"])
@pytest.mark.parametrize("rotation", ["none", "so3", "z"])
def test_conditioning_normalized_for_every_track_count(cond_count_dir, rotation, frame):
    """cond_tracks == normalize(cond, center, scale, rotation) for Na = 1, 2, 3,
    per sample and in the batched path (both write into slices of padded arrays),
    the world positions first taken into the sample's frame."""
    aug = AugmentConfig.off()
    aug.rotation = rotation
    ds = _ds(cond_count_dir, augment=aug, frame=frame)
    eps = pz_dataset.open(cond_count_dir)
    keys = [(i, 4, 7 + i) for i in range(len(ds))]
    batch = ds[keys]
    seen = set()
    for b, key in enumerate(keys):
        one = ds[key]
        ep = eps[key[0]]
        na = ep.dims["Na"]
        seen.add(na)
        for s in (one, {k: v[b] for k, v in batch.items()}):
            pose = s["to_world"].double().numpy()
            want = normalize(to_frame(ep.cond_tracks, pose), s["center"].double().numpy(),
                             float(s["scale"]), s["rotation"].double().numpy())
            got = s["cond_tracks"].numpy()
            np.testing.assert_allclose(got[:, :na], want, atol=2e-5, err_msg=f"Na={na}")
            assert (got[:, na:] == 0).all()
            np.testing.assert_array_equal(s["cond_mask"].numpy(), np.arange(3) < na)
            # the conditioning tracks are the dense tracks of their points, normalized alike
            dense = normalize(to_frame(ep.tracks[:, ep.cond_idx], pose),
                              s["center"].double().numpy(), float(s["scale"]),
                              s["rotation"].double().numpy())
            np.testing.assert_allclose(got[:, :na], dense, atol=2e-5)
    assert seen == {1, 2, 3}


def test_affine_writes_through_any_view():
    """_affine into a non-contiguous slice (the 2-of-3 conditioning slots) keeps b."""
    from pz_dataset.loader import _affine

    rng = np.random.default_rng(0)
    A = rng.standard_normal((3, 3)).astype(np.float32)
    b = np.array([-2.0, -4.0, -6.0], np.float32)
    for na in (1, 2, 3):
        x = rng.standard_normal((5, na, 3)).astype(np.float32)
        padded = np.zeros((5, 3, 3), np.float32)
        _affine(x, A, b, out=padded[:, :na])
        np.testing.assert_allclose(padded[:, :na], x @ A + b, atol=1e-5)
        assert (padded[:, na:] == 0).all()
        batch = np.zeros((2, 5, 3, 3), np.float32)
        _affine(x, A, b, out=batch[1, :, :na])
        np.testing.assert_allclose(batch[1, :, :na], x @ A + b, atol=1e-5)
        assert (batch[0] == 0).all()


def _samples_equal(a, b) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a)


def test_repeated_draws_in_an_epoch_differ(loader_dir):
    """Two draws of one episode in an epoch are different samples; the draw key
    reproduces each of them exactly."""
    ds = _ds(loader_dir, augment=AugmentConfig(image_p=1.0), seed=5)
    a, b = ds[(2, 3, 0)], ds[(2, 3, 1)]
    for k in ("points", "tracks", "rotation", "point_idx", "image"):
        assert not torch.equal(a[k], b[k]), k
    assert _samples_equal(a, ds[(2, 3, 0)])
    # (index, epoch) and a plain index are the draw = index keys
    assert _samples_equal(ds[(2, 3)], ds[(2, 3, 2)])
    ds.set_epoch(3)
    assert _samples_equal(ds[2], ds[(2, 3, 2)])


@pytest.mark.parametrize("workers", [0, 2])
def test_sampler_repeats_are_distinct_and_reproducible(loader_dir, workers):
    """With far more draws than episodes, every draw is its own sample, and a rerun
    (fresh dataset, sampler and loader, same seeds) gives the same batches."""
    def run():
        ds = _ds(loader_dir, augment=AugmentConfig(image_p=1.0), seed=2)
        sampler = CategoryMixSampler(ds, num_samples=24, seed=9)
        sampler.set_epoch(1)
        return list(sampler), list(make_loader(ds, 8, sampler=sampler, num_workers=workers))

    keys, batches = run()
    points = torch.cat([b["points"] for b in batches])
    index = torch.cat([b["index"] for b in batches])
    assert index.tolist() == [i for i, _, _ in keys]
    assert len(set(index.tolist())) < len(keys)  # 24 draws of 5 episodes repeat
    flat = points.reshape(len(keys), -1)
    assert len({tuple(r[:12].tolist()) for r in flat}) == len(keys)  # no two alike
    keys2, batches2 = run()
    assert keys2 == keys
    for x, y in zip(batches, batches2, strict=True):
        assert _samples_equal(x, y)


def test_sample_key_rejects_negative_words():
    from pz_dataset.loader import sample_key

    assert sample_key(1, 2, 3, 4)[:4] == [1, 2, 3, 4]
    with pytest.raises(ValueError, match=">= 0"):
        sample_key(0, 0, -1, 0)


@pytest.mark.parametrize("points_from", ["tracks", "depth"])
def test_sample_is_its_steps_in_order(loader_dir, points_from):
    """Each step of SAMPLE_STEPS runs once, in order, and wrapping them from outside (as the
    perf script does) leaves the sample byte-identical."""
    from pz_dataset.loader import SAMPLE_STEPS

    reader = _ds(loader_dir, augment=AugmentConfig(), points_from=points_from).reader
    plain = reader.sample(1, 2, 3)
    called: list[str] = []

    def wrapped(name):
        step = getattr(reader, name)

        def call(*args, **kwargs):
            called.append(name)
            return step(*args, **kwargs)
        return call

    for name in SAMPLE_STEPS:
        setattr(reader, name, wrapped(name))
    timed = reader.sample(1, 2, 3)
    assert called == [s for s in SAMPLE_STEPS if s != "_sense"]  # no sensor here
    assert sorted(plain) == sorted(timed)
    for k in plain:
        np.testing.assert_array_equal(plain[k], timed[k], err_msg=k)
    assert not hasattr(reader, "step_clock")


def test_batch_tensors_are_aligned_views_of_one_buffer():
    shapes = {"a": ((3,), np.dtype(np.float32)), "s": ((), np.dtype(np.float32)),
              "m": ((5,), np.dtype(bool)), "i": ((2, 2), np.dtype(np.int64)),
              "u": ((3, 4, 4), np.dtype(np.uint8))}
    t = batch_tensors(shapes, 7)
    assert {k: (tuple(v.shape), v.dtype) for k, v in t.items()} == {
        "a": ((7, 3), torch.float32), "s": ((7,), torch.float32), "m": ((7, 5), torch.bool),
        "i": ((7, 2, 2), torch.int64), "u": ((7, 3, 4, 4), torch.uint8)}
    assert len({v.untyped_storage().data_ptr() for v in t.values()}) == 1
    # 84, 28, 35, 224 bytes, each rounded up to 64: offsets 0, 128, 192, 256, 512
    assert [v.storage_offset() * v.element_size() for v in t.values()] == [0, 128, 192, 256, 512]
    assert t["u"].untyped_storage().nbytes() == 512 + 7 * 48 + (-7 * 48) % 64
    for k, v in t.items():  # no two keys overlap: each keeps what was written
        v.view(torch.uint8).fill_(len(k) + ord(k))
    for k, v in t.items():
        assert bool((v.view(torch.uint8) == len(k) + ord(k)).all()), k
    assert not t["a"].is_shared() and batch_tensors(shapes, 2, shared=True)["a"].is_shared()


def test_make_loader_batch_arrives_as_one_storage(loader_dir):
    """A worker's batch crosses to the main process as one shared buffer (one file
    descriptor), with the values of per-sample reads."""
    ds = _ds(loader_dir, augment=AugmentConfig())
    sampler = CategoryMixSampler(ds, num_samples=8, seed=3)
    keys = list(sampler)
    batches = list(make_loader(ds, 4, sampler=sampler, num_workers=2))
    assert len(batches) == 2
    for j, batch in enumerate(batches):
        assert len({v.untyped_storage().data_ptr() for v in batch.values()}) == 1
        assert set(batch) == set(ds.reader.sample_shapes())
        for b in range(4):
            ref = ds[keys[4 * j + b]]
            for k, v in ref.items():
                assert batch[k].dtype == v.dtype and torch.equal(batch[k][b], v), k


def test_collate_is_default_collate_in_one_buffer(loader_dir):
    ds = _ds(loader_dir, augment=AugmentConfig(image_p=1.0))
    samples = [ds[(i, 1, i + 3)] for i in range(5)]
    got, ref = collate(samples), default_collate(samples)
    assert list(got) == list(ref)
    for k in ref:
        assert got[k].dtype == ref[k].dtype and torch.equal(got[k], ref[k]), k
    assert len({v.untyped_storage().data_ptr() for v in got.values()}) == 1
    with pytest.raises(ValueError, match="no samples"):
        collate([])
    odd = dict(samples[1], image=samples[1]["image"][:, :8])
    with pytest.raises(ValueError, match=r"sample 1 differs from sample 0 in \['image'\]"):
        collate([samples[0], odd])


class _PerSample(torch.utils.data.Dataset):
    """A dataset's samples one ``ds[k]`` at a time (no ``__getitems__``): what a plain
    DataLoader did before batches were built in one piece."""

    def __init__(self, ds):
        self.ds = ds

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, key):
        return self.ds[key]


def _same_batches(got, ref):
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        assert list(a) == list(b) and type(a) is dict
        for k in a:
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("workers", [0, 2])
def test_plain_dataloader_builds_each_batch_in_one_piece(loader_dir, workers):
    """The issue's plain shuffled DataLoader: the batches of per-sample reads stacked by
    ``default_collate`` (same permutation, same values), each arriving as one storage;
    with ``collate`` the same."""
    ds = _ds(loader_dir, augment=AugmentConfig())

    def batches(data, **kw):
        torch.manual_seed(5)  # the shuffle's permutation
        return list(DataLoader(data, batch_size=3, shuffle=True, num_workers=workers, **kw))

    plain, ref = batches(ds), batches(_PerSample(ds))
    assert len(plain) == -(-len(ds) // 3)
    _same_batches(plain, ref)
    _same_batches(batches(ds, collate_fn=collate), ref)
    for a, b in zip(plain, ref, strict=True):
        assert len({v.untyped_storage().data_ptr() for v in a.values()}) == 1
        assert len({v.untyped_storage().data_ptr() for v in b.values()}) == len(b)
        if workers and batchpool.pool_available():  # in a buffer the worker reuses
            assert a["points"].data_ptr() % 4096 == batchpool.HEADER_BYTES


def test_batch_samples_stack_as_plain_dicts_when_not_one_whole_batch(loader_dir):
    """``__getitems__``'s samples are views of one batch; collation hands that batch back
    only for all its rows in order, unchanged: any other list is stacked as before."""
    ds = _ds(loader_dir, augment=AugmentConfig())
    keys = [(2, 1, 0), (0, 1, 1), (3, 1, 2), (1, 1, 3)]
    samples = ds.__getitems__(keys)
    ref = [ds[k] for k in keys]
    for s, r in zip(samples, ref, strict=True):
        assert isinstance(s, BatchSample) and list(s) == list(r)
        for k in r:
            assert torch.equal(s[k], r[k]), k
    whole = default_collate(samples)
    assert whole is not samples[0].batch and whole.keys() == samples[0].batch.keys()
    assert all(whole[k] is samples[0].batch[k] for k in whole)  # no copy
    _same_batches([collate(samples)], [default_collate(ref)])
    parts = [(samples[1:3], ref[1:3]), (samples[::-1], ref[::-1]),
             (samples[:2] + ds.__getitems__(keys[2:]), ref)]  # rows of two batches
    for part, want in parts:
        got = default_collate(part)
        assert got["points"].untyped_storage().data_ptr() != \
            samples[0]["points"].untyped_storage().data_ptr()
        _same_batches([got], [default_collate(want)])
    changed = ds.__getitems__(keys)
    changed[1]["points"] = torch.zeros_like(changed[1]["points"])
    got = default_collate(changed)
    assert not got["points"][1].any() and torch.equal(got["points"][0], ref[0]["points"])
    import pickle  # a BatchSample pickles as the plain dict it holds (no batch with it)
    back = pickle.loads(pickle.dumps(samples[2]))
    assert type(back) is dict and torch.equal(back["tracks"], ref[2]["tracks"])


def test_a_used_dataset_pickles_and_spawned_workers_give_the_same_batches(loader_dir):
    """After samples were read in this process (its chunk readers hold local functions),
    the dataset still pickles, as spawn and forkserver workers (Python 3.14's default on
    Linux) need, and gives the same samples there."""
    import pickle

    ds = _ds(loader_dir, augment=AugmentConfig())
    keys = [(i % len(ds), 0, i) for i in range(6)]
    ref = [ds[k] for k in keys]
    back = pickle.loads(pickle.dumps(ds))
    for k, r in zip(keys, ref, strict=True):
        for name, v in back[k].items():
            assert torch.equal(v, r[name]), (k, name)
    got = list(DataLoader(ds, batch_size=3, sampler=keys, num_workers=1,
                          multiprocessing_context="spawn"))
    _same_batches(got, [default_collate(ref[:3]), default_collate(ref[3:])])
