"""Config values and command-line counts refused before anything is created, with the
dotted key and the value named, and exit code 2 (issue 28, item 8)."""

from __future__ import annotations

import dataclasses
import json
import logging

import pytest

from generators.registry import get_generator
from generators.runner import generate_dataset
from generators.test_scene import GENERATOR, TestSceneConfig
from pz_dataset.cli import main as pz
from pz_dataset.config import (
    OMIT_DEFAULT,
    ConfigError,
    deep_merge,
    from_dict,
    load_config,
    read_config_file,
    to_dict,
)
from tests.factories import SMALL, make_dataset, small_config

#: the small test-scene config of tests/factories.py, as ``--set`` arguments
SMALL_SETS = [a for k, v in (("num_frames", 6), ("observer.camera.height", 48),
                             ("observer.camera.width", 64),
                             ("observer.gates.min_points", 50))
              for a in ("--set", f"{k}={json.dumps(v)}")]
assert SMALL["num_frames"] == 6 and SMALL["observer"]["camera"]["height"] == 48


@pytest.mark.parametrize("generator, override, message", [
    ("rigid", "throw_probability=1.5", "throw_probability: 1.5 is not a probability in [0, 1]"),
    ("rigid", "mesh_probability=-0.25",
     "mesh_probability: -0.25 is not a probability in [0, 1]"),
    ("rigid", "num_objects_probs=[0.9, 0.9, 0.9]",
     "num_objects_probs: [0.9, 0.9, 0.9] must sum to 1, not 2.7"),
    ("rigid", "num_objects_probs=[1.5, -0.5, 0]",
     "num_objects_probs: [1.5, -0.5, 0.0] has a negative entry: -0.5"),
    ("rigid", "observer.lighting.num_lights_probs=[2, 0]",
     "observer.lighting.num_lights_probs: [2.0, 0.0] must sum to 1, not 2"),
    ("rigid", "size_m=[-0.1, 0.3]", "size_m: [-0.1, 0.3] has an entry that is not > 0: -0.1"),
    ("rigid", "spin_radps=[-8, 0]", "spin_radps: [-8.0, 0.0] has an entry that is not >= 0"),
    ("articulated", "partnet_probability=2", "partnet_probability: 2.0 is not a probability"),
    ("articulated", "min_moving_points=-1", "min_moving_points: -1 is not >= 0"),
    ("test-scene", 'split_fractions={"train": 0.5, "test": 0.6}',
     'split_fractions: {"train": 0.5, "test": 0.6} must sum to 1, not 1.1'),
    ("test-scene", 'split_fractions={"train": -1, "test": 2}',
     "split_fractions: {\"train\": -1.0, \"test\": 2.0} has a negative entry: -1.0"),
    ("test-scene", 'split_fractions={"training": 1}',
     "split_fractions: unknown key 'training' in {\"training\": 1.0} (did you mean 'train'?)"),
    ("test-scene", "observer.gates.min_points=0", "observer.gates.min_points: 0 is not > 0"),
    ("test-scene", "observer.appearance.texture_prob=1.5",
     "observer.appearance.texture_prob: 1.5 is not a probability in [0, 1]"),
    ("test-scene", "observer.camera.look_at_jitter_m=-0.1",
     "observer.camera.look_at_jitter_m: -0.1 is not >= 0"),
    ("test-scene", "observer.surroundings.table_margin_m=[0.5, 0.2]",
     "observer.surroundings.table_margin_m: low 0.5 > high 0.2"),
    ("cloth", "max_strain=-1", "max_strain: -1.0 is not > 0"),
    ("cloth", "garment.rounding=-2", "garment.rounding: -2 is not >= 0"),
])
def test_generator_config_values_are_checked_by_the_loader(generator, override, message):
    """Each was accepted before, or refused without its dotted key and value (a range of
    the observer's surroundings named ``observer.surroundings: table_margin_m``)."""
    cls = get_generator(generator).config_cls
    with pytest.raises(ConfigError) as exc:
        load_config(cls, overrides=[override])
    assert message in str(exc.value)


