"""The paper's mix: frame parsing, the plan's rounding, hold-outs, dry run and a tiny run."""

from __future__ import annotations

import dataclasses
import json
import logging
from fractions import Fraction

import numpy as np
import pytest

from generators.mix import (
    HELD_OUT_SPLITS,
    MIX_SPLIT_FRACTIONS,
    MixRecipe,
    RecipePart,
    estimate,
    format_plan,
    parse_frames,
    plan_mix,
    run_mix,
)
from pz_dataset.cli import main as pz
from pz_dataset.config import ConfigError, to_dict
from pz_dataset.observe.splits import split_for_seed

#: Tiny articulated and rigid scenes (real simulation and rendering, small images).
TINY = [f"--set={g}.{kv}" for g in ("articulated", "rigid") for kv in (
    "observer.camera.height=40", "observer.camera.width=48", "observer.gates.min_points=30",
    "num_frames=5")] + ["--set=articulated.min_moving_points=10",
                        "--set=articulated.min_moving_flow_px=1",
                        '--set=articulated.families=["laptop", "chest"]']


@pytest.mark.parametrize("text, frames", [("2.9M", 2_900_000), ("100k", 100_000),
                                          ("5000", 5000), ("1.2e6", 1_200_000),
                                          ("2_900_000", 2_900_000), (" 3K ", 3000), (70, 70)])
def test_parse_frames(text, frames):
    assert parse_frames(text) == frames


@pytest.mark.parametrize("text, message", [("0", "positive"), ("-5k", "positive"),
                                           ("lots", "expected a number"), ("inf", "positive"),
                                           ("1.2345k", "not a whole number"), ("", "number")])
def test_parse_frames_rejects(text, message):
    with pytest.raises(ValueError, match=message):
        parse_frames(text)


def _by_category(plan):
    out: dict[str, float] = {}
    for p in plan:
        out[p.category] = out.get(p.category, 0.0) + p.share
    return out


def test_paper_plan_has_the_paper_proportions():
    plan = plan_mix(parse_frames("2.9M"))
    counts = {p.name: p.num_episodes for p in plan}
    assert counts == {"cloth/shorts": 41_250, "cloth/tshirt": 41_250, "cloth/towel": 41_250,
                      "articulated": 125_000, "rigid": 41_250}
    assert sum(p.frames for p in plan) == 2_900_000
    cats = _by_category(plan)
    assert cats["deformable"] == pytest.approx(0.4267, abs=5e-5)
    assert cats["articulated"] == pytest.approx(0.4310, abs=5e-5)
    assert cats["rigid"] == pytest.approx(0.1422, abs=5e-5)
    assert {p.subtype for p in plan if p.generator == "cloth"} == {"shorts", "tshirt", "towel"}
    for p in plan:
        assert p.config.num_frames == p.frames_per_episode == 10
        if p.generator == "cloth":
            assert tuple(p.config.subtypes) == (p.subtype,)


@pytest.mark.parametrize("frames", [71, 100, 999, 12_345, 100_001, 2_899_999])
def test_plan_rounds_by_largest_remainder(frames):
    plan = plan_mix(frames)
    assert plan == plan_mix(frames)  # deterministic
    assert sum(p.frames for p in plan) <= frames
    assert sum(p.num_episodes for p in plan) == frames // 10  # as many episodes as fit
    weights = {"cloth/shorts": Fraction(33), "cloth/tshirt": Fraction(33),
               "cloth/towel": Fraction(33), "articulated": Fraction(100), "rigid": Fraction(33)}
    total = frames // 10
    for p in plan:
        quota = total * weights[p.name] / sum(weights.values())
        assert abs(p.num_episodes - quota) < 1
    cloth = [p.num_episodes for p in plan if p.generator == "cloth"]
    assert max(cloth) - min(cloth) <= 1


def test_plan_with_other_frames_per_episode_stays_within_the_budget():
    recipe = MixRecipe(overrides={"cloth": ["num_frames=24"], "rigid": ["num_frames=7"]})
    plan = plan_mix(100_000, recipe)
    assert sum(p.frames for p in plan) <= 100_000
    assert 100_000 - sum(p.frames for p in plan) < 24  # no part could take one more episode
    cats = _by_category(plan)
    assert cats["deformable"] == pytest.approx(0.4267, abs=2e-3)
    assert cats["rigid"] == pytest.approx(0.1422, abs=2e-3)
    assert {p.frames_per_episode for p in plan if p.generator == "cloth"} == {24}


def test_small_requests_say_what_is_missing(caplog):
    with pytest.raises(ValueError, match="give no episode"):
        plan_mix(9)
    with caplog.at_level(logging.WARNING, logger="generators.mix"):
        plan = plan_mix(50)
    assert sum(p.num_episodes for p in plan) == 5
    assert "no episode to rigid" in caplog.text and "at least 71 frames" in caplog.text
    assert all(p.num_episodes >= 1 for p in plan_mix(71))


def test_run_seeds_give_every_part_its_own_ids():
    a, b = plan_mix(1000), plan_mix(1000, MixRecipe(seed=1))
    prefixes = [p.id_prefix for p in a]
    assert len(set(prefixes)) == len(a)
    assert [p.id_prefix for p in plan_mix(1000)] == prefixes
    assert not set(prefixes) & {p.id_prefix for p in b}
    assert all(p.id_prefix.startswith(f"{p.generator}-s") for p in a)


