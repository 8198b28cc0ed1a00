"""``pz bench``: run a model over a split, and print result tables.

The options every benchmark command shares (the dataset ``DATA``, ``--split``,
``--split-file``, ``--samples``, ``--seed``, ``--num-points``, ``--no-progress``)
are defined once, by the ``add_*_option`` functions here. Building the parser
imports no model and no metric.
"""

from __future__ import annotations

import argparse
import json
import os

from benchmarks.splits import ALL_POINTS, DEFAULT_NUM_POINTS, DEFAULT_SAMPLES
from pz_dataset.cli_common import (
    COUNT,
    NON_NEGATIVE_INT,
    add_dataset_argument,
    add_out_option,
    check_out,
    print_result,
)
from pz_dataset.errors import UsageError

__all__ = ["add_data_option", "add_num_points_option", "add_progress_option",
           "add_samples_option", "add_seed_option", "add_split_options", "register"]


def add_data_option(parser: argparse.ArgumentParser, *, shift_to: str | None = None) -> None:
    """The dataset: the positional ``DATA`` (``--data`` is its deprecated alias; see
    :func:`pz_dataset.cli_common.add_dataset_argument`)."""
    add_dataset_argument(parser, shift_to=shift_to)


def add_split_options(parser: argparse.ArgumentParser, *, split_file: bool = True) -> None:
    """``--split`` (default test) and, unless ``split_file`` is False, ``--split-file``."""
    parser.add_argument("--split", default="test", help="train, val, test or all (pz info "
                        "DATA shows the episodes of each)")
    if split_file:
        parser.add_argument("--split-file", help="pinned split file (pz bench split): use its "
                            "episodes, points and S, and refuse a dataset that does not "
                            "match it")


def add_samples_option(parser: argparse.ArgumentParser, *, default: int | None = None,
                       help: str | None = None) -> None:
    """``--samples``, S: by default None (the split file's, else the benchmark's)."""
    parser.add_argument("--samples", type=COUNT, default=default, help=help or (
        f"seeded samples per scene (default: the split file's, else {DEFAULT_SAMPLES})"))


def add_seed_option(parser: argparse.ArgumentParser) -> None:
    """``--seed`` of the models' samples (default 0)."""
    parser.add_argument("--seed", type=NON_NEGATIVE_INT, default=0, help="seed of the samples")


def num_points_type(text: str) -> int | str:
    """argparse ``type`` of ``--num-points``: a count >= 1, or ``all``."""
    return ALL_POINTS if text == ALL_POINTS else COUNT(text)


def add_num_points_option(parser: argparse.ArgumentParser, *, pinned: bool = True) -> None:
    """``--num-points``, benchmark points per scene: a count or ``all`` (every tracked
    point). Default None: the split file's, else :data:`DEFAULT_NUM_POINTS`
    (``pinned`` False, for ``pz bench split``: the default itself)."""
    default = f"the split file's, else {DEFAULT_NUM_POINTS}" if pinned \
        else str(DEFAULT_NUM_POINTS)
    parser.add_argument("--num-points", type=num_points_type,
                        default=None if pinned else DEFAULT_NUM_POINTS,
                        help=f"benchmark points per scene, or 'all' (every tracked point "
                             f"of each scene; docs/benchmark.md, 'All points') (default: "
                             f"{default})")


def add_progress_option(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bar."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_scene_options(parser: argparse.ArgumentParser, *, seed: bool = True,
                       samples_help: str | None = None, then: str | None = None) -> None:
    """The options of every command that goes over a split's scenes (``then``: the
    positional argument after DATA, if any)."""
    add_data_option(parser, shift_to=then)
    add_split_options(parser)
    add_samples_option(parser, help=samples_help)
    if seed:
        add_seed_option(parser)
    add_num_points_option(parser)
    add_progress_option(parser)


def _add_workers_option(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--workers", type=COUNT, default=1,
                        help=f"processes that score scenes {what} (1: all in this "
                             "process); the results are the same")


