"""``pz generate mix``: the command over :mod:`generators.mix`'s plan and costs."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Any

from generators.cli_options import add_generator_options, check_run_options
from generators.mix.costs import COSTS_FILE, format_plan, load_costs
from generators.mix.plan import (
    PAPER_PARTS,
    MixPart,
    MixRecipe,
    parse_frames,
    plan_mix,
    run_mix,
)
from generators.registry import get_generator
from pz_dataset.cli_common import print_result
from pz_dataset.config import ConfigError, read_config_file, to_dict
from pz_dataset.errors import UsageError

__all__ = ["add_mix_parser", "recipe_from_args", "run_command"]


def add_mix_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds ``pz generate mix`` to ``pz generate``'s subcommands."""
    parts = ", ".join(f"{p.name} {p.weight:g}" for p in PAPER_PARTS)
    p = subparsers.add_parser(
        "mix", help="the paper's mix of deformable, articulated and rigid episodes",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Make the paper's category mix into one dataset folder: weights "
        f"(shares of frames) {parts}; about 42.67% deformable, 43.10% articulated, "
        "14.22% rigid.",
        epilog="examples:\n"
        "  pz generate mix --frames 2.9M --dry-run\n"
        "  pz generate mix --frames 100k --out DIR --hold-out cabinet,shorts\n"
        "  pz generate mix --frames 5000 --out DIR --set cloth.garment.target_vertices=300\n"
        "  pz generate mix --frames 2.9M --out s3://bucket/pz --ray auto\n"
        "  pz generate mix --frames 5000 --out DIR --set observer.camera.height=64 \\\n"
        "      --set observer.camera.width=64 --set cloth.observer.camera.height=128\n"
        "--set and --config address a generator (--set GENERATOR.KEY=VALUE; a --config "
        "file's section per generator) or every generator (--set KEY=VALUE; a --config "
        "file's keys outside the generators' sections), and a generator's own key wins; "
        "an optional [weights] section replaces recipe weights.")
    add_generator_options(p, changes={  # the shared options, as the mix reads them
        # the mix counts frames, not episodes: --num-episodes is refused (run_command)
        "num_episodes": {"help": argparse.SUPPRESS, "default": None},
        "seed": {"help": "mix seed (>= 0); each part's run seed derives from it and the "
                 "part's name"},
        "config": {"help": "JSON or TOML file: one section per generator (cloth, "
                   "articulated, rigid), keys for every generator outside them, and an "
                   "optional weights section"},
        "set": {"help": "override one config value of one generator, GENERATOR.KEY=VALUE, "
                "or of every generator, KEY=VALUE (num_frames, fps, observer.*, "
                "split_fractions; a generator's own key wins); JSON value; repeatable"},
    })
    p.add_argument("--frames", default="2.9M",
                   help="stored frames in all, at most (2.9M, 100k, 5000, 1.2e6; default 2.9M)")
    p.add_argument("--hold-out", action="append", default=[], metavar="FAMILY[,FAMILY]",
                   help="asset families whose every episode goes to the test split: "
                   "articulated families (cabinet, ...), rigid shape families (box, ...) or "
                   "cloth subtypes (shorts, tshirt, towel); repeatable")
    p.add_argument("--weight", action="append", default=[], metavar="PART=W",
                   help="replace a recipe weight: a part (cloth/shorts) or a generator "
                   "(cloth=0 drops cloth); repeatable")
    p.add_argument("--dry-run", action="store_true",
                   help="print the plan, expected core-hours and bytes; write nothing")
    p.add_argument("--costs", metavar="FILE", default=None,
                   help="measured costs for the dry run (default: the package's "
                   f"generators/mix/{COSTS_FILE.name})")
    p.set_defaults(func=run_command)
    return p


