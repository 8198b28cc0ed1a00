"""Where a learned entry's training step spends its time: torch.profiler on a CPU or a GPU.

    python -m tools.perf.baselines_profile --train DIR --device cuda --json OUT \\
        [--entries ptv3 pgnd] [--variant 'ptv3:offsets:model.sparse_conv="offsets"'] \\
        [--steps 5] [--warmup 3] [--profile-steps 2] [--scale gpu]
    python -m tools.perf.baselines_profile --from-json OUT [OUT ...]   # the docs section

For every entry (and every ``--variant``, an entry's run with extra ``key=value``
overrides, e.g. the older way of a layer) at its GPU-scale config
(:data:`tools.perf.baselines.GPU_CONFIGS`; ``--scale board`` for the board's):
the trainer's timed seconds per optimizer step (:func:`tools.perf.baselines.train_rate`,
synchronized), then ``--profile-steps`` more steps under torch.profiler, from which
per step:

- **device events** (kernels, copies and fills on the GPU) and **launches** (the
  host's ``cudaLaunchKernel`` calls): hundreds of small kernels where a few large
  ones would do are the first sign of a step bound by its host;
- **device busy** [ms]: the sum of the kernels' own times; with the step's wall
  time it gives the share of the step in which the GPU computes;
- **host syncs**: ``aten::_local_scalar_dense`` calls (``.item()``, ``int()`` of a
  tensor, ``.tolist()``) and stream or device synchronizations;
- **allocations**: the CUDA runtime's ``cudaMalloc``/``cudaFree`` calls (shapes
  that change every step can make the caching allocator allocate and free);
- the operators of most device time (CPU time on a CPU), and the host-side events
  of most self CPU time, per step;
- the host time inside a model's own ``record_function("pz.<model>.<part>")``
  labels (PTv3: its tables, CPE, attention and MLP; inclusive, forward only:
  autograd's backward runs outside them).

The JSON keeps every figure and the top operators; ``--from-json`` writes the
``baselines_profile`` section of docs/performance.md (before/after rows of the
same card side by side). The figures belong to the machine they were taken on
(``env`` in the JSON): compare rows of one run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SECTION = "baselines_profile"
TITLE = "Learned entries: where a training step goes"
#: host-side events that launch work on the GPU
LAUNCHES = ("cudaLaunchKernel", "cuLaunchKernel", "cudaLaunchKernelExC", "cuLaunchKernelEx")
#: host-side events that wait for the GPU
SYNCS = ("cudaStreamSynchronize", "cudaDeviceSynchronize", "cudaEventSynchronize")
#: the CUDA runtime's allocations and frees (the caching allocator growing or emptying)
ALLOCS = ("cudaMalloc", "cudaFree", "cudaMallocAsync", "cudaFreeAsync", "cudaHostAlloc")
#: the prefix of the models' record_function labels (PTv3's "pz.ptv3.cpe", ...)
LABEL_PREFIX = "pz."
#: aten's host read of a tensor value (item, int(), tolist)
HOST_READ = "aten::_local_scalar_dense"
TOP = 12


def parse_variant(text: str) -> tuple[str, str, list[str]]:
    """``ENTRY:NAME:key=value[;key=value...]`` -> (entry, name, overrides)."""
    parts = text.split(":", 2)
    if len(parts) != 3 or not all(parts) or "=" not in parts[2]:
        raise ValueError(f"--variant {text!r}: expected ENTRY:NAME:key=value[;key=value...]")
    return parts[0], parts[1], [s for s in parts[2].split(";") if s]


def summarize(prof, steps: int, device: str, *, shapes: bool = False) -> dict[str, Any]:
    """Per-step figures of a finished ``torch.profiler.profile`` over ``steps`` steps;
    ``shapes`` (a profile that recorded them) adds the top operators by input shapes."""
    from torch.autograd import DeviceType

    events = prof.events()
    dev_events = [e for e in events if e.device_type == DeviceType.CUDA]
    names: dict[str, int] = {}
    for e in events:
        if e.device_type == DeviceType.CPU:
            names[e.name] = names.get(e.name, 0) + 1
    launches = sum(names.get(n, 0) for n in LAUNCHES)
    syncs = sum(names.get(n, 0) for n in SYNCS)
    ka = prof.key_averages()
    if device == "cuda":
        def own(a) -> float:
            return a.self_device_time_total
        rows = [a for a in ka if a.device_type == DeviceType.CPU and own(a) > 0]
        busy_us = sum(e.self_device_time_total for e in ka if e.device_type == DeviceType.CUDA)
    else:
        def own(a) -> float:
            return a.self_cpu_time_total
        rows = [a for a in ka if own(a) > 0]
        busy_us = None
    rows.sort(key=own, reverse=True)
    top = [{"op": a.key, "ms_per_step": own(a) / 1e3 / steps, "calls_per_step": a.count / steps}
           for a in rows[:TOP]]
    host = sorted((a for a in ka if a.device_type == DeviceType.CPU and a.self_cpu_time_total > 0
                   and not a.key.startswith("ProfilerStep")),
                  key=lambda a: a.self_cpu_time_total, reverse=True)
    top_host = [{"op": a.key, "ms_per_step": a.self_cpu_time_total / 1e3 / steps,
                 "calls_per_step": a.count / steps} for a in host[:TOP]]
    host_ms = sum(a.self_cpu_time_total for a in ka if a.device_type == DeviceType.CPU) / 1e3
    # the models' own labels (record_function("pz.<model>.<part>")): host time, inclusive
    labels = {a.key: a.cpu_time_total / 1e3 / steps for a in ka
              if a.key.startswith(LABEL_PREFIX) and a.device_type == DeviceType.CPU}
    by_shape = []
    if shapes:
        own_dev = (lambda a: a.self_device_time_total) if device == "cuda" else (
            lambda a: a.self_cpu_time_total)
        grouped = sorted((a for a in prof.key_averages(group_by_input_shape=True)
                          if a.device_type == DeviceType.CPU and own_dev(a) > 0),
                         key=own_dev, reverse=True)
        by_shape = [{"op": a.key, "shapes": str(a.input_shapes)[:160],
                     "ms_per_step": own_dev(a) / 1e3 / steps,
                     "calls_per_step": a.count / steps} for a in grouped[:TOP]]
    return {
        "top_by_shape": by_shape,
        "profile_steps": steps,
        "device_events_per_step": len(dev_events) / steps if device == "cuda" else None,
        "launches_per_step": launches / steps if device == "cuda" else None,
        "device_busy_ms_per_step": busy_us / 1e3 / steps if busy_us is not None else None,
        "host_reads_per_step": names.get(HOST_READ, 0) / steps,
        "syncs_per_step": syncs / steps,
        "aten_ops_per_step": sum(v for k, v in names.items() if k.startswith("aten::")) / steps,
        "allocs_per_step": sum(names.get(n, 0) for n in ALLOCS) / steps,
        "host_self_ms_per_step": host_ms / steps,
        "top": top,
        "top_host": top_host,
        "labels_ms_per_step": dict(sorted(labels.items(), key=lambda kv: -kv[1])),
    }


def profile_entry(entry, train_dir: Path, *, sets: list[str], steps: int, warmup: int,
                  profile_steps: int, scale: str, device: str, shapes: bool = False,
                  batch_size: int | None = None, num_points: int | None = None,
                  num_workers: int = 0) -> dict[str, Any]:
    """Timed steps then profiled steps of one entry (with ``sets`` applied)."""
    from torch.profiler import ProfilerActivity, profile

    from tools.perf.baselines import train_rate

    prof_box: dict[str, Any] = {}

    def after(trainer, batches, sync) -> None:
        acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device == "cuda" else [])
        with profile(activities=acts, record_shapes=shapes) as prof:
            for _ in range(profile_steps):
                trainer.train_step(next(batches))
            sync()
        prof_box["summary"] = summarize(prof, profile_steps, device, shapes=shapes)

    out = train_rate(entry, train_dir, steps, warmup=warmup, scale=scale, device=device,
                     batch_size=batch_size, num_points=num_points, num_workers=num_workers,
                     sets=sets, after=after if profile_steps > 0 else None)
    out.update(prof_box.get("summary", {}))
    if out.get("device_busy_ms_per_step") is not None:
        out["device_busy_share"] = out["device_busy_ms_per_step"] / 1e3 / out["s_per_step"]
    return out


def run(entries, variants: list[tuple[str, str, list[str]]], train_dir: Path, *,
        steps: int, warmup: int, profile_steps: int, scale: str, device: str,
        shapes: bool = False,
        batch_size: int | None = None, num_points: int | None = None, num_workers: int = 0,
        on_result=None) -> list[dict[str, Any]]:
    """Every entry as configured, then every variant; a failure is a row with ``error``."""
    from tools.perf.baselines import _free_memory

    by_name = {e.name: e for e in entries}
    plan = [(e, "as configured", []) for e in entries]
    plan += [(by_name[n], name, sets) for n, name, sets in variants]
    results: list[dict[str, Any]] = []
    for e, name, sets in plan:
        res: dict[str, Any] = {"entry": e.name, "variant": name, "sets": sets, "scale": scale}
        try:
            res.update(profile_entry(e, train_dir, sets=sets, steps=steps, warmup=warmup,
                                     profile_steps=profile_steps, scale=scale, device=device,
                                     shapes=shapes, batch_size=batch_size, num_points=num_points,
                                     num_workers=num_workers))
        except Exception as exc:  # one run's failure (out of memory, ...) is a row
            log.exception("%s (%s) failed", e.name, name)
            res["error"] = f"{type(exc).__name__}: {exc}"[:300]
        finally:
            _free_memory(device)
        results.append(res)
        print(json.dumps({k: v for k, v in res.items() if k != "top"}), flush=True)
        if on_result is not None:
            on_result(results)
    return results


def _f(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def table(results: list[dict[str, Any]]) -> str:
    """The Markdown table of the runs of one JSON, and each run's top operators."""
    from baselines.perf import SPEEDUP_TARGET, speedup, target_met
    from tools.perf.report import table as md

    def factor(r: dict[str, Any]) -> str:
        x = speedup(r["entry"], r["samples_per_s"])
        if x is None:
            return "-"
        met = target_met(r["entry"], r["samples_per_s"])
        goal = SPEEDUP_TARGET.get(r["entry"])
        return f"{x:.2f}" + ("" if met is None else
                             f" ({'meets' if met else 'below'} {goal:g})")

    rows = []
    for r in results:
        if r.get("error"):
            rows.append([f"`{r['entry']}`", r["variant"], "failed: " + r["error"][:80],
                         *["-"] * 8])
            continue
        rows.append([f"`{r['entry']}`", r["variant"], f"{r['s_per_step'] * 1e3:.0f}",
                     f"{r['samples_per_s']:.1f}", factor(r),
                     _f(r.get("device_events_per_step"), ".0f"),
                     _f(r.get("launches_per_step"), ".0f"),
                     _f(r.get("device_busy_ms_per_step"), ".0f"),
                     _f(r.get("device_busy_share"), ".0%"),
                     f"{r['host_reads_per_step']:.0f}", f"{r['aten_ops_per_step']:.0f}"])
    out = md(["entry", "variant", "ms/step", "samples/s", "x before (target)",
              "device events/step",
              "launches/step", "device busy ms/step", "busy share", "host reads/step",
              "aten ops/step"], rows)
    def ops(top: list[dict[str, Any]]) -> str:
        return "; ".join(f"`{t['op']}` {t['ms_per_step']:.1f} ms ({t['calls_per_step']:.0f}x)"
                         for t in top[:6])

    for r in results:
        if r.get("top"):
            out += f"\n\n- `{r['entry']}`, {r['variant']}: {ops(r['top'])}"
            if r.get("top_host"):
                out += (f"; on the host ({r['host_self_ms_per_step']:.0f} ms of self CPU "
                        f"time, {r['allocs_per_step']:.0f} allocations or frees): "
                        f"{ops(r['top_host'])}")
            if r.get("labels_ms_per_step"):
                out += "; forward host time by part: " + ", ".join(
                    f"`{k.removeprefix(LABEL_PREFIX)}` {v:.0f} ms"
                    for k, v in r["labels_ms_per_step"].items())
    return out


