"""GPU throughput of the reference model on synthetic batches: one command, torch only.

    python -m tools.perf.reference_gpu --out perf.json                 # Small and Base, bf16
    python -m tools.perf.reference_gpu --compile --out perf_compile.json
    python -m tools.perf.reference_gpu --device cpu --size tiny --batch-size 2 \\
        --num-points 128 --train-steps 2 --warmup 1 --scenes 2 --out /tmp/perf.json
    python -m tools.perf.reference_gpu --write-doc perf.json perf_compile.json

Measures, per size:

- training: optimizer steps per second and samples per second (AdamW, bf16
  autocast on GPUs, gradient clipping; the objective's real loss), model FLOPs
  per step and MFU, the first step's time (torch.compile's compilation), peak
  memory;
- sampling latency: one scene, S samples of N points (``--samples 1 10``: each S
  is timed), the context encoded once, the sampler's Euler steps (4); median,
  mean and best time per scene, peak memory;
- whether PyTorch's flash-attention kernel accepts the model's attention calls.

Variants: ``--compile`` (torch.compile of the training model, and of ``encode``
and ``denoise`` for sampling), ``--adamw`` (fused, foreach or for-loop),
``--attention`` (restrict SDPA to one kernel). ``--profile`` adds torch.profiler
tables (``key_averages``) of a few training steps and of one sampled scene to the
JSON and to ``<out>.profile.txt``. The JSON is rewritten after each size, so a run
that is cut short keeps what it measured.

Needs no dataset: :func:`synthetic_batch` makes rigidly moving random point
clouds with conditioning tracks and random images (pass another generator
function to :func:`measure` to time other data). Imports torch and the project's
code (pz_dataset, hence zarr: tools/gpu carries its wheels), and runs from a
source tree on a bare GPU machine.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from pz_dataset.files import write_text_atomic
from pz_train.trainer import count_parameters
from reference_model.config import SIZES, ModelConfig, ObjectiveConfig
from reference_model.model import PointZero
from reference_model.objectives import sample, training_loss

__all__ = ["measure", "synthetic_batch", "table"]

BatchFn = Callable[..., dict[str, torch.Tensor]]
ADAMW = ("auto", "fused", "foreach", "for-loop")
ATTENTION = ("auto", "flash", "efficient", "cudnn", "math")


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


def _reset_memory(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def attention_kernel(name: str):
    """A context that restricts SDPA to one kernel (``auto``: PyTorch chooses)."""
    if name == "auto":
        return contextlib.nullcontext()
    from torch.nn.attention import SDPBackend, sdpa_kernel

    backend = {"flash": SDPBackend.FLASH_ATTENTION, "efficient": SDPBackend.EFFICIENT_ATTENTION,
               "cudnn": SDPBackend.CUDNN_ATTENTION, "math": SDPBackend.MATH}[name]
    return sdpa_kernel([backend])


def _adamw(params: list[torch.nn.Parameter], kind: str, device: torch.device
           ) -> tuple[torch.optim.Optimizer, str]:
    if kind == "auto":
        kind = "fused" if device.type == "cuda" else "foreach"
    flags = {"fused": {"fused": True}, "foreach": {"foreach": True},
             "for-loop": {"foreach": False}}[kind]
    return torch.optim.AdamW(params, lr=1e-4, **flags), kind


def _flash_ok(model: PointZero, batch: dict[str, torch.Tensor], autocast) -> bool | None:
    """Does a forward pass run with only the flash-attention backend allowed?"""
    if batch["points"].device.type != "cuda":
        return None
    small = {k: v[:1] for k, v in batch.items()}
    x = torch.zeros(1, small["points"].shape[1], model.future, 3, device=small["points"].device)
    try:
        with torch.no_grad(), autocast(), attention_kernel("flash"):
            model(small, x, torch.zeros(1, device=x.device))
        return True
    except RuntimeError:
        return False


def _profile_table(run: Callable[[], Any], device: torch.device, steps: int) -> str:
    """torch.profiler's ``key_averages`` table of ``steps`` calls of ``run``, sorted by
    self device time on a GPU (self CPU time otherwise)."""
    from torch.profiler import ProfilerActivity, profile

    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    with profile(activities=acts) as prof:
        for _ in range(steps):
            run()
        _sync(device)
    sort = "self_device_time_total" if device.type == "cuda" else "self_cpu_time_total"
    try:
        return prof.key_averages().table(sort_by=sort, row_limit=30)
    except (AttributeError, KeyError):  # older torch names the device column cuda
        return prof.key_averages().table(sort_by="self_cuda_time_total", row_limit=30)


def measure(size: str, *, device: torch.device, batch_size: int = 32, num_points: int = 2048,
            num_frames: int = 10, visual: str = "dinov2", objective: str = "jit",
            train_steps: int = 20, warmup: int = 5, samples: Sequence[int] = (1, 10),
            scenes: int = 20, precision: str = "bf16", compile_model: bool = False,
            adamw: str = "auto", attention: str = "auto", profile: bool = False,
            profile_steps: int = 3, train: bool = True, sampling: bool = True, seed: int = 0,
            batch_fn: BatchFn = synthetic_batch) -> dict[str, Any]:
    """Training throughput and sampling latency of one size; see the module docstring."""
    torch.manual_seed(seed)
    cfg = ModelConfig(size=size, visual=visual, num_frames=num_frames)
    model = PointZero(cfg).to(device)
    bf16 = precision == "bf16" and device.type == "cuda"

    def autocast():
        return (torch.autocast("cuda", dtype=torch.bfloat16) if bf16
                else contextlib.nullcontext())

    g = torch.Generator().manual_seed(seed)
    batch = batch_fn(batch_size, num_points, num_frames, model.cfg.image_size, generator=g,
                     device=device)
    result: dict[str, Any] = {"size": size, "visual": visual, "objective": objective,
                              "parameters": count_parameters(model),
                              "trainable": count_parameters(model, trainable_only=True),
                              "batch_size": batch_size, "num_points": num_points,
                              "num_frames": num_frames, "precision": "bf16" if bf16 else "fp32",
                              "compile": compile_model, "attention": attention}
    result["flash_attention"] = _flash_ok(model, batch, autocast)
    common = {"device": device, "autocast": autocast, "attention": attention,
              "compile_model": compile_model, "profile": profile,
              "profile_steps": profile_steps}
    if train:
        _reset_memory(device)
        result["train"] = _measure_train(model, batch, ObjectiveConfig(kind=objective),
                                         train_steps=train_steps, warmup=warmup, adamw=adamw,
                                         bf16=bf16, **common)
        result["adamw"] = result["train"].get("adamw")
    if sampling:
        scene = batch_fn(1, num_points, num_frames, model.cfg.image_size, generator=g,
                         device=device)
        sob = ObjectiveConfig(kind="jit" if objective == "reg" else objective)
        result["sampling"] = [_measure_sampling(model, scene, sob, samples=s, scenes=scenes,
                                                seed=seed, **common) for s in samples]
    return result


def _measure_train(model: PointZero, batch: dict[str, torch.Tensor], ob: ObjectiveConfig, *,
                   device: torch.device, autocast, attention: str, compile_model: bool,
                   train_steps: int, warmup: int, adamw: str, bf16: bool, profile: bool,
                   profile_steps: int) -> dict[str, Any]:
    num_frames = batch["tracks"].shape[1]
    target = batch["tracks"][:, 1:].permute(0, 2, 1, 3)  # (B, N, F, 3)
    r = batch["points"].repeat(1, 1, num_frames - 1)
    params = [p for p in model.parameters() if p.requires_grad]
    opt, adamw = _adamw(params, adamw, device)

    def step(net_model) -> torch.Tensor:
        def net(x_t, t):
            return net_model(batch, x_t, t)["out"], r

        with autocast(), attention_kernel(attention):
            loss, _ = training_loss(net, target, ob)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        return loss

    model.train()
    out: dict[str, Any] = {"adamw": adamw}
    try:
        # model FLOPs of forward + backward (matmuls and attention, as
        # torch.utils.flop_counter sees them), counted on the eager model, before the
        # optimizer has state: the same count for eager and compiled runs
        counter = FlopCounterMode(display=False)
        with counter:
            with autocast(), attention_kernel(attention):
                loss, _ = training_loss(lambda x_t, t: (model(batch, x_t, t)["out"], r),
                                        target, ob)
            loss.backward()
        opt.zero_grad(set_to_none=True)
        flops = counter.get_total_flops()
        net_model = torch.compile(model) if compile_model else model
        _sync(device)
        t0 = time.perf_counter()
        step(net_model)  # with --compile: the compilation
        _sync(device)
        first = time.perf_counter() - t0
        for _ in range(max(warmup - 1, 0)):
            step(net_model)
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(train_steps):
            loss = step(net_model)
        _sync(device)
        dt = time.perf_counter() - t0
    except torch.cuda.OutOfMemoryError:
        return {**out, "error": f"out of memory at batch {batch['points'].shape[0]}"}
    except Exception as exc:  # a compile or kernel failure is a result, not a crash
        return {**out, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"}
    peak = peak_flops(device) if bf16 else None
    achieved = flops * train_steps / dt if flops else None
    bsz = batch["points"].shape[0]
    out.update({"steps_per_s": train_steps / dt, "samples_per_s": train_steps * bsz / dt,
                "ms_per_step": 1e3 * dt / train_steps, "first_step_s": first,
                "model_flops_per_step": flops,
                "achieved_tflops": achieved / 1e12 if achieved else None,
                "peak_tflops": peak / 1e12 if peak else None,
                "mfu": achieved / peak if achieved and peak else None,
                "peak_mem_gib": _peak_gib(device), "final_loss": float(loss.detach())})
    if profile:
        out["profile"] = _profile_table(lambda: step(net_model), device, profile_steps)
    return out


def _measure_sampling(model: PointZero, scene: dict[str, torch.Tensor], sob: ObjectiveConfig,
                      *, samples: int, scenes: int, seed: int, device: torch.device, autocast,
                      attention: str, compile_model: bool, profile: bool,
                      profile_steps: int) -> dict[str, Any]:
    """Latency of one scene with ``samples`` samples: encode once, then the Euler steps."""
    model.eval()
    _reset_memory(device)
    encode, denoise_fn = model.encode, model.denoise
    if compile_model:  # one specialized graph per sample count
        encode = torch.compile(model.encode, dynamic=False)
        denoise_fn = torch.compile(model.denoise, dynamic=False)
    num_points, future = scene["points"].shape[1], model.future
    g = torch.Generator(device=device).manual_seed(seed)

    def one_scene() -> torch.Tensor:
        with torch.no_grad(), autocast(), attention_kernel(attention):
            ctx = encode(scene)

            def denoise(x_t, t):
                return denoise_fn(ctx, x_t, t)[0], ctx.r.expand(x_t.shape[0], -1, -1)

            x0 = torch.randn(samples, num_points, future, 3, device=device, generator=g) * 0.2
            return sample(denoise, x0, sob)

    out: dict[str, Any] = {"samples": samples, "euler_steps": sob.sample_steps}
    try:
        times = []
        for _ in range((3 if compile_model else 2) + scenes):
            _sync(device)
            t0 = time.perf_counter()
            x = one_scene()
            _sync(device)
            times.append(time.perf_counter() - t0)
        times = times[-scenes:]
    except torch.cuda.OutOfMemoryError:
        return {**out, "error": "out of memory"}
    except Exception as exc:
        return {**out, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"}
    med = statistics.median(times)
    out.update({"ms_median": 1e3 * med, "ms_mean": 1e3 * statistics.fmean(times),
                "ms_min": 1e3 * min(times), "scenes_per_s": 1 / med,
                "samples_per_s": samples / med, "peak_mem_gib": _peak_gib(device),
                "finite": bool(torch.isfinite(x).all())})
    if profile:
        out["profile"] = _profile_table(one_scene, device, profile_steps)
    return out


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


def variant(r: dict[str, Any]) -> str:
    """How a result was run: eager or compile, and any non-default optimizer or kernel."""
    parts = ["compile" if r.get("compile") else "eager"]
    if r.get("adamw") not in (None, "fused"):
        parts.append(f"AdamW {r['adamw']}")
    if r.get("attention") not in (None, "auto"):
        parts.append(f"SDPA {r['attention']}")
    return ", ".join(parts)


def table(results: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`measure` results (one row per size and variant)."""
    counts = sorted({s["samples"] for r in results for s in r.get("sampling", [])})
    head = (["size", "params", "variant", "batch x N", "train ms / step", "train samples/s",
             "model TFLOP/s", "MFU", "first step [s]", "train peak GiB"]
            + [f"{steps_label(results)}-step latency S = {s} [ms]" for s in counts]
            + ["sample peak GiB", "flash"])
    rows = ["| " + " | ".join(head) + " |",
            "| --- | ---: | --- | --- |" + " ---: |" * (len(head) - 5) + " --- |"]
    for r in results:
        tr = r.get("train", {})
        by_s = {s["samples"]: s for s in r.get("sampling", [])}
        lat = [by_s[s].get("error") or _fmt(by_s[s].get("ms_median"), ".1f") if s in by_s
               else "-" for s in counts]
        peaks = [s["peak_mem_gib"] for s in by_s.values() if s.get("peak_mem_gib") is not None]
        cells = [r["size"], f"{r['parameters'] / 1e6:.1f}M", variant(r),
                 f"{r['batch_size']} x {r['num_points']}",
                 tr.get("error") or _fmt(tr.get("ms_per_step"), ".1f") if tr else "-",
                 _fmt(tr.get("samples_per_s"), ".1f"), _fmt(tr.get("achieved_tflops"), ".0f"),
                 _fmt(tr.get("mfu"), ".1%"), _fmt(tr.get("first_step_s"), ".1f"),
                 _fmt(tr.get("peak_mem_gib"), ".2f"), *lat,
                 _fmt(max(peaks) if peaks else None, ".2f"), str(r.get("flash_attention"))]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def steps_label(results: list[dict[str, Any]]) -> str:
    steps = {s["euler_steps"] for r in results for s in r.get("sampling", [])}
    return "/".join(str(s) for s in sorted(steps)) or "?"


