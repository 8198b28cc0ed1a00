"""The `pz` command's conventions: results-only stdout, fast lazy parsers, one way to
name the dataset, episodes and outputs, errors that say what exists."""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
from pathlib import Path

import pytest

from pz_dataset import cli
from pz_dataset.cli_common import add_dataset_argument, add_out_option, check_out, plain_text

SMALL = ["--set", "observer.camera.height=40", "--set", "observer.camera.width=48",
         "--set", "num_frames=5", "--set", "observer.gates.min_points=30"]


def run_pz(*args, module: str = "pz_dataset") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *map(str, args)],
                          capture_output=True, text=True)


def _assert_only_result(proc: subprocess.CompletedProcess) -> dict:
    """stdout is exactly one JSON line; stderr has no banner and no carriage returns."""
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout
    result = json.loads(proc.stdout)
    assert "\r" not in proc.stderr  # no progress bar into a pipe (a log file)
    for noise in ("Warp ", "Module ", "CUDA driver", "initialized:"):
        assert noise not in proc.stdout + proc.stderr, proc.stderr
    return result


def test_generate_test_scene_prints_only_its_result(tmp_path):
    out = tmp_path / "d"
    proc = run_pz("generate", "test-scene", "--out", out, "--num-episodes", 2, "--seed", 1,
                  "--workers", 2, *SMALL)
    result = _assert_only_result(proc)
    assert result["out"] == str(out) and result["written"] == 2 and result["failed"] == 0


def test_generate_cloth_with_workers_prints_only_its_result(tmp_path):
    """Warp starts in every worker process without a banner, module lines or the
    missing-driver warning."""
    out = tmp_path / "c"
    proc = run_pz("generate", "cloth", "--out", out, "--num-episodes", 2, "--seed", 0,
                  "--workers", 2, "--set", "garment.target_vertices=100",
                  "--set", "observer.camera.height=48", "--set", "observer.camera.width=48",
                  "--set", "observer.gates.min_points=30")
    result = _assert_only_result(proc)
    assert result["written"] + result["failed"] == 2 and result["written"] >= 1