#: ``--statistic`` of ``pz bench table``: benchmarks.stats.STATISTICS (not imported here,
#: so that building the parser imports no metric; a test keeps the two equal)
STATISTIC_NAMES = ("first", "mean", "medoid", "oracle", "oracle_mde", "pooled_median",
                   "pooled_median_subdataset")
#: ``--mse-unit`` -> the display unit of MSE (benchmarks.metrics.display_units("mse"))
MSE_UNITS = {"1e-2m2": "1e-2 m^2", "cm2": "cm^2"}


def _add_mse_unit_option(parser: argparse.ArgumentParser, *, table: bool = False) -> None:
    default = ("the unit the results files record, which must agree" if table
               else "1e-2m2")
    parser.add_argument("--mse-unit", choices=tuple(MSE_UNITS), default=None,
                        help="show MSE in 1e-2 m^2 (1e-2m2: the paper's synthetic tables) "
                             "or cm^2 (cm2: its real-world tables); values are stored in "
                             "m^2 either way" + ("" if table else ", the unit is recorded "
                                                 "in the results file (display_units)")
                             + f" (default: {default})")


def _with_mse_unit(results: dict, args: argparse.Namespace) -> dict:
    """The results with the ``--mse-unit`` asked for in their ``display_units``."""
    if getattr(args, "mse_unit", None):
        results["display_units"] = {**results.get("display_units", {}),
                                    "mse": MSE_UNITS[args.mse_unit]}
    return results


def register(subparsers: argparse._SubParsersAction) -> None:
    """Score models on a dataset split, write predictions files, tables and leaderboards."""
    bench = subparsers.add_parser("bench", help="score models on a dataset split")
    sub = bench.add_subparsers(dest="bench_command", metavar="COMMAND", required=True)
    run = sub.add_parser("run", help="run a registered model over a split and score it")
    run.add_argument("--model", required=True, help="model name (pz bench models lists them)")
    _add_scene_options(run)
    run.add_argument("--emd-curves", action="store_true", help="EMD at every timestep too")
    run.add_argument("--tapvid3d", action="store_true", help="also TAPVid-3D's metrics (APD, "
                     "OA, 3D-AJ over whole tracks, camera frame, median scaling; every point "
                     "counts as predicted visible)")
    run.add_argument("--limit", type=COUNT, help="score only the first N scenes")
    add_out_option(run, kind="file", what="the results JSON to write", suffixes=(".json",))
    _add_mse_unit_option(run)
    _add_workers_option(run, "while the model predicts")
    run.set_defaults(func=_run)
    _register_submissions(sub)
    _register_inputs(sub)
    table = sub.add_parser("table", help="print a Markdown or LaTeX table of results files")
    table.add_argument("results", nargs="+", help="results JSON files")
    table.add_argument("--statistic", default="mean", choices=STATISTIC_NAMES,
                       metavar="STATISTIC",
                       help="first, mean, medoid (no ground truth); oracle (per-metric "
                       "best of S) or oracle_mde (all metrics of the sample of lowest "
                       "MDE, the paper's real-world best-of-S), both oracles choosing with "
                       "the ground truth; pooled_median (per category) or "
                       "pooled_median_subdataset (per sub-dataset, as the paper); "
                       "docs/benchmark.md says more (default: mean)")
    _add_mse_unit_option(table, table=True)
    table.add_argument("--format", choices=("markdown", "latex"), default="markdown",
                       help="markdown or latex (a booktabs table)")
    table.set_defaults(func=_table)
    board = sub.add_parser("leaderboard", help="write a static HTML leaderboard of a folder "
                           "of results files")
    board.add_argument("results_dir", metavar="RESULTS_DIR", help="folder of results JSON files")
    add_out_option(board, kind="folder", what="where index.html and results.json go "
                   "(created)")
    board.set_defaults(func=_leaderboard)
    t3d = sub.add_parser("tapvid3d", help="score a folder of TAPVid-3D predictions (.npz "
                         "with tracks_XYZ, visibility) on a folder of TAPVid-3D clips "
                         "(pz convert --to tapvid3d, or TAPVid-3D's own)")
    t3d.add_argument("gt_dir", metavar="GT_DIR", help="folder of ground-truth clips")
    t3d.add_argument("pred_dir", metavar="PRED_DIR", help="folder of predictions, the "
                     "clips' file names")
    t3d.add_argument("--scaling", default="median",
                     choices=("median", "mean", "per_trajectory", "none"),
                     help="scale alignment of the predictions (TAPVid-3D's default: median)")
    t3d.add_argument("--split", choices=("minival", "full_eval"), default=None,
                     help="tapnet's layout (GT_DIR holds splits.json: pz convert --layout "
                     "tapnet): the split list to score (default: minival, as tapnet's)")
    t3d.add_argument("--source", action="append", default=None, metavar="NAME",
                     help="tapnet's layout: score only this source folder (repeatable; "
                     "default: every source of the split lists)")
    add_out_option(t3d, kind="file", what="the results JSON to write", suffixes=(".json",))
    t3d.set_defaults(func=_tapvid3d)
    models = sub.add_parser("models", help="list the registered models")
    models.add_argument("--json", action="store_true", help="print one JSON object (name and "
                        "factory of every model) instead of one name a line")
    models.set_defaults(func=_models)