def _environment(device: torch.device) -> dict[str, Any]:
    return {"device": (torch.cuda.get_device_name(device) if device.type == "cuda"
                       else platform.processor() or "cpu"),
            "device_type": device.type, "torch": torch.__version__,
            "python": platform.python_version(), "cuda": torch.version.cuda}


def _write_json(path: Path, data: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(data, indent=1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="JSON file to write")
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
    p.add_argument("--samples", type=int, nargs="+", default=[1, 10],
                   help="samples S per scene; each count is timed")
    p.add_argument("--scenes", type=int, default=20, help="scenes to time per sample count")
    p.add_argument("--precision", default="bf16", choices=("bf16", "fp32"))
    p.add_argument("--compile", action="store_true",
                   help="torch.compile the training model and the sampler's encode/denoise")
    p.add_argument("--adamw", default="auto", choices=ADAMW,
                   help="AdamW implementation (auto: fused on GPUs)")
    p.add_argument("--attention", default="auto", choices=ATTENTION,
                   help="restrict scaled_dot_product_attention to one kernel")
    p.add_argument("--only", choices=("train", "sampling"), help="measure only this")
    p.add_argument("--profile", action="store_true",
                   help="add torch.profiler tables of training steps and one sampled scene")
    p.add_argument("--profile-steps", type=int, default=3)
    p.add_argument("--write-doc", metavar="JSON", nargs="+", help="write the "
                   "docs/performance.md section from JSONs this script wrote (on a GPU "
                   "machine; one row per size and variant) and exit")
    args = p.parse_args(argv)
    if args.write_doc:
        return write_doc([Path(f) for f in args.write_doc])
    if not args.out:
        p.error("--out is required (or --write-doc JSON ...)")
    if min(args.samples) < 1 or args.train_steps < 1 or args.scenes < 1:
        p.error("--samples, --train-steps and --scenes must be >= 1")
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print("no CUDA device; use --device cpu for a functional check", file=sys.stderr)
        return 2
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
    out = Path(args.out)
    data = {"env": _environment(device), "date": datetime.date.today().isoformat(),
            "argv": list(sys.argv[1:] if argv is None else argv), "results": []}
    for size in args.size:
        res = measure(size, device=device, batch_size=args.batch_size,
                      num_points=args.num_points, num_frames=args.num_frames,
                      visual=args.visual, objective=args.objective,
                      train_steps=args.train_steps, warmup=args.warmup, samples=args.samples,
                      scenes=args.scenes, precision=args.precision, compile_model=args.compile,
                      adamw=args.adamw, attention=args.attention, profile=args.profile,
                      profile_steps=args.profile_steps, train=args.only != "sampling",
                      sampling=args.only != "train")
        data["results"].append(res)
        _write_json(out, data)  # after each size: a run cut short keeps what it measured
        print(table([res]).splitlines()[-1], flush=True)
        del res
        _reset_memory(device)
    if args.profile:
        _write_profiles(out.with_suffix(".profile.txt"), data["results"])
    print(f"{data['env']['device']}, torch {data['env']['torch']}")
    print(table(data["results"]))
    return 0


def _write_profiles(path: Path, results: list[dict[str, Any]]) -> None:
    parts = []
    for r in results:
        label = f"{r['size']} ({variant(r)})"
        if r.get("train", {}).get("profile"):
            parts.append(f"== {label}: training steps\n{r['train']['profile']}")
        for s in r.get("sampling", []):
            if s.get("profile"):
                parts.append(f"== {label}: one scene, S = {s['samples']}\n{s['profile']}")
    path.write_text("\n\n".join(parts) + "\n")


def write_doc(paths: list[Path]) -> int:
    """The "Reference model on the GPU" section of docs/performance.md from JSONs of
    this script (e.g. an eager and a ``--compile`` run on the same card)."""
    from tools.perf.report import write_section

    datas = [json.loads(p.read_text()) for p in paths]
    results = [r for d in datas for r in d["results"]]
    if not results:
        print(f"no results in {', '.join(map(str, paths))}", file=sys.stderr)
        return 1
    env = datas[0]["env"]
    devices = {d["env"]["device"] for d in datas}
    if len(devices) > 1:
        print(f"the JSONs come from different devices ({', '.join(sorted(devices))}); "
              "write one section per device", file=sys.stderr)
        return 1
    r0 = results[0]
    peak = next((r["train"]["peak_tflops"] for r in results
                 if r.get("train", {}).get("peak_tflops")), None)
    body = (f"torch {env['torch']}, CUDA {env['cuda']}.\n\nSynthetic batches "
            f"(`synthetic_batch`: rigidly moving random clouds, no dataset), "
            f"N = {r0['num_points']} points, T = "
            f"{r0['num_frames']}, {r0['objective']} objective, {r0['visual']} visual encoder "
            f"(frozen, random weights), {r0['precision']} autocast. Training: "
            f"batch x N per step, forward + backward + gradient clipping + AdamW step "
            f"(fused unless the variant says otherwise); 'first step' is the first step's "
            f"time (with compile: its compilation). Model FLOPs per step "
            f"are counted by `torch.utils.flop_counter` on one eager step (matmuls and "
            f"attention, forward and backward); MFU = those FLOPs x steps/s / the card's dense "
            f"bf16 peak ({_fmt(peak, '.0f') if peak else '?'} TFLOP/s). Sampling latency: "
            f"one scene, S samples of N points, the context encoded once, "
            f"{steps_label(results)} Euler steps, median over the timed scenes; "
            f"'compile' also compiles `encode` and `denoise`.\n\n" + table(results) + "\n")
    print("wrote", write_section("reference_gpu", "Reference model on the GPU", body,
                                 command="python -m tools.perf.reference_gpu",
                                 measured_on=f"{env['device']} (the device tool's lent card)"
                                 if env.get("device_type", "cuda") == "cuda"
                                 else f"{env['device']} (a CPU check, not a GPU)",
                                 date=datas[0].get("date")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
