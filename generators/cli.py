"""``pz generate <generator>``: the options every generator shares."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging

from generators.cli_options import add_generator_options, check_run_options
from generators.mix.command import add_mix_parser
from generators.registry import GENERATORS, get_generator
from generators.runner import check_run_size, generate_dataset
from generators.sheet import contact_sheet
from pz_dataset.config import ConfigError, describe, load_config, to_dict

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Entry point: adds ``pz generate`` to the ``pz`` command."""
    gen = subparsers.add_parser("generate", help="generate episodes with a generator")
    sub = gen.add_subparsers(dest="generator", metavar="GENERATOR", required=True)
    for name in sorted(GENERATORS):
        g = get_generator(name)
        keys = "\n".join(f"  {k} = {d}  {h}" for k, d, h in describe(g.config_cls))
        p = sub.add_parser(name, help=(g.config_cls.__doc__ or "").strip().splitlines()[0],
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           epilog=f"config keys (--set KEY=VALUE):\n{keys}")
        add_generator_options(p)
        known = _subtypes(g.config_cls)
        if known:
            p.add_argument("--subtype", action="append", metavar="|".join([*known, "all"]),
                           help="subtype to generate (repeatable; default: all)")
        p.set_defaults(func=run)
    add_mix_parser(sub)


def _subtypes(config_cls: type) -> tuple[str, ...]:
    """The subtypes a generator's config can choose from (its ``subtypes`` default)."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    return tuple(config_cls().subtypes) if "subtypes" in names else ()


def run(args: argparse.Namespace) -> int:
    g = get_generator(args.generator)
    try:
        config = load_config(g.config_cls, file=args.config, overrides=args.set)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    if getattr(args, "subtype", None):
        default = _subtypes(g.config_cls)
        chosen = default if "all" in args.subtype else tuple(args.subtype)
        bad = sorted(set(chosen) - set(default))
        if bad:
            log.error("unknown --subtype %s; known: %s, all", ", ".join(bad), ", ".join(default))
            return 2
        config.subtypes = chosen
    if args.show_config:
        print(json.dumps(to_dict(config), indent=2))
        return 0
    try:  # before anything is created
        check_run_size(args.num_episodes, args.seed)
    except ValueError as exc:
        log.error("--%s", str(exc).replace("_", "-", 1))
        return 2
    workers = check_run_options(args)
    if workers is None:
        return 2
    report = generate_dataset(g, config, args.out, num_episodes=args.num_episodes,
                              seed=args.seed, episodes_per_shard=args.episodes_per_shard,
                              progress=not args.no_progress, workers=workers, ray=args.ray)
    print(json.dumps({"out": args.out, **report.as_dict()}))
    return 1 if report.failed else 0


def register_sheet(subparsers: argparse._SubParsersAction) -> None:
    """Entry point: adds ``pz sheet`` (contact sheets of a generator's families)."""
    p = subparsers.add_parser("sheet", help="render a contact sheet: one episode per family, "
                              "first and last frame")
    p.add_argument("generator", choices=sorted(GENERATORS))
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one config value")
    p.add_argument("--columns", type=int, default=4)
    p.set_defaults(func=run_sheet)


def run_sheet(args: argparse.Namespace) -> int:
    g = get_generator(args.generator)
    try:
        config = load_config(g.config_cls, overrides=args.set)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    path = contact_sheet(g, config, args.out, seed=args.seed, columns=args.columns)
    print(path)
    return 0
