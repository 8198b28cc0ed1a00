"""Loader throughput, zarr-python's per-call cost and bytes per episode.

Usage: ``python -m benchmarks.perf.loader [--data DIR] [--episodes 96] [--batches 40]``

Measures, on a dataset at the default resolution (generated from test scenes
unless ``--data`` is given):

1. the cost of one zarr-python read against one direct chunk read;
2. a naive layout (each episode's whole track array one chunk, read through
   zarr-python, random points chosen after reading) against ours, per core;
3. ``PointTrackDataset`` through a ``DataLoader`` (N = 2048 points, T = 10
   frames, a 224x224 image, batch 64) with 0 and 2 workers, augmentations off
   and on, with the peak memory of the worker processes;
4. stored bytes per episode.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
import zarr

from benchmarks.perf.report import calibration_ms, table, write_section


def _rate(fn, n: int) -> float:
    t = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - t)


def zarr_call_cost(path: str) -> list[list[str]]:
    import pz_dataset
    from pz_dataset.io.fastread import ChunkCache
    from pz_dataset.io.layout import Location

    ds = pz_dataset.open(path)
    e = ds.entries[0]
    group = ds.shard_group(e["shard"])[f"episodes/{e['episode_id']}"]
    base = f"shards/{e['shard']}/episodes/{e['episode_id']}"
    cache = ChunkCache(Location(path))
    rows = []
    for name, sel in [("K", (slice(None),)), ("tracks", (slice(None), slice(0, 1024)))]:
        arr, key = group[name], f"{base}/{name}"
        arr[sel]
        z = 1e3 / _rate(lambda _, a=arr, s=sel: a[s], 300)
        cache.read(key, *sel)
        d = 1e3 / _rate(lambda _, k=key, s=sel: cache.read(k, *s), 300)
        rows.append([f"`{name}{'[:, :1024]' if name == 'tracks' else ''}`",
                     f"{z:.3f}", f"{d:.3f}", f"{z / d:.1f}x"])
    return rows


def naive_layout(path: str, tmp: str, num_points: int, n: int) -> tuple[float, float]:
    """Samples/s on one core: naive one-chunk layout via zarr vs ours."""
    import pz_dataset
    from pz_dataset.loader import SampleReader, normalization

    ds = pz_dataset.open(path)
    root = zarr.open_group(f"{tmp}/naive.zarr", mode="w")
    names = []
    for i, ep in enumerate(ds):
        g = root.create_group(f"e{i}")
        for name in ("tracks", "visible", "cond_tracks", "rgb"):
            a = getattr(ep, name)
            chunks = a.shape if name != "rgb" else (1, *a.shape[1:])
            g.create_array(name, shape=a.shape, dtype=a.dtype, chunks=chunks)[...] = a
        names.append(f"e{i}")
    groups = [zarr.open_group(f"{tmp}/naive.zarr/{k}", mode="r") for k in names]

    def naive(i: int) -> None:
        g = groups[i % len(groups)]
        rng = np.random.default_rng(i)
        tracks = g["tracks"][...]
        visible = g["visible"][...]
        idx = rng.choice(tracks.shape[1], num_points, replace=tracks.shape[1] < num_points)
        tr, vis = tracks[:, idx], visible[:, idx]
        c, s = normalization(tr[0])
        _ = (tr - c) / s, vis, g["cond_tracks"][...], g["rgb"][0]

    reader = SampleReader(path, num_points=num_points, image_size=224)
    for i in range(len(reader)):
        reader.sample(i)
    naive(0)
    return _rate(naive, n), _rate(lambda i: reader.sample(i % len(reader), 1 + i), n)


def dataloader_rate(path: str, workers: int, augment: bool, batches: int, fast: bool,
                    batch_size: int = 64) -> tuple[float, float]:
    import torch
    from torch.utils.data import DataLoader

    from pz_dataset.loader import AugmentConfig
    from pz_dataset.torch import CategoryMixSampler, PointTrackDataset, make_loader

    ds = PointTrackDataset(path, num_points=2048, num_frames=10, image_size=224,
                           augment=AugmentConfig() if augment else None)
    warm = 4
    sampler = CategoryMixSampler(ds, num_samples=(batches + warm) * batch_size, seed=0)
    if fast:
        loader = make_loader(ds, batch_size, sampler=sampler, num_workers=workers)
    else:
        loader = DataLoader(ds, batch_size=batch_size, sampler=sampler, num_workers=workers,
                            prefetch_factor=4 if workers else None)
    it = iter(loader)
    for _ in range(warm):
        next(it)
    t = time.perf_counter()
    n = 0
    for batch in it:
        n += batch["points"].shape[0]
    rate = n / (time.perf_counter() - t)
    del it, loader
    torch.cuda.is_available()
    peak_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return rate, peak_children


def _fresh_process_rate(path: str, fast: bool, workers: int, augment: bool,
                        batches: int) -> tuple[float, float, float]:
    """One loader setting in a new process, so that no state of this one is forked."""
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.perf.loader", "--data", path, "--batches",
         str(batches), "--one", f"{int(fast)},{workers},{int(augment)}"],
        capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return res["rate"], res["peak"], res["calibration"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", help="dataset folder (default: generate test scenes)")
    ap.add_argument("--episodes", type=int, default=96)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs per loader setting; the table shows the best and the median")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--one", metavar="FAST,WORKERS,AUGMENT",
                    help="internal: measure one loader setting on --data, print JSON")
    args = ap.parse_args()
    if args.one:
        fast, workers, augment = (int(x) for x in args.one.split(","))
        cal = calibration_ms()
        rate, peak = dataloader_rate(args.data, workers, bool(augment), args.batches, bool(fast))
        print(json.dumps({"rate": rate, "peak": peak, "calibration": cal}))
        return
    import pz_dataset

    tmp = tempfile.mkdtemp(prefix="pz-loader-")
    if args.data:
        path, source, gen_rate = args.data, f"`{args.data}`", None
    else:
        from generators.runner import generate_dataset
        from generators.test_scene import GENERATOR, TestSceneConfig

        path = f"{tmp}/data"
        t = time.perf_counter()
        generate_dataset(GENERATOR, TestSceneConfig(), path, num_episodes=args.episodes,
                         seed=7, progress=True)
        gen_rate = args.episodes / (time.perf_counter() - t)
        source = f"{args.episodes} test-scene episodes at the default 224x224, T = 10 (seed 7)"
    ds = pz_dataset.open(path)
    ns = np.array([e["N"] for e in ds.entries])
    nbytes = np.array([e["nbytes"] for e in ds.entries])

    zrows = zarr_call_cost(path)
    naive, ours = naive_layout(path, tmp, 2048, 300)
    lrows = []
    for fast in (False, True):
        for workers in (0, 2):
            for augment in (False, True):
                runs = [_fresh_process_rate(path, fast, workers, augment, args.batches)
                        for _ in range(args.repeats)]
                rates = [r[0] for r in runs]
                lrows.append(["`make_loader`" if fast else "`DataLoader`", str(workers),
                              "on" if augment else "off", f"{max(rates):.0f}",
                              f"{np.median(rates):.0f}",
                              f"{max(r[1] for r in runs):.0f}" if workers else "-",
                              f"{min(r[2] for r in runs):.0f}-{max(r[2] for r in runs):.0f}"])
                print(lrows[-1], flush=True)
    main_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    body = "\n\n".join([
        f"Data: {source}; N per episode: median {np.median(ns):.0f}, range "
        f"{ns.min()}..{ns.max()}.",
        "**One read, zarr-python against the direct chunk reader** "
        "(`pz_dataset.io.fastread`), ms per call:\n\n"
        + table(["array", "zarr-python", "direct", "ratio"], zrows),
        "**Layout, one core, samples/s** (2048 points, T = 10, frame-0 image, "
        "normalization, no augmentation): naive = each episode's whole `tracks` and "
        "`visible` one chunk read through zarr-python, points chosen after reading; "
        "ours = points stored shuffled in 1024-point chunks, one run of consecutive points "
        "(wrapping) read directly.\n\n"
        + table(["layout", "samples/s"], [["naive", f"{naive:.0f}"], ["ours", f"{ours:.0f}"]]),
        "**`PointTrackDataset` + `DataLoader`**, N = 2048, T = 10, 224x224 image, batch 64, "
        "`CategoryMixSampler`, each setting run `--repeats` times, each run in a fresh "
        "process (calibration measured at the start of each run); peak RSS is the largest "
        f"worker process (this script's own process peaked at {main_rss:.0f} MB):\n\n"
        + table(["loader", "workers", "augmentations", "best samples/s",
                 "median samples/s", "worker peak RSS MB", "calibration ms"], lrows),
        f"**Bytes per episode on disk** at the default resolution: mean "
        f"{nbytes.mean() / 1e6:.2f} MB, median {np.median(nbytes) / 1e6:.2f} MB "
        f"({nbytes.mean() / 10 / 1e3:.0f} kB per frame).",
    ] + ([f"**Test-scene generation**, one process, writing included: "
          f"{gen_rate:.2f} episodes/s ({1 / gen_rate:.2f} s per episode)."] if gen_rate else []))
    print(body)
    if not args.no_write:
        print("wrote", write_section("loader", "Loader", body))


if __name__ == "__main__":
    main()
