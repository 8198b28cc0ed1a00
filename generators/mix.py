"""The paper's dataset mix: ``pz generate mix --frames 2.9M --out DIR``.

The paper's recorded training weights are 0.33 each for shorts, t-shirts and
towels, 1.0 for articulated objects and 0.33 for rigid objects: about 42.67 %
deformable, 43.10 % articulated and 14.22 % rigid. Here the weights are shares
of *frames* (equal to shares of episodes while every generator stores the same
number of frames, 10 by default).

A :class:`MixRecipe` is plain data: the weighted parts (generator, subtype),
the mix seed, per-generator config values and the asset families held out for
zero-shot evaluation. :func:`plan_mix` turns a frame budget into episode counts
per part (largest remainder, deterministic); :func:`run_mix` makes every part
with :func:`generators.runner.generate_dataset` into one dataset folder;
:func:`estimate` prices a plan from the measured costs in
``generators/mix_costs.json`` (written by ``python -m benchmarks.perf.scaling``).

Each part is a run of its own with a run seed derived from the mix seed and
the part's name, so its episode ids (``<generator>-s<run seed>-<index>``) differ
from every other part's, the three cloth subtypes included. Splits stay a
hash of each episode's seed; a held-out family's episodes all go to ``test``
(its part's config has ``split_fractions = {"test": 1.0}``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import tomllib
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from fractions import Fraction
from pathlib import Path
from typing import Any

from generators.registry import get_generator
from generators.runner import GenerationReport, derive_seed, generate_dataset, run_prefix
from pz_dataset.config import ConfigError, load_config, to_dict

log = logging.getLogger(__name__)

__all__ = ["COSTS_FILE", "PAPER_PARTS", "MixPart", "MixRecipe", "RecipePart", "add_mix_parser",
           "estimate", "format_plan", "load_costs", "parse_frames", "plan_mix", "run_mix"]

#: Measured costs per part, written by ``python -m benchmarks.perf.scaling``.
COSTS_FILE = Path(__file__).with_name("mix_costs.json")
#: Split fractions of a held-out family's episodes: every one of them is a test episode.
HELD_OUT_SPLITS = {"test": 1.0}
#: Machines the plan's wall time is given for: (label, cores).
CLUSTERS = (("2 local cores", 2), ("one 64-core node", 64), ("16 nodes x 64 cores", 16 * 64))
_SUFFIXES = {"k": 10**3, "m": 10**6, "g": 10**9, "b": 10**9}
_RUN_SEEDS = 1_000_000_000  # run seeds have at most 9 digits, for readable episode ids


@dataclass(frozen=True)
class RecipePart:
    """One weighted part of a mix: a generator, optionally restricted to one subtype."""

    generator: str
    #: the generator's subtype (cloth: towel, tshirt, shorts) or family; None = all
    subtype: str | None = None
    #: share of the mix's frames, relative to the other parts' weights
    weight: float = 1.0

    @property
    def name(self) -> str:
        """``generator`` or ``generator/subtype``."""
        return f"{self.generator}/{self.subtype}" if self.subtype else self.generator


#: The paper's recorded training weights (appendix, "Dataset Mixing").
PAPER_PARTS: tuple[RecipePart, ...] = (
    RecipePart("cloth", "shorts", 0.33),
    RecipePart("cloth", "tshirt", 0.33),
    RecipePart("cloth", "towel", 0.33),
    RecipePart("articulated", None, 1.0),
    RecipePart("rigid", None, 0.33),
)


@dataclass
class MixRecipe:
    """What a mix is made of; everything else (counts, seeds, configs) follows from it."""

    #: the weighted parts
    parts: tuple[RecipePart, ...] = PAPER_PARTS
    #: mix seed; each part's run seed derives from it and the part's name
    seed: int = 0
    #: generator -> config values (a ``--config`` file's section), before ``overrides``
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: generator -> ``key=value`` overrides (``--set generator.key=value``)
    overrides: dict[str, list[str]] = field(default_factory=dict)
    #: asset families (articulated or rigid families, cloth subtypes) held out: test only
    hold_out: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"the mix seed must be >= 0, got {self.seed}")
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"recipe parts must be distinct, got {names}")
        if any(p.weight < 0 for p in self.parts):
            raise ValueError("recipe weights must be >= 0")
        known = {p.generator for p in self.parts}
        for gen in (*self.configs, *self.overrides):
            if gen not in known:
                raise ConfigError(f"config for {gen!r}, which is no part of the recipe "
                                  f"({', '.join(sorted(known))})")

    def with_weights(self, weights: dict[str, float]) -> MixRecipe:
        """The recipe with some weights replaced; a key is a part name (``cloth/shorts``)
        or a generator name (every part of it)."""
        parts = list(self.parts)
        for key, w in weights.items():
            hits = [i for i, p in enumerate(parts) if key in (p.name, p.generator)]
            if not hits:
                raise ValueError(f"no recipe part {key!r}; parts: "
                                 f"{', '.join(p.name for p in parts)}")
            for i in hits:
                parts[i] = dataclasses.replace(parts[i], weight=float(w))
        return dataclasses.replace(self, parts=tuple(parts))

    def config_for(self, part: RecipePart) -> Any:
        """The part's generator config: defaults < ``configs`` < ``overrides``, then the
        part's subtype (``subtypes`` or ``families`` restricted to it)."""
        gen = get_generator(part.generator)
        config = load_config(gen.config_cls, base=json.loads(json.dumps(
            self.configs.get(part.generator, {}))), overrides=self.overrides.get(part.generator))
        if part.subtype:
            name = _family_field(config)
            if name is None:
                raise ConfigError(f"{part.generator} has no subtypes or families to pick "
                                  f"{part.subtype!r} from")
            config = dataclasses.replace(config, **{name: (part.subtype,)})
            _validate(config, part.name)
        return config

    def run_seed(self, name: str) -> int:
        """Run seed of the part called ``name``: a hash of the mix seed and the name."""
        return derive_seed(self.seed, 0, generator=f"mix:{name}") % _RUN_SEEDS


