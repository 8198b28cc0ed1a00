"""A mix's recipe and plan: parts and weights -> episode counts, seeds and configs.

See :mod:`generators.mix` for the whole story; the cost tables are in
:mod:`generators.mix.costs`, the command in :mod:`generators.mix.command`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from fractions import Fraction
from typing import Any

from generators.episodes import on_device
from generators.mix.shared import check_shared, dotted_keys, merge_sections
from generators.registry import get_generator
from generators.runner import (
    GenerationReport,
    check_same_run,
    derive_seed,
    generate_dataset,
    run_prefix,
)
from pz_dataset.config import ConfigError, did_you_mean, load_config, load_config_data
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.loader import PAPER_MIX_WEIGHTS
from pz_dataset.schema import Category

log = logging.getLogger("generators.mix")  # the name its messages have always carried

__all__ = ["HELD_OUT_SPLITS", "MIX_GENERATORS", "MIX_SPLIT_FRACTIONS", "PAPER_PARTS", "MixPart",
           "MixRecipe", "RecipePart", "family_field", "parse_frames", "plan_mix", "run_mix"]

#: Split fractions of a held-out family's episodes: every one of them is a test episode.
HELD_OUT_SPLITS = {"test": 1.0}
#: The mix's split fractions (unless a part's config gives ``split_fractions``): a test
#: split of the paper's size (it evaluates on about 32k held-out scenes of 290k, 11 %)
#: and a validation split of 2 % beside it, so 13 % of the scenes are not trained on
MIX_SPLIT_FRACTIONS = {"train": 0.87, "val": 0.02, "test": 0.11}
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


#: The generator that makes each category's episodes in a mix.
MIX_GENERATORS: dict[str, str] = {"deformable": "cloth", "articulated": "articulated",
                                  "rigid": "rigid"}


def _paper_parts() -> tuple[RecipePart, ...]:
    """The parts of :data:`pz_dataset.loader.PAPER_MIX_WEIGHTS`, whose keys are a
    category (a part of the category's generator) or a deformable subtype (a part of
    the cloth generator restricted to it)."""
    categories = {c.value for c in Category}
    return tuple(RecipePart(MIX_GENERATORS[key], None, w) if key in categories
                 else RecipePart(MIX_GENERATORS[Category.DEFORMABLE.value], key, w)
                 for key, w in PAPER_MIX_WEIGHTS.items())


#: The paper's recorded training weights (appendix, "Dataset Mixing"), as recipe parts.
PAPER_PARTS: tuple[RecipePart, ...] = _paper_parts()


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
    #: config values for every generator (a ``--config`` file's keys outside the
    #: generators' sections), below each generator's own (:mod:`generators.mix.shared`)
    shared: dict[str, Any] = field(default_factory=dict)
    #: ``key=value`` overrides for every generator (``--set observer.camera.height=64``),
    #: over ``shared`` and below each generator's own
    shared_overrides: list[str] = field(default_factory=list)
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
                                  f"({', '.join(sorted(known))}){did_you_mean(gen, known)}")

    def with_weights(self, weights: dict[str, float]) -> MixRecipe:
        """The recipe with some weights replaced; a key is a part name (``cloth/shorts``)
        or a generator name (every part of it)."""
        parts = list(self.parts)
        for key, w in weights.items():
            hits = [i for i, p in enumerate(parts) if key in (p.name, p.generator)]
            if not hits:
                names = [p.name for p in parts]
                raise ValueError(f"no recipe part {key!r}{did_you_mean(key, names)}; parts: "
                                 f"{', '.join(names)}")
            for i in hits:
                parts[i] = dataclasses.replace(parts[i], weight=float(w))
        return dataclasses.replace(self, parts=tuple(parts))

    def config_for(self, part: RecipePart) -> Any:
        """The part's generator config: defaults with the mix's split fractions
        (:data:`MIX_SPLIT_FRACTIONS`) < ``shared`` < ``shared_overrides`` < ``configs``
        < ``overrides``, then the part's subtype (``subtypes`` or ``families``
        restricted to it).

        Raises:
            ConfigError: a bad key or value (naming the generator); a shared key that
                a generator of the recipe lacks (naming the key and the generator).
        """
        gen = get_generator(part.generator)
        cls = gen.config_cls
        self.check_shared()
        base: dict[str, Any] = {"split_fractions": dict(MIX_SPLIT_FRACTIONS)}
        shared = load_config_data(base=json.loads(json.dumps(self.shared)),
                                  overrides=self.shared_overrides)
        merge_sections(cls, base, shared)
        merge_sections(cls, base, json.loads(json.dumps(self.configs.get(part.generator, {}))))
        config = load_config(cls, base=base, overrides=self.overrides.get(part.generator),
                             where=part.generator)  # (errors name rigid.throw_probability)
        if part.subtype:
            name = family_field(config)
            if name is None:
                raise ConfigError(f"{part.generator} has no subtypes or families to pick "
                                  f"{part.subtype!r} from")
            config = dataclasses.replace(config, **{name: (part.subtype,)})
            _validate(config, part.name)
        return config

    def check_shared(self) -> None:
        """Refuse a shared key (``shared``, ``shared_overrides``) that a generator of the
        recipe's weighted parts lacks (:func:`generators.mix.shared.check_shared`)."""
        gens = {p.generator: get_generator(p.generator).config_cls
                for p in self.parts if p.weight > 0}
        for item in self.shared_overrides:
            if "=" not in item:
                raise ConfigError(f"--set {item!r}: expected KEY=VALUE or GENERATOR.KEY=VALUE")
            check_shared(item.split("=", 1)[0].strip(), gens, item=item)
        for cls in gens.values():
            for key in dotted_keys(cls, self.shared):
                check_shared(key, gens)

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
        fam_field = family_field(config)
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
        known = sorted({f for c in configs if family_field(c)
                        for f in getattr(c, family_field(c))})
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
            max_attempts: int = 20, device: str = "cpu") -> dict[str, GenerationReport]:
    """Make every part of ``plan`` into the dataset folder ``out``, one run per part.

    Rerunning the same plan resumes (each run skips the ids already listed); a
    part whose ids exist in ``out`` with another config is refused before any
    part is made (:class:`generators.runner.ConfigMismatchError`). The plan is
    recorded in ``info.json`` under ``mixes`` (by mix seed). With ``ray``, one
    Ray session serves every part. Every part runs on Warp's ``device``
    (:func:`generators.runner.generate_dataset`). Returns each part's report by part name.
    """
    with DatasetWriter(out, episodes_per_shard=episodes_per_shard) as writer:
        for p in plan:  # refuse a resume with other configs before making anything
            g = get_generator(p.generator)
            check_same_run(writer, g, on_device(g, p.config, device), p.seed)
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
                progress=progress, workers=workers, ray=ray, device=device)
    finally:
        if started:
            ray_mod.shutdown()
    return reports


def family_field(config: Any) -> str | None:
    """The config field a generator draws its asset families from (cloth: ``subtypes``;
    articulated and rigid: ``families``), or None."""
    names = {f.name for f in dataclasses.fields(config)}
    return next((n for n in ("subtypes", "families") if n in names), None)


def _validate(config: Any, where: str) -> None:
    try:
        config.validate()
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
