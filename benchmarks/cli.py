"""``pz bench``: run a model over a split, and print result tables."""

from __future__ import annotations

import argparse
import json
import logging

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Entry point: adds ``pz bench`` to the ``pz`` command."""
    bench = subparsers.add_parser("bench", help="score models on a dataset split")
    sub = bench.add_subparsers(dest="bench_command", metavar="COMMAND", required=True)
    run = sub.add_parser("run", help="run a registered model over a split and score it")
    run.add_argument("--model", required=True, help="model name (pz bench models lists them)")
    run.add_argument("--data", required=True, help="dataset folder or URL")
    run.add_argument("--split", default="test", help="train, val, test or all")
    run.add_argument("--samples", type=int, default=10, help="seeded samples per scene")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--num-points", type=int, default=2048, help="benchmark points per scene")
    run.add_argument("--emd-curves", action="store_true", help="EMD at every timestep too")
    run.add_argument("--limit", type=int, help="score only the first N scenes")
    run.add_argument("--out", required=True, help="results JSON to write")
    run.add_argument("--no-progress", action="store_true")
    run.set_defaults(func=_run)
    table = sub.add_parser("table", help="print a Markdown table of results files")
    table.add_argument("results", nargs="+", help="results JSON files")
    table.add_argument("--statistic", default="mean",
                       help="first, mean, medoid, oracle or pooled_median")
    table.set_defaults(func=_table)
    models = sub.add_parser("models", help="list the registered models")
    models.set_defaults(func=_models)


def _run(args: argparse.Namespace) -> int:
    from benchmarks.harness import run_model, write_results
    from benchmarks.protocol import get_model
    from pz_dataset.io.reader import open_dataset

    try:
        model = get_model(args.model)
    except KeyError as exc:
        log.error("%s", exc.args[0])
        return 2
    results = run_model(model, open_dataset(args.data), split=args.split,
                        samples=args.samples, seed=args.seed, num_points=args.num_points,
                        emd_curves=args.emd_curves, limit=args.limit,
                        progress=not args.no_progress)
    path = write_results(results, args.out)
    overall = {m: results["summary"]["mean"][m]["overall"] for m in ("mde", "chamfer", "emd")}
    print(json.dumps({"out": str(path), "model": results["model"],
                      "scenes": results["num_scenes"], "mean_overall_m": overall,
                      "seconds": round(results["seconds"], 2)}))
    return 0


def _table(args: argparse.Namespace) -> int:
    from pathlib import Path

    from benchmarks.tables import markdown_table

    results = [json.loads(Path(p).read_text()) for p in args.results]
    try:
        print(markdown_table(results, args.statistic))
    except ValueError as exc:
        log.error("%s", exc)
        return 2
    return 0


def _models(args: argparse.Namespace) -> int:
    from benchmarks.protocol import available_models

    print("\n".join(available_models()))
    return 0