@dataclass
class MixPart:
    """One run of a planned mix."""

    #: ``generator``, ``generator/subtype``, with `` [held out]`` for a hold-out run
    name: str
    generator: str
    subtype: str | None
    category: str
    num_episodes: int
    #: stored frames: ``num_episodes * frames_per_episode``
    frames: int
    #: share of the plan's frames, and the recipe's share for it
    share: float
    target_share: float
    frames_per_episode: int
    #: run seed (episode ids ``<generator>-s<seed>-<index:06d>``)
    seed: int
    config: Any
    #: families of this run that are held out (all its episodes are test episodes)
    held_out: tuple[str, ...] = ()
    #: the recipe's seed
    mix_seed: int = 0

    @property
    def id_prefix(self) -> str:
        return run_prefix(self.generator, self.seed)


def parse_frames(text: str | int) -> int:
    """A frame count: ``2.9M``, ``100k``, ``5000``, ``1.2e6``, ``2_900_000``.

    Raises:
        ValueError: not a positive whole number of frames.
    """
    s = str(text).strip().replace("_", "")
    scale = 1
    if s and s[-1].lower() in _SUFFIXES:
        scale, s = _SUFFIXES[s[-1].lower()], s[:-1]
    try:
        value = Decimal(s) * scale
    except InvalidOperation:
        raise ValueError(f"frames {text!r}: expected a number such as 2.9M, 100k, 5000 or "
                         "1.2e6") from None
    if not value.is_finite() or value <= 0:
        raise ValueError(f"frames {text!r}: must be positive")
    if value != value.to_integral_value():
        raise ValueError(f"frames {text!r} is {value} frames, not a whole number")
    return int(value)