def test_hold_out_families_become_test_only_runs():
    plan = plan_mix(2_900_000, MixRecipe(hold_out=("cabinet", "shorts", "box")))
    by = {p.name: p for p in plan}
    assert by["cloth/shorts [held out]"].num_episodes == 41_250
    assert "cloth/shorts" not in by
    art, art_held = by["articulated"], by["articulated [held out]"]
    assert art.num_episodes + art_held.num_episodes == 125_000
    from generators.articulated.families import FAMILIES

    assert art_held.num_episodes == round(125_000 / len(FAMILIES))
    assert "cabinet" not in art.config.families and art_held.config.families == ("cabinet",)
    assert by["rigid [held out]"].config.families == ("box",)
    for p in plan:
        held = bool(p.held_out)
        assert (p.config.split_fractions == HELD_OUT_SPLITS) == held
    assert _by_category(plan)["articulated"] == pytest.approx(0.4310, abs=5e-5)
    with pytest.raises(ValueError, match="no part of the mix draws this family.*known:"):
        plan_mix(1000, MixRecipe(hold_out=("spaceship",)))


def test_recipe_errors_are_clear():
    with pytest.raises(ConfigError, match="garment"):
        plan_mix(1000, MixRecipe(overrides={"cloth": ["garment.nope=1"]}))
    with pytest.raises(ConfigError, match="no part of the recipe"):
        MixRecipe(overrides={"test-scene": ["fps=5"]})
    with pytest.raises(ValueError, match="no recipe part"):
        MixRecipe().with_weights({"fluids": 1.0})
    with pytest.raises(ValueError, match="weight 0"):
        plan_mix(1000, MixRecipe().with_weights({"cloth": 0, "articulated": 0, "rigid": 0}))


def test_estimate_from_measured_costs():
    plan = plan_mix(10_000)
    costs = {"costs": {"cloth": {"s_per_episode": 20.0, "bytes_per_episode": 2e6,
                                 "efficiency_2": 0.5, "efficiency_2_steady": 0.8},
                       "cloth/towel": {"s_per_episode": None, "bytes_per_episode": 1e6},
                       "articulated": {"s_per_episode": 0.5, "bytes_per_episode": 1e6},
                       "rigid": {"s_per_episode": 1.0, "bytes_per_episode": 1e6}}}
    est = estimate(plan, costs)
    n = {p.name: p.num_episodes for p in plan}
    cloth = n["cloth/shorts"] + n["cloth/tshirt"] + n["cloth/towel"]
    core_s = cloth * 20 + n["articulated"] * 0.5 + n["rigid"]
    assert est["core_hours"] == pytest.approx(core_s / 3600)
    assert est["bytes"] == pytest.approx((n["cloth/shorts"] + n["cloth/tshirt"]) * 2e6
                                         + (n["cloth/towel"] + n["articulated"] + n["rigid"]) * 1e6)
    node = est["wall_hours"]["one 64-core node"]
    assert node["ideal"] == pytest.approx(core_s / 64 / 3600)
    assert node["measured_efficiency"] == pytest.approx(
        (cloth * 20 / 0.8 + n["articulated"] * 0.5 + n["rigid"]) / 64 / 3600)
    text = format_plan(plan, {**costs, "date": "2026-01-01", "machine": "m", "script": "s"})
    assert "16 nodes x 64 cores" in text and "measured 2026-01-01 by `s` on m" in text
    assert "no measurements" in format_plan(plan, None)


def test_gpu_estimate_from_costs_measured_on_a_gpu(tmp_path, capsys):
    from generators.mix.costs import estimate_gpu

    plan = plan_mix(10_000)
    n = {p.name: p.num_episodes for p in plan}
    cpu = {g: {"s_per_episode": 1.0, "bytes_per_episode": 1e6}
           for g in ("cloth", "articulated", "rigid")}
    gpu = {"date": "2026-12-24", "machine": "NVIDIA H100", "script": "g",
           "costs": {"cloth": {"s_per_episode": 0.5, "worlds": 128},
                     "articulated": {"s_per_episode": 0.1, "workers": 8},
                     "rigid": {"s_per_episode": 0.2}}}
    costs = {"costs": cpu, "devices": {"cuda": gpu}}
    est = estimate_gpu(plan, costs)
    cloth = n["cloth/shorts"] + n["cloth/tshirt"] + n["cloth/towel"]
    gpu_s = cloth * 0.5 + n["articulated"] * 0.1 + n["rigid"] * 0.2
    assert est["gpu_hours"] == pytest.approx(gpu_s / 3600)
    assert est["wall_hours"]["one 8-GPU node"] == pytest.approx(gpu_s / 8 / 3600)
    assert estimate_gpu(plan, {"costs": cpu}) is None
    no_rigid = {"costs": cpu, "devices": {"cuda": {**gpu, "costs": {"cloth": {
        "s_per_episode": 0.5}, "articulated": {"s_per_episode": 0.1}}}}}
    assert estimate_gpu(plan, no_rigid)["gpu_hours"] is None  # a part not measured
    text = format_plan(plan, costs, device="cuda:1")
    assert "GPU-h" in text and "one 8-GPU node" in text and "NVIDIA H100" in text
    # each part's setting: worlds per batch x worker processes sharing the GPU
    rows = {line.split()[0]: line.split() for line in text.splitlines() if line.strip()}
    assert rows["cloth/towel"][2:5] == ["128", "x", "1"]
    assert rows["articulated"][2:5] == ["1", "x", "8"]
    assert rows["rigid"][2:5] == ["1", "x", "1"]
    assert "GPU-h" not in format_plan(plan, costs)  # the CPU's plan as it was
    assert "no GPU generation costs" in format_plan(plan, {"costs": cpu}, device="cuda")
    path = tmp_path / "costs.json"
    path.write_text(json.dumps(costs))
    assert pz(["generate", "mix", "--frames", "10000", "--dry-run", "--device", "cuda",
               "--costs", str(path)]) == 0
    out = capsys.readouterr().out
    assert "4 nodes x 8 GPUs" in out and f"{gpu_s / 3600:.3f}" in out