def _run(args: argparse.Namespace) -> int:
    from benchmarks.harness import run_model
    from benchmarks.protocol import get_model
    from benchmarks.submission import resolve_samples

    check_out(args.out, kind="file", suffixes=(".json",))
    try:
        model = get_model(args.model)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    try:
        split_file = _split_file(args)
        results = run_model(model, _scored_data(args.data), split=args.split,
                            samples=resolve_samples(args.samples, split_file), seed=args.seed,
                            num_points=args.num_points,
                            emd_curves=args.emd_curves, limit=args.limit,
                            progress=not args.no_progress, split_file=split_file,
                            workers=args.workers, tapvid3d=args.tapvid3d)
    except ValueError as exc:  # split file unusable, dataset mismatch, bad predictions
        raise UsageError(str(exc)) from exc
    return _report(_with_mse_unit(results, args), args.out,
                   seconds=round(results["seconds"], 2))


def _report(results: dict, out: str, **extra) -> int:
    """Write a results JSON and print a one-line summary of it."""
    from benchmarks.harness import write_results

    path = write_results(results, out)
    overall = {m: results["summary"]["mean"][m]["overall"] for m in ("mde", "chamfer", "emd")}
    print_result(json.dumps({"out": str(path), "model": results["model"],
                             "scenes": results["num_scenes"], "mean_overall_m": overall,
                             **extra}))
    return 0


def _tapvid3d(args: argparse.Namespace) -> int:
    from benchmarks.harness import write_results
    from benchmarks.tapvid3d_score import score_clips

    check_out(args.out, kind="file", suffixes=(".json",))
    from pz_dataset.tapvid3d_layout import SPLITS_FILE

    tapnet = os.path.lexists(os.path.join(args.gt_dir, SPLITS_FILE))
    if not tapnet and (args.split or args.source):
        raise UsageError(f"--split and --source apply to tapnet's layout only; "
                         f"{args.gt_dir} has no {SPLITS_FILE} (pz convert --to tapvid3d "
                         "--layout tapnet writes one)")
    try:
        if tapnet:
            from benchmarks.tapvid3d_score import score_layout

            results = score_layout(args.gt_dir, args.pred_dir, split=args.split or "minival",
                                   sources=args.source, scaling=args.scaling)
        else:
            results = score_clips(args.gt_dir, args.pred_dir, scaling=args.scaling)
    except ValueError as exc:  # ClipScoringError
        raise UsageError(str(exc)) from exc
    path = write_results(results, args.out)
    mean = results["mean"]
    where = {"split": results["split"], "sources": list(results["sources"])} if tapnet else {}
    print_result(json.dumps({"out": str(path), "clips": results["num_clips"], **where,
                             "scaling": args.scaling,
                             "apd": mean["average_pts_within_thresh"],
                             "oa": mean["occlusion_accuracy"],
                             "aj": mean["average_jaccard"],
                             "predictions_sha256": results["predictions_sha256"]}))
    return 0


