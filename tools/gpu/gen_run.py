"""The ``gen`` part's steps: ``pz generate --device cuda`` of every generator, timed.

    python -m tools.gpu.gen_run --out RES --data /tmp/pz-gpu-kit/gen-data --budget 480

Each step is one ``pz generate`` (``python -m pz_dataset.cli``, fixed seed, default
224 x 224 px, ``--workers 1``, into a fresh folder) and ``pz validate`` of what it
wrote, under the smaller of its own limit and what is left of ``--budget``. While a
step runs, ``nvidia-smi`` is read every half second (the card's memory in use: its
peak, and what stays after the step). Every step's figures go into ``RES/gen.json``
(rewritten after each step, so a part stopped by its limit keeps the finished ones),
its output into ``RES/logs/gen_<step>.log``. Seconds per episode are wall seconds of
the ``pz generate`` process (its start, Warp's init and kernel compiles included)
over the episodes written: the first cloth step with one world pays Warp's compiles
(cached in ~/.cache/warp), the second one does not. See docs/gpu.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class GenStep:
    """One step: ``pz generate`` (``module`` ``pz_dataset.cli``, then ``pz validate``),
    a timed run of :mod:`tools.gpu.gen_bench` (``worlds`` per batch, after a warm-up;
    then ``pz validate`` of its run), or any other script (``module`` and ``args``;
    ``{res}`` in an argument is the results folder, ``{data}`` the step's scratch
    folder), whose last JSON line is its result."""

    name: str
    generator: str = ""
    device: str = "cuda"
    episodes: int = 0
    sets: tuple[str, ...] = ()
    limit_s: int = 120
    module: str = "pz_dataset.cli"
    worlds: int = 1
    args: tuple[str, ...] = ()
    workers: int = 1
    fill_ahead: bool = False

    def argv(self, out: Path, seed: int, res: Path | None = None) -> list[str]:
        if self.module == "pz_dataset.cli":
            args = ["generate", self.generator, "--out", str(out), "--num-episodes",
                    str(self.episodes), "--seed", str(seed), "--workers", "1", "--device",
                    self.device]
        elif self.module == "tools.gpu.gen_bench":
            args = ["--generator", self.generator, "--device", self.device, "--episodes",
                    str(self.episodes), "--worlds", str(self.worlds), "--out", str(out)]
            if self.workers > 1:
                args += ["--workers", str(self.workers)]
            if self.fill_ahead:
                args += ["--fill-ahead"]
        else:
            return [a.replace("{res}", str(res or out)).replace("{data}", str(out))
                    for a in self.args]
        for s in self.sets:
            args += ["--set", s]
        return args

    def written_folder(self, out: Path) -> Path | None:
        """The dataset folder the step writes (validated after it), None for a script."""
        return {"pz_dataset.cli": out, "tools.gpu.gen_bench": out / "run"}.get(self.module)


def _bench(name: str, generator: str, episodes: int, worlds: int = 1, limit_s: int = 120,
           sets: tuple[str, ...] = (), workers: int = 1, fill_ahead: bool = False) -> GenStep:
    return GenStep(name, generator, "cuda:0", episodes, sets, limit_s,
                   module="tools.gpu.gen_bench", worlds=worlds, workers=workers,
                   fill_ahead=fill_ahead)


def _script(name: str, module: str, *args: str, limit_s: int = 120) -> GenStep:
    return GenStep(name, limit_s=limit_s, module=module, args=args)


def _levers(name: str, sets: tuple[str, ...]) -> tuple[GenStep, GenStep]:
    """A physics lever's two steps: ``cloth_batch`` at 32 and 128 worlds and
    ``cloth_quality`` on 64 seeds at 32 worlds, both with ``sets``."""
    flags = tuple(a for kv in sets for a in ("--set", kv))
    return (_script(f"cloth_batch_{name}", "tools.perf.cloth_batch", "--device", "cuda:0",
                    "--worlds", "32,128", *flags, "--out-json",
                    f"{{res}}/cloth_batch_{name}.json", "--no-write", limit_s=200),
            _script(f"cloth_quality_{name}", "tools.perf.cloth_quality", "--device",
                    "cuda:0", "--seeds", "64", "--worlds", "32", *flags, "--json",
                    f"{{res}}/cloth_quality_{name}.json", "--no-write", limit_s=150))


#: the steps, in groups of one call each (``GEN_ARGS="--only ..."``, docs/gpu.md):
#: cloth's first step pays Warp's compiles (more than 150 s on an H200, 2026-12-24)
GROUPS = {
    # the call that installs: cloth at the default config, 1 to 32 worlds
    "cloth": ("cloth_k1", "cloth_k8", "cloth_k32"),
    # simulation alone against worlds, and 128 worlds through pz generate's path
    "worlds": ("cloth_batch", "cloth_k128"),
    # the same with graph replay, and the kernel profile
    "graphs": ("cloth_batch_graph", "cloth_profile"),
    # 256 worlds (what --device cuda picks on an 80 GB card) over more than one full
    # batch, so that the retries' small batches at the end weigh less (2026-12-24, H100:
    # 128 episodes at 128 worlds took 1.24 s an episode, the simulation alone 0.54 s)
    "steady": ("cloth_k256",),
    # the same at the smaller self-contact reach (levers_gap below; 2026-12-25, H100: 384
    # episodes did not finish in 512 s, so both steps now make 288, and gen_bench logs
    # its progress lines, which show the rate of a step stopped at its limit)
    "steady_gap12": ("cloth_k256_gap12",),
    # the physics levers against the 0.1 s target (self-contact is 86 % of the device
    # time, 2026-12-24, H100), each timed at 32 and 128 worlds and gated on the
    # cloth_quality seeds (compare with --compare against cloth_quality): half as many
    # substeps with twice the detection gap (the same 4.5-4.9 m/s speed cap), and fewer
    # VBD iterations with detection once a substep
    "levers_dt": ("cloth_batch_dt240", "cloth_quality_dt240"),
    "levers_it": ("cloth_batch_it3", "cloth_quality_it3"),
    # a smaller detection reach at the default substep: margin + gap 16 mm against 24,
    # so fewer candidate pairs for detection, forces and truncation
    "levers_gap": ("cloth_batch_gap12", "cloth_quality_gap12"),
    # 2026-12-24, H200: gap 0.012 kept the acceptance (48 of 64 against 50) and the
    # episodes over each gate's limit (self-intersections 10 against 9) at 1.65x the
    # substeps' speed; a reach of 20 mm between the two, for the margin
    "levers_gap16": ("cloth_batch_gap16", "cloth_quality_gap16"),
    # the strain rejections' cause, the grippers' point load (1 to 7 particles held in a
    # 2 cm radius, docs/generators.md): quality only, grasping 3.5 and 5 cm patches
    "levers_grasp": ("cloth_quality_grasp35", "cloth_quality_grasp50"),
    # the host's share spread over processes: 4 or 8 pz workers share the card, each
    # building, tracking and writing its own batches (2026-12-25, H100: model building
    # took 27 of the 84 s of a 128-world batch, and the substeps 0.37 s an episode)
    "cloth_workers": ("cloth_w4", "cloth_w8"),
    # a run's short last batches filled with later attempts (generate_dataset's
    # fill_ahead), against cloth_k32 and cloth_k128 of the same card
    "fill": ("cloth_k32_fill", "cloth_k128_fill"),
    # self-contact detected once a substep instead of twice: speed and quality on the
    # cloth_quality step's seeds (compare with --compare)
    "detection": ("cloth_batch_pre_init", "cloth_quality_pre_init"),
    # the other generators at 224 x 224, rendering, quality by device, free fall, collapse
    "others": ("test_scene", "rigid", "articulated", "rigid_w8", "articulated_w8",
               "test_scene_cpu", "render", "cloth_quality", "cloth_freefall",
               "cloth_collapse"),
}
STEPS = (
    _bench("cloth_k1", "cloth", 2, 1, limit_s=300),
    _bench("cloth_k8", "cloth", 16, 8, limit_s=120),
    # 64 episodes at 32 worlds: 3-4 batches of ~35 s each on an H200 (2026-12-24: 150 s
    # was too short)
    _bench("cloth_k32", "cloth", 64, 32, limit_s=240),
    # 2026-12-24, H200, before the sparse contact filters: one batch took 11.7 s with
    # 1 world, 26 s with 8 and 47 s with 32 (150 s was too short for 1, 8, 32 and 128)
    # and the host's model building of 32 worlds under cProfile (2026-12-24, H200: 9 s
    # for 32 worlds, 49 s for 128, against 0.09 s a world on this 2-core CPU)
    _script("cloth_batch", "tools.perf.cloth_batch", "--device", "cuda:0", "--worlds",
            "1,32,128", "--profile-build", "32", "--out-json", "{res}/cloth_batch.json",
            "--no-write", limit_s=260),
    _script("cloth_batch_graph", "tools.perf.cloth_batch", "--device", "cuda:0", "--worlds",
            "1,32,128", "--graph", "--out-json", "{res}/cloth_batch_graph.json",
            "--no-write", limit_s=200),
    # device time by kernel: 3 frames of 32 worlds (Warp's activity timing slows the
    # launches, so its batch time is not the one to quote)
    _script("cloth_profile", "tools.perf.cloth_batch", "--device", "cuda:0", "--worlds",
            "32", "--frames", "3", "--profile", "--out-json", "{res}/cloth_profile.json",
            "--no-write", limit_s=90),
    _bench("cloth_k128", "cloth", 128, 128, limit_s=300),
    _bench("cloth_k256", "cloth", 288, 256, limit_s=540),
    _bench("cloth_k256_gap12", "cloth", 288, 256, limit_s=540,
           sets=("sim.self_contact_gap_m=0.012",)),
    # 256 episodes: 4 x 64 and 8 x 32 worlds at once (tasks of at most 64 episodes)
    _bench("cloth_w4", "cloth", 256, 64, limit_s=270, workers=4),
    _bench("cloth_w8", "cloth", 256, 32, limit_s=270, workers=8),
    _bench("cloth_k32_fill", "cloth", 64, 32, limit_s=240, fill_ahead=True),
    _bench("cloth_k128_fill", "cloth", 128, 128, limit_s=300, fill_ahead=True),
    _script("cloth_batch_pre_init", "tools.perf.cloth_batch", "--device", "cuda:0",
            "--worlds", "1,32", "--graph", "--set", "sim.self_contact_detection=pre_init",
            "--out-json", "{res}/cloth_batch_pre_init.json", "--no-write", limit_s=120),
    _script("cloth_quality_pre_init", "tools.perf.cloth_quality", "--device", "cuda:0",
            "--seeds", "64", "--worlds", "32", "--set", "sim.self_contact_detection=pre_init",
            "--json", "{res}/cloth_quality_pre_init.json", "--no-write", limit_s=150),
    *_levers("dt240", ("sim.substep_s=0.004166666666666667", "sim.self_contact_gap_m=0.04",
                       "sim.vbd_contact_buffer=128")),
    *_levers("it3", ("sim.iterations=3", "sim.self_contact_detection=pre_init")),
    *_levers("gap12", ("sim.self_contact_gap_m=0.012",)),
    *_levers("gap16", ("sim.self_contact_gap_m=0.016",)),
    *(_levers(f"grasp{r}", (f"grasp_radius_m=0.0{r}",))[1] for r in (35, 50)),
    _bench("test_scene", "test-scene", 32, limit_s=60),
    _bench("rigid", "rigid", 32, limit_s=60),
    _bench("articulated", "articulated", 32, limit_s=60),
    # 8 processes sharing the card: one world's episode spends ~70 % of its time writing
    # on the host (2026-12-24), so the host's cores write in parallel
    _bench("rigid_w8", "rigid", 256, limit_s=90, workers=8),
    _bench("articulated_w8", "articulated", 256, limit_s=90, workers=8),
    # the same on the card's host CPU (one core): the baseline on the same machine
    GenStep("test_scene_cpu", "test-scene", "cpu", 4, limit_s=60,
            module="tools.gpu.gen_bench"),
    _script("render", "tools.perf.render", "--device", "cuda:0", "--episodes", "5",
            "--json", "{res}/render.json", "--no-write", limit_s=90),
    _script("cloth_quality", "tools.perf.cloth_quality", "--device", "cuda:0", "--seeds",
            "64", "--worlds", "32", "--json", "{res}/cloth_quality.json", "--no-write",
            limit_s=150),
    _script("cloth_freefall", "tools.perf.cloth_freefall", "--device", "cuda:0", "--json",
            "{res}/cloth_freefall.json", "--no-write", limit_s=60),
    _script("cloth_collapse", "tools.perf.cloth_collapse", "--device", "cuda:0", "--json",
            "{res}/cloth_collapse.json", "--no-write", limit_s=90),
)
#: a dry run (PZ_GPU_KIT_DRY=1, on a CPU): tiny test scenes only
DRY_STEPS = (GenStep("test_scene_cpu", "test-scene", "cpu", 2,
                     ("observer.camera.height=32", "observer.camera.width=32"), limit_s=60),
             GenStep("test_scene_bench_cpu", "test-scene", "cpu", 2,
                     ("observer.camera.height=32", "observer.camera.width=32"), limit_s=60,
                     module="tools.gpu.gen_bench"))


def gpu_memory_mib() -> float | None:
    """Memory in use on GPU 0 [MiB] (nvidia-smi), None without it."""
    if not shutil.which("nvidia-smi"):
        return None
    try:
        q = subprocess.run(["nvidia-smi", "--query-gpu=memory.used", "--format=csv,noheader,"
                            "nounits", "-i", "0"], capture_output=True, text=True, timeout=10)
        return float(q.stdout.split()[0])
    except (OSError, ValueError, IndexError, subprocess.TimeoutExpired):
        return None


@dataclass
class _Poll:
    peak: float | None = None
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        while not self.stop.is_set():
            m = gpu_memory_mib()
            if m is not None:
                self.peak = m if self.peak is None else max(self.peak, m)
            self.stop.wait(0.5)


def _json_line(text: str) -> dict | None:
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                continue
    return None


def _run(argv: list[str], limit: float, log, module: str = "pz_dataset.cli"
         ) -> tuple[int, float, str]:
    """Run ``python -m MODULE ARGV``; returns (exit status, wall s, stdout)."""
    cmd = [sys.executable, "-m", module, *argv]
    log.write(f"$ {' '.join(cmd)}\n")
    log.flush()
    t = time.perf_counter()
    try:
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, text=True,
                           timeout=max(limit, 1))
        rc, out = p.returncode, p.stdout
    except subprocess.TimeoutExpired as exc:
        rc = 124
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
    wall = time.perf_counter() - t
    log.write(out)
    log.write(f"\n[exit {rc} after {wall:.1f} s]\n")
    log.flush()
    return rc, wall, out


def run_steps(steps: tuple[GenStep, ...], out: Path, data: Path, budget: float,
              seed: int = 0) -> dict:
    """Run ``steps`` within ``budget`` seconds; writes and returns ``out/gen.json``."""
    t0 = time.perf_counter()
    (out / "logs").mkdir(parents=True, exist_ok=True)
    result = {"budget_s": budget, "seed": seed, "date": time.strftime("%Y-%m-%d"),
              "gpu_memory_mib_before": gpu_memory_mib(),
              "steps": []}
    for step in steps:
        left = budget - (time.perf_counter() - t0)
        row = {**asdict(step), "sets": list(step.sets)}
        if left < 20:
            row["status"] = "skipped (no time left)"
            result["steps"].append(row)
            continue
        folder = data / step.name
        shutil.rmtree(folder, ignore_errors=True)
        poll = _Poll()
        th = threading.Thread(target=poll.run, daemon=True)
        th.start()
        with open(out / "logs" / f"gen_{step.name}.log", "w") as log:
            rc, wall, text = _run(step.argv(folder, seed, out), min(step.limit_s, left - 10),
                                  log, step.module)
            poll.stop.set()
            th.join()
            summary = _json_line(text) or {}
            row.update(rc=rc, wall_s=round(wall, 2), result=summary,
                       gpu_memory_peak_mib=poll.peak, gpu_memory_after_mib=gpu_memory_mib())
            written = summary.get("written")
            if written is None:  # a bench row
                written = (summary.get("report") or {}).get("written")
            row["s_per_episode"] = (summary.get("s_per_episode")
                                    or (round(wall / written, 3) if written else None))
            row["rejections"] = summary.get("rejections",
                                            (summary.get("report") or {}).get("rejections"))
            left = budget - (time.perf_counter() - t0)
            target = step.written_folder(folder)
            if target is not None and written and left > 5:
                vrc, vwall, vtext = _run(["validate", str(target)], min(60, left - 2), log)
                row["validate"] = {"rc": vrc, "wall_s": round(vwall, 2),
                                   "text": vtext.strip().splitlines()[-1:] or [""]}
            elif target is None:
                row["validate"] = {"rc": 0, "text": ["(a script: nothing to validate)"]}
        row["status"] = ("ok" if rc == 0 and row.get("validate", {}).get("rc") == 0
                         else "timed out" if rc == 124 else f"failed (exit {rc})"
                         if rc else "validate failed")
        result["steps"].append(row)
        (out / "gen.json").write_text(json.dumps(result, indent=1))
        print(line(row), flush=True)
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    (out / "gen.json").write_text(json.dumps(result, indent=1))
    return result


def line(row: dict) -> str:
    """One step of gen.json as a line of text."""
    if "rc" not in row:
        return f"{row['name']:<18} {row['status']}"
    v = row.get("validate", {})
    mem = row.get("gpu_memory_peak_mib")
    spe = row.get("s_per_episode")
    res = row["result"]
    written = res.get("written", (res.get("report") or {}).get("written", 0)) or 0
    return (f"{row['name']:<18} {row['status']:<16} {written:>3} ep "
            f"{row['wall_s']:>7.1f} s  " + (f"{spe:>7.2f} s/ep" if spe else "      - s/ep")
            + f"  GPU peak {mem if mem is not None else '-'} MiB  rejections "
            f"{row.get('rejections')}  validate: {' '.join(v.get('text', ['-']))}")


def select_steps(steps: tuple[GenStep, ...], group: str | None, only: list[str] | None
                 ) -> tuple[GenStep, ...]:
    """The steps of ``group`` (in their order), or those named by ``only`` in the order
    given (a short call runs what matters first); ValueError names an unknown step."""
    if group:
        steps = tuple(s for s in steps if s.name in GROUPS[group])
    if only:
        by_name = {s.name: s for s in steps}
        unknown = [n for n in only if n not in by_name]
        if unknown:
            raise ValueError(f"unknown step(s) {', '.join(unknown)}; "
                             f"known: {', '.join(by_name)}")
        steps = tuple(by_name[n] for n in dict.fromkeys(only))
    return steps


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="results folder (gen.json, logs)")
    p.add_argument("--data", type=Path, required=True, help="scratch folder of the datasets")
    p.add_argument("--budget", type=float, default=480, help="seconds for all the steps")
    p.add_argument("--only", nargs="*", help="step names to run")
    p.add_argument("--group", choices=sorted(GROUPS), help="one group of steps (a call's)")
    p.add_argument("--dry", action="store_true", help="tiny CPU steps (a smoke test)")
    args = p.parse_args(argv)
    try:
        steps = select_steps(DRY_STEPS if args.dry else STEPS,
                             None if args.dry else args.group, args.only)
    except ValueError as exc:
        p.error(str(exc))
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    # gen_bench's progress lines in each step's log, twice as often as pz's default
    os.environ.setdefault("PZ_PROGRESS_INTERVAL_S", "15")
    res = run_steps(steps, args.out, args.data, args.budget)
    bad = [s for s in res["steps"] if s["status"] != "ok"]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