@pytest.mark.parametrize("override, message", [
    ("optim.warmup_steps=-5", "optim.warmup_steps: -5 is not >= 0"),
    ("data.augment.point_noise_std=-1", "data.augment.point_noise_std: -1.0 is not >= 0"),
    ("data.augment.image_p=1.5", "data.augment.image_p: 1.5 is not a probability in [0, 1]"),
    ("data.sensor.dark_dropout=2", "data.sensor.dark_dropout: 2.0 is not a probability"),
    ("optim.betas=[0.9, 1.0]", "optim.betas: [0.9, 1.0] has an entry that is not in [0, 1)"),
    ("optim.lr=-1", "optim.lr: -1.0 is not >= 0"),
    ('data.mix_weights={"rigid": -1}', 'data.mix_weights: {"rigid": -1.0} has an entry'),
    ("data.num_points=0", "data.num_points: 0 is not > 0"),
    ("keep_checkpoints=-1", "keep_checkpoints: -1 is not >= 0"),
    ("objective.p_t0=1.5", "objective.p_t0: 1.5 is not a probability in [0, 1]"),
    ("model.heads=0", "model.heads: 0 is not > 0"),
])
def test_training_config_values_are_checked_by_the_loader(override, message):
    from pz_train.task import load_run_config

    with pytest.raises(ConfigError) as exc:
        load_run_config(overrides=[override])
    assert message in str(exc.value)


def test_a_baseline_with_zero_heads_is_a_config_error_not_a_zero_division():
    from baselines.particleformer import ParticleFormerRunConfig

    with pytest.raises(ConfigError, match=r"model\.heads: 0 is not > 0"):
        from_dict(ParticleFormerRunConfig, {"model": {"heads": 0}})


def test_the_paper_defaults_and_every_shipped_config_pass():
    from pathlib import Path

    from pz_train.task import load_run_config

    for name in ("articulated", "cloth", "rigid", "test-scene"):
        load_config(get_generator(name).config_cls).validate()
    root = Path(__file__).resolve().parents[2]
    files = sorted(root.glob("baselines/configs/*.toml")) + sorted(
        root.glob("reference_model/configs/*.toml"))
    assert len(files) >= 10
    for f in files:
        load_run_config(file=f).validate()


def test_a_config_built_in_python_is_checked_by_validate(tmp_path):
    """``validate()`` checks the field rules too (``check_values``), so a config that never
    went through the loader is refused, and ``generate_dataset`` refuses it before it
    creates the folder (it wrote an all-train dataset for these fractions)."""
    from pz_dataset.loader import AugmentConfig
    from pz_dataset.observe.sensor import SensorConfig

    with pytest.raises(ConfigError, match=r"augment\.point_noise_std: -1 is not >= 0"):
        AugmentConfig(point_noise_std=-1).validate()
    with pytest.raises(ConfigError, match=r"sensor\.read_noise: low 0.5 > high 0.1"):
        SensorConfig(read_noise=(0.5, 0.1)).validate()
    bad = dataclasses.replace(small_config(), split_fractions={"train": 0.5})
    out = tmp_path / "d"
    with pytest.raises(ConfigError, match=r"split_fractions: \{\"train\": 0.5\} must sum to 1"):
        generate_dataset(GENERATOR, bad, str(out), num_episodes=1, seed=0, progress=False)
    assert not out.exists()


def test_an_unknown_key_gets_the_closest_known_one():
    from pz_train.task import load_run_config

    with pytest.raises(ConfigError, match=r"unknown config key 'throw_probabilty' for "
                       r"RigidConfig \(did you mean 'throw_probability'\?\)"):
        load_config(get_generator("rigid").config_cls, overrides=["throw_probabilty=1"])
    with pytest.raises(ConfigError, match=r"'observer.camera.fov' for CameraConfig \(did you "
                       r"mean 'fov_deg'\?\)"):
        load_config(TestSceneConfig, overrides=["observer.camera.fov=[40, 50]"])
    with pytest.raises(ConfigError, match=r"'optim.warmup' for OptimConfig \(did you mean "
                       r"'warmup_steps'\?\)"):
        load_run_config(overrides=["optim.warmup=5"])
    with pytest.raises(ConfigError, match=r"unknown task 'particleformr' \(did you mean "
                       r"'particleformer'\?\)"):
        load_run_config(overrides=["task=particleformr"])
    # nothing close: the known keys are listed instead
    with pytest.raises(ConfigError, match="; known keys: box_aspect, floor_half_m"):
        load_config(TestSceneConfig, overrides=["zzz=1"])


