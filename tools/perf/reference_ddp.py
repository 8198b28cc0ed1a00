"""Data-parallel training throughput with the real loader, at 1, 2, 4 and 8 processes.

    python -m tools.perf.reference_ddp run --data DIR --gpus 1 2 4 8 --seconds 90 \\
        --out ddp.json              # one torchrun job per process count
    python -m tools.perf.reference_ddp report ddp.json [--write-doc]

Each job trains one config (default PointZero Base, bf16, N = 2048, T = 10;
``--config`` / ``--set`` as for ``pz train``) through the toolkit's own trainer
and loader on generated episodes, for a fixed wall time (``time_limit_s``), with
``torchrun --standalone --nproc_per_node n``. From the trainer's timeline (step,
time, loader wait at every log point) it takes the steady state, after
``--skip-s`` seconds of warm-up (workers starting, cuDNN tuning, the first
steps), and reports per job: samples/s, samples/s per process, the scaling
efficiency against one process (samples/s(n) / (n x samples/s(1))), model FLOPs
per sample (``torch.utils.flop_counter`` on one eager forward and backward of a
real batch) and MFU against the card's dense bf16 peak, the share of time rank
0 waited for data (a loader stall leaves the GPU idle), and the largest peak
GPU memory of any rank.

NVLink multicast stays off in every process started here (``NCCL_NVLS_ENABLE=0``,
``TORCH_SYMM_MEM_DISABLE_MULTICAST=1``, ``NVSHMEM_DISABLE_NVLS=1``), as the lent
GPU machines require. ``--device cpu`` runs the same jobs with gloo on CPU
processes (the test suite does, with a tiny model).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["main", "scaling_rows", "steady_state"]

DEFAULT_CONFIG = "reference_model/configs/pretrain_base.toml"
#: what the lent machines require of every process that may start NCCL
NCCL_ENV = {"NCCL_NVLS_ENABLE": "0", "TORCH_SYMM_MEM_DISABLE_MULTICAST": "1",
            "NVSHMEM_DISABLE_NVLS": "1"}
#: overrides of every job: no checkpoint until the time limit, no TensorBoard,
#: a fresh start, frequent log points for the timeline
JOB_OVERRIDES = ["steps=1000000000", "checkpoint_every=1000000000", "keep_checkpoints=1",
                 "resume=null", "tensorboard=false"]


def steady_state(timeline: list[tuple[int, float, float]], skip_s: float
                 ) -> tuple[int, float, float] | None:
    """(steps, seconds, loader-wait seconds) between the first log point at or after
    ``skip_s`` and the last one; None when fewer than two points lie there."""
    pts = [p for p in timeline if p[1] >= skip_s]
    if len(pts) < 2:
        return None
    (s0, t0, w0), (s1, t1, w1) = pts[0], pts[-1]
    return s1 - s0, t1 - t0, w1 - w0


# ----------------------------------------------------------------- the worker
def _flops_per_sample(trainer: Any) -> float | None:
    """Model FLOPs of one forward and backward of a real batch, per sample."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from pz_train.task import StepContext

    batch = next(iter(trainer.loader))
    ctx = StepContext(trainer.device, torch.Generator(device=trainer.device).manual_seed(0),
                      trainer._autocast, 0)
    counter = FlopCounterMode(display=False)
    trainer.model.train()
    with counter:
        loss, _ = trainer.task.loss(trainer.model, batch, ctx)
        loss.backward()
    trainer.optimizer.zero_grad(set_to_none=True)
    flops = counter.get_total_flops()
    return flops / trainer.cfg.batch_size if flops else None


