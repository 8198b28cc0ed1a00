"""Options and config values refused before anything is written, and the hint for a
missing extra (issue 16, item 8)."""

from __future__ import annotations

import importlib.util
import logging
import re
import time
import tomllib
from pathlib import Path

import pytest

from generators.runner import MAX_EPISODES_PER_RUN, generate_dataset
from generators.test_scene import GENERATOR, TestSceneConfig
from pz_dataset.cli import _EXTRA_OF, install_hint
from pz_dataset.cli import main as pz
from pz_dataset.config import ConfigError, load_config
from tests.factories import small_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_config_numbers_are_refused(value, tmp_path, caplog):
    """``--set fps=NaN`` once passed the config checks (``NaN <= 0`` is false)."""
    with pytest.raises(ConfigError, match="fps: expected a finite number, got (nan|inf|-inf)"):
        load_config(TestSceneConfig, overrides=[f"fps={value}"])
    with pytest.raises(ConfigError, match="size_m: expected a finite number"):
        load_config(TestSceneConfig, overrides=[f"size_m=[0.3, {value}]"])
    out = tmp_path / "d"
    assert pz(["generate", "test-scene", "--out", str(out), "--set", f"fps={value}",
               "--no-progress"]) == 2
    assert "expected a finite number" in caplog.text and not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--seed", "-5"], "--seed must be an integer >= 0, got -5"),
    (["--num-episodes", "-1"], "--num-episodes: must be an integer in 1..1000000"),
    (["--num-episodes", "1000000000"], "--num-episodes: must be an integer in 1..1000000 "
     "(episode ids have a 6-digit index; use several seeds for more), got 1000000000"),
])
def test_bad_run_options_create_nothing(args, message, tmp_path, caplog, capsys):
    """``--seed -5`` failed after creating the folder; ``--num-episodes 1000000000``
    built a list of every pending index (3.5 GB) before failing with MemoryError.
    (``--num-episodes`` is refused by its argparse type since issue 28.)"""
    out = tmp_path / "d"
    caplog.set_level(logging.ERROR)
    start = time.monotonic()
    try:
        code = pz(["generate", "test-scene", "--out", str(out), *args, "--no-progress"])
    except SystemExit as exc:  # (argparse's usage error)
        code = exc.code
    assert code == 2
    assert time.monotonic() - start < 10
    assert message in caplog.text + capsys.readouterr().err
    assert not out.exists()


def test_generate_dataset_checks_before_opening_the_folder(tmp_path):
    out = tmp_path / "d"
    with pytest.raises(ValueError, match="seed must be an integer >= 0, got -5"):
        generate_dataset(GENERATOR, small_config(), str(out), num_episodes=2, seed=-5,
                         progress=False)
    with pytest.raises(ValueError, match=f"num_episodes must be an integer in "
                       f"0..{MAX_EPISODES_PER_RUN}"):
        generate_dataset(GENERATOR, small_config(), str(out), num_episodes=10**9, seed=0,
                         progress=False)
    assert not out.exists()


def _extras() -> set[str]:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return set(data["project"]["optional-dependencies"])


def test_install_hint_names_the_extra_that_exists():
    """The s3 hint once named '[viz]' and '[gen]'; every named extra must exist."""
    missing = ModuleNotFoundError("No module named 's3fs'", name="s3fs")
    assert install_hint(missing) == "pip install 'pointzero-toolkit[s3]' provides s3fs"
    # fsspec's own message for s3:// without s3fs carries no module name
    assert "[s3]" in install_hint(ImportError("Install s3fs to access S3"))
    assert "[gcs]" in install_hint(ImportError("Please install gcsfs to access Google Storage"))
    assert "[viz]" in install_hint(ModuleNotFoundError("No module named 'cv2'", name="cv2"))
    # a module whose name only contains another's is not taken for it
    assert "[bench]" not in install_hint(ModuleNotFoundError("No module named 'otter'",
                                                             name="otter"))
    named = {re.search(r"\[(\w+)\]", install_hint(ModuleNotFoundError(name=m))).group(1)
             for m in _EXTRA_OF}
    assert named <= _extras(), named - _extras()


@pytest.mark.skipif(importlib.util.find_spec("s3fs") is not None,
                    reason="s3fs is installed: the command would try the network")