def plan_mix(frames: int, recipe: MixRecipe | None = None) -> list[MixPart]:
    """Episode counts per part for at most ``frames`` stored frames.

    The recipe's weights are shares of frames. Part ``p`` with weight ``w_p`` and
    ``T_p`` frames per episode has the quota ``frames * w_p / (sum w * T_p)``
    episodes; each part gets the whole part of its quota, then the parts with
    the largest remainders (ties: recipe order) one more episode each while the
    frame budget allows (largest remainder; exact rational arithmetic, so the
    counts are the same on every machine). A held-out family's share of a part
    (its fraction of the part's families, which are drawn uniformly) becomes a
    run of its own whose episodes are all test episodes.

    Raises:
        ValueError: no part has a weight, ``frames`` gives no episode at all, or a
            held-out family belongs to no part.
    """
    recipe = recipe or MixRecipe()
    if frames <= 0:
        raise ValueError(f"frames must be positive, got {frames}")
    active = [p for p in recipe.parts if p.weight > 0]
    if not active:
        raise ValueError("every part of the recipe has weight 0")
    configs = [recipe.config_for(p) for p in active]
    per_ep = [int(c.num_frames) for c in configs]
    weights = [Fraction(str(p.weight)) for p in active]
    total_w = sum(weights)
    quotas = [Fraction(frames) * w / (total_w * t) for w, t in zip(weights, per_ep, strict=True)]
    counts = [math.floor(q) for q in quotas]
    budget = frames - sum(n * t for n, t in zip(counts, per_ep, strict=True))
    for i in sorted(range(len(active)), key=lambda i: (-(quotas[i] - counts[i]), i)):
        if quotas[i] > counts[i] and per_ep[i] <= budget:
            counts[i] += 1
            budget -= per_ep[i]
    if sum(counts) == 0:
        raise ValueError(f"{frames} frames give no episode: the shortest part stores "
                         f"{min(per_ep)} frames per episode")
    planned = sum(n * t for n, t in zip(counts, per_ep, strict=True))
    held_all = set(recipe.hold_out)
    matched: set[str] = set()
    parts: list[MixPart] = []
    for p, config, n, t, w in zip(active, configs, counts, per_ep, weights, strict=True):
        category = get_generator(p.generator).category
        fam_field = _family_field(config)
        families = tuple(getattr(config, fam_field)) if fam_field else ()
        held = tuple(f for f in families if f in held_all)
        matched.update(held)
        kept = tuple(f for f in families if f not in held_all)
        if not held:
            n_held = 0
        elif not kept:
            n_held = n
        else:  # the held-out families' share of the part, rounded half up
            n_held = math.floor(Fraction(n * len(held), len(families)) + Fraction(1, 2))
        nf = len(families) or 1
        runs = []
        if kept or not held:
            cfg = dataclasses.replace(config, **{fam_field: kept}) if held else config
            runs.append((p.name, cfg, n - n_held, w * (len(kept) if held else nf) / nf, ()))
        if held:
            cfg = dataclasses.replace(config, **{fam_field: held},
                                      split_fractions=dict(HELD_OUT_SPLITS))
            runs.append((f"{p.name} [held out]", cfg, n_held, w * len(held) / nf, held))
        for name, cfg, k, wk, h in runs:
            parts.append(MixPart(name=name, generator=p.generator, subtype=p.subtype,
                                 category=category, num_episodes=k, frames=k * t,
                                 share=k * t / planned, target_share=float(wk / total_w),
                                 frames_per_episode=t, seed=recipe.run_seed(name), config=cfg,
                                 held_out=h, mix_seed=recipe.seed))
    unknown = sorted(held_all - matched)
    if unknown:
        known = sorted({f for c in configs if _family_field(c)
                        for f in getattr(c, _family_field(c))})
        raise ValueError(f"--hold-out {', '.join(unknown)}: no part of the mix draws "
                         f"{'this family' if len(unknown) == 1 else 'these families'}; "
                         f"known: {', '.join(known)}")
    prefixes = [q.id_prefix for q in parts]
    if len(set(prefixes)) != len(prefixes):  # two 9-digit hashes met: another mix seed helps
        raise ValueError(f"mix seed {recipe.seed} gives two parts the same run seed; "
                         "use another --seed")
    empty = [q.name for q in parts if q.num_episodes == 0]
    if empty:
        need = max(math.ceil(total_w * t / w) for w, t in zip(weights, per_ep, strict=True))
        log.warning("%d frames give no episode to %s; at least %d frames give every part "
                    "one episode", frames, ", ".join(empty), need)
    return parts