def write_doc(paths: list[Path]) -> int:
    from tools.perf.report import write_section

    parts = []
    for path in paths:
        data = json.loads(path.read_text())
        env = data["env"]
        parts.append(f"**{env.get('device_name') or env.get('device')}**, {data['date']} "
                     f"(`{path.name}`; {data['settings']['steps']} timed steps after "
                     f"{data['settings']['warmup']} warm-up, then "
                     f"{data['settings']['profile_steps']} profiled; scale "
                     f"{data['settings']['scale']}; {data.get('data') or 'data not described'})"
                     + (f". {data['note']}" if data.get("note") else "")
                     + ":\n\n" + table(data["results"]))
    from baselines.perf import BEFORE_CARD, BEFORE_DATE

    body = ("Each learned entry's optimizer steps timed (synchronized), then profiled with "
            "torch.profiler (`python -m tools.perf.baselines_profile`): per step the GPU's "
            "events and the host's kernel launches, the kernels' own time (busy share = "
            "that time over the step's wall time), the host's reads of tensor values, and "
            "the operators of most device time (ms per step, calls per step). A variant is "
            "the same run with the overrides named in the JSON. 'x before' is the "
            f"samples/s over the entry's figure of {BEFORE_DATE} ({BEFORE_CARD}, "
            "`baselines.perf.BEFORE`), with the factor `baselines.perf.SPEEDUP_TARGET` "
            "asks; it compares hosts as well as code (rows of one run compare code only), "
            "and a run of 5 timed steps after 3 warm-up ones, as the first runs here, "
            "counts more of the loader's start than the 20 steps behind the figures of "
            "that day.\n\n" + "\n\n".join(parts))
    print(body)
    print("wrote", write_section(SECTION, TITLE, body,
                                 command="python -m tools.perf.baselines_profile --from-json"))
    return 0