def test_config_diff_names_dotted_keys_old_and_new():
    from pz_dataset.config import config_diff

    old = {"fps": 10.0, "observer": {"camera": {"fov_deg": [40, 60], "height": 48}}, "a": 1}
    new = {"fps": 5.0, "observer": {"camera": {"fov_deg": [41, 60], "height": 48}}, "b": 2}
    assert config_diff(old, new, limit=10) == [
        "a: 1 -> (none)", "b: (none) -> 2", "fps: 10.0 -> 5.0",
        "observer.camera.fov_deg: [40, 60] -> [41, 60]"]
    assert config_diff(old, new, limit=2) == ["a: 1 -> (none)", "b: (none) -> 2"]
    assert config_diff(old, json.loads(json.dumps(old))) == []


# -- the pz command -------------------------------------------------------------------------


@pytest.mark.parametrize("generator, sets, message", [
    ("rigid", ["--set", "throw_probability=1.5"],
     "throw_probability: 1.5 is not a probability in [0, 1]"),
    ("rigid", ["--set", "num_objects_probs=[0.9,0.9,0.9]"],
     "num_objects_probs: [0.9, 0.9, 0.9] must sum to 1"),
    ("test-scene", ["--set", "observer.lighting.num_lights_probs=[2,0]"],
     "observer.lighting.num_lights_probs: [2.0, 0.0] must sum to 1"),
    ("test-scene", ["--set", 'split_fractions={"train": -1}'],  # exit 1, folder made, before
     'split_fractions: {"train": -1.0} has a negative entry'),
    ("test-scene", ["--set", 'split_fractions={"foo": 1}'],  # exit 1, folder made, before
     "split_fractions: unknown key 'foo'"),
    ("test-scene", ["--set", "sizem=[0.1, 0.2]"], "(did you mean 'size_m'?)"),
])
def test_pz_generate_refuses_a_bad_config_value_with_exit_2_and_creates_nothing(
        generator, sets, message, tmp_path, caplog):
    out = tmp_path / "d"
    assert pz(["generate", generator, "--out", str(out), "--num-episodes", "1",
               "--workers", "1", "--no-progress", *sets]) == 2
    assert message in caplog.text
    assert not out.exists()


def test_pz_generate_mix_names_the_generator_of_a_bad_value(tmp_path, caplog):
    out = tmp_path / "d"
    assert pz(["generate", "mix", "--frames", "100", "--out", str(out), "--set",
               "rigid.throw_probability=1.5"]) == 2
    assert "rigid.throw_probability: 1.5 is not a probability in [0, 1]" in caplog.text
    assert pz(["generate", "mix", "--frames", "100", "--out", str(out), "--set",
               "rigid.num_objects_prob=[1, 0, 0]"]) == 2
    assert ("unknown config key 'rigid.num_objects_prob' for RigidConfig (did you mean "
            "'num_objects_probs'?)") in caplog.text
    assert pz(["generate", "mix", "--frames", "100", "--out", str(out), "--set",
               "rigdi.throw_probability=0.5"]) == 2
    assert "(did you mean 'rigid'?)" in caplog.text
    assert not out.exists()


@pytest.mark.parametrize("sets, message", [
    (["--set", "optim.warmup_steps=-5"], "optim.warmup_steps: -5 is not >= 0"),
    (["--set", "data.augment.point_noise_std=-1"],
     "data.augment.point_noise_std: -1.0 is not >= 0"),
])
def test_pz_train_refuses_a_bad_config_value_with_exit_2_and_creates_nothing(
        sets, message, tmp_path, caplog):
    out = tmp_path / "run"
    assert pz(["train", str(tmp_path / "data"), "--out", str(out), *sets]) == 2
    assert message in caplog.text
    assert not out.exists()