def worker(args: argparse.Namespace) -> int:
    """One torchrun job: train for ``--seconds`` and write rank 0's figures."""
    import torch
    import torch.distributed as dist

    from pz_train.task import load_run_config
    from pz_train.trainer import Trainer
    from tools.perf.reference_gpu import peak_flops

    overrides = [*args.set, *JOB_OVERRIDES, f"data.path={json.dumps(args.data)}",
                 f"out_dir={json.dumps(args.run_dir)}", f"time_limit_s={args.seconds}",
                 f"log_every={args.log_every}", f"device={json.dumps(args.device)}"]
    cfg = load_run_config(file=args.config, overrides=overrides)
    trainer = Trainer(cfg, progress=False)
    try:
        trainer.build_data()
        flops = _flops_per_sample(trainer) if trainer.is_main else None
        result = trainer.fit()
        peak = torch.tensor([result.peak_memory_gib or 0.0], device=trainer.device)
        if trainer.distributed:
            dist.all_reduce(peak, op=dist.ReduceOp.MAX)
    finally:
        trainer.close()
    if not trainer.is_main:
        return 0
    steady = steady_state(result.timeline, args.skip_s)
    world, bsz = trainer.world, cfg.batch_size
    out: dict[str, Any] = {
        "processes": world, "batch_per_process": bsz, "device": str(trainer.device),
        "device_name": (torch.cuda.get_device_name(trainer.device)
                        if trainer.device.type == "cuda" else "cpu"),
        "bf16": trainer.use_bf16, "num_points": cfg.data.num_points,
        "num_workers": cfg.data.num_workers, "steps": result.step,
        "wall_s": result.wall_s, "skip_s": args.skip_s,
        "parameters": trainer.params_total, "trainable": trainer.params_trainable,
        "model_flops_per_sample": flops,
        "peak_memory_gib": float(peak.item()) if trainer.device.type == "cuda" else None,
        "torch": torch.__version__, "task": cfg.task}
    if steady is None:
        out["error"] = (f"fewer than two log points after {args.skip_s:.0f} s (log_every "
                        f"{args.log_every}, {result.step} steps in {result.wall_s:.0f} s)")
    else:
        steps, secs, wait = steady
        sps = steps * bsz * world / secs
        peak_f = peak_flops(trainer.device) if trainer.use_bf16 else None
        out.update({"steady_steps": steps, "steady_s": secs, "samples_per_s": sps,
                    "samples_per_s_per_process": sps / world,
                    "data_wait_fraction": wait / secs,
                    "mfu": (flops * sps / world / peak_f) if flops and peak_f else None})
    _write_json(Path(args.out), out)
    return 0


# ------------------------------------------------------------------ the driver
def _write_json(path: Path, data: dict[str, Any]) -> None:
    from pz_dataset.files import write_text_atomic

    write_text_atomic(path, json.dumps(data, indent=1) + "\n")


def _available(device: str) -> int | None:
    if device != "cuda":
        return None
    import torch

    return torch.cuda.device_count()


def run(args: argparse.Namespace) -> int:
    """One torchrun job per process count; the figures into ``--out``."""
    have = _available(args.device)
    jobs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="pz-ddp-") as tmp:
        for n in args.gpus:
            if have is not None and n > have:
                log.warning("%d processes: skipped, this machine has %d GPUs", n, have)
                jobs.append({"processes": n, "error": f"skipped: {have} GPUs here"})
                continue
            out = Path(tmp) / f"ddp-{n}.json"
            cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone",
                   f"--nproc_per_node={n}", "-m", "tools.perf.reference_ddp", "worker",
                   "--data", args.data, "--run-dir", str(Path(tmp) / f"run-{n}"),
                   "--seconds", str(args.seconds), "--skip-s", str(args.skip_s),
                   "--log-every", str(args.log_every), "--device", args.device,
                   "--out", str(out)]
            if args.config:
                cmd += ["--config", args.config]
            for s in args.set:
                cmd += ["--set", s]
            env = {**os.environ, **NCCL_ENV, "OMP_NUM_THREADS": os.environ.get(
                "OMP_NUM_THREADS", "1" if args.device == "cpu" else "4")}
            log.info("%d processes: %s", n, " ".join(cmd))
            t0 = time.perf_counter()
            try:
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True,
                                      timeout=args.seconds * 3 + 180)
            except subprocess.TimeoutExpired:
                jobs.append({"processes": n, "error": "the job ran out of time"})
                continue
            if proc.returncode != 0 or not out.is_file():
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
                jobs.append({"processes": n, "error": f"exit {proc.returncode}: "
                             + " | ".join(tail)[-600:]})
                log.error("%d processes failed: %s", n, jobs[-1]["error"])
                continue
            job = json.loads(out.read_text())
            job["job_s"] = time.perf_counter() - t0
            jobs.append(job)
            log.info("%d processes: %.1f samples/s", n, job.get("samples_per_s") or 0.0)
    data = {"date": time.strftime("%Y-%m-%d"), "config": args.config or DEFAULT_CONFIG,
            "set": list(args.set), "seconds": args.seconds, "jobs": jobs}
    _write_json(Path(args.out), data)
    print(render(data))
    return 0 if all("error" not in j for j in jobs) else 1


