"""GPU throughput of the reference model on synthetic batches: one command, torch only.

    python -m reference_model.perf_gpu --out perf.json                 # Small and Base, bf16
    python -m reference_model.perf_gpu --device cpu --size tiny --batch-size 2 \\
        --num-points 128 --train-steps 2 --warmup 1 --scenes 2 --out /tmp/perf.json

Measures, per size:

- training: optimizer steps per second and samples per second (AdamW, bf16
  autocast on GPUs, gradient clipping; the objective's real loss), peak memory;
- sampling: scenes per second with S samples of N points and the sampler's
  Euler steps (4), the context encoded once per scene, peak memory;
- whether PyTorch's flash-attention kernel accepts the model's attention calls.

Needs no dataset: :func:`synthetic_batch` makes rigidly moving random point
clouds with conditioning tracks and random images (pass another generator
function to :func:`measure` to time other data). Imports nothing but torch and
this package's model code, so it runs on a bare GPU machine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from reference_model.config import SIZES, ModelConfig, ObjectiveConfig
from reference_model.model import PointZero, count_parameters
from reference_model.objectives import sample, training_loss

__all__ = ["measure", "synthetic_batch"]

BatchFn = Callable[..., dict[str, torch.Tensor]]


def synthetic_batch(batch_size: int, num_points: int, num_frames: int, image_size: int, *,
                    generator: torch.Generator, device: torch.device | str,
                    cond_tracks: int = 3) -> dict[str, torch.Tensor]:
    """A loader-like batch in normalized coordinates: points (B, N, 3), tracks (B, T, N, 3),
    cond_tracks (B, T, 3, 3) (the first ``cond_tracks`` points' tracks, zero-padded),
    image (B, 3, S, S) uint8. Each cloud turns about z and translates at a random rate."""
    g = generator
    B, N, T = batch_size, num_points, num_frames
    pts = torch.randn(B, N, 3, generator=g) * 0.5
    omega = (torch.rand(B, generator=g) - 0.5) * 0.4  # rad per frame
    vel = torch.randn(B, 3, generator=g) * 0.05
    k = torch.arange(T, dtype=torch.float32)
    ang = omega[:, None] * k[None]  # (B, T)
    c, s = ang.cos(), ang.sin()
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]  # (B, N)
    tracks = torch.stack([c[:, :, None] * x[:, None] - s[:, :, None] * y[:, None],
                          s[:, :, None] * x[:, None] + c[:, :, None] * y[:, None],
                          z[:, None].expand(B, T, N)], dim=-1)  # (B, T, N, 3)
    tracks = tracks + vel[:, None, None] * k[None, :, None, None]
    cond = torch.zeros(B, T, 3, 3)
    cond[:, :, :cond_tracks] = tracks[:, :, :cond_tracks]
    image = torch.randint(0, 256, (B, 3, image_size, image_size), dtype=torch.uint8, generator=g)
    out = {"points": pts, "tracks": tracks, "cond_tracks": cond, "image": image}
    if cond_tracks < 3:
        out["cond_mask"] = (torch.arange(3) < cond_tracks).expand(B, 3).clone()
    return {key: v.to(device) for key, v in out.items()}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _peak_gib(device: torch.device) -> float | None:
    return torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None


def _flash_ok(model: PointZero, batch: dict[str, torch.Tensor], autocast) -> bool | None:
    """Does a forward pass run with only the flash-attention backend allowed?"""
    if batch["points"].device.type != "cuda":
        return None
    from torch.nn.attention import SDPBackend, sdpa_kernel

    small = {k: v[:1] for k, v in batch.items()}
    x = torch.zeros(1, small["points"].shape[1], model.future, 3, device=small["points"].device)
    try:
        with torch.no_grad(), autocast(), sdpa_kernel([SDPBackend.FLASH_ATTENTION]):
            model(small, x, torch.zeros(1, device=x.device))
        return True
    except RuntimeError:
        return False


def measure(size: str, *, device: torch.device, batch_size: int = 32, num_points: int = 2048,
            num_frames: int = 10, visual: str = "dinov2", objective: str = "jit",
            train_steps: int = 20, warmup: int = 5, samples: int = 10, scenes: int = 20,
            precision: str = "bf16", compile_model: bool = False, seed: int = 0,
            batch_fn: BatchFn = synthetic_batch) -> dict[str, Any]:
    """Training and sampling throughput of one size; see the module docstring."""
    torch.manual_seed(seed)
    cfg = ModelConfig(size=size, visual=visual, num_frames=num_frames)
    model = PointZero(cfg).to(device)
    ob = ObjectiveConfig(kind=objective)
    bf16 = precision == "bf16" and device.type == "cuda"

    def autocast():
        return (torch.autocast("cuda", dtype=torch.bfloat16) if bf16
                else contextlib.nullcontext())

    g = torch.Generator().manual_seed(seed)
    batch = batch_fn(batch_size, num_points, num_frames, model.cfg.image_size, generator=g,
                     device=device)
    net_model = torch.compile(model) if compile_model else model
    target = batch["tracks"][:, 1:].permute(0, 2, 1, 3)
    r = batch["points"].repeat(1, 1, num_frames - 1)

    def net(x_t, t):
        return net_model(batch, x_t, t)["out"], r

    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-4, fused=device.type == "cuda")
    result: dict[str, Any] = {"size": size, "visual": visual, "objective": objective,
                              "parameters": count_parameters(model),
                              "trainable": count_parameters(model, trainable_only=True),
                              "batch_size": batch_size, "num_points": num_points,
                              "num_frames": num_frames, "precision": "bf16" if bf16 else "fp32"}
    result["flash_attention"] = _flash_ok(model, batch, autocast)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    try:
        model.train()
        flops = None
        for i in range(warmup + train_steps):
            if i == warmup:
                _sync(device)
                t0 = time.perf_counter()
            # the first step counts the model FLOPs of forward + backward (matmuls and
            # attention, as torch.utils.flop_counter sees them)
            counter = FlopCounterMode(display=False) if i == 0 else contextlib.nullcontext()
            with counter:
                with autocast():
                    loss, _ = training_loss(net, target, ob)
                opt.zero_grad(set_to_none=True)
                loss.backward()
            if i == 0:
                flops = counter.get_total_flops()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
        _sync(device)
        dt = time.perf_counter() - t0
        peak = peak_flops(device) if bf16 else None
        achieved = flops * train_steps / dt if flops else None
        result["train"] = {"steps_per_s": train_steps / dt,
                           "samples_per_s": train_steps * batch_size / dt,
                           "ms_per_step": 1e3 * dt / train_steps,
                           "model_flops_per_step": flops, "achieved_tflops": (
                               achieved / 1e12 if achieved else None),
                           "peak_tflops": peak / 1e12 if peak else None,
                           "mfu": achieved / peak if achieved and peak else None,
                           "peak_mem_gib": _peak_gib(device), "final_loss": float(loss.detach())}
    except torch.cuda.OutOfMemoryError:
        result["train"] = {"error": f"out of memory at batch {batch_size}"}
    del opt
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
    model.eval()
    scene = batch_fn(1, num_points, num_frames, model.cfg.image_size, generator=g, device=device)
    sob = ObjectiveConfig(kind="jit" if objective == "reg" else objective)
    try:
        for i in range(1 + scenes):
            if i == 1:
                _sync(device)
                t0 = time.perf_counter()
            with torch.no_grad(), autocast():
                ctx = model.encode(scene)

                def denoise(x_t, t, ctx=ctx):
                    return model.denoise(ctx, x_t, t)[0], ctx.r.expand(x_t.shape[0], -1, -1)

                x0 = torch.randn(samples, num_points, num_frames - 1, 3, device=device) * 0.2
                out = sample(denoise, x0, sob)
        _sync(device)
        dt = time.perf_counter() - t0
        result["sample"] = {"scenes_per_s": scenes / dt, "ms_per_scene": 1e3 * dt / scenes,
                            "samples": samples, "euler_steps": sob.sample_steps,
                            "peak_mem_gib": _peak_gib(device),
                            "finite": bool(torch.isfinite(out).all())}
    except torch.cuda.OutOfMemoryError:
        result["sample"] = {"error": "out of memory"}
    return result


#: dense bf16 tensor-core peak [FLOP/s] by device name (vendor data sheets)
PEAK_BF16 = {"H100 SXM": 989.4e12, "H100 80GB HBM3": 989.4e12, "H100 PCIe": 756.5e12,
             "H100 NVL": 835.5e12, "H200": 989.4e12, "A100": 312e12}


def peak_flops(device: torch.device) -> float | None:
    """The device's dense bf16 peak, or None when the card is not in :data:`PEAK_BF16`."""
    if device.type != "cuda":
        return None
    name = torch.cuda.get_device_name(device)
    for key, value in PEAK_BF16.items():
        if key in name:
            return value
    if "H100" in name:
        return PEAK_BF16["H100 SXM"]
    return None


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def table(results: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`measure` results."""
    rows = ["| size | params | batch x N | train steps/s | train samples/s | model TFLOP/s | "
            "MFU | train peak GiB | sample scenes/s (S, steps) | ms per scene | "
            "sample peak GiB | flash |",
            "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in results:
        tr, sa = r.get("train", {}), r.get("sample", {})
        rows.append(
            f"| {r['size']} | {r['parameters'] / 1e6:.1f}M | {r['batch_size']} x "
            f"{r['num_points']} | {tr.get('error') or _fmt(tr.get('steps_per_s'), '.2f')} | "
            f"{_fmt(tr.get('samples_per_s'), '.1f')} | {_fmt(tr.get('achieved_tflops'), '.0f')} | "
            f"{_fmt(tr.get('mfu'), '.1%')} | "
            f"{_fmt(tr.get('peak_mem_gib'), '.2f')} | "
            f"{sa.get('error') or _fmt(sa.get('scenes_per_s'), '.2f')} ({sa.get('samples')}, "
            f"{sa.get('euler_steps')}) | {_fmt(sa.get('ms_per_scene'), '.1f')} | "
            f"{_fmt(sa.get('peak_mem_gib'), '.2f')} | "
            f"{r.get('flash_attention')} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--device", default="cuda", help="cuda (default) or cpu")
    p.add_argument("--size", nargs="+", default=["small", "base"], choices=sorted(SIZES))
    p.add_argument("--batch-size", type=int, default=32, help="training batch per step")
    p.add_argument("--num-points", type=int, default=2048)
    p.add_argument("--num-frames", type=int, default=10)
    p.add_argument("--visual", default="dinov2", choices=("dinov2", "scratch", "none"),
                   help="image encoder (random weights; DINOv2 frozen)")
    p.add_argument("--objective", default="jit", choices=("reg", "fm", "jit"))
    p.add_argument("--train-steps", type=int, default=20)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--samples", type=int, default=10, help="samples S per scene")
    p.add_argument("--scenes", type=int, default=20, help="scenes to time for sampling")
    p.add_argument("--precision", default="bf16", choices=("bf16", "fp32"))
    p.add_argument("--compile", action="store_true", help="torch.compile the training model")
    p.add_argument("--write-doc", metavar="JSON", help="write the docs/performance.md "
                   "section from a JSON this script wrote (on a GPU machine) and exit")
    args = p.parse_args(argv)
    if args.write_doc:
        return _write_doc(Path(args.write_doc))
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print("no CUDA device; use --device cpu for a functional check", file=sys.stderr)
        return 2
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
    results = [measure(size, device=device, batch_size=args.batch_size,
                       num_points=args.num_points, num_frames=args.num_frames,
                       visual=args.visual, objective=args.objective,
                       train_steps=args.train_steps, warmup=args.warmup, samples=args.samples,
                       scenes=args.scenes, precision=args.precision, compile_model=args.compile)
               for size in args.size]
    env = {"device": (torch.cuda.get_device_name(device) if device.type == "cuda"
                      else platform.processor() or "cpu"),
           "torch": torch.__version__, "python": platform.python_version(),
           "cuda": torch.version.cuda}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    import datetime

    Path(args.out).write_text(json.dumps({"env": env, "results": results,
                                          "date": datetime.date.today().isoformat()}, indent=1))
    print(f"{env['device']}, torch {env['torch']}")
    print(table(results))
    return 0


def _write_doc(path: Path) -> int:
    """The "Reference model on the GPU" section of docs/performance.md from a JSON."""
    from benchmarks.perf.report import write_section

    data = json.loads(path.read_text())
    env, results = data["env"], data["results"]
    r0 = results[0]
    body = (f"torch {env['torch']}, CUDA {env['cuda']}.\n\nSynthetic batches "
            f"(`synthetic_batch`: rigidly moving random clouds, no dataset), "
            f"N = {r0['num_points']} points, T = "
            f"{r0['num_frames']}, {r0['objective']} objective, {r0['visual']} visual encoder "
            f"(frozen, random weights), {r0['precision']} autocast, fused AdamW. Training: "
            f"batch x N per step, forward + backward + optimizer step. Model FLOPs per step "
            f"are counted by `torch.utils.flop_counter` on the first step (matmuls and "
            f"attention, forward and backward); MFU = those FLOPs x steps/s / the card's dense "
            f"bf16 peak ({r0.get('train', {}).get('peak_tflops') or '?'} TFLOP/s). Sampling: "
            f"one scene at a time, S samples of N points, the context encoded once, four "
            f"Euler steps.\n\n" + table(results) + "\n")
    print("wrote", write_section("reference_gpu", "Reference model on the GPU", body,
                                 command="python -m reference_model.perf_gpu",
                                 measured_on=f"{env['device']} (the device tool's lent card)",
                                 date=data.get("date")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
