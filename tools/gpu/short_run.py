"""A short real training run, scored against the analytic entries on held-out episodes.

    python -m tools.gpu.short_run --train TRAIN_DIR --eval EVAL_DIR --out OUT \\
        [--run-dir RUN] [--config reference_model/configs/short_gpu.toml] [--set KEY=VALUE ...]

Trains PointZero with ``pz train``'s code on ``TRAIN_DIR`` (every split), then
scores the trained entry and the analytic entries (``static``, ``nearest-track``,
``rigid-fit``) with :func:`benchmarks.harness.run_model` on every episode of
``EVAL_DIR`` (episodes of other seeds: held out), and writes the results JSONs,
the Markdown table and ``summary.json`` (the run's configuration, training
time, final loss) into ``OUT``. Needs no installed entry points, so it runs
from a source tree on a bare GPU machine.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

#: the run's default config: PointZero Small on one GPU (a package config of reference_model)
CONFIG = Path(__file__).resolve().parents[2] / "reference_model" / "configs" / "short_gpu.toml"
ANALYTIC = ("static", "nearest-track", "rigid-fit")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", help="training dataset folder")
    p.add_argument("--eval", help="held-out dataset folder")
    p.add_argument("--out", help="folder for the results, table and summary")
    p.add_argument("--run-dir", help="training run folder (default: OUT/run)")
    p.add_argument("--config", default=str(CONFIG))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--samples", type=int, default=10, help="samples per scene when scoring")
    p.add_argument("--num-points", type=int, default=512, help="benchmark points per scene")
    p.add_argument("--describe", default="", metavar="TEXT",
                   help="how the training and held-out data were made (kept in summary.json "
                   "and the docs section)")
    p.add_argument("--write-doc", metavar="OUT", help="write the docs/performance.md section "
                   "from a finished run's OUT folder (e.g. fetched from a GPU machine) and exit")
    args = p.parse_args(argv)
    if args.write_doc:
        return write_doc(Path(args.write_doc))
    missing = [f"--{a}" for a in ("train", "eval", "out") if not getattr(args, a)]
    if missing:
        p.error(f"{', '.join(missing)} required (or --write-doc OUT)")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from benchmarks.harness import run_model, write_results
    from benchmarks.protocol import get_model
    from benchmarks.tables import markdown_table
    from pz_dataset.io.reader import open_dataset
    from pz_train.cli import main as train_main
    from reference_model.entry import PointZeroEntry

    out = Path(args.out)
    run_dir = Path(args.run_dir) if args.run_dir else out / "run"
    sets = [x for kv in args.set for x in ("--set", kv)]
    t0 = time.perf_counter()
    rc = train_main([args.train, "--config", args.config, "--out", str(run_dir),
                     "--resume", "none", "--no-progress", *sets])
    if rc:
        return rc
    train_s = time.perf_counter() - t0
    entry = PointZeroEntry(str(run_dir))
    info = entry.checkpoint_info
    ds = open_dataset(args.eval)
    results = []
    for model in (entry, *(get_model(n) for n in ANALYTIC)):
        res = run_model(model, ds, split="all", samples=args.samples,
                        num_points=args.num_points, progress=False)
        write_results(res, str(out / f"{model.name}.json"))
        results.append(res)
    table = markdown_table(results)
    (out / "table.md").write_text(table + "\n")
    import torch

    from tools.perf.report import machine

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "CPU"
    summary = {"device": device, "host": machine(), "date": time.strftime("%Y-%m-%d"),
               "train_seconds": train_s, "step": int(info["step"]),
               "metrics": info.get("metrics"),
               "config": info.get("config"), "eval_scenes": len(ds),
               "train": args.train, "eval": args.eval, "data_note": args.describe,
               "samples": args.samples, "num_points": args.num_points,
               "overrides": " ".join(f"--set {kv}" for kv in args.set),
               "emd_overall_cm": {r["model"]: 100 * r["summary"]["mean"]["emd"]["overall"]
                                  for r in results}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    print(table)
    print(json.dumps({k: summary[k] for k in ("train_seconds", "step", "emd_overall_cm")}))
    return 0


def write_doc(out: Path) -> int:
    """The "Reference model: a short training run" section from ``summary.json`` and
    ``table.md`` of a finished run."""
    from tools.perf.report import write_section

    summary = json.loads((out / "summary.json").read_text())
    cfg = summary.get("config") or {}
    model, data, optim = cfg.get("model", {}), cfg.get("data", {}), cfg.get("optim", {})
    metrics = summary.get("metrics") or {}
    planned = cfg.get("steps")
    of = (f" of the {planned} planned (stopped by the time limit; the cosine schedule "
          "had not ended)" if planned and summary["step"] < planned else "")
    prec = cfg.get("precision")
    prec = "auto precision (bf16 on a GPU, fp32 on a CPU)" if prec == "auto" else f"{prec}"
    loss = metrics.get("loss")
    where = (f"Data: {summary['data_note'].rstrip('.')}. Trained on the training episodes"
             if summary.get("data_note") else f"Trained on `{summary['train']}`")
    held_out = ("held-out episodes" if summary.get("data_note")
                else f"held-out episodes of `{summary['eval']}` (other seeds)")
    body = (f"{summary['step']} steps{of} in "
            f"{summary['train_seconds'] / 60:.1f} min, batch {cfg.get('batch_size')} x "
            f"{data.get('num_points')} points, {prec}; PointZero "
            f"{model.get('size')} ({model.get('visual')} image encoder at "
            f"{model.get('image_size')} px), objective {cfg.get('objective', {}).get('kind')}, "
            f"AdamW lr {optim.get('lr')} with {optim.get('warmup_steps')} warm-up steps and a "
            f"cosine decay, EMA {cfg.get('ema_decay')}; final training loss "
            f"{f'{loss:.4g}' if isinstance(loss, float) else '?'}. {where}, scored with "
            f"`benchmarks.harness.run_model` on the {summary['eval_scenes']} {held_out}, "
            f"{summary['samples']} samples, {summary['num_points']} benchmark points per "
            f"scene, beside the analytic entries. Config "
            f"`reference_model/configs/short_gpu.toml`"
            + (f" with `{summary['overrides']}`" if summary.get("overrides") else "")
            + ".\n\n"
            + (out / "table.md").read_text())
    on_gpu = summary.get("device", "CPU") != "CPU"
    name, title = (("reference_short_run", "Reference model: a short training run") if on_gpu
                   else ("reference_short_run_cpu", "Reference model: a short CPU training run"))
    print("wrote", write_section(name, title, body, command="python -m tools.gpu.short_run",
                                 measured_on=f"{summary.get('device', '?')} (host "
                                 f"{summary.get('host', '?')})", date=summary.get("date")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