def run_mix(plan: list[MixPart], out: str, *, workers: int = 1, ray: str | bool | None = None,
            progress: bool = True, episodes_per_shard: int = 64,
            max_attempts: int = 20) -> dict[str, GenerationReport]:
    """Make every part of ``plan`` into the dataset folder ``out``, one run per part.

    Rerunning the same plan resumes (each run skips the ids already listed); a
    part whose ids exist in ``out`` with another config is refused before any
    part is made (:class:`generators.runner.ConfigMismatchError`). The plan is
    recorded in ``info.json`` under ``mixes`` (by mix seed). With ``ray``, one
    Ray session serves every part. Returns each part's report by part name.
    """
    from generators.runner import _check_same_run
    from pz_dataset.io.writer import DatasetWriter

    with DatasetWriter(out, episodes_per_shard=episodes_per_shard) as writer:
        for p in plan:  # refuse a resume with other configs before making anything
            _check_same_run(writer, get_generator(p.generator), p.config, p.seed)
        record = {"hold_out": sorted({f for p in plan for f in p.held_out}),
                  "frames": sum(p.frames for p in plan),
                  "parts": [{"name": p.name, "generator": p.generator, "subtype": p.subtype,
                             "run_seed": p.seed, "id_prefix": p.id_prefix,
                             "num_episodes": p.num_episodes, "frames": p.frames,
                             "held_out": list(p.held_out)} for p in plan]}
        seeds = {str(p.mix_seed) for p in plan}
        for s in seeds:
            writer.info.extra.setdefault("mixes", {})[s] = record
    started = False
    if ray:
        try:
            import ray as ray_mod
        except ImportError as exc:
            raise RuntimeError("--ray needs Ray: pip install 'pointzero-toolkit[ray]'") from exc
        if not ray_mod.is_initialized():
            ray_mod.init(address=None if ray is True else str(ray), log_to_driver=False,
                         include_dashboard=False)
            started = True
    reports: dict[str, GenerationReport] = {}
    try:
        for p in plan:
            if p.num_episodes == 0:
                continue
            log.info("mix part %s: %d episodes, ids %s*", p.name, p.num_episodes, p.id_prefix)
            reports[p.name] = generate_dataset(
                get_generator(p.generator), p.config, out, num_episodes=p.num_episodes,
                seed=p.seed, episodes_per_shard=episodes_per_shard, max_attempts=max_attempts,
                progress=progress, workers=workers, ray=ray)
    finally:
        if started:
            ray_mod.shutdown()
    return reports


# -- costs -------------------------------------------------------------------------


def load_costs(path: str | Path | None = None) -> dict[str, Any] | None:
    """The measured costs (``mix_costs.json``), or None when there is no such file."""
    path = Path(path) if path else COSTS_FILE
    if not path.exists():
        return None
    return json.loads(path.read_text())


def _cost(costs: dict[str, Any] | None, part: MixPart, key: str) -> float | None:
    """A measured figure of a part: its ``generator/subtype`` entry, else its generator's."""
    table = (costs or {}).get("costs", {})
    for name in (f"{part.generator}/{part.subtype}" if part.subtype else None, part.generator):
        if name and table.get(name, {}).get(key) is not None:
            return float(table[name][key])
    return None


