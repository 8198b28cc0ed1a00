"""``pz train``: train PointZero or a learned baseline from a config file.

    pz train --config reference_model/configs/pretrain_small.toml --data data/ --out runs/s
    pz train --config baselines/configs/particleformer.toml --data data/ --out runs/pf
    torchrun --nproc_per_node 8 -m pz_train.cli --config ... --data ... --out ...

The config's ``task`` key (default ``pointzero``) says which model it trains
(:func:`pz_train.task.load_run_config`). ``register(subparsers)`` is the
``pz.commands`` entry point; ``python -m pz_train.cli`` (or ``python -m
reference_model.cli``) runs the same command without ``pz`` (for torchrun).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

log = logging.getLogger(__name__)

__all__ = ["add_train_options", "main", "register", "run"]


def add_train_options(p: argparse.ArgumentParser) -> None:
    """Options of ``pz train``."""
    p.add_argument("--config", metavar="FILE",
                   help="JSON or TOML file of run config values; its task key picks the model")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one config value (JSON value; dotted keys; repeatable)")
    p.add_argument("--data", help="dataset folder (sets data.path)")
    p.add_argument("--out", help="run folder (sets out_dir)")
    p.add_argument("--steps", type=int, help="optimizer steps (sets steps)")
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
    """Entry point: adds ``pz train`` to the ``pz`` command."""
    from pz_dataset.config import describe
    from pz_train.config import RunConfig
    from pz_train.task import available_tasks

    keys = "\n".join(f"  {k} = {d}  {h}" for k, d, h in describe(RunConfig))
    p = subparsers.add_parser("train", help="train PointZero or a learned baseline",
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              epilog=f"config keys of every task (--set KEY=VALUE):\n{keys}\n"
                              "plus each task's own sections: --show-config prints them all "
                              "(docs/reference_model.md, docs/baselines.md)\n"
                              f"tasks: {', '.join(available_tasks())}\n\n"
                              "multi-GPU: torchrun --nproc_per_node N -m pz_train.cli "
                              "[options]")
    add_train_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pz train`` with parsed arguments; returns the exit status."""
    from pz_dataset.config import ConfigError, to_dict
    from pz_train.task import load_run_config

    overrides = list(args.set)
    for flag, key in (("data", "data.path"), ("out", "out_dir"), ("steps", "steps"),
                      ("init_from", "post.init_from")):
        value = getattr(args, flag, None)
        if value is not None:
            overrides.append(f"{key}={json.dumps(value)}")
    if args.resume is not None:
        overrides.append("resume=null" if args.resume.lower() == "none"
                         else f"resume={json.dumps(args.resume)}")
    try:
        cfg = load_run_config(file=args.config, overrides=overrides)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    if args.show_config:
        print(json.dumps(to_dict(cfg), indent=2))
        return 0
    if not cfg.data.path:
        log.error("no training data: set data.path in the config or pass --data")
        return 2
    from pz_train.trainer import Trainer

    trainer = Trainer(cfg, progress=not args.no_progress)
    try:
        result = trainer.fit()
    finally:
        trainer.close()
    if trainer.is_main:
        last = result.losses[-1] if result.losses else None
        print(json.dumps({"out_dir": cfg.out_dir, "step": result.step, "loss": last,
                          "checkpoint": str(result.checkpoint) if result.checkpoint else None,
                          "stopped_early": result.stopped_early,
                          "wall_s": round(result.wall_s, 3),
                          "data_wait_fraction": round(result.data_wait_fraction, 4)}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m pz_train.cli [options]``: ``pz train`` without the ``pz`` command."""
    parser = argparse.ArgumentParser(prog="pz_train.cli",
                                     description="train PointZero or a learned baseline")
    parser.add_argument("-v", "--verbose", action="count", default=1)
    add_train_options(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
