"""Loader throughput, zarr-python's per-call cost and bytes per episode.

Usage: ``python -m tools.perf.loader [--data DIR] [--episodes 96] [--batches 40]``

Measures, on a dataset at the default resolution (generated from test scenes
unless ``--data`` is given):

1. the cost of one zarr-python read against one direct chunk read;
2. a naive layout (each episode's whole track array one chunk, read through
   zarr-python, random points chosen after reading) against ours, per core;
3. ``PointTrackDataset`` through a ``DataLoader`` (N = 2048 points, T = 10
   frames, a 224x224 image, batch 64) with 0 and 2 workers, augmentations off
   and on, with the peak memory of the worker processes, and issue 21's setting:
   a plain ``DataLoader(ds, batch_size=32, shuffle=True, num_workers=2)`` with the
   default augmentations; the 2-worker loaders also with ``PZ_WORKER_BUFFERS=0``
   (fresh shared memory for every batch, no reused worker buffers); beside
   samples/s, the CPU time per sample of the main process and its workers
   together, which a shared machine's load changes far less than the wall-clock rate;
4. where a sample's CPU time goes, step by step (one process, no workers);
5. stored bytes per episode.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np
import zarr

from tools.perf.report import calibration_ms, table, write_section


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


#: the loader settings of the table: (loader, workers, augment, batch size, sampler);
#: "mix" is the CategoryMixSampler, "shuffle" what ``shuffle=True`` makes (below),
#: "shuffle-collate" the same with ``collate_fn=pz_dataset.torch.collate``; a "-fresh"
#: suffix runs with ``PZ_WORKER_BUFFERS=0`` (no reused worker buffers: fresh shared
#: memory for every batch, as before pz_dataset.batchpool); the last setting is the
#: issue's plain DataLoader
SETTINGS: list[tuple[bool, int, bool, int, str]] = [
    (fast, workers, augment, 64, "mix")
    for fast in (False, True) for workers in (0, 2) for augment in (False, True)
] + [(True, 2, False, 64, "mix-fresh"), (True, 2, True, 64, "mix-fresh"),
     (False, 2, True, 32, "shuffle-fresh"), (False, 2, True, 32, "shuffle-collate"),
     (False, 2, True, 32, "shuffle")]


def _cpu_s(pid: int | None = None) -> float:
    """User + system CPU seconds of this process, or of process ``pid`` (/proc)."""
    if pid is None:
        ru = resource.getrusage(resource.RUSAGE_SELF)
        return ru.ru_utime + ru.ru_stime
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def dataloader_rate(path: str, workers: int, augment: bool, batches: int, fast: bool,
                    batch_size: int = 64, sampler_kind: str = "mix"
                    ) -> tuple[float, float, float, float]:
    """Samples/s, the largest worker's peak RSS [MB], the CPU time per sample [ms]
    of the main process and its workers together, and that of the main process alone,
    over ``batches`` batches after 4 warm-up batches (the worker pids are the
    DataLoader iterator's ``_workers``).

    ``sampler_kind`` "shuffle" is a plain ``DataLoader(..., shuffle=True)``'s sampler,
    ``RandomSampler(ds)``, drawing as many permutations as the run needs (the
    ``num_samples`` argument): the steady state of an epoch over a dataset of that
    many episodes, where the 96 test episodes alone would make an epoch of 3 batches
    and time mostly the start of the workers.
    """
    import torch
    from torch.utils.data import DataLoader, RandomSampler

    from pz_dataset.loader import AugmentConfig
    from pz_dataset.torch import CategoryMixSampler, PointTrackDataset, collate, make_loader

    ds = PointTrackDataset(path, num_points=2048, num_frames=10, image_size=224,
                           augment=AugmentConfig() if augment else None)
    warm, spare = 4, 16  # spare: batches left in the sampler, so the workers stay busy
    total = (batches + warm + spare) * batch_size
    sampler = (RandomSampler(ds, num_samples=total) if sampler_kind.startswith("shuffle")
               else CategoryMixSampler(ds, num_samples=total, seed=0))
    extra = {"collate_fn": collate} if sampler_kind == "shuffle-collate" else {}
    if fast:
        loader = make_loader(ds, batch_size, sampler=sampler, num_workers=workers)
    else:
        loader = DataLoader(ds, batch_size=batch_size, sampler=sampler, num_workers=workers,
                            prefetch_factor=4 if workers and sampler_kind.startswith("mix")
                            else None,
                            **extra)
    it = iter(loader)
    for _ in range(warm):
        next(it)
    pids = [w.pid for w in getattr(it, "_workers", [])]
    main0 = _cpu_s()
    cpu0 = main0 + sum(_cpu_s(p) for p in pids)
    t = time.perf_counter()
    n = 0
    for _ in range(batches):
        n += next(it)["points"].shape[0]
    rate = n / (time.perf_counter() - t)
    # at both readings the workers are as many batches ahead (the DataLoader keeps
    # its prefetch queue full), so the difference is the work of the n samples
    main1 = _cpu_s()
    cpu_ms = (main1 + sum(_cpu_s(p) for p in pids) - cpu0) / n * 1e3
    main_ms = (main1 - main0) / n * 1e3
    del it, loader
    torch.cuda.is_available()
    peak_children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return rate, peak_children, cpu_ms, main_ms


#: the table's row of each step of ``SampleReader.sample`` (``pz_dataset.loader.SAMPLE_STEPS``)
STEP_ROWS: dict[str, str] = {
    "_choose_points": "point choice",
    "_read": "read tracks, visible, cond_tracks, frame pose, rgb (open, checksum, "
             "decompress, copy)",
    "_sense": "sensor noise",
    "_frame_map": "frame map (normalization, augmentation rotation)",
    "_fill": "fill (affine map to the frame, point and cond_tracks noise, small keys)",
    "_image": "image (resize, augmentations, to CHW)",
}


def _time_steps(reader, clock: dict[str, float]) -> None:
    """Wrap each step method of ``reader`` (on the instance) so that it adds its CPU
    seconds to ``clock`` under its row's name; :func:`_untime_steps` undoes it."""
    from pz_dataset.loader import SAMPLE_STEPS

    for name in SAMPLE_STEPS:
        step, row = getattr(reader, name), STEP_ROWS[name]

        def timed(*args, _step=step, _row=row, **kwargs):
            t = time.process_time()
            try:
                return _step(*args, **kwargs)
            finally:
                clock[_row] = clock.get(_row, 0.0) + time.process_time() - t
        setattr(reader, name, timed)


def _untime_steps(reader) -> None:
    from pz_dataset.loader import SAMPLE_STEPS

    for name in SAMPLE_STEPS:
        reader.__dict__.pop(name, None)


def step_costs(path: str, n: int, repeats: int = 3) -> tuple[list[list[str]], float]:
    """CPU ms per sample of each step of ``SampleReader.sample`` and of the plain
    ``DataLoader``'s per-sample work (tensors, collation), in one process, for the
    issue-21 setting (default augmentations, batch 32): the rows, and the total
    measured with no step wrapped. The best of ``repeats`` passes of ``n`` samples.

    Each step is timed by wrapping its method on the reader (:func:`_time_steps`);
    the rest of ``sample`` (output arrays, sample key, RNG) is its time less its steps'."""
    import torch
    from torch.utils.data import default_collate

    from pz_dataset.loader import AugmentConfig
    from pz_dataset.torch import PointTrackDataset

    ds = PointTrackDataset(path, num_points=2048, num_frames=10, image_size=224,
                           augment=AugmentConfig())
    keys = np.random.default_rng(0).integers(0, len(ds), n).tolist()
    rest = "output arrays, sample key, RNG"

    def run(epoch: int, clock: dict[str, float] | None) -> float:
        if clock is not None:
            clock[rest] = 0.0
            _time_steps(ds.reader, clock)
        batch: list = []
        t0 = time.process_time()
        for draw, i in enumerate(keys):
            s0 = time.process_time()
            arrays = ds.reader.sample(i, epoch, draw)
            a = time.process_time()
            batch.append({k: torch.from_numpy(v) for k, v in arrays.items()})
            b = time.process_time()
            if len(batch) == 32:
                default_collate(batch)
                batch = []
            if clock is not None:
                clock[rest] += a - s0
                clock["tensors (from_numpy)"] = clock.get("tensors (from_numpy)", 0.0) + b - a
                clock["collation (default_collate)"] = (
                    clock.get("collation (default_collate)", 0.0) + time.process_time() - b)
        _untime_steps(ds.reader)
        if clock is not None:  # the sample's time less its steps'
            clock[rest] -= sum(clock.get(row, 0.0) for row in STEP_ROWS.values())
        return time.process_time() - t0

    run(0, None)
    total = min(run(1 + r, None) for r in range(repeats)) / n * 1e3
    best: dict[str, float] | None = None
    for r in range(repeats):
        clock: dict[str, float] = {}
        run(10 + r, clock)
        if best is None or sum(clock.values()) < sum(best.values()):
            best = clock
    assert best is not None
    s = sum(best.values())
    rows = [[name, f"{v / n * 1e3:.3f}", f"{100 * v / s:.0f}%"] for name, v in best.items()]
    rows.append(["sum (with the steps timed)", f"{s / n * 1e3:.3f}", "100%"])
    return rows, total


def sample_bytes(path: str) -> dict[str, int]:
    """Bytes of each key of one sample of the loader table's setting."""
    from pz_dataset.loader import SampleReader

    shapes = SampleReader(path, num_points=2048, num_frames=10, image_size=224).sample_shapes()
    return {k: int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            for k, (shape, dtype) in shapes.items()}


def _fresh_process_rate(path: str, setting: tuple[bool, int, bool, int, str],
                        batches: int) -> tuple[float, float, float, float, float]:
    """One loader setting in a new process, so that no state of this one is forked."""
    fast, workers, augment, batch, kind = setting
    env = dict(os.environ)
    if kind.endswith("-fresh"):
        env["PZ_WORKER_BUFFERS"] = "0"
    out = subprocess.run(
        [sys.executable, "-m", "tools.perf.loader", "--data", path, "--batches",
         str(batches), "--one", f"{int(fast)},{workers},{int(augment)},{batch},{kind}"],
        capture_output=True, text=True, check=True, env=env)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    return res["rate"], res["peak"], res["calibration"], res["cpu_ms"], res["main_ms"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", help="dataset folder (default: generate test scenes)")
    ap.add_argument("--episodes", type=int, default=96)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs per loader setting; the table shows the best and the median")
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--data-note", default=None,
                    help="what --data holds, for the section (default: its path)")
    ap.add_argument("--load", default=None,
                    help="what else ran on the machine, for the section (the load average "
                         "at the start is added)")
    ap.add_argument("--one", metavar="FAST,WORKERS,AUGMENT,BATCH,SAMPLER",
                    help="internal: measure one loader setting on --data, print JSON")
    args = ap.parse_args()
    if args.one:
        f, w, a, b, kind = args.one.split(",")
        cal = calibration_ms()
        rate, peak, cpu_ms, main_ms = dataloader_rate(
            args.data, int(w), bool(int(a)), args.batches, bool(int(f)), int(b), kind)
        print(json.dumps({"rate": rate, "peak": peak, "calibration": cal, "cpu_ms": cpu_ms,
                          "main_ms": main_ms}))
        return
    load = "load average {:.1f} / {:.1f} / {:.1f} (1 / 5 / 15 min) at the start".format(
        *os.getloadavg())
    load = f"{args.load}; {load}" if args.load else load
    import pz_dataset

    tmp = tempfile.mkdtemp(prefix="pz-loader-")
    if args.data:
        path, source, gen_rate = args.data, args.data_note or f"`{args.data}`", None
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
    for setting in SETTINGS:
        fast, workers, augment, batch, kind = setting
        runs = [_fresh_process_rate(path, setting, args.batches) for _ in range(args.repeats)]
        rates = [r[0] for r in runs]
        name = ("`make_loader`" if fast else "`DataLoader` + `collate`"
                if kind == "shuffle-collate" else "`DataLoader`")
        if kind.endswith("-fresh"):
            name += ", fresh shared memory"
        lrows.append([name, str(workers), "on" if augment else "off", str(batch),
                      "shuffle" if kind.startswith("shuffle") else "mix", f"{max(rates):.0f}",
                      f"{np.median(rates):.0f}", f"{min(r[3] for r in runs):.2f}",
                      f"{min(r[4] for r in runs):.2f}" if workers else "-",
                      f"{max(r[1] for r in runs):.0f}" if workers else "-",
                      f"{min(r[2] for r in runs):.0f}-{max(r[2] for r in runs):.0f}"])
        print(lrows[-1], flush=True)
    steps, step_total = step_costs(path, 1500)
    issue = lrows[-1]  # SETTINGS ends with issue 21's setting
    issue_cpu, issue_main = float(issue[7]), float(issue[8])
    ceiling = 2000 / issue_cpu
    def row(name: str, augment: str, batch: str = "64") -> list[str]:
        return next(r for r in lrows if r[0] == name and r[1] == "2" and r[2] == augment
                    and r[3] == batch)

    fresh_issue = row("`DataLoader`, fresh shared memory", "on", "32")
    fast_off, fast_off_fresh = row("`make_loader`", "off"), \
        row("`make_loader`, fresh shared memory", "off")
    verdict = (
        f"**The plain `DataLoader` target** of issues 21 and 34, 1,000 samples/s (last row of "
        f"the loader table): {issue[5]} samples/s at best here ({issue[6]} median), under "
        "the load above"
        + (", so not shown on this machine" if float(issue[5]) < 1000 else "")
        + f". Its {issue_cpu:.2f} CPU ms/sample would allow at most {ceiling:.0f} "
        "samples/s if the main process and both workers had two idle cores to themselves "
        + ("(short of 1,000 even then). " if ceiling < 1000 else
           "(a bound: the three processes never share two cores perfectly). ")
        + f"The sample itself costs {step_total:.2f} ms (the step table, measured minutes "
        "apart: the chunk reads and the image augmentations first); the rest, "
        f"{issue_cpu - step_total:.2f} ms or so, is the moving of batches from the workers "
        "to the main process. `PointTrackDataset.__getitems__` (which PyTorch's fetcher calls "
        "whenever it batches) builds each batch in one buffer, which `default_collate` hands "
        "back as it is, and a worker writes it into one of its reused shared buffers "
        "(`pz_dataset.batchpool`): one file descriptor a batch and no fresh pages. The rows "
        "marked *fresh shared memory* run the same loaders with `PZ_WORKER_BUFFERS=0`, "
        "fresh shared pages for every batch (what PyTorch's collation does in a worker), "
        "whose faulting and zeroing the workers pay: "
        f"{fresh_issue[7]} against {issue[7]} CPU ms/sample for the plain `DataLoader` "
        f"({fresh_issue[5]} against {issue[5]} samples/s), {fast_off_fresh[7]} against "
        f"{fast_off[7]} for `make_loader` without augmentations ({fast_off_fresh[5]} against "
        f"{fast_off[5]} samples/s). The main process's own share is {issue_main:.2f} "
        "ms/sample. The reused buffers stay mapped in the workers, so a worker's resident "
        "memory grows by the batches it has out at once (the peak RSS column). On this "
        "shared VM the CPU time per sample of one setting varies by up to a third between "
        "runs (the neighbours' load slows every core), so compare rows of one run.")
    main_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    moved = sample_bytes(path)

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
        f"**`PointTrackDataset` + `DataLoader`**, N = 2048, T = 10, 224x224 image; machine "
        f"load: {load}. Sampler `mix` = `CategoryMixSampler`; `shuffle` = what "
        "`shuffle=True` makes, `RandomSampler(ds)`, drawing as many permutations as the "
        "run needs (an epoch of a dataset that large; the last row is issue 21's plain "
        "`DataLoader(ds, batch_size=32, shuffle=True, num_workers=2)` with "
        "`augment=AugmentConfig()`, the row above it the same with "
        "`collate_fn=pz_dataset.torch.collate`). *Fresh shared memory*: run with "
        "`PZ_WORKER_BUFFERS=0`, no reused worker buffers. Each setting run "
        "`--repeats` times, each run in a "
        "fresh process (calibration measured at the start of each run). CPU ms/sample = "
        "user + system time of the main process and its workers over the timed batches, "
        "the best run: what a sample costs whatever else the machine runs; two cores give "
        "at most 2000 / (CPU ms/sample) samples/s. Peak RSS is the largest worker "
        f"process (this script's own process peaked at {main_rss:.0f} MB):\n\n"
        + table(["loader", "workers", "augmentations", "batch", "sampler", "best samples/s",
                 "median samples/s", "CPU ms/sample", "main process CPU ms/sample",
                 "worker peak RSS MB",
                 "calibration ms"], lrows),
        "**Where a sample's CPU time goes** (one process, no workers, default "
        "augmentations, batch 32 through `default_collate`; the steps of "
        "`SampleReader.sample` (`pz_dataset.loader.SAMPLE_STEPS`) timed with "
        "`time.process_time` by wrapping each step's method, best of 3 passes of 1500 "
        f"samples; {step_total:.3f} ms/sample with no step wrapped). In a 2-worker "
        "`DataLoader` a batch is built in one buffer (no per-sample tensors, no "
        "collation copy) and the main process maps and frees every batch; the table above "
        "has those costs, this one not:\n\n"
        + table(["step", "CPU ms/sample", "share"], steps),
        verdict,
        f"**Bytes a sample moves** from a worker to the main process (2048 points, T = 10, "
        f"224x224 image): {sum(moved.values()) / 1e3:.0f} kB; "
        + ", ".join(f"`{k}` {v / 1e3:.1f}" for k, v in sorted(moved.items(),
                                                          key=lambda kv: -kv[1])[:5])
        + f" kB, the other keys {sum(sorted(moved.values())[:-5])} bytes together; the image "
        "travels as uint8 (3, 224, 224), not as float32.",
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