def estimate(plan: list[MixPart], costs: dict[str, Any] | None) -> dict[str, Any]:
    """Core-hours, bytes and wall time of ``plan`` from measured ``costs``.

    Per part: ``s_per_episode`` (one process on one core, warm), ``core_hours``,
    ``bytes``. Totals: ``core_hours``, ``bytes`` (None where a part has no
    measurement) and ``wall_hours``: per machine of :data:`CLUSTERS`, ``ideal``
    (core-hours / cores) and ``measured_efficiency`` (each part's core-hours
    divided by its measured 2-worker scaling efficiency, after worker start-up
    where measured, then by the cores).
    """
    rows, core_s, derated_s, total_bytes = [], 0.0, 0.0, 0.0
    complete = True
    for p in plan:
        s = _cost(costs, p, "s_per_episode")
        b = _cost(costs, p, "bytes_per_episode")
        eff = (_cost(costs, p, "efficiency_2_steady") or _cost(costs, p, "efficiency_2")
               or 1.0)
        rows.append({"part": p.name, "s_per_episode": s,
                     "core_hours": None if s is None else p.num_episodes * s / 3600,
                     "bytes": None if b is None else p.num_episodes * b})
        if s is None or b is None:
            complete = complete and p.num_episodes == 0
            continue
        core_s += p.num_episodes * s
        derated_s += p.num_episodes * s / min(1.0, eff)
        total_bytes += p.num_episodes * b
    wall = {label: {"cores": n, "ideal": core_s / n / 3600,
                    "measured_efficiency": derated_s / n / 3600} for label, n in CLUSTERS}
    return {"parts": rows, "core_hours": core_s / 3600 if complete else None,
            "bytes": total_bytes if complete else None, "wall_hours": wall if complete else None}


def format_plan(plan: list[MixPart], costs: dict[str, Any] | None, *,
                requested: int | None = None, costs_path: str | Path | None = None) -> str:
    """The dry run's text: a table per part, totals, category shares, wall times, sources."""
    est = estimate(plan, costs)
    header = ["part", "ids", "episodes", "frames", "share", "target", "s/ep/core", "core-h",
              "bytes"]
    rows = []
    for p, e in zip(plan, est["parts"], strict=True):
        rows.append([p.name, f"{p.id_prefix}*", f"{p.num_episodes:,}", f"{p.frames:,}",
                     f"{100 * p.share:.2f}%", f"{100 * p.target_share:.2f}%",
                     _num(e["s_per_episode"], "{:.2f}"), _core_hours(e["core_hours"]),
                     _bytes(e["bytes"])])
    episodes, frames = sum(p.num_episodes for p in plan), sum(p.frames for p in plan)
    rows.append(["total", "", f"{episodes:,}", f"{frames:,}", "100.00%", "100.00%", "",
                 _core_hours(est["core_hours"]), _bytes(est["bytes"])])
    seed = plan[0].mix_seed if plan else 0
    lines = [f"mix plan: {frames:,} frames in {episodes:,} episodes"
             + (f" (requested {requested:,})" if requested is not None else "")
             + f", mix seed {seed}", "", _text_table(header, rows), ""]
    cats: dict[str, list[float]] = {}
    for p in plan:
        c = cats.setdefault(p.category, [0.0, 0.0])
        c[0] += p.share
        c[1] += p.target_share
    lines.append("by category: " + ", ".join(f"{c} {100 * s:.2f}% (target {100 * t:.2f}%)"
                                             for c, (s, t) in cats.items()))
    held = sorted({f for p in plan for f in p.held_out})
    if held:
        lines.append(f"held out (every episode in test): {', '.join(held)}")
    if est["wall_hours"]:
        lines.append("wall time (ideal / at the measured 2-worker scaling efficiency):")
        width = max(len(label) for label in est["wall_hours"])
        for label, w in est["wall_hours"].items():
            lines.append(f"  {label.ljust(width)}  {_hours(w['ideal']).rjust(9)} / "
                         f"{_hours(w['measured_efficiency']).rjust(9)}")
    where = Path(costs_path) if costs_path else COSTS_FILE
    if where.is_absolute() and where.is_relative_to(Path.cwd()):
        where = where.relative_to(Path.cwd())
    if costs:
        lines.append(f"costs: {where}, measured {costs.get('date', '?')} by "
                     f"`{costs.get('script', '?')}` on {costs.get('machine', '?')}:")
        lines.append("  seconds per episode in one warm process on one core (rejected "
                     "attempts included) and bytes per episode on disk, at each generator's "
                     "default config")
        overridden = sorted({p.generator for p in plan if _is_overridden(p)})
        if overridden:
            lines.append("note: the costs are measured at default configs; "
                         f"{', '.join(overridden)} {'runs' if len(overridden) == 1 else 'run'} "
                         "with config changes")
    else:
        lines.append(f"costs: no measurements ({where} is missing); run "
                     "`python -m benchmarks.perf.scaling` to measure them")
    return "\n".join(lines)


