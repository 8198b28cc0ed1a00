"""``pz generate <generator>``: the options every generator shares.

Building the parser imports no generator (nor Warp, Newton or MuJoCo): a
generator's module is imported when it runs, or when its ``--help`` lists its
config keys.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from generators.cli_options import add_generator_options, check_run_options
from generators.registry import GENERATORS
from pz_dataset.cli_common import (
    COUNT,
    NON_NEGATIVE_INT,
    add_out_option,
    check_out,
    help_line,
    print_result,
)
from pz_dataset.errors import UsageError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Generate episodes with a generator into a dataset folder."""
    from generators.mix.command import add_mix_parser

    gen = subparsers.add_parser("generate", help=_doc_line(register),
                                description=_doc_line(register))
    sub = gen.add_subparsers(dest="generator", metavar="GENERATOR", required=True)
    for name in sorted(GENERATORS):
        p = sub.add_parser(name, help=GENERATORS[name].summary,
                           description=GENERATORS[name].summary,
            formatter_class=argparse.RawDescriptionHelpFormatter,
            epilog=lambda name=name: _config_epilog(name))
        add_generator_options(p)
        p.add_argument("--subtype", action="append", metavar="SUBTYPE",
                       help="subtype to generate (repeatable; 'all', the default, for every "
                       "one; the config keys below list them as subtypes)")
        p.set_defaults(func=run)
    add_mix_parser(sub)


def _doc_line(fn) -> str:
    return help_line(fn.__doc__)


def _config_epilog(name: str) -> str:
    """The config keys of generator ``name`` (imports it: only for ``--help``)."""
    from generators.registry import get_generator
    from pz_dataset.config import describe

    g = get_generator(name)
    keys = "\n".join(f"  {k} = {d}  {h}" for k, d, h in describe(g.config_cls))
    return f"config keys (--set KEY=VALUE):\n{keys}"


def _subtypes(config_cls: type) -> tuple[str, ...]:
    """The subtypes a generator's config can choose from (its ``subtypes`` default)."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    return tuple(config_cls().subtypes) if "subtypes" in names else ()


def run(args: argparse.Namespace) -> int:
    from generators.episodes import with_auto_worlds
    from generators.registry import get_generator
    from generators.runner import check_run_size, generate_dataset
    from pz_dataset.config import from_dict, load_config_data, to_dict

    g = get_generator(args.generator)
    data = load_config_data(file=args.config, overrides=args.set)  # ConfigError
    config = from_dict(g.config_cls, data)
    if getattr(args, "subtype", None):
        default = _subtypes(g.config_cls)
        if not default:
            raise UsageError(f"generator {args.generator} has no subtypes; leave out --subtype")
        chosen = default if "all" in args.subtype else tuple(args.subtype)
        bad = sorted(set(chosen) - set(default))
        if bad:
            raise UsageError(f"unknown --subtype {', '.join(bad)}; known: "
                             f"{', '.join(default)}, all")
        config.subtypes = chosen
    if args.show_config:
        print_result(json.dumps(to_dict(config), indent=2))
        return 0
    try:  # before anything is created
        check_run_size(args.num_episodes, args.seed)
    except ValueError as exc:
        raise UsageError("--" + str(exc).replace("_", "-", 1)) from exc
    opts = check_run_options(args)
    config = with_auto_worlds(g, config, opts.device, given="worlds" in data)
    # a resume with another config: ConfigMismatchError (a UsageError), before a run
    report = generate_dataset(g, config, args.out, num_episodes=args.num_episodes,
                              seed=args.seed, episodes_per_shard=args.episodes_per_shard,
                              progress=not args.no_progress, workers=opts.workers,
                              ray=args.ray, device=opts.device)
    print_result(json.dumps({"out": args.out, **report.as_dict()}))
    return 1 if report.failed else 0


def register_sheet(subparsers: argparse._SubParsersAction) -> None:
    """Render a contact sheet of a generator: one episode per family, first and last frame."""
    p = subparsers.add_parser("sheet", help=_doc_line(register_sheet))
    p.add_argument("generator", choices=sorted(GENERATORS), help="the generator")
    add_out_option(p, kind="file", what="the PNG image to write", suffixes=(".png",))
    p.add_argument("--seed", type=NON_NEGATIVE_INT, default=0, help="run seed")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one config value (JSON value; repeatable)")
    p.add_argument("--columns", type=COUNT, default=4, help="episodes per row")
    p.set_defaults(func=run_sheet)


def run_sheet(args: argparse.Namespace) -> int:
    from generators.registry import get_generator
    from generators.sheet import contact_sheet
    from pz_dataset.config import load_config

    check_out(args.out, kind="file", suffixes=(".png",))
    g = get_generator(args.generator)
    config = load_config(g.config_cls, overrides=args.set)  # ConfigError: exit 2
    path = contact_sheet(g, config, args.out, seed=args.seed, columns=args.columns)
    print_result(path)
    return 0
