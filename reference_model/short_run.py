"""A short real training run, scored against the analytic entries on held-out episodes.

    python -m reference_model.short_run --train TRAIN_DIR --eval EVAL_DIR --out OUT \\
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

ANALYTIC = ("static", "nearest-track", "rigid-fit")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True, help="training dataset folder")
    p.add_argument("--eval", required=True, help="held-out dataset folder")
    p.add_argument("--out", required=True, help="folder for the results, table and summary")
    p.add_argument("--run-dir", help="training run folder (default: OUT/run)")
    p.add_argument("--config", default=str(Path(__file__).parent / "configs" / "short_gpu.toml"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--samples", type=int, default=10, help="samples per scene when scoring")
    p.add_argument("--num-points", type=int, default=512, help="benchmark points per scene")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from benchmarks.harness import run_model, write_results
    from benchmarks.protocol import get_model
    from benchmarks.tables import markdown_table
    from pz_dataset.io.reader import open_dataset
    from reference_model.checkpoint import load_checkpoint
    from reference_model.cli import main as train_main
    from reference_model.entry import PointZeroEntry

    out = Path(args.out)
    run_dir = Path(args.run_dir) if args.run_dir else out / "run"
    sets = [x for kv in args.set for x in ("--set", kv)]
    t0 = time.perf_counter()
    rc = train_main(["--config", args.config, "--data", args.train, "--out", str(run_dir),
                     "--resume", "none", "--no-progress", *sets])
    if rc:
        return rc
    train_s = time.perf_counter() - t0
    ckpt = load_checkpoint(str(run_dir))
    entry = PointZeroEntry(str(run_dir))
    entry.name = f"pointzero-{entry.objective.kind}"
    ds = open_dataset(args.eval)
    results = []
    for model in (entry, *(get_model(n) for n in ANALYTIC)):
        res = run_model(model, ds, split="all", samples=args.samples,
                        num_points=args.num_points, progress=False)
        write_results(res, str(out / f"{model.name}.json"))
        results.append(res)
    table = markdown_table(results)
    (out / "table.md").write_text(table + "\n")
    summary = {"train_seconds": train_s, "step": ckpt.step, "metrics": ckpt.info.get("metrics"),
               "config": ckpt.info.get("config"), "eval_scenes": len(ds),
               "train": args.train, "eval": args.eval, "samples": args.samples,
               "num_points": args.num_points,
               "emd_overall_cm": {r["model"]: 100 * r["summary"]["mean"]["emd"]["overall"]
                                  for r in results}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    print(table)
    print(json.dumps({k: summary[k] for k in ("train_seconds", "step", "emd_overall_cm")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