def _is_overridden(part: MixPart) -> bool:
    """Whether the part's config differs from its generator's defaults in more than the
    subtype, families and splits that the mix sets itself."""
    default = to_dict(get_generator(part.generator).config_cls())
    mine = to_dict(part.config)
    skip = {"subtypes", "families", "split_fractions"}
    return any(mine[k] != v for k, v in default.items() if k not in skip)


def _num(x: float | None, fmt: str) -> str:
    return "-" if x is None else fmt.format(x)


def _core_hours(h: float | None) -> str:
    return "-" if h is None else f"{h:,.1f}" if h >= 1 else f"{h:.3f}"


def _bytes(x: float | None) -> str:
    if x is None:
        return "-"
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if x >= scale:
            return f"{x / scale:.1f} {unit}"
    return f"{x:.0f} B"


def _hours(h: float) -> str:
    return f"{h * 60:.0f} min" if h < 1 else f"{h:,.1f} h"


def _text_table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    fmt = [(str.ljust if i < 2 else str.rjust) for i in range(len(header))]
    out = ["  ".join(f(c, w) for f, c, w in zip(fmt, r, widths, strict=True)).rstrip()
           for r in [header, *rows]]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)


def _family_field(config: Any) -> str | None:
    """The config field a generator draws its asset families from (cloth: ``subtypes``;
    articulated and rigid: ``families``), or None."""
    names = {f.name for f in dataclasses.fields(config)}
    return next((n for n in ("subtypes", "families") if n in names), None)


def _validate(config: Any, where: str) -> None:
    try:
        config.validate()
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


# -- the command ---------------------------------------------------------------------


def add_mix_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds ``pz generate mix`` to ``pz generate``'s subcommands."""
    from generators.cli import add_generator_options

    parts = ", ".join(f"{p.name} {p.weight:g}" for p in PAPER_PARTS)
    p = subparsers.add_parser(
        "mix", help="The paper's mix of deformable, articulated and rigid episodes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Make the paper's category mix into one dataset folder: weights "
        f"(shares of frames) {parts}; about 42.67% deformable, 43.10% articulated, "
        "14.22% rigid.",
        epilog="examples:\n"
        "  pz generate mix --frames 2.9M --dry-run\n"
        "  pz generate mix --frames 100k --out DIR --hold-out cabinet,shorts\n"
        "  pz generate mix --frames 5000 --out DIR --set cloth.garment.target_vertices=300\n"
        "  pz generate mix --frames 2.9M --out s3://bucket/pz --ray auto\n"
        "--set and --config address a generator: --set GENERATOR.KEY=VALUE; a --config "
        "file has one section per generator and an optional [weights] section.")
    add_generator_options(p)
    mix_help = {  # the shared options, as the mix reads them
        "num_episodes": argparse.SUPPRESS,  # the mix counts frames, not episodes
        "seed": "mix seed (>= 0); each part's run seed derives from it and the part's name",
        "config": "JSON or TOML file: one section per generator (cloth, articulated, rigid) "
        "and an optional weights section",
        "set": "override one config value of one generator: GENERATOR.KEY=VALUE (JSON "
        "value; repeatable)",
    }
    for action in p._actions:
        if action.dest in mix_help:
            action.help = mix_help[action.dest]
        if action.dest == "num_episodes":
            action.default = None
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
                   help=f"measured costs for the dry run (default {COSTS_FILE.name})")
    p.set_defaults(func=run_command)
    return p