def main(argv: list[str] | None = None) -> int:
    from tools.leaderboard_run import ENTRIES
    from tools.perf.baselines import SCALES, _write_json, environment

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--train", type=Path, help="training dataset")
    src.add_argument("--from-json", type=Path, nargs="+", metavar="JSON",
                     help=f"write the '{TITLE}' section of docs/performance.md and exit")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    p.add_argument("--entries", nargs="+", metavar="NAME", help="default: every learned entry")
    p.add_argument("--variant", action="append", default=[], metavar="ENTRY:NAME:SETS",
                   help="also run ENTRY with these ';'-separated key=value overrides")
    p.add_argument("--scale", choices=SCALES, default="gpu")
    p.add_argument("--steps", type=int, default=20,
                   help="timed steps (20, as tools.perf.baselines times them)")
    p.add_argument("--warmup", type=int, default=3, help="warm-up steps")
    p.add_argument("--profile-steps", type=int, default=2, help="profiled steps")
    p.add_argument("--shapes", action="store_true",
                   help="also record input shapes: the top operators by shape in the JSON")
    p.add_argument("--batch-size", type=int, help="replace the config's batch")
    p.add_argument("--num-points", type=int, help="replace the config's training points")
    p.add_argument("--num-workers", type=int, default=0, help="loader worker processes")
    p.add_argument("--describe", help="how the data were made (kept in --json)")
    p.add_argument("--json", type=Path, help="write the figures here (required with --train)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    if args.from_json:
        return write_doc(args.from_json)
    if args.json is None:
        p.error("--train needs --json")
    if min(args.steps, args.profile_steps) < 1 or args.warmup < 0:
        p.error("--steps and --profile-steps must be >= 1, --warmup >= 0")
    known = {e.name: e for e in ENTRIES}
    try:
        variants = [parse_variant(v) for v in args.variant]
    except ValueError as exc:
        p.error(str(exc))
    names = list(args.entries or known)
    unknown = [n for n in names + [v[0] for v in variants] if n not in known]
    if unknown:
        p.error(f"unknown entries {', '.join(sorted(set(unknown)))}; known: {', '.join(known)}")
    if any(v[0] not in names for v in variants):
        p.error("a --variant's entry must be one of --entries")
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            print("no CUDA device visible to torch; use --device cpu", file=sys.stderr)
            return 2
    data = {"env": environment(args.device), "date": datetime.date.today().isoformat(),
            "argv": list(sys.argv[1:] if argv is None else argv), "data": args.describe,
            "settings": {"steps": args.steps, "warmup": args.warmup,
                         "profile_steps": args.profile_steps, "scale": args.scale,
                         "num_workers": args.num_workers}, "results": []}

    def keep(results: list[dict[str, Any]]) -> None:
        data["results"] = list(results)
        _write_json(args.json, data)

    results = run([known[n] for n in names], variants, args.train.resolve(),
                  steps=args.steps, warmup=args.warmup, profile_steps=args.profile_steps,
                  scale=args.scale, device=args.device, shapes=args.shapes,
                  batch_size=args.batch_size,
                  num_points=args.num_points, num_workers=args.num_workers, on_result=keep)
    keep(results)
    print(table(results))
    return 1 if any(r.get("error") for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