def _table(args: argparse.Namespace) -> int:
    from benchmarks.results import load_results
    from benchmarks.tables import latex_table, markdown_table

    fmt = latex_table if args.format == "latex" else markdown_table
    try:  # every file checked before any is used (a bad one: its name and the key)
        results = [load_results(p) for p in args.results]
        units = {"mse": MSE_UNITS[args.mse_unit]} if args.mse_unit else None
        print_result(fmt(results, args.statistic, units=units))
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    return 0


def _leaderboard(args: argparse.Namespace) -> int:
    from benchmarks.leaderboard import build_leaderboard

    check_out(args.out, kind="folder")
    try:
        page = build_leaderboard(args.results_dir, args.out)
    except (FileNotFoundError, ValueError) as exc:
        raise UsageError(str(exc)) from exc
    print_result(json.dumps({"out": str(page)}))
    return 0


def _models(args: argparse.Namespace) -> int:
    from importlib.metadata import entry_points

    from benchmarks.protocol import ENTRY_POINT_GROUP, available_models

    if args.json:
        factories = {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}
        print_result(json.dumps({"models": [{"name": n, "factory": factories[n]}
                                            for n in available_models()]}))
    else:
        print_result("\n".join(available_models()))
    return 0


def _register_submissions(sub: argparse._SubParsersAction) -> None:
    """``pz bench predict``, ``pz bench score`` and ``pz bench split``."""
    pred = sub.add_parser("predict", help="run a registered model and write a predictions "
                          "file (a leaderboard submission); DATA may be an inputs folder "
                          "(pz bench export-inputs), whose split, points and S it takes")
    pred.add_argument("--model", required=True, help="model name (pz bench models lists them)")
    _add_scene_options(pred)
    pred.add_argument("--limit", type=COUNT, help="only the first N scenes")
    add_out_option(pred, kind="folder", what="the predictions folder to write",
                   suffixes=(".zarr",))
    pred.set_defaults(func=_predict)
    score = sub.add_parser("score", help="validate a predictions file and score it",
                           usage="%(prog)s [options] DATA PREDICTIONS")
    _add_scene_options(score, seed=False, then="predictions", samples_help=(
        f"S the file must hold per scene (default: the split file's, else "
        f"{DEFAULT_SAMPLES}); never taken from the file"))
    score.add_argument("predictions", metavar="PREDICTIONS", nargs="?", default=None,
                       help="the predictions folder (.zarr) or URL to score")
    score.add_argument("--emd-curves", action="store_true", help="EMD at every timestep too")
    score.add_argument("--tapvid3d", action="store_true", help="also TAPVid-3D's metrics (APD, "
                     "OA, 3D-AJ over whole tracks, camera frame, median scaling; every point "
                     "counts as predicted visible)")
    score.add_argument("--max-bytes", type=COUNT, help="refuse larger files (default: 10%% "
                       "over the raw float32 size of S samples of the split's scenes)")
    add_out_option(score, kind="file", what="the results JSON to write", suffixes=(".json",))
    _add_mse_unit_option(score)
    _add_workers_option(score, "once checked")
    score.set_defaults(func=_score)
    split = sub.add_parser("split", help="pin a split: write its episode ids and content "
                           "checksums to a versioned split file")
    add_data_option(split)
    add_split_options(split, split_file=False)
    split.add_argument("--name", help="the split's name (default pointzero-SPLIT)")
    add_num_points_option(split, pinned=False)
    add_samples_option(split, default=DEFAULT_SAMPLES,
                       help=f"S, the samples per scene every entry is scored with (default "
                            f"{DEFAULT_SAMPLES})")
    add_out_option(split, kind="file", what="the split file to write", suffixes=(".json",))
    split.set_defaults(func=_split)