# ------------------------------------------------------------------ the report
def scaling_rows(jobs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The jobs with the scaling efficiency against the one-process job added."""
    one = next((j.get("samples_per_s") for j in jobs
                if j.get("processes") == 1 and "error" not in j), None)
    rows = []
    for j in jobs:
        r = dict(j)
        sps = j.get("samples_per_s")
        r["efficiency"] = sps / (j["processes"] * one) if sps and one else None
        rows.append(r)
    return rows


def _f(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def render(data: dict[str, Any]) -> str:
    from tools.perf.report import table

    rows = []
    for r in scaling_rows(data["jobs"]):
        if "error" in r:
            rows.append([str(r["processes"]), "-", "-", "-", "-", "-", "-", "-", r["error"]])
            continue
        rows.append([str(r["processes"]), _f(r.get("samples_per_s"), ".1f"),
                     _f(r.get("samples_per_s_per_process"), ".1f"),
                     _f(r.get("efficiency"), ".0%"), _f(r.get("mfu"), ".1%"),
                     _f(r.get("data_wait_fraction"), ".1%"),
                     _f(r.get("peak_memory_gib"), ".1f"), str(r.get("steps")), ""])
    return table(["processes", "samples/s", "per process", "scaling efficiency", "MFU",
                  "loader wait", "peak GiB", "steps", "note"], rows)


def report(args: argparse.Namespace) -> int:
    data = json.loads(Path(args.json).read_text())
    body = render(data)
    print(body)
    if args.write_doc:
        from tools.perf.report import write_section

        ok = [j for j in data["jobs"] if "error" not in j]
        first = ok[0] if ok else {}
        about = (f"Config `{data['config']}`"
                 + (f" with `{' '.join(data['set'])}`" if data["set"] else "")
                 + f"; {first.get('batch_per_process', '?')} samples of "
                 f"{first.get('num_points', '?')} points per process and step, "
                 f"{first.get('num_workers', '?')} loader workers per process, bf16 "
                 f"{'on' if first.get('bf16') else 'off'}; each job trains for "
                 f"{data['seconds']} s of wall time and is measured after its first "
                 f"{first.get('skip_s', '?')} s. Samples/s: all processes together in the "
                 "steady state; scaling efficiency: samples/s(n) / (n x samples/s(1)); "
                 "MFU: model FLOPs per sample (torch.utils.flop_counter, one eager forward "
                 "and backward) x samples/s per process / the card's dense bf16 peak; loader "
                 "wait: the share of rank 0's steady-state time spent waiting for a batch; "
                 "peak GiB: the largest of the ranks' peak allocated memory.")
        write_section("ddp_scaling", "Data-parallel training (torchrun, real loader)",
                      f"{about}\n\n{body}", command="python -m tools.perf.reference_ddp run",
                      measured_on=first.get("device_name", "?"), date=data.get("date"))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="tools.perf.reference_ddp",
                                description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--data", required=True, help="training dataset folder")
        q.add_argument("--config", default=None,
                       help=f"run config (default {DEFAULT_CONFIG}, with random frozen "
                       "DINOv2 weights when its weights file is missing)")
        q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
        q.add_argument("--seconds", type=float, default=90.0, help="training time per job")
        q.add_argument("--skip-s", type=float, default=None,
                       help="warm-up seconds left out of the rates (default: a third)")
        q.add_argument("--log-every", type=int, default=5, help="steps between log points")
        q.add_argument("--device", default="cuda", choices=("cuda", "cpu"))

    r = sub.add_parser("run", help="one torchrun job per process count")
    common(r)
    r.add_argument("--gpus", type=int, nargs="+", default=[1, 2, 4, 8],
                   help="process counts (counts above the GPUs present are skipped)")
    r.add_argument("--out", required=True, help="JSON file of the figures")
    w = sub.add_parser("worker", help=argparse.SUPPRESS)
    common(w)
    w.add_argument("--run-dir", required=True)
    w.add_argument("--out", required=True)
    rep = sub.add_parser("report", help="the table of a run's JSON")
    rep.add_argument("json")
    rep.add_argument("--write-doc", action="store_true",
                     help="write the section of docs/performance.md")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if args.cmd == "report":
        return report(args)
    if args.skip_s is None:
        args.skip_s = args.seconds / 3
    if args.config is None:
        args.config = DEFAULT_CONFIG
        weights = Path("weights/dinov2_vitb14_pretrain.pth")
        if not weights.is_file():  # the same FLOPs and memory with random frozen weights
            args.set = ["model.dinov2_weights=null", *args.set]
    return run(args) if args.cmd == "run" else worker(args)


if __name__ == "__main__":
    sys.exit(main())