def recipe_from_args(args: argparse.Namespace) -> MixRecipe:
    """The recipe a command line asks for."""
    sections: dict[str, Any] = read_config_file(args.config) if args.config else {}
    weights = sections.pop("weights", {}) or {}
    if not isinstance(weights, dict):
        raise ConfigError(f"config file {args.config}: weights must be a section of "
                          "PART = WEIGHT")
    weights = dict(weights)
    gens = {p.generator for p in PAPER_PARTS}
    for name, value in sections.items():
        if name in gens and not isinstance(value, dict):
            raise ConfigError(f"config file {args.config}: {name} must be a section of "
                              f"{name}'s config values")
    # keys outside the generators' sections go to every generator
    common = {k: v for k, v in sections.items() if k not in gens}
    for item in args.weight:
        key, sep, value = item.partition("=")
        try:
            weights[key.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--weight {item!r}: expected PART=NUMBER") from None
        if not sep:
            raise ConfigError(f"--weight {item!r}: expected PART=NUMBER")
    overrides: dict[str, list[str]] = {}
    shared: list[str] = []
    known = sorted({p.generator for p in PAPER_PARTS})
    for item in args.set:
        gen, dot, rest = item.partition(".")
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: the mix needs GENERATOR.KEY=VALUE with a "
                              f"generator of the mix ({', '.join(known)}), e.g. "
                              "cloth.garment.target_vertices=300, or KEY=VALUE for every "
                              "generator, e.g. observer.camera.height=64")
        if dot and gen in known and "=" not in gen:
            overrides.setdefault(gen, []).append(rest)
        else:  # a key for every generator (checked against each: MixRecipe.check_shared)
            shared.append(item)
    sections = {k: v for k, v in sections.items() if k in known}
    hold = tuple(f.strip() for item in args.hold_out for f in item.split(",") if f.strip())
    recipe = MixRecipe(seed=args.seed, configs=sections, overrides=overrides, hold_out=hold,
                       shared=common, shared_overrides=shared)
    return recipe.with_weights(weights) if weights else recipe


def _with_auto_worlds(plan: list[MixPart], recipe: MixRecipe, device: str) -> list[MixPart]:
    """The plan with each batch generator's worlds per batch chosen for ``device``
    (:func:`generators.episodes.with_auto_worlds`), where the recipe does not give them
    (a ``[cloth]`` section's ``worlds``, or ``--set cloth.worlds=K``)."""
    from generators.episodes import with_auto_worlds

    out = []
    for p in plan:
        given = ("worlds" in (recipe.configs.get(p.generator) or {})
                 or "worlds" in recipe.shared
                 or any(o.split("=", 1)[0].strip() == "worlds"
                        for o in [*recipe.overrides.get(p.generator, []),
                                  *recipe.shared_overrides]))
        config = with_auto_worlds(get_generator(p.generator), p.config, device, given=given)
        out.append(p if config is p.config else dataclasses.replace(p, config=config))
    return out


def run_command(args: argparse.Namespace) -> int:
    """``pz generate mix``."""
    if args.num_episodes is not None:
        raise UsageError("the mix counts frames: use --frames instead of --num-episodes")
    try:
        frames = parse_frames(args.frames)
        recipe = recipe_from_args(args)
        plan = plan_mix(frames, recipe)
    except ValueError as exc:  # a ConfigError, or frames the plan refuses
        raise UsageError(str(exc)) from exc
    if args.show_config:
        print_result(json.dumps({p.name: to_dict(p.config) for p in plan}, indent=2))
        return 0
    costs = load_costs(args.costs)
    device = args.device
    if device == "auto":  # which device the plan is priced for (says which on stderr)
        from pz_dataset.device import resolve_device

        device = resolve_device(device)
    text = format_plan(plan, costs, requested=frames, costs_path=args.costs, device=device)
    if args.dry_run:  # the plan is the result
        print_result(text)
        return 0
    opts = check_run_options(args, out_hint=" (or --dry-run)")
    plan = _with_auto_worlds(plan, recipe, opts.device)
    if not getattr(args, "quiet", False):  # the plan, before the run: on stderr
        print(text, file=sys.stderr, flush=True)
    # a resume with other configs: ConfigMismatchError (a UsageError), before any part
    reports = run_mix(plan, args.out, workers=opts.workers, ray=args.ray, device=opts.device,
                      progress=not args.no_progress,
                      episodes_per_shard=args.episodes_per_shard)
    totals = {k: sum(getattr(r, k) for r in reports.values())
              for k in ("written", "skipped", "failed")}
    print_result(json.dumps({"out": args.out, **totals,
                             "parts": {name: r.as_dict() for name, r in reports.items()}}))
    return 1 if totals["failed"] else 0