def _register_inputs(sub: argparse._SubParsersAction) -> None:
    """``pz bench export-inputs``: a pinned split's private test inputs."""
    exp = sub.add_parser("export-inputs", help="write what a model may see of each scene of "
                         "a pinned split (frame-0 RGB-D, camera, observed points, "
                         "conditioning tracks; no ground truth), for submitters: pz bench "
                         "predict takes the folder as DATA")
    add_data_option(exp)
    exp.add_argument("--split-file", required=True, help="pinned split file (pz bench split): "
                     "its episodes, points and S")
    add_progress_option(exp)
    add_out_option(exp, kind="folder", what="the inputs folder to write (replaced whole only "
                   "when complete)")
    exp.set_defaults(func=_export_inputs)


def _export_inputs(args: argparse.Namespace) -> int:
    from benchmarks.inputs import export_inputs, is_inputs_folder
    from pz_dataset.io.reader import open_dataset

    check_out(args.out, kind="folder")
    if is_inputs_folder(args.data):
        raise UsageError(f"{args.data}: is an inputs folder; export from the full dataset")
    try:
        split_file = _split_file(args)
        out = export_inputs(open_dataset(args.data), split_file, args.out,
                            progress=not args.no_progress)
    except ValueError as exc:  # split file unusable, dataset mismatch
        raise UsageError(str(exc)) from exc
    print_result(json.dumps({"out": out, "scenes": len(split_file["episodes"]),
                             "split_file": split_file["name"], "hash": split_file["hash"]}))
    return 0


def _scored_data(path: str):
    """The full dataset to score on; an inputs folder (no ground truth) is refused."""
    from benchmarks.inputs import is_inputs_folder
    from pz_dataset.io.reader import open_dataset

    if is_inputs_folder(path):
        raise UsageError(f"{path}: is an inputs folder (pz bench export-inputs), which holds "
                         "no ground truth; scoring needs the full dataset (pz bench predict "
                         "takes an inputs folder)")
    return open_dataset(path)


def _split_file(args: argparse.Namespace):
    from benchmarks.splits import load_split_file

    return load_split_file(args.split_file) if getattr(args, "split_file", None) else None


def _predict(args: argparse.Namespace) -> int:
    from benchmarks.inputs import is_inputs_folder, read_inputs
    from benchmarks.protocol import get_model
    from benchmarks.submission import write_model_predictions
    from pz_dataset.io.reader import open_dataset

    check_out(args.out, kind="folder", suffixes=(".zarr",))
    try:
        model = get_model(args.model)
        # an inputs folder (pz bench export-inputs) or the full dataset: the same file
        source = read_inputs(args.data) if is_inputs_folder(args.data) \
            else open_dataset(args.data)
        out = write_model_predictions(model, source, args.out,
                                      split=args.split, samples=args.samples, seed=args.seed,
                                      num_points=args.num_points, limit=args.limit,
                                      split_file=_split_file(args),
                                      progress=not args.no_progress)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    print_result(json.dumps({"out": out, "model": args.model}))
    return 0


def _score(args: argparse.Namespace) -> int:
    from benchmarks.submission import score_predictions

    check_out(args.out, kind="file", suffixes=(".json",))
    try:
        results = score_predictions(args.predictions, _scored_data(args.data),
                                    split=args.split, split_file=_split_file(args),
                                    num_points=args.num_points, samples=args.samples,
                                    emd_curves=args.emd_curves,
                                    max_bytes=args.max_bytes, progress=not args.no_progress,
                                    workers=args.workers, tapvid3d=args.tapvid3d)
    except ValueError as exc:  # SubmissionError, SplitMismatchError, SplitFileError
        raise UsageError(str(exc)) from exc
    return _report(_with_mse_unit(results, args), args.out,
                   predictions_sha256=results["predictions_sha256"])


def _split(args: argparse.Namespace) -> int:
    from benchmarks.splits import make_split_file, write_split_file
    from pz_dataset.io.reader import open_dataset

    check_out(args.out, kind="file", suffixes=(".json",))
    try:
        pinned = make_split_file(open_dataset(args.data), split=args.split, name=args.name,
                                 num_points=args.num_points, samples=args.samples)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    out = write_split_file(pinned, args.out)
    print_result(json.dumps({"out": out, "name": pinned["name"],
                             "episodes": len(pinned["episodes"]), "hash": pinned["hash"]}))
    return 0