def test_s3_url_without_s3fs_names_the_s3_extra(caplog):
    assert pz(["info", "s3://pz-no-such-bucket/data"]) == 1
    assert "pip install 'pointzero-toolkit[s3]' provides s3fs" in caplog.text


@pytest.mark.parametrize("to, extra, message", [
    ("rerun", ["--no-viewing"],
     "viewing applies to --to mcap only, not 'rerun' (--no-viewing does nothing"),
    ("tapvid3d", ["--no-viewing"], "viewing applies to --to mcap only, not 'tapvid3d'"),
    ("zarr", ["--no-viewing"], "viewing applies to --to mcap only, not 'zarr'"),
    ("mcap", ["--episodes-per-shard", "8"],
     "episodes_per_shard applies to --to zarr only, not 'mcap' (--episodes-per-shard"),
    ("tapvid3d", ["--episodes-per-shard", "8"], "episodes_per_shard applies to --to zarr only"),
    ("rerun", ["--episodes-per-shard", "64"], "episodes_per_shard applies to --to zarr only"),
    ("zarr", ["--max-points", "5"], "max_points applies to --to tapvid3d and rerun only"),
    ("mcap", ["--max-points", "5"], "max_points applies to --to tapvid3d and rerun only"),
    ("tapvid3d", ["--max-tracks", "3"], "max_tracks applies to --to rerun only"),
    ("zarr", ["--color-by", "rgb"], "color_by applies to --to rerun only, not 'zarr'"),
    ("mcap", ["--depth-mm"], "depth_mm applies to --to rgbd only, not 'mcap' (--depth-mm "
     "does nothing"),
    ("rgbd", ["--max-points", "5"], "max_points applies to --to tapvid3d and rerun only, "
     "not 'rgbd'"),
])
def test_convert_refuses_options_of_another_target(to, extra, message, dataset_dir, tmp_path,
                                                   caplog, capsys):
    out = tmp_path / "out"
    assert pz(["convert", str(dataset_dir), "--to", to, "--out", str(out), "--no-progress",
               *extra]) == 2
    assert message in caplog.text
    assert not out.exists() and capsys.readouterr().out == ""


@pytest.mark.parametrize("to, out_name", [
    ("tapvid3d", "c1.npz"), ("rerun", "c1.rrd"), ("mcap", "c1.mcap"), ("zarr", "c1.npz"),
    ("tapvid3d", "C1.NPZ"), ("tapvid3d", "c1.npz/"), ("rgbd", "c1.npz"),
])
def test_convert_refuses_an_out_named_like_a_file(to, out_name, dataset_dir, tmp_path, caplog,
                                                  capsys):
    """Every target writes a folder, even for one episode: ``--out c1.npz --index 0`` once
    made a folder called c1.npz."""
    out = str(tmp_path / out_name)
    assert pz(["convert", str(dataset_dir), "--to", to, "--out", out, "--index", "0",
               "--no-progress"]) == 2
    suffix = "." + out_name.rstrip("/").rsplit(".", 1)[1].lower()
    assert f"--out {out}: names a {suffix} file, but --to {to} writes a folder there" in caplog.text
    assert "give a folder name, e.g. " in caplog.text
    assert not (tmp_path / out_name.rstrip("/")).exists() and capsys.readouterr().out == ""


def test_convert_takes_the_options_of_its_target(dataset_dir, tmp_path, capsys):
    """The options of each target still work, and a folder name with a dot is a folder."""
    import json

    import pz_dataset

    out = tmp_path / "ds.v2"
    assert pz(["convert", str(dataset_dir), "--to", "zarr", "--out", str(out),
               "--episodes-per-shard", "2", "--no-progress"]) == 0
    ds = pz_dataset.open(out)
    assert len({e.shard for e in ds.entries}) == 3 and len(ds) == 6
    assert json.loads(capsys.readouterr().out)["written"] == 6
    mcap = tmp_path / "m"
    assert pz(["convert", str(dataset_dir), "--to", "mcap", "--out", str(mcap), "--index", "0",
               "--no-viewing", "--no-progress"]) == 0
    assert len(list(mcap.glob("*.mcap"))) == 1
    from pz_dataset.convert import check_options

    with pytest.raises(ValueError, match="viewing applies to --to mcap only"):
        check_options("zarr", tmp_path / "z", viewing=True)  # given, even as True
    check_options("mcap", tmp_path / "z", viewing=True, episodes_per_shard=None)