def recipe_from_args(args: argparse.Namespace) -> MixRecipe:
    """The recipe a command line asks for."""
    sections: dict[str, Any] = _read_sections(args.config) if args.config else {}
    weights = dict(sections.pop("weights", {}) or {})
    for item in args.weight:
        key, sep, value = item.partition("=")
        try:
            weights[key.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--weight {item!r}: expected PART=NUMBER") from None
        if not sep:
            raise ConfigError(f"--weight {item!r}: expected PART=NUMBER")
    overrides: dict[str, list[str]] = {}
    known = sorted({p.generator for p in PAPER_PARTS})
    for item in args.set:
        gen, dot, rest = item.partition(".")
        if not dot or "=" not in rest or "=" in gen or gen not in known:
            raise ConfigError(f"--set {item!r}: the mix needs GENERATOR.KEY=VALUE with a "
                              f"generator of the mix ({', '.join(known)}), e.g. "
                              "cloth.garment.target_vertices=300")
        overrides.setdefault(gen, []).append(rest)
    hold = tuple(f.strip() for item in args.hold_out for f in item.split(",") if f.strip())
    recipe = MixRecipe(seed=args.seed, configs=sections, overrides=overrides, hold_out=hold)
    return recipe.with_weights(weights) if weights else recipe


def _read_sections(path: str) -> dict[str, Any]:
    p = Path(path)
    try:
        text = p.read_text()
        data = tomllib.loads(text) if p.suffix == ".toml" else json.loads(text)
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc}") from exc
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"config file {p} is not valid {p.suffix[1:] or 'JSON'}: {exc}") \
            from exc
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise ConfigError(f"config file {p}: expected one section per generator "
                          "(and an optional weights section)")
    return data


def run_command(args: argparse.Namespace) -> int:
    """``pz generate mix``."""
    if args.num_episodes is not None:
        log.error("the mix counts frames: use --frames instead of --num-episodes")
        return 2
    try:
        frames = parse_frames(args.frames)
        recipe = recipe_from_args(args)
        plan = plan_mix(frames, recipe)
    except (ConfigError, ValueError) as exc:
        log.error("%s", exc)
        return 2
    if args.show_config:
        print(json.dumps({p.name: to_dict(p.config) for p in plan}, indent=2))
        return 0
    costs = load_costs(args.costs)
    text = format_plan(plan, costs, requested=frames, costs_path=args.costs)
    if args.dry_run:
        print(text)
        return 0
    from generators.cli import check_run_options  # lazily: generators.cli imports this module

    workers = check_run_options(args, out_hint=" (or --dry-run)")
    if workers is None:
        return 2
    print(text, flush=True)
    reports = run_mix(plan, args.out, workers=workers, ray=args.ray,
                      progress=not args.no_progress, episodes_per_shard=args.episodes_per_shard)
    totals = {k: sum(getattr(r, k) for r in reports.values())
              for k in ("written", "skipped", "failed")}
    print(json.dumps({"out": args.out, **totals,
                      "parts": {name: r.as_dict() for name, r in reports.items()}}))
    return 1 if totals["failed"] else 0
