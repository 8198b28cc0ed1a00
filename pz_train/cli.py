"""``pz train``: train PointZero or a learned baseline from a config file.

    pz train data/ --config reference_model/configs/pretrain_small.toml --out runs/s
    pz train data/ --config baselines/configs/particleformer.toml --out runs/pf
    torchrun --nproc_per_node 8 -m pz_train.cli data/ --config ... --out ...

The config's ``task`` key (default ``pointzero``) says which model it trains
(:func:`pz_train.task.load_run_config`). ``register(subparsers)`` is the
``pz.commands`` entry point; ``python -m pz_train.cli`` runs the same command
without ``pz`` (for torchrun).
"""

from __future__ import annotations

import argparse
import json
import sys

from pz_dataset.cli import run_command
from pz_dataset.cli_common import (
    COUNT,
    PzParser,
    add_dataset_argument,
    add_out_option,
    check_out,
    configure_logging,
    print_result,
    progress_allowed,
)
from pz_dataset.errors import UsageError

__all__ = ["add_train_options", "main", "register", "run"]


def add_train_options(p: argparse.ArgumentParser) -> None:
    """Options of ``pz train`` (``p`` must be a :class:`PzParser`)."""
    add_dataset_argument(p, required=False, help="dataset folder or fsspec URL (sets "
                         "data.path; else the config's)")
    p.add_argument("--config", metavar="FILE",
                   help="JSON or TOML file of run config values; its task key picks the model")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one config value (JSON value; dotted keys; repeatable)")
    add_out_option(p, kind="folder", what="the run folder: checkpoints, logs, config (sets "
                   "out_dir; else the config's)", required=False)
    p.add_argument("--steps", type=COUNT, help="optimizer steps (sets steps)")
    p.add_argument("--resume", metavar="PATH",
                   help="checkpoint or run folder to resume from; 'auto' (default) resumes "
                   "the run folder's latest checkpoint if there is one, 'none' starts fresh")
    p.add_argument("--init-from", metavar="PATH",
                   help="pre-trained checkpoint for PointZero post-training (sets "
                   "post.init_from)")
    p.add_argument("--show-config", action="store_true",
                   help="print the resolved config as JSON and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Train PointZero or a learned baseline from a config file."""
    p = subparsers.add_parser("train", help="train PointZero or a learned baseline",
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog=_epilog)
    add_train_options(p)
    p.set_defaults(func=run)


def _epilog() -> str:
    """The config keys and tasks, for ``--help`` (imports no torch)."""
    from importlib.metadata import entry_points

    from pz_dataset.config import describe
    from pz_train.config import TASK_GROUP, RunConfig

    keys = "\n".join(f"  {k} = {d}  {h}" for k, d, h in describe(RunConfig))
    tasks = sorted({ep.name for ep in entry_points(group=TASK_GROUP)})
    return (f"config keys of every task (--set KEY=VALUE):\n{keys}\n"
            "plus each task's own sections: --show-config prints them all "
            "(docs/reference_model.md, docs/baselines.md)\n"
            f"tasks: {', '.join(tasks)}\n\n"
            "multi-GPU: torchrun --nproc_per_node N -m pz_train.cli DATA [options]")


def run(args: argparse.Namespace) -> int:
    """Run ``pz train`` with parsed arguments; returns the exit status."""
    from pz_dataset.config import to_dict
    from pz_train.task import load_run_config

    check_out(args.out, kind="folder")
    overrides = list(args.set)
    for flag, key in (("data", "data.path"), ("out", "out_dir"), ("steps", "steps"),
                      ("init_from", "post.init_from")):
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(f"{key}={json.dumps(value)}")
    if args.resume is not None:
        overrides.append("resume=null" if args.resume.lower() == "none"
                         else f"resume={json.dumps(args.resume)}")
    cfg = load_run_config(file=args.config, overrides=overrides)  # ConfigError: exit 2
    if args.show_config:
        print_result(json.dumps(to_dict(cfg), indent=2))
        return 0
    if not cfg.data.path:
        raise UsageError("no training data: pass the dataset (pz train DATA ...) or set "
                         "data.path in the config")
    from pz_train.trainer import Trainer

    trainer = Trainer(cfg, progress=not args.no_progress)
    try:
        result = trainer.fit()
    finally:
        trainer.close()
    if trainer.is_main:
        last = result.losses[-1] if result.losses else None
        print_result(json.dumps({
            "out_dir": cfg.out_dir, "step": result.step, "loss": last,
            "checkpoint": str(result.checkpoint) if result.checkpoint else None,
            "stopped_early": result.stopped_early, "wall_s": round(result.wall_s, 3),
            "data_wait_fraction": round(result.data_wait_fraction, 4)}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m pz_train.cli [options]``: ``pz train`` without the ``pz`` command."""
    parser = PzParser(prog="pz_train.cli", top_level=True,
                      description="train PointZero or a learned baseline")
    add_train_options(parser)
    args = parser.parse_args(argv)
    configure_logging(args.verbose + 1, args.quiet)  # INFO unless --quiet (as before)
    if args.quiet or not progress_allowed():  # no bar into a log file
        args.no_progress = True
    return run_command(run, args)


if __name__ == "__main__":
    sys.exit(main())