def test_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    costs = tmp_path / "costs.json"
    costs.write_text(json.dumps({"date": "2026-01-01", "machine": "here", "script": "s",
                                 "costs": {g: {"s_per_episode": 1.0, "bytes_per_episode": 1e6}
                                           for g in ("cloth", "articulated", "rigid")}}))
    out = tmp_path / "never"
    assert pz(["generate", "mix", "--frames", "2.9M", "--dry-run", "--out", str(out),
               "--costs", str(costs)]) == 0
    text = capsys.readouterr().out
    assert not out.exists()
    for needle in ("cloth/shorts", "41,250", "125,000", "290,000", "2,900,000", "14.22%",
                   "43.10%", "deformable 42.67%", "core-h", "80.6", "290.0 GB",
                   "one 64-core node", "16 nodes x 64 cores", str(costs)):
        assert needle in text, needle


@pytest.mark.parametrize("args, message", [
    (["--num-episodes", "5"], "use --frames"),
    (["--set", "garment.target_vertices=300"], "cloth.garment.target_vertices=300"),
    (["--frames", "lots"], "expected a number"),
    (["--hold-out", "spaceship"], "spaceship"),
    (["--weight", "cloth"], "PART=NUMBER"),
    (["--seed", "-1"], "mix seed"),
    ([], "--out is required"),
])
def test_cli_errors_are_clear(args, message, caplog):
    with caplog.at_level(logging.ERROR):
        assert pz(["generate", "mix", "--frames", "1000", *args]) == 2
    assert message in caplog.text


def test_tiny_mix_run_resumes_and_holds_out(tmp_path, capsys):
    out = tmp_path / "mix"
    args = ["generate", "mix", "--frames", "60", "--out", str(out), "--weight", "cloth=0",
            "--hold-out", "laptop", "--workers", "1", "--no-progress", "--seed", "3", *TINY]
    assert pz(args) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    from pz_dataset.io.reader import open_dataset

    ds = open_dataset(out)
    plan = plan_mix(60, MixRecipe(seed=3, hold_out=("laptop",), overrides={
        g: [a.split(".", 1)[1] for a in TINY if a.startswith(f"--set={g}.")]
        for g in ("articulated", "rigid")}).with_weights({"cloth": 0}))
    assert first["written"] == len(ds.entries) == sum(p.num_episodes for p in plan) == 12
    for p in plan:
        mine = [e for e in ds.entries if e["episode_id"].startswith(p.id_prefix)]
        assert len(mine) == p.num_episodes
    held = [p for p in plan if p.held_out]
    assert held and held[0].num_episodes > 0
    for e in ds.entries:
        if e["subtype"] == "laptop":
            assert e["split"] == "test" and e["episode_id"].startswith(held[0].id_prefix)
        else:
            assert e["split"] == split_for_seed(e["seed"], MIX_SPLIT_FRACTIONS)
    record = ds.info.extra["mixes"]["3"]
    assert record["hold_out"] == ["laptop"] and record["frames"] == 60
    assert pz(args) == 0  # the same command again: nothing left to make
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["written"] == 0 and again["skipped"] == 12


