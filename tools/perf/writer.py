"""Milliseconds per episode of ``DatasetWriter.write``: zarr-python's path against the direct one.

Usage: ``python -m tools.perf.writer [--data DIR] [--episodes 6] [--repeats 5] [--no-write]``

Real episodes at the default 224x224 (made once with ``pz generate`` into
``--data`` and reused): rigid and articulated at their defaults, cloth with a short
settling, no pre-fold and about 300 vertices (``CLOTH_SETS``: the simulation is
shortened, the arrays are the default size). Every episode is loaded into memory,
then written into a fresh dataset folder (one shard) by the dataset writer, once
per path and repeat, the two paths alternating:

- *zarr-python*: the writer's path until 2026-12-24, reproduced: the checksum,
  every array created and filled through zarr-python's synchronous API
  (``write_episode_group_serial``), the group's size by ``du``, then the
  statistics, one after another on the calling thread;
- *direct*: the writer as it is (``pz_dataset.io.fastwrite``: the files encoded
  and written by a few threads, the checksum and statistics beside them).

The two folders are compared file by file (they must be the same bytes). Figures:
the median over every write of every repeat of the wall time of ``write`` (the
shard's commit at ``close`` is not in it), and the CPU time of this process per
episode (all threads).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import Future
from pathlib import Path

from pz_dataset.episode import Episode
from pz_dataset.io import fastwrite
from pz_dataset.io import writer as writer_mod
from pz_dataset.io.reader import open_dataset
from tools.perf.report import calibration_ms, table, write_section

GENERATORS = ("rigid", "articulated", "cloth")
#: the cloth episodes' overrides: a short simulation, arrays at the default size
CLOTH_SETS = ("settle_s=0.05", "prefold_probability=0", "garment.target_vertices=300")
SEED = 3


def ensure_episodes(data: Path, gen: str, n: int) -> Path:
    """``data/<gen>``: ``n`` episodes of ``gen`` made by ``pz generate`` (seed
    :data:`SEED`, one worker), unless that folder already holds ``n``."""
    out = data / gen
    if out.exists():
        try:
            if len(open_dataset(str(out))) >= n:
                return out
        except Exception:  # noqa: BLE001 - an unfinished folder: made again
            pass
        shutil.rmtree(out)
    cmd = [sys.executable, "-m", "pz_dataset.cli", "generate", gen, "--out", str(out),
           "--num-episodes", str(n), "--seed", str(SEED), "--workers", "1", "--no-progress"]
    for s in CLOTH_SETS if gen == "cloth" else ():
        cmd += ["--set", s]
    print("+", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True, env={**os.environ, "MUJOCO_GL": os.environ.get(
        "MUJOCO_GL", "egl")})
    return out


def load(path: Path, n: int) -> list[Episode]:
    """The first ``n`` episodes of a dataset, every array in memory."""
    ds = open_dataset(str(path))
    return [Episode(dict(ds[i].meta), ds[i].arrays()) for i in range(min(n, len(ds)))]


def _done(fn, *args) -> Future:
    """``fn(*args)`` computed now, on the calling thread, as a finished future."""
    f: Future = Future()
    f.set_result(fn(*args))
    return f


def write_all(episodes: list[Episode], out: str, path: str) -> tuple[list[float], float]:
    """Write the episodes into a new folder ``out`` by ``path``; returns the wall time
    of each ``write`` and the CPU time per episode [s]."""
    saved = writer_mod.write_episode_group, fastwrite.submit
    if path == "zarr-python":
        writer_mod.write_episode_group = writer_mod.write_episode_group_serial
        fastwrite.submit = _done
    times = []
    try:
        with writer_mod.DatasetWriter(out, episodes_per_shard=len(episodes) + 1) as w:
            c0 = time.process_time()
            for ep in episodes:
                t = time.perf_counter()
                w.write(ep)
                times.append(time.perf_counter() - t)
            cpu = (time.process_time() - c0) / len(episodes)
    finally:
        writer_mod.write_episode_group, fastwrite.submit = saved
    return times, cpu


def same_files(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    return fa == fb and all((a / f).read_bytes() == (b / f).read_bytes() for f in fa)


PATHS = ("zarr-python", "direct")


def measure(episodes: list[Episode], repeats: int) -> dict:
    times = {p: [] for p in PATHS}
    cpus = {p: [] for p in PATHS}
    same = True
    with tempfile.TemporaryDirectory(prefix="pz-perf-writer-") as tmp:
        for r in range(repeats):
            order = PATHS if r % 2 == 0 else PATHS[::-1]
            for p in order:
                out = Path(tmp) / p / "data"  # the same folder name: the same card
                shutil.rmtree(out, ignore_errors=True)
                t, c = write_all(episodes, str(out), p)
                times[p] += t
                cpus[p].append(c)
            same = same and same_files(Path(tmp) / PATHS[0] / "data",
                                       Path(tmp) / PATHS[1] / "data")
    return {"ms": {p: 1e3 * statistics.median(times[p]) for p in PATHS},
            "cpu_ms": {p: 1e3 * statistics.median(cpus[p]) for p in PATHS},
            "same": same, "writes": len(times[PATHS[0]])}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path.home() / ".cache" / "pointzero" /
                    "perf-writer", help="where the episodes are made once and kept")
    ap.add_argument("--episodes", type=int, default=6, help="episodes per generator")
    ap.add_argument("--repeats", type=int, default=5, help="writes of them per path")
    ap.add_argument("--generators", nargs="+", default=list(GENERATORS), choices=GENERATORS)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args(argv)

    sources = {g: ensure_episodes(args.data, g, args.episodes) for g in args.generators}
    load_start = os.getloadavg()
    cal = calibration_ms()
    rows, notes = [], []
    for gen, src in sources.items():
        eps = load(src, args.episodes)
        mb = statistics.mean(sum(a.nbytes for a in ep.arrays().values()) for ep in eps) / 1e6
        n = statistics.median(ep.dims["N"] for ep in eps)
        res = measure(eps, args.repeats)
        old, new = res["ms"]["zarr-python"], res["ms"]["direct"]
        rows.append([gen, str(len(eps)), f"{mb:.2f}", f"{n:.0f}", f"{old:.1f}", f"{new:.1f}",
                     f"{old / new:.2f}x", f"{res['cpu_ms']['zarr-python']:.1f}",
                     f"{res['cpu_ms']['direct']:.1f}", "yes" if res["same"] else "**no**"])
        if not res["same"]:
            notes.append(f"{gen}: the two folders differ")
        print(rows[-1], flush=True)
    load_end = os.getloadavg()
    header = ["generator", "episodes", "MB of arrays / episode", "median N",
              "zarr-python ms / episode", "direct ms / episode", "speed-up",
              "zarr-python CPU ms / episode", "direct CPU ms / episode", "same bytes"]
    threads = fastwrite.thread_count()
    body = (
        f"`DatasetWriter.write` per episode, median over {args.repeats} writes of each "
        f"episode per path (the two paths alternating, each into a fresh folder, one "
        f"shard; the commit at `close` not included). Episodes: {args.episodes} per "
        f"generator made by `pz generate` (seed {SEED}, one worker) at the default "
        f"224x224, T = 10; cloth with `--set` {', '.join(f'`{s}`' for s in CLOTH_SETS)} "
        f"(a shorter simulation, arrays of the default size). *zarr-python*: the "
        f"writer's path until 2026-12-24 (checksum, then every array created and filled "
        f"through zarr-python's synchronous API, `du` of the group, then the statistics, "
        f"one after another); *direct*: `pz_dataset.io.fastwrite` ({threads} writing "
        f"threads here: one per core, at most {fastwrite.MAX_THREADS}). CPU: this "
        f"process's CPU time per episode, all threads. Same bytes: the two folders "
        f"compared file by file. Machine load: load average "
        f"{load_start[0]:.1f} / {load_start[1]:.1f} / {load_start[2]:.1f} (1 / 5 / 15 "
        f"min) at the start, {load_end[0]:.1f} / {load_end[1]:.1f} / {load_end[2]:.1f} "
        f"at the end (the benchmark itself keeps the writing threads busy; nothing "
        f"else of ours ran; other sessions' jobs may share the host); calibration "
        f"workload at the start {cal:.0f} ms.\n\n" + table(header, rows))
    if notes:
        body += "\n\n" + "; ".join(notes)
    print(body)
    if not args.no_write:
        print("wrote", write_section("writer", "Episode writer", body))


if __name__ == "__main__":
    main()