def test_json_outputs_parse_and_carry_their_keys(dataset_dir, tmp_path, capsys):
    assert cli.main(["info", str(dataset_dir), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["episodes"] == 6 and sum(info["splits"].values()) == 6
    assert {"url", "format_version", "groups", "total"} <= set(info)
    assert info["groups"][0]["category"] == "rigid" and info["total"]["episodes"] == 6

    assert cli.main(["validate", str(dataset_dir), "--json", "--no-arrays"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is True and report["errors"] == 0 and report["problems"] == []
    assert report["episodes_checked"] == 0  # --no-arrays checks no episode's arrays

    assert cli.main(["stats", str(dataset_dir), "--out", str(tmp_path / "s"), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert sorted(Path(p).name for p in stats["files"]) == ["motion.png", "points.png",
                                                            "visibility.png"]

    assert cli.main(["bench", "models", "--json"]) == 0
    models = json.loads(capsys.readouterr().out)["models"]
    assert {"static", "nearest-track"} <= {m["name"] for m in models}
    assert all(":" in m["factory"] for m in models)


def test_info_table_has_split_counts(dataset_dir, capsys):
    assert cli.main(["info", str(dataset_dir)]) == 0
    out = capsys.readouterr().out
    split_line = next(line for line in out.splitlines() if line.startswith("splits:"))
    assert sum(int(tok.rstrip(",")) for tok in split_line.split()[2::2]) == 6


def _modules_after(code: str) -> set[str]:
    proc = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                           "print(json.dumps(sorted(sys.modules)))"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


HEAVY = {"torch", "warp", "newton", "mujoco", "scipy", "matplotlib", "zarr"}


def test_top_level_help_imports_no_plugin_and_nothing_heavy():
    mods = _modules_after("from pz_dataset.cli import build_parser\n"
                          "p = build_parser(['--help']); p.format_help()")
    assert not (HEAVY | {"numpy"}) & mods
    assert not {"generators", "benchmarks", "pz_train", "reference_model"} & mods


@pytest.mark.parametrize("command", ["generate", "train", "bench", "sheet"])
def test_plugin_parsers_build_and_format_help_without_torch_or_simulators(command):
    mods = _modules_after(
        "from pz_dataset.cli import build_parser\n"
        f"p = build_parser([{command!r}])\n"
        f"sub = next(a for a in p._actions if hasattr(a, 'choices') and a.choices)\n"
        f"sub.choices[{command!r}].format_help()")
    assert not {"torch", "warp", "newton", "mujoco"} & mods


def test_version_and_python_m(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    from pz_dataset.version import __version__

    assert capsys.readouterr().out.strip() == f"pz {__version__}"
    proc = run_pz("--help")
    assert proc.returncode == 0 and "COMMAND" in proc.stdout and "generate" in proc.stdout


def _walk(parser: argparse.ArgumentParser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _walk(sub)


def test_every_help_shows_defaults_and_no_markup():
    parser = cli.build_parser()
    helps = {p.prog: " ".join(p.format_help().split()) for p in _walk(parser)}
    assert {"pz info", "pz bench run", "pz generate cloth", "pz train"} <= set(helps)
    for prog, text in helps.items():
        assert "``" not in text and ":data:`" not in text and ":func:`" not in text, prog
    assert "(default: 80)" in helps["pz show"]
    assert "(default: test)" in helps["pz bench run"]
    assert "(default: 8)" in helps["pz generate test-scene"]
    assert "config keys (--set KEY=VALUE): num_frames = 10" in helps["pz generate cloth"]
    assert plain_text("see ``x`` and :data:`Y`") == "see x and Y"


@pytest.mark.parametrize("argv,verbose,quiet", [
    (["info", "D", "-v"], 1, False), (["-v", "info", "D"], 1, False),
    (["info", "D", "-vv"], 2, False), (["info", "D", "--quiet"], 0, True),
    (["bench", "models", "-q"], 0, True), (["-q", "bench", "models"], 0, True),
    (["bench", "run", "D", "--model", "m", "--out", "r.json", "-v"], 1, False)])
def test_log_options_after_the_subcommand(argv, verbose, quiet):
    args = cli.build_parser(argv).parse_args(argv)
    assert (args.verbose, args.quiet) == (verbose, quiet)


def test_dataset_is_positional_everywhere_and_data_flag_warns(caplog):
    parser = cli.build_parser()
    for argv in (["info", "D"], ["validate", "D"], ["show", "D"], ["stats", "D", "--out", "o"],
                 ["convert", "D", "--to", "mcap", "--out", "o"],
                 ["export", "usd", "D", "--out", "o.usda"], ["repair", "D"],
                 ["bench", "run", "D", "--model", "m", "--out", "r.json"],
                 ["bench", "predict", "D", "--model", "m", "--out", "p.zarr"],
                 ["bench", "score", "D", "P", "--out", "r.json"],
                 ["bench", "split", "D", "--out", "s.json"], ["train", "D"]):
        assert parser.parse_args(argv).data == "D", argv
    with caplog.at_level(logging.WARNING):
        args = parser.parse_args(["bench", "run", "--model", "m", "--data", "D", "--out",
                                  "r.json"])
    assert args.data == "D" and "--data is deprecated" in caplog.text
    assert not hasattr(args, "_data_flag") and not hasattr(args, "_data_positional")
    plain = argparse.ArgumentParser()  # a plain parser (a plugin's own tests) works too
    add_dataset_argument(plain)
    assert plain.parse_args(["D"]).data == "D" and plain.parse_args(["--data", "E"]).data == "E"
    assert plain.parse_args([]).data is None
    old = parser.parse_args(["bench", "score", "P", "--data", "D", "--out", "r.json"])
    assert (old.data, old.predictions) == ("D", "P")
    with pytest.raises(SystemExit):
        parser.parse_args(["info", "D", "--data", "E"])  # given twice, differently
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "run", "--model", "m", "--out", "r.json"])  # no DATA
    assert parser.parse_args(["train"]).data is None  # optional: the config may name it


def test_episode_and_index_select_and_errors_say_what_exists(dataset_dir, tmp_path, caplog):
    from pz_dataset import open_dataset

    ids = open_dataset(dataset_dir).episode_ids
    png = tmp_path / "a.png"
    assert cli.main(["show", str(dataset_dir), "--index", "2", "--out", str(png)]) == 0
    for argv in (["show", str(dataset_dir), "--index", "9", "--out", str(png)],
                 ["export", "usd", str(dataset_dir), "--index", "9", "--out",
                  str(tmp_path / "e.usda")]):
        caplog.clear()
        assert cli.main(argv) == 2
        assert "out of range" in caplog.text and "indices 0 to 5" in caplog.text
        assert "splits:" in caplog.text and "rigid (test_scene 6)" in caplog.text
    caplog.clear()
    assert cli.main(["show", str(dataset_dir), "--episode", "nope", "--out", str(png)]) == 2
    assert "no episode 'nope'" in caplog.text and ids[0] in caplog.text
    parser = cli.build_parser()
    args = parser.parse_args(["convert", "D", "--to", "mcap", "--out", "o", "--index", "0",
                              "--index", "3"])
    assert args.index == [0, 3]
    with pytest.raises(SystemExit):
        parser.parse_args(["show", "D", "--episode", "x", "--index", "1"])


def test_out_is_checked_as_file_or_folder(dataset_dir, tmp_path, caplog):
    a_file = tmp_path / "f.txt"
    a_file.write_text("x")
    assert cli.main(["stats", str(dataset_dir), "--out", str(a_file)]) == 2
    assert "is a file; this command writes a folder" in caplog.text
    caplog.clear()
    assert cli.main(["export", "usd", str(dataset_dir), "--out", str(tmp_path)]) == 2
    assert "is a folder; this command writes a file" in caplog.text
    caplog.clear()
    assert cli.main(["bench", "run", str(dataset_dir), "--model", "static", "--out",
                     str(tmp_path / "r.txt")]) == 2
    assert "expected a file ending in .json" in caplog.text
    with pytest.raises(ValueError, match="is a file"):
        check_out(a_file, kind="folder")
    check_out("memory://x/results.json", kind="file", suffixes=(".json",))  # URLs: suffix only
    with pytest.raises(ValueError, match="kind must be"):
        add_out_option(argparse.ArgumentParser(), kind="dir", what="x")


def test_empty_split_error_lists_splits_and_the_fix(dataset_dir, tmp_path, caplog):
    from pz_dataset import open_dataset
    from pz_dataset.summary import split_counts

    counts = split_counts(open_dataset(dataset_dir).entries)
    empty = next(s for s in ("test", "val", "train") if s not in counts)
    assert cli.main(["bench", "run", str(dataset_dir), "--model", "static", "--split", empty,
                     "--out", str(tmp_path / "r.json"), "--no-progress"]) == 2
    text = caplog.text
    assert f"no episodes in split '{empty}'" in text
    for split, n in counts.items():
        assert f"{split} {n}" in text and f"--split {split}" in text
    assert "--split all" in text and not (tmp_path / "r.json").exists()