def test_config_file_sections_and_show_config(tmp_path, capsys):
    cfg = tmp_path / "mix.toml"
    cfg.write_text('[cloth.garment]\ntarget_vertices = 300\n[weights]\nrigid = 1.0\n')
    assert pz(["generate", "mix", "--config", str(cfg), "--show-config",
               "--set", "articulated.fps=5"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["cloth/towel"]["garment"]["target_vertices"] == 300
    assert shown["cloth/towel"]["subtypes"] == ["towel"]
    assert shown["articulated"]["fps"] == 5.0
    costs = tmp_path / "costs.json"
    costs.write_text(json.dumps({"costs": {"cloth": {"s_per_episode": 1.0,
                                                     "bytes_per_episode": 1.0}}}))
    assert pz(["generate", "mix", "--config", str(cfg), "--frames", "2.9M", "--dry-run",
               "--costs", str(costs)]) == 0
    text = capsys.readouterr().out
    assert "rigid" in text and "cloth runs with config changes" in text
    bad = tmp_path / "bad.toml"
    bad.write_text("[fluids]\nviscosity = 1\n")
    assert pz(["generate", "mix", "--config", str(bad), "--dry-run"]) == 2


def test_a_resume_with_other_configs_is_refused_before_anything_is_made(tmp_path):
    from generators.runner import ConfigMismatchError
    from pz_dataset.io.reader import open_dataset

    overrides = {g: [a.split(".", 1)[1] for a in TINY if a.startswith(f"--set={g}.")]
                 for g in ("articulated", "rigid")}
    recipe = MixRecipe(overrides=overrides).with_weights({"cloth": 0, "rigid": 0})
    run_mix(plan_mix(20, recipe), str(tmp_path / "d"), progress=False)
    changed = MixRecipe(overrides={**overrides, "articulated": [
        *overrides["articulated"], "scale=[0.9, 1.1]"]}).with_weights({"cloth": 0})
    with pytest.raises(ConfigMismatchError):
        run_mix(plan_mix(40, changed), str(tmp_path / "d"), progress=False)
    assert len(open_dataset(tmp_path / "d").entries) == 4  # rigid was not made either


# --- the mix's splits: a test split of the paper's size -------------------------------------


def test_the_mix_holds_out_a_test_split_of_the_papers_size():
    """The paper evaluates on about 32k held-out scenes of 290k (11 %): the mix's test
    split is 11 %, its validation split 2 % beside it, unless a part gives its own."""
    assert MIX_SPLIT_FRACTIONS == {"train": 0.87, "val": 0.02, "test": 0.11}
    for p in plan_mix(parse_frames("2.9M")):
        assert p.config.split_fractions == MIX_SPLIT_FRACTIONS, p.name
    held = {p.name: p for p in plan_mix(1000, MixRecipe(hold_out=("box",)))}
    assert held["rigid [held out]"].config.split_fractions == HELD_OUT_SPLITS
    assert held["rigid"].config.split_fractions == MIX_SPLIT_FRACTIONS
    own = {p.name: p for p in plan_mix(1000, MixRecipe(
        overrides={"rigid": ['split_fractions={"train": 0.5, "test": 0.5}']},
        configs={"articulated": {"split_fractions": {"train": 1.0}}}))}
    assert own["rigid"].config.split_fractions == {"train": 0.5, "test": 0.5}
    assert own["articulated"].config.split_fractions == {"train": 1.0}
    seeds = range(20_000)  # the hash gives each split its share
    got = [split_for_seed(s, MIX_SPLIT_FRACTIONS) for s in seeds]
    assert got.count("test") / len(got) == pytest.approx(0.11, abs=0.006)
    assert got.count("val") / len(got) == pytest.approx(0.02, abs=0.003)


def test_a_mix_draws_partnet_objects_when_its_articulated_part_says_so(tmp_path, capsys):
    """``--set articulated.source=partnet --set articulated.partnet.root=DIR`` reaches
    the articulated part: its episodes are the folder's objects."""
    from pz_dataset.io.reader import open_dataset
    from tests.factories import write_partnet_objects

    root = write_partnet_objects(tmp_path / "partnet", names=("100",))
    out = tmp_path / "mix"
    assert pz(["generate", "mix", "--frames", "15", "--out", str(out), "--weight", "cloth=0",
               "--weight", "rigid=0", "--workers", "1", "--no-progress",
               "--set=articulated.source=partnet", f"--set=articulated.partnet.root={root}",
               "--set=articulated.partnet.up=z", *TINY]) == 0
    entries = open_dataset(out).entries
    assert len(entries) == 3
    assert {e["subtype"] for e in entries} == {"partnet:StorageFurniture:100"}


def test_a_cost_measured_at_another_generator_version_is_noted():
    from generators.mix.costs import stale_notes
    from generators.registry import get_generator

    plan = plan_mix(10_000)
    rigid_now = get_generator("rigid").version
    entry = {"s_per_episode": 1.0, "bytes_per_episode": 1e6}
    costs = {"costs": {"cloth": {**entry, "generator_version": get_generator("cloth").version},
                       "articulated": dict(entry),  # no version recorded: not judged
                       "rigid": {**entry, "generator_version": "0.9.0"}},
             "devices": {"cuda": {"costs": {"rigid": {"s_per_episode": 0.2,
                                                      "generator_version": rigid_now}}}}}
    notes = stale_notes(plan, costs)
    assert notes == [f"note: rigid's cost was measured at rigid generator 0.9.0; today's is "
                     f"{rigid_now} (its defaults may have changed: re-measure with "
                     "`python -m tools.perf.scaling`)"]
    assert stale_notes(plan, costs, "cuda") == []
    text = format_plan(plan, {**costs, "date": "d", "machine": "m", "script": "s"})
    assert notes[0] in text


# --- options given once for every generator of a mix ----------------------------------------


def test_a_key_without_a_generator_reaches_every_generator_and_its_own_key_wins(tmp_path,
                                                                                capsys):
    """Order: shared file values < shared --set < a generator's section < its --set."""
    cfg = tmp_path / "mix.toml"
    cfg.write_text("fps = 5.0\nnum_frames = 6\n[observer.camera]\nheight = 32\nwidth = 40\n"
                   "[rigid.observer.camera]\nheight = 48\n[weights]\ncloth = 0.5\n")
    assert pz(["generate", "mix", "--config", str(cfg), "--show-config",
               "--set", "observer.camera.height=64", "--set", "num_frames=8",
               "--set", "cloth.observer.camera.height=128",
               "--set", 'split_fractions={"train": 0.5, "test": 0.5}']) == 0
    shown = json.loads(capsys.readouterr().out)
    got = {k: (v["observer"]["camera"]["height"], v["observer"]["camera"]["width"],
               v["num_frames"], v["fps"]) for k, v in shown.items()}
    assert got == {"cloth/shorts": (128, 40, 8, 5.0), "cloth/tshirt": (128, 40, 8, 5.0),
                   "cloth/towel": (128, 40, 8, 5.0), "articulated": (64, 40, 8, 5.0),
                   "rigid": (48, 40, 8, 5.0)}
    # a dict-valued setting is replaced whole, never mixed with the mix's own fractions
    assert {json.dumps(v["split_fractions"]) for v in shown.values()} == {
        '{"train": 0.5, "test": 0.5}'}
    # the other observer values stay the generators' own (rigid's preset included)
    from generators.registry import get_generator
    from pz_dataset.config import default_config, to_dict

    rigid = to_dict(default_config(get_generator("rigid").config_cls))["observer"]
    assert shown["rigid"]["observer"]["camera"]["distance_m"] == rigid["camera"]["distance_m"]
    assert shown["rigid"]["observer"]["lighting"] == rigid["lighting"]


def test_a_held_out_part_keeps_its_test_split_under_shared_fractions():
    plan = plan_mix(1000, MixRecipe(hold_out=("box",), shared_overrides=[
        'split_fractions={"train": 0.5, "test": 0.5}']))
    by = {p.name: p for p in plan}
    assert by["rigid [held out]"].config.split_fractions == HELD_OUT_SPLITS
    assert by["rigid"].config.split_fractions == {"train": 0.5, "test": 0.5}


@pytest.mark.parametrize("item, needles", [
    ("observer.camera.heigth=64", ["'observer.camera.heigth'", "cloth has no config key",
                                   "did you mean 'height'"]),
    ("worlds=4", ["articulated has no config key 'worlds'", "cloth has it",
                  "--set cloth.worlds=4"]),
    ("garment.target_vertices=300", ["articulated has no config key",
                                     "cloth.garment.target_vertices=300"]),
    ("clth.garment.x=1", ["'clth' a generator of the mix", "did you mean 'cloth'"]),
    ("nothing", ["KEY=VALUE"]),
])
def test_a_shared_key_a_generator_lacks_is_refused(item, needles, caplog):
    with caplog.at_level(logging.ERROR):
        assert pz(["generate", "mix", "--frames", "1000", "--dry-run", "--set", item]) == 2
    for needle in needles:
        assert needle in caplog.text, needle


def test_a_shared_key_is_checked_against_every_weighted_generator():
    # worlds is cloth's alone: fine once cloth is the only generator with a weight
    only_cloth = MixRecipe(shared_overrides=["worlds=2"]).with_weights(
        {"articulated": 0, "rigid": 0})
    assert {p.config.worlds for p in plan_mix(100, only_cloth)} == {2}
    with pytest.raises(ConfigError, match="rigid has no config key 'worlds'"):
        plan_mix(100, MixRecipe(shared_overrides=["worlds=2"]).with_weights({"articulated": 0}))
    with pytest.raises(ConfigError, match=r"config key 'scale' \(outside the generators' "
                       r"sections\).*cloth has no config key 'scale'.*articulated has it"):
        plan_mix(100, MixRecipe(shared={"scale": [0.9, 1.1]}))


@dataclasses.dataclass
class _Inner:
    height: int = 1
    probs: dict = dataclasses.field(default_factory=lambda: {"a": 0.5, "b": 0.5})


@dataclasses.dataclass
class _A:
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    extra: int = 0


@dataclasses.dataclass
class _B:
    inner: _Inner = dataclasses.field(default_factory=_Inner)


def test_find_key_walks_nested_sections():
    from generators.mix.shared import check_shared, find_key, merge_sections

    A, B = _A, _B
    assert find_key(A, "inner.height") is None and find_key(A, "inner.probs.a") is None
    assert find_key(A, "inner.width") == ("inner.width", ["height", "probs"])
    assert find_key(B, "extra") == ("extra", ["inner"])
    with pytest.raises(ConfigError, match="b has no config key 'extra' \\(a has it"):
        check_shared("extra", {"a": A, "b": B}, item="extra=3")
    check_shared("inner.height", {"a": A, "b": B}, item="inner.height=3")
    dst = {"inner": {"height": 2, "probs": {"a": 1.0}}}
    assert merge_sections(A, dst, {"inner": {"probs": {"b": 1.0}}, "extra": 1}) == {
        "inner": {"height": 2, "probs": {"b": 1.0}}, "extra": 1}


#: A tiny mix of test scenes and rigid drops (the TINY rigid config, 64 x 64).
SMALL_MIX = (RecipePart("test-scene"), RecipePart("rigid"))
SMALL_EACH = ["num_frames=5", "observer.gates.min_points=30"]


def test_a_mix_with_shared_keys_makes_the_episodes_of_per_generator_keys(tmp_path):
    """One --set per key for every generator, or the same keys per generator: the same
    configs, so the same episodes (checksums and arrays), 64 x 64, and each episode's
    meta.config records the values it was made with."""
    from pz_dataset.io.reader import open_dataset

    size = ["observer.camera.height=64", "observer.camera.width=64"]
    shared = MixRecipe(parts=SMALL_MIX, seed=5, shared_overrides=[*size, *SMALL_EACH])
    each = MixRecipe(parts=SMALL_MIX, seed=5, overrides={
        g: [*size, *SMALL_EACH] for g in ("test-scene", "rigid")})
    plans = [plan_mix(20, r) for r in (shared, each)]
    assert [to_dict(p.config) for p in plans[0]] == [to_dict(p.config) for p in plans[1]]
    sets = []
    for name, plan in zip(("shared", "each"), plans, strict=True):
        run_mix(plan, str(tmp_path / name), progress=False)
        sets.append(open_dataset(tmp_path / name))
    a, b = sets
    assert len(a.entries) == len(b.entries) == 4
    assert {e["subtype"] for e in a.entries} >= {"test_scene"}
    assert [(e["episode_id"], e["checksum"]) for e in a.entries] == \
        [(e["episode_id"], e["checksum"]) for e in b.entries]
    for e in a.entries:
        assert (e["H"], e["W"], e["T"]) == (64, 64, 5)
    for i in range(len(a.entries)):
        ea, eb = a[i], b[i]
        assert ea.rgb.shape == (5, 64, 64, 3)
        np.testing.assert_array_equal(ea.rgb, eb.rgb)
        np.testing.assert_array_equal(ea.tracks, eb.tracks)
        cam = ea.meta["config"]["observer"]["camera"]
        assert (cam["height"], cam["width"], ea.meta["config"]["num_frames"]) == (64, 64, 5)


# --- estimates with ranges, scaled to each part's config ------------------------------------


def _spread(lo, mid, hi, n):
    return {"min": lo, "median": mid, "max": hi, "episodes": n}


#: Measured at the defaults (224 x 224, 10 frames): cloth with a spread and a split.
SPREAD_COSTS = {"date": "2026-01-01", "machine": "m", "script": "s", "costs": {
    "cloth": {"s_per_episode": 100.0, "s_per_episode_spread": _spread(50.0, 90.0, 200.0, 4),
              "bytes_per_episode": 2e6, "bytes_per_episode_spread": _spread(1e6, 2e6, 3e6, 4),
              "bytes_parts": {"pixels": 1.2e6, "points": 0.6e6, "fixed": 0.2e6},
              "step_s_per_episode": {"render_s": 10.0, "track_s": 5.0, "write_s": 1.0},
              "episodes": 4},
    "articulated": {"s_per_episode": 1.0, "bytes_per_episode": 1e6, "episodes": 16},
    "rigid": {"s_per_episode": 2.0, "bytes_per_episode": 1e6, "episodes": 16}}}


def test_low_and_high_figures_come_from_the_measured_spread():
    plan = plan_mix(10_000)
    n = {p.name: p.num_episodes for p in plan}
    cloth = n["cloth/shorts"] + n["cloth/tshirt"] + n["cloth/towel"]
    est = estimate(plan, SPREAD_COSTS)
    rows = {r["part"]: r for r in est["parts"]}
    # each cloth episode at the cheapest (50 s) and at the dearest (200 s) measured one
    assert rows["cloth/towel"]["core_hours_range"] == pytest.approx(
        (n["cloth/towel"] * 50 / 3600, n["cloth/towel"] * 200 / 3600))
    assert rows["cloth/towel"]["bytes_range"] == pytest.approx(
        (n["cloth/towel"] * 1e6, n["cloth/towel"] * 3e6))
    assert rows["rigid"]["core_hours_range"] is None  # no spread recorded: a single figure
    other = n["articulated"] * 1.0 + n["rigid"] * 2.0
    lo, hi = est["core_hours_range"]
    assert (lo, hi) == pytest.approx(((cloth * 50 + other) / 3600, (cloth * 200 + other) / 3600))
    assert lo < est["core_hours"] < hi
    assert est["spread_unknown"] == {"time": ["articulated", "rigid"],
                                     "bytes": ["articulated", "rigid"]}
    node = est["wall_hours"]["one 64-core node"]
    assert node["ideal_range"] == pytest.approx((lo / 64, hi / 64))
    text = format_plan(plan, SPREAD_COSTS)
    assert "core-h low–high" in text and "bytes low–high" in text
    total = next(line for line in text.splitlines() if line.startswith("total"))
    assert f"{lo:.1f}–{hi:.1f}" in total
    assert "episodes measured: cloth 4\n" in text
    assert "spread of the time unknown for articulated, rigid" in text


def test_an_old_cost_file_without_a_spread_gives_single_figures(tmp_path, capsys):
    old = {"date": "d", "machine": "m", "script": "s",
           "costs": {g: {"s_per_episode": 1.0, "bytes_per_episode": 1e6}
                     for g in ("cloth", "articulated", "rigid")}}
    plan = plan_mix(10_000)
    est = estimate(plan, old)
    assert all(r["core_hours_range"] is None and r["bytes_range"] is None
               for r in est["parts"])
    assert est["core_hours_range"] == pytest.approx((est["core_hours"], est["core_hours"]))
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    assert pz(["generate", "mix", "--frames", "10000", "--dry-run", "--costs", str(path)]) == 0
    text = capsys.readouterr().out
    assert "low–high" not in text and "spread: unknown" in text
    assert f"{est['core_hours']:.3f}" in text
    # the package's file: its CPU entries record the spread (tools.perf.scaling of
    # 2026-12-25), its GPU entries (the kit's one run each) do not
    from generators.mix import COSTS_FILE, load_costs

    shipped = load_costs(COSTS_FILE)
    for g in ("cloth", "articulated", "rigid"):
        spread = shipped["costs"][g]["s_per_episode_spread"]
        assert spread["min"] <= spread["median"] <= spread["max"], g
        assert spread["episodes"] == shipped["costs"][g]["episodes"] > 0, g
    cpu = format_plan(plan_mix(2_900_000), shipped)
    assert "low–high" in cpu and "spread: unknown" not in cpu
    assert "episodes measured: cloth 4, articulated 16, rigid 16" in cpu
    assert shipped["devices"]["cuda"]["costs"]["cloth"]["s_per_episode_spread"] is None
    assert "spread: unknown" in format_plan(plan_mix(2_900_000), shipped, device="cuda")


def test_the_scaling_model_by_hand():
    from generators.mix.scaling import AREA_EXPONENT, Dims, array_part, scale_entry

    assert [array_part(a) for a in ("rgb", "depth", "instance", "tracks", "visible",
                                    "track_uv", "point_instance", "K", "cond_tracks",
                                    "cam_to_world", "actuators")] == \
        ["pixels"] * 3 + ["points"] * 4 + ["fixed"] * 4
    assert AREA_EXPONENT == 0.88
    measured, planned = Dims(100, 100, 10, 1), Dims(50, 50, 20, 2)
    # area x1/4, frames x2, color rays x4: pixel work x0.5; stored bytes 0.25**0.88 x 2
    stored = 0.25 ** 0.88 * 2  # 0.5905
    sc = scale_entry(measured, planned, bytes_parts={"pixels": 600, "points": 200,
                                                     "fixed": 200},
                     steps={"render_s": 2.0, "track_s": 1.0, "write_s": 0.5,
                            "frames_s": 0.7}, s_per_episode=10.0)
    b = (800 * stored + 200) / 1000
    assert sc.bytes == pytest.approx(b) and sc.bytes == pytest.approx(0.6724, abs=1e-4)
    # render 2 x 0.5 x 4 + track 1 x 0.5 + write 0.5 x b + the rest 6.5 x 2 (frames_s is
    # a part of render_s: not counted twice)
    assert sc.time == pytest.approx((4 + 0.5 + 0.5 * b + 13) / 10)
    assert sc.bytes_split and sc.time_split
    bare = scale_entry(measured, planned, bytes_parts=None, steps={}, s_per_episode=10.0)
    assert bare.bytes == pytest.approx(stored)
    assert (bare.time, bare.bytes_split, bare.time_split) == (2.0, False, False)
    same = scale_entry(measured, measured, bytes_parts=None, steps=None, s_per_episode=1.0)
    assert (same.bytes, same.time) == (1.0, 1.0)


def test_the_estimate_follows_set_changes(capsys, tmp_path):
    """The package's costs at 224 x 224: a 64 x 64 mix's image and per-point bytes are
    (64²/224²)^0.88 of them, the fixed part stays (each part's own ``bytes_parts``); its
    time drops by the rendering's share, most for articulated, least for cloth."""
    from generators.mix import COSTS_FILE, load_costs

    costs = load_costs(COSTS_FILE)
    full = estimate(plan_mix(10_000), costs)
    small = estimate(plan_mix(10_000, MixRecipe(shared_overrides=[
        "observer.camera.height=64", "observer.camera.width=64"])), costs)
    r = (64 * 64 / (224 * 224)) ** 0.88
    for a, b in zip(full["parts"], small["parts"], strict=True):
        parts = costs["costs"][a["part"]]["bytes_parts"]
        f, grow = parts["fixed"], parts["pixels"] + parts["points"]
        assert b["bytes"] == pytest.approx(a["bytes"] * (f + grow * r) / (f + grow)), a["part"]
        assert b["core_hours"] < a["core_hours"]
        if a["part"] == "articulated":  # rendering is most of it
            assert b["core_hours"] < 0.2 * a["core_hours"]
        if a["part"].startswith("cloth"):  # simulation is most of it
            assert b["core_hours"] > 0.95 * a["core_hours"]
    frames = estimate(plan_mix(10_000, MixRecipe(shared_overrides=["num_frames=5"])), costs)
    # half the image and per-point bytes per episode, twice the episodes: the same bytes
    # but for the fixed part (an episode's meta, K, ...), which every episode stores
    assert full["bytes"] < frames["bytes"] < 1.01 * full["bytes"]
    path = tmp_path / "c.json"
    path.write_text(json.dumps(SPREAD_COSTS))
    assert pz(["generate", "mix", "--frames", "10000", "--dry-run", "--costs", str(path),
               "--set", "observer.camera.height=112", "--set", "observer.camera.width=112",
               "--set", "cloth.garment.target_vertices=300"]) == 0
    text = capsys.readouterr().out
    # cloth: (pixels + points) x (1/4)**0.88 + fixed; time: render and track x 1/4,
    # write x bytes
    b = (1.8e6 * 0.25 ** 0.88 + 0.2e6) / 2e6
    t = (10 / 4 + 5 / 4 + 1 * b + 84) / 100
    assert (f"scaled: cloth at 112x112, 10 frames from 224x224, 10 frames: bytes x{b:.3g}, "
            f"time x{t:.3g}") in text
    assert "scaled: rigid at 112x112, 10 frames from 224x224, 10 frames: bytes x0.295 (all " \
        "of them with the pixels: no bytes_parts), time x1 (with the frames only: no step " \
        "times)" in text
    assert "cloth runs with config changes the scaling does not follow" in text
    est = estimate(plan_mix(10_000, MixRecipe(shared_overrides=[
        "observer.camera.height=112", "observer.camera.width=112"])), SPREAD_COSTS)
    towel = next(r for r in est["parts"] if r["part"] == "cloth/towel")
    assert towel["s_per_episode"] == pytest.approx(100 * t)
    assert towel["core_hours_range"][1] == pytest.approx(towel["core_hours"] * 2.0)


#: The byte estimate from a measured tiny mix lies within this factor of what another
#: resolution and frame count write (docs/generators.md, "Dry run").
BYTES_FACTOR = 1.15


def test_the_byte_estimate_holds_for_a_real_tiny_mix(tmp_path):
    """Measure a tiny mix (test scenes and rigid drops) at 128², 5 frames and at 64², 8
    frames as ``python -m tools.perf.scaling`` measures; each predicts the other's bytes."""
    from generators.mix.scaling import BYTE_PARTS, spread_summary
    from pz_dataset.io.reader import open_dataset
    from tools.perf.scaling import episode_bytes, measured_at

    runs = {}
    for hw, t in ((128, 5), (64, 8)):
        recipe = MixRecipe(parts=SMALL_MIX, seed=2, shared_overrides=[
            f"observer.camera.height={hw}", f"observer.camera.width={hw}", f"num_frames={t}",
            "observer.gates.min_points=30"])
        plan = plan_mix(8 * t, recipe)
        out = tmp_path / f"m{hw}"
        reports = run_mix(plan, str(out), progress=False)
        for r in reports.values():  # one wall time per written episode, rejections in it
            assert len(r.episode_s) == r.written and all(s > 0 for s in r.episode_s)
        rows = episode_bytes(str(out))
        assert len(rows) == len(open_dataset(out).entries) == 8
        for r in rows:
            assert r["nbytes"] == sum(r[k] for k in BYTE_PARTS)
            assert min(r[k] for k in BYTE_PARTS) > 0 and (r["H"], r["T"]) == (hw, t)
        costs = {}
        for p in plan:
            mine = [r for r, e in zip(rows, open_dataset(out).entries, strict=True)
                    if e["episode_id"].startswith(p.id_prefix)]
            nb = [r["nbytes"] for r in mine]
            costs[p.generator] = {
                "s_per_episode": 1.0, "bytes_per_episode": sum(nb) / len(nb),
                "bytes_per_episode_spread": spread_summary(nb),
                "bytes_parts": {k: sum(r[k] for r in mine) / len(mine) for k in BYTE_PARTS},
                "measured_at": measured_at(p.config, mine)}
        written = sum(r["nbytes"] for r in rows)
        runs[hw] = (plan, {"costs": costs}, written)
    for a, b in ((128, 64), (64, 128)):
        plan_b, written_b = runs[b][0], runs[b][2]
        est = estimate(plan_b, runs[a][1])
        assert 1 / BYTES_FACTOR < est["bytes"] / written_b < BYTES_FACTOR, (a, b)
        lo, hi = est["bytes_range"]
        assert lo <= est["bytes"] <= hi
        bare = {"costs": {g: {k: v for k, v in e.items() if k != "bytes_parts"}
                          for g, e in runs[a][1]["costs"].items()}}
        ratio = estimate(plan_b, bare)["bytes"] / written_b  # all bytes with the pixels
        assert 1 / 1.3 < ratio < 1.3, (a, b, ratio)
        # the fixed part is what the model without bytes_parts misses
        assert abs(est["bytes"] / written_b - 1) < abs(ratio - 1), (a, b)


def test_gpu_hours_get_their_range_where_the_gpu_entries_record_a_spread():
    from generators.mix.costs import estimate_gpu

    plan = plan_mix(10_000)
    n = {p.name: p.num_episodes for p in plan}
    gpu = {"costs": {"cloth": {"s_per_episode": 2.0, "worlds": 8,
                               "s_per_episode_spread": _spread(1.0, 2.0, 4.0, 16)},
                     "articulated": {"s_per_episode": 0.1, "s_per_episode_spread": None},
                     "rigid": {"s_per_episode": 0.2}}}
    costs = {**SPREAD_COSTS, "devices": {"cuda": gpu}}
    est = estimate_gpu(plan, costs)
    cloth = n["cloth/shorts"] + n["cloth/tshirt"] + n["cloth/towel"]
    other = n["articulated"] * 0.1 + n["rigid"] * 0.2
    assert est["gpu_hours_range"] == pytest.approx(((cloth + other) / 3600,
                                                    (cloth * 4 + other) / 3600))
    assert est["spread_unknown"] == ["articulated", "rigid"]
    text = format_plan(plan, costs, device="cuda")
    gpu_text = text[text.index("on cuda"):]
    assert "GPU-h low–high" in gpu_text and "episodes measured: cloth 16" in gpu_text
    rows = {line.split()[0]: line.split() for line in gpu_text.splitlines() if line.strip()}
    assert rows["cloth/towel"][2:5] == ["8", "x", "1"]
    lo, hi = est["gpu_hours_range"]
    assert rows["total"][-1] == f"{lo:.3f}–{hi:.3f}" or rows["total"][-1] == \
        f"{lo:,.1f}–{hi:,.1f}"


@pytest.mark.parametrize("text, message", [
    ("cloth = 5\n", "cloth must be a section"),
    ("weights = 2\n", "weights must be a section"),
    ("[fluids]\nviscosity = 1\n", "'fluids' a generator of the mix"),
    ("[observer.camera]\nheigth = 64\n", "did you mean 'height'"),
])
def test_a_config_file_with_a_bad_shared_key_or_section_is_refused(tmp_path, caplog, text,
                                                                   message):
    cfg = tmp_path / "mix.toml"
    cfg.write_text(text)
    with caplog.at_level(logging.ERROR):
        assert pz(["generate", "mix", "--config", str(cfg), "--frames", "1000",
                   "--dry-run"]) == 2
    assert message in caplog.text