def _usage_error(argv: list[str], capsys) -> str:
    """Run ``pz argv``, expecting argparse's usage error (exit 2); its stderr."""
    with pytest.raises(SystemExit) as exc:
        pz(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("command, flag, value, rule", [
    (["bench", "run", "DATA", "--model", "static", "--out", "OUT/r.json"], "--limit", "-1",
     ">= 1"),  # scored 2 of 3 scenes
    (["bench", "run", "DATA", "--model", "static", "--out", "OUT/r.json"], "--seed", "-1",
     ">= 0"),
    (["bench", "predict", "DATA", "--model", "static", "--out", "OUT/p.zarr"], "--limit",
     "0", ">= 1"),
    (["bench", "split", "DATA", "--out", "OUT/s.json"], "--num-points", "0",
     ">= 1"),  # pinned 0 points
    (["bench", "score", "DATA", "P.zarr", "--out", "OUT/r.json"], "--samples", "0", ">= 1"),
    (["bench", "score", "DATA", "P.zarr", "--out", "OUT/r.json"], "--workers", "0", ">= 1"),
    (["bench", "score", "DATA", "P.zarr", "--out", "OUT/r.json"], "--max-bytes", "-5",
     ">= 1"),
    (["stats", "DATA", "--out", "OUT/plots"], "--max-episodes", "-1",
     ">= 1"),  # left an empty folder
    (["validate", "DATA"], "--max-rows", "-1", ">= 0"),
    (["show", "DATA", "--out", "OUT/s.png"], "--frames", "0", ">= 1"),  # exit 1 before
    (["show", "DATA", "--out", "OUT/s.png"], "--max-tracks", "-1", ">= 0"),  # exit 1 before
    (["show", "DATA", "--video", "OUT/v.mp4"], "--video-fps", "0", "> 0"),  # exit 1 before
    (["generate", "test-scene", "--out", "OUT/d"], "--num-episodes", "0", "in 1..1000000"),
    (["generate", "test-scene", "--out", "OUT/d"], "--episodes-per-shard", "0", ">= 1"),
    (["generate", "test-scene", "--out", "OUT/d"], "--workers", "0", ">= 1"),
    (["generate", "mix", "--out", "OUT/d"], "--workers", "-2", ">= 1"),
    (["sheet", "test-scene", "--out", "OUT/s.png"], "--columns", "0", ">= 1"),
    (["sheet", "test-scene", "--out", "OUT/s.png"], "--seed", "-3", ">= 0"),
    (["train", "DATA", "--out", "OUT/run"], "--steps", "0", ">= 1"),
])
def test_counts_are_refused_by_argparse_before_anything_is_created(
        command, flag, value, rule, tmp_path, capsys):
    """A count below 1 (or a seed below 0) is a usage error: exit 2, nothing read or made
    (``DATA`` need not exist: the refusal comes first)."""
    out = tmp_path / "out"
    argv = [a.replace("DATA", str(tmp_path / "data")).replace("OUT", str(out))
            for a in command] + [flag, value]
    err = _usage_error(argv, capsys)
    assert f"argument {flag}: must be " in err and rule in err and value in err
    assert not out.exists() and not (tmp_path / "data").exists()


def test_a_count_that_is_no_integer_says_what_was_expected(tmp_path, capsys):
    err = _usage_error(["bench", "split", str(tmp_path), "--out", str(tmp_path / "s.json"),
                        "--num-points", "many"], capsys)
    assert "argument --num-points: expected an integer >= 1, got 'many'" in err


@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    """A dataset of one test-scene episode of run seed 0 (SMALL config)."""
    return make_dataset(tmp_path_factory.mktemp("run") / "d", num_episodes=1,
                        episodes_per_shard=1)


def test_a_refused_resume_names_the_keys_that_differ(one_run, tmp_path, caplog):
    """It said only "made with a different config" (and ``pz generate`` exited 1)."""
    from generators.runner import ConfigMismatchError
    from pz_dataset.io.reader import open_dataset

    changed = small_config(fps=5.0, size_m=[0.2, 0.3])
    with pytest.raises(ConfigMismatchError) as exc:
        generate_dataset(GENERATOR, changed, str(one_run), num_episodes=2, seed=0,
                         progress=False)
    assert ("made with a different config (fps: 10.0 -> 5.0; size_m: [0.2, 0.45] -> "
            "[0.2, 0.3]); resuming would mix") in str(exc.value)
    caplog.set_level(logging.ERROR)
    assert pz(["generate", "test-scene", "--out", str(one_run), "--num-episodes", "2",
               "--workers", "1", "--no-progress", *SMALL_SETS,
               "--set", "observer.camera.fov_deg=[41, 60]"]) == 2
    assert "(observer.camera.fov_deg: [40.0, 60.0] -> [41.0, 60.0])" in caplog.text
    assert len(open_dataset(str(one_run))) == 1  # nothing was added


def test_stats_with_no_episode_to_read_makes_no_folder(one_run, tmp_path):
    """``write_stats_plots`` made the folder, then refused ``max_episodes=0``."""
    from pz_dataset.inspect import write_stats_plots
    from pz_dataset.io.reader import open_dataset

    out = tmp_path / "plots"
    with pytest.raises(ValueError, match="max_episodes must be >= 1"):
        write_stats_plots(open_dataset(str(one_run)), out, max_episodes=0)
    assert not out.exists()


def test_pz_generate_mix_refuses_a_resume_with_another_config_with_exit_2(tmp_path, caplog):
    """The mix's resume refusal was a ConfigMismatchError, exit 1."""
    from pz_dataset.io.reader import open_dataset

    tiny = [f"--set=articulated.{kv}" for kv in (
        "observer.camera.height=40", "observer.camera.width=48",
        "observer.gates.min_points=30", "num_frames=5", "min_moving_points=10",
        "min_moving_flow_px=1", 'families=["laptop", "chest"]')]
    out = tmp_path / "mix"
    args = ["generate", "mix", "--frames", "10", "--out", str(out), "--weight", "cloth=0",
            "--weight", "rigid=0", "--workers", "1", "--no-progress", *tiny]
    assert pz(args) == 0
    assert pz([*args, "--set=articulated.scale=[0.9, 1.1]"]) == 2
    assert ("made with a different config (scale: [0.85, 1.15] -> [0.9, 1.1])"
            in caplog.text)
    assert len(open_dataset(str(out))) == 2


@pytest.mark.parametrize(("suffix", "text", "message"), [
    (".json", '{"fps": NaN}', "NaN and Infinity are refused"),
    (".json", '{"fps": 1' + "0" * 400 + "}", "out of range"),
    (".json", "[" * 50_000 + "]" * 50_000, "nested too deeply"),
    (".json", "[1, 2]", "the top level must be a table/object"),
    (".toml", "fps = nan", "nan is not a finite number"),
    (".toml", "a = " + "[" * 5_000 + "]" * 5_000, "nested"),
    (".toml", "fps = ", "is not valid toml"),
])
def test_hostile_config_files_are_config_errors(tmp_path, suffix, text, message):
    path = tmp_path / f"c{suffix}"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        read_config_file(path)
    assert str(path) in str(info.value)


def test_the_python_api_refuses_counts_below_one_too(dataset_dir):
    """The CLI checks them in argparse; the functions behind it check them as well."""
    import pz_dataset
    from benchmarks.harness import select_entries
    from benchmarks.splits import make_split_file

    ds = pz_dataset.open(dataset_dir)
    for limit in (-1, 0, True):
        with pytest.raises(ValueError, match="limit must be an integer >= 1"):
            select_entries(ds, "all", limit=limit)
    assert len(select_entries(ds, "all", limit=2)[1]) == 2
    for bad in (0, -3, True, "some"):
        with pytest.raises(ValueError, match="num_points must be a positive integer"):
            make_split_file(ds, split="all", num_points=bad)


def test_deep_merge_merges_tables_and_replaces_the_rest():
    dst = {"a": 1, "t": {"x": 1, "u": {"p": 1, "q": 2}}, "s": {"k": 1}, "n": None}
    src = {"a": 2, "t": {"u": {"q": 3}, "y": 4}, "s": 5, "n": {"m": 1}, "new": {"z": 0}}
    out = deep_merge(dst, src)
    assert out is dst
    assert dst == {"a": 2, "t": {"x": 1, "u": {"p": 1, "q": 3}, "y": 4}, "s": 5,
                   "n": {"m": 1}, "new": {"z": 0}}
    assert deep_merge({"t": {"x": 1}}, {"t": {}}) == {"t": {"x": 1}}


@dataclasses.dataclass
class _Inner:
    kept: int = 1
    opt_in: bool = dataclasses.field(default=False, metadata=OMIT_DEFAULT)


@dataclasses.dataclass
class _Outer:
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    level: float = dataclasses.field(default=0.5, metadata=OMIT_DEFAULT)


def test_omit_default_fields_leave_the_config_dict_as_it_was_until_set():
    assert to_dict(_Outer()) == {"inner": {"kept": 1}}
    on = _Outer(_Inner(kept=2, opt_in=True), level=0.75)
    assert to_dict(on) == {"inner": {"kept": 2, "opt_in": True}, "level": 0.75}
    assert from_dict(_Outer, to_dict(on)) == on
    assert from_dict(_Outer, to_dict(_Outer())) == _Outer()
