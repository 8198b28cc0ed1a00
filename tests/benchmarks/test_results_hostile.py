"""Hostile results files, split files, checkpoints and entries files (issue 28, item 6).

Results files are real ``pz bench run`` output on the session's small dataset, then
damaged: lists where numbers belong, NaN, 10**400, nesting 50,000 deep, wrong types.
``pz bench table`` refuses each with exit code 2 and one line naming the file and
the key; ``pz bench leaderboard`` skips each with a warning and builds its page from
the good files; a failed or interrupted build leaves no partial site. A checkpoint's
JSON, its safetensors headers, an entries file and a split file get the same rules.
"""

from __future__ import annotations

import json
import logging
import os
import re
import resource
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from benchmarks.leaderboard import build_leaderboard
from benchmarks.results import READABLE_VERSIONS, ResultsFileError, load_results
from benchmarks.splits import SplitFileError, load_split_file, make_split_file, split_hash
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset
from pz_dataset.untrusted import load_json
from pz_train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from pz_train.entries import ENTRY_CONFIG_ENV, entry_config

ROOT = Path(__file__).resolve().parents[2]
DEEP = "[" * 50_000 + "]" * 50_000


@pytest.fixture(scope="module")
def good_dir(dataset_dir, tmp_path_factory) -> Path:
    """Two results files written by ``pz bench run`` (the static and nearest-track entries)."""
    out = tmp_path_factory.mktemp("good")
    for model in ("static", "nearest-track"):
        assert pz(["bench", "run", str(dataset_dir), "--model", model, "--split", "all",
                   "--samples", "2", "--num-points", "32", "--no-progress",
                   "--out", str(out / f"{model}.json")]) == 0
    return out


def _set(obj: dict, path: tuple, value) -> dict:
    obj = json.loads(json.dumps(obj))
    node = obj
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return obj


def _text_with(good: dict, path: tuple, raw: str) -> str:
    """The results' JSON with the value at ``path`` replaced by the JSON text ``raw``."""
    marker = "__RAW__"
    return json.dumps(_set(good, path, marker)).replace(f'"{marker}"', raw)


S = ("summary", "mean", "mde", "overall")
#: name -> (damage: good results dict -> file text, what the message must hold)
DAMAGE = {
    "list-for-number": (lambda g: json.dumps(_set(g, S, [1, 2])),
                        "summary['mean']['mde']['overall'] is not a finite number (a list)"),
    "nan-num-scenes": (lambda g: _text_with(g, ("num_scenes",), "NaN"),
                       "num_scenes is not a finite number (nan)"),
    "nan-value": (lambda g: _text_with(g, S, "NaN"),
                  "summary['mean']['mde']['overall'] is not a finite number (nan)"),
    "infinity": (lambda g: _text_with(g, ("summary", "first", "emd", "rigid"), "-Infinity"),
                 "summary['first']['emd']['rigid'] is not a finite number (-inf)"),
    "float-overflow": (lambda g: _text_with(g, S, "1e999"),
                       "summary['mean']['mde']['overall'] is not a finite number (inf)"),
    "huge-int": (lambda g: _text_with(g, ("num_scenes",), "1" + "0" * 400),
                 "num_scenes is an integer of 401 digits, out of range (64-bit at most)"),
    "deep": (lambda g: _text_with(g, ("card",), DEEP), "JSON nested too deeply"),
    "string-scenes": (lambda g: json.dumps(_set(g, ("num_scenes",), "3")),
                      "num_scenes is not an integer (a string)"),
    "zero-scenes": (lambda g: json.dumps(_set(g, ("num_scenes",), 0)),
                    "num_scenes is 0, not an integer >= 1"),
    "model-number": (lambda g: json.dumps(_set(g, ("model",), 5)),
                     "model is not a string (5)"),
    "summary-list": (lambda g: json.dumps(_set(g, ("summary",), [])),
                     "summary is not an object (a list)"),
    "metric-number": (lambda g: json.dumps(_set(g, ("summary", "mean", "mde"), 0.1)),
                      "summary['mean']['mde'] is not an object (0.1)"),
    "negative": (lambda g: json.dumps(_set(g, S, -0.5)), "mde is never negative"),
    "fraction": (lambda g: json.dumps(_set(g, ("summary", "mean", "tapvid3d_apd"),
                                           {"overall": 1.5})),
                 "summary['mean']['tapvid3d_apd']['overall'] is 1.5; tapvid3d_apd is a "
                 "fraction, at most 1"),
    "bool-samples": (lambda g: json.dumps(_set(g, ("samples",), True)),
                     "samples is not an integer (a boolean)"),
    "bad-hash": (lambda g: json.dumps(_set(g, ("split_hash",), ["ab"])),
                 "split_hash is not a sha256 hex digest (a list)"),
    "card-list": (lambda g: json.dumps(_set(g, ("card",), [1])), "card is not an object"),
    "parameters": (lambda g: json.dumps(_set(g, ("card", "parameters"), {"n": 1})),
                   "card['parameters'] is not a count or a string (an object)"),
    "version": (lambda g: json.dumps(_set(g, ("results_version",), "2")),
                "results_version '2' is not one this toolkit reads"),
    "top-list": (lambda g: "[1, 2, 3]", "top level is a list, not an object"),
    "not-json": (lambda g: '{"model": ', "not valid JSON"),
    "ci-nan": (lambda g: _text_with(g, ("intervals", "ci95", "mean", "mde", "overall", 0),
                                    "NaN"),
               "intervals['ci95']['mean']['mde']['overall'][0] is not a finite number (nan)"),
    "ci-three": (lambda g: json.dumps(_set(g, ("intervals", "ci95", "mean", "mde", "rigid"),
                                           [0.1, 0.2, 0.3])),
                 "intervals['ci95']['mean']['mde']['rigid'] holds 3 values, not 2"),
    "ci-reversed": (lambda g: json.dumps(_set(g, ("intervals", "ci95", "mean", "mde",
                                                  "overall"), [0.3, 0.1])),
                    "intervals['ci95']['mean']['mde']['overall'] is [0.3, 0.1]: lo above hi"),
    "ci-statistic": (lambda g: json.dumps(_set(g, ("intervals", "ci95", "pooled_median"), {})),
                     "intervals['ci95']['pooled_median'] is not a statistic with intervals"),
    "ci-resamples": (lambda g: json.dumps(_set(g, ("intervals", "resamples"), 0)),
                     "intervals['resamples'] is 0, not an integer >= 1"),
    "ci-level": (lambda g: json.dumps(_set(g, ("intervals", "level"), 95)),
                 "intervals['level'] is 95, not a coverage in (0, 1)"),
    "scene-id": (lambda g: json.dumps(_set(g, ("scenes", 0, "episode_id"), 7)),
                 "scenes[0]['episode_id'] is not a string (7)"),
    "scene-errors": (lambda g: json.dumps(_set(g, ("scenes", 1, "errors", "mde"), [])),
                     "scenes[1]['errors']['mde'] is an empty list"),
    "scene-negative": (lambda g: json.dumps(_set(g, ("scenes", 0, "errors", "emd", 1), -1)),
                       "scenes[0]['errors']['emd'][1] is -1; emd is never negative"),
    "scene-medoid": (lambda g: json.dumps(_set(g, ("scenes", 0, "medoid", "mse"), "x")),
                     "scenes[0]['medoid']['mse'] is not a finite number (a string)"),
    "forged-name": (lambda g: json.dumps(_set(g, ("model",), "x |\n| 1 | forged |")),
                    "model 'x |\\n| 1 | forged |' holds a control or format character"),
}


def _good(good_dir: Path) -> dict:
    return json.loads((good_dir / "static.json").read_text())


def test_results_carry_intervals_and_old_files_without_them_load(good_dir, tmp_path):
    from benchmarks.intervals import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_ci, scene_table

    good = _good(good_dir)
    iv = good["intervals"]
    assert (iv["resamples"], iv["seed"], iv["level"]) == (BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED,
                                                          0.95)
    for stat in ("first", "mean", "medoid", "oracle"):
        for metric, groups in good["summary"][stat].items():
            assert set(iv["ci95"][stat][metric]) == set(groups)
            for group, value in groups.items():
                lo, hi = iv["ci95"][stat][metric][group]
                assert lo <= value + 1e-12 and value <= hi + 1e-12, (stat, metric, group)
    # the recorded interval is the bootstrap of the file's own per-scene values
    vals = scene_table(good["scenes"], "mean", "mde")["overall"]
    assert iv["ci95"]["mean"]["mde"]["overall"] == list(bootstrap_ci(
        [vals[k] for k in sorted(vals)]))
    old = {k: v for k, v in good.items() if k != "intervals"}
    (tmp_path / "old.json").write_text(json.dumps(old))
    assert load_results(tmp_path / "old.json")["summary"] == good["summary"]


@pytest.mark.parametrize("name", list(DAMAGE))
def test_table_refuses_a_damaged_results_file(name, good_dir, tmp_path, caplog, capsys):
    damage, message = DAMAGE[name]
    bad = tmp_path / f"{name}.json"
    bad.write_text(damage(_good(good_dir)))
    caplog.set_level(logging.ERROR)
    assert pz(["bench", "table", str(good_dir / "static.json"), str(bad)]) == 2
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "\n" not in errors[0]
    assert errors[0].startswith(f"{bad}: ") and message in errors[0], errors[0]
    assert capsys.readouterr().out == ""  # no table printed from the good file alone
    with pytest.raises(ResultsFileError, match=re.escape(message)):
        load_results(bad)


def test_table_reads_real_results_and_refuses_missing_links_and_large(good_dir, tmp_path,
                                                                       caplog, capsys):
    files = [str(good_dir / "static.json"), str(good_dir / "nearest-track.json")]
    assert pz(["bench", "table", *files]) == 0
    assert "| static-mean |" in capsys.readouterr().out
    assert load_results(files[0]) == json.loads(Path(files[0]).read_text())
    assert pz(["bench", "table", str(tmp_path / "missing.json")]) == 2
    assert f"{tmp_path / 'missing.json'}: no such results file" in caplog.text
    link = tmp_path / "link.json"
    link.symlink_to(files[0])
    assert pz(["bench", "table", str(link)]) == 2
    assert f"{link}: a symbolic link" in caplog.text
    with pytest.raises(ResultsFileError, match="bytes, at most 100 expected"):
        load_results(files[0], max_bytes=100)


def test_table_on_a_fifo_is_refused_at_once(good_dir, tmp_path):
    """Opening a FIFO for reading waits for a writer: the old reader hung here."""
    fifo = tmp_path / "results.json"
    os.mkfifo(fifo)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "pz_dataset", "bench", "table", str(fifo)],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and f"{fifo}: not a regular file" in proc.stderr


def test_readable_versions_include_what_the_harness_writes():
    from benchmarks.harness import RESULTS_VERSION

    assert RESULTS_VERSION in READABLE_VERSIONS


def test_leaderboard_skips_damaged_files_with_a_warning(good_dir, tmp_path, caplog):
    folder = tmp_path / "results"
    folder.mkdir()
    for name in ("static", "nearest-track"):
        (folder / f"{name}.json").write_text((good_dir / f"{name}.json").read_text())
    for name, (damage, _) in DAMAGE.items():
        (folder / f"bad-{name}.json").write_text(damage(_good(good_dir)))
    (folder / ".tmp-1234abcd-half.json").write_text('{"model": "half", "summ')  # being written
    caplog.set_level(logging.WARNING)
    site = tmp_path / "site"
    assert pz(["bench", "leaderboard", str(folder), "--out", str(site)]) == 0
    for name, (_, message) in DAMAGE.items():
        line = next(r.getMessage() for r in caplog.records if f"bad-{name}.json" in
                    r.getMessage())
        assert line.startswith("skipping ") and message in line, line
    assert ".tmp-" not in caplog.text
    assert sorted(os.listdir(site)) == ["index.html", "results.json"]
    data = load_json((site / "results.json").read_bytes(), "results.json")  # no NaN in it
    assert [e["file"] for e in data["entries"]] == ["nearest-track.json", "static.json"]
    page = (site / "index.html").read_text()
    embedded = re.search(r'id="leaderboard-data">(.*?)</script>', page, re.S).group(1)
    assert load_json(embedded, "page") == data


def _site_files(site: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(site.iterdir())}


def test_failed_build_writes_nothing(good_dir, tmp_path, monkeypatch):
    """The page was rendered after results.json was written: a failure while
    rendering left a results.json without its page."""
    import benchmarks.leaderboard as board

    def broken(data):
        raise RuntimeError("renderer failed")

    monkeypatch.setattr(board, "render_page", broken)
    with pytest.raises(RuntimeError, match="renderer failed"):
        build_leaderboard(good_dir, tmp_path / "site")
    assert os.listdir(tmp_path) == []  # no site, no temporary folder
    # an existing site is left as it was
    monkeypatch.undo()
    build_leaderboard(good_dir, tmp_path / "site")
    before = _site_files(tmp_path / "site")
    monkeypatch.setattr(board, "render_page", broken)
    with pytest.raises(RuntimeError):
        build_leaderboard(good_dir, tmp_path / "site")
    assert _site_files(tmp_path / "site") == before


@pytest.mark.parametrize("point", [0, 1])
def test_interrupted_build_leaves_no_partial_site(point, good_dir, tmp_path, monkeypatch):
    """Interrupted at each rename of a rebuild: the site is the old one, or the new
    page beside the old results.json; never a new results.json without its page and
    never a temporary file. A new site appears whole or not at all."""
    from datetime import UTC, datetime

    site = tmp_path / "site"
    build_leaderboard(good_dir, site, built=datetime(2020, 1, 1, tzinfo=UTC))
    old = _site_files(site)
    real_replace, calls = os.replace, []

    def interrupting(src, dst):
        calls.append(Path(dst).name)
        if len(calls) - 1 == point:
            raise KeyboardInterrupt
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", interrupting)
    with pytest.raises(KeyboardInterrupt):
        build_leaderboard(good_dir, site, built=datetime(2021, 1, 1, tzinfo=UTC))
    monkeypatch.undo()
    now = _site_files(site)
    assert sorted(now) == ["index.html", "results.json"]  # and no temporary file
    assert now["results.json"] == old["results.json"]  # results.json is renamed last
    assert calls[-1] == ("index.html", "results.json")[point]
    if point == 0:
        assert now == old

    def no_rename(src, dst):
        raise KeyboardInterrupt

    # a new folder: renamed into place whole, or absent
    monkeypatch.setattr(os, "rename", no_rename)
    with pytest.raises(KeyboardInterrupt):
        build_leaderboard(good_dir, tmp_path / "fresh")
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ["site"]


# --- checkpoints and entries files -------------------------------------------------------

@pytest.fixture()
def ckpt(tmp_path) -> Path:
    """A real checkpoint (save_checkpoint) of a two-tensor model with an optimizer state."""
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.ones(1, 3)).sum().backward()
    opt.step()
    info = {"task": "pointzero", "config": {"data": {"frame": "world"}},
            "metrics": {"loss": float("nan")}, "world_size": 1}
    return save_checkpoint(tmp_path / "run", 5, model_state=model.state_dict(), info=info,
                           optimizer_state=opt.state_dict())


def test_checkpoint_round_trip_writes_nan_as_null(ckpt):
    loaded = load_checkpoint(ckpt)
    assert loaded.step == 5 and loaded.info["metrics"] == {"loss": None}
    assert loaded.optimizer_state()["param_groups"][0]["lr"] == 1e-3


@pytest.mark.parametrize("key, raw, message", [
    ("step", '"five"', "step must be an integer >= 0, not 'five'"),
    ("step", "1" + "0" * 400, "step is an integer of 401 digits, out of range"),
    ("version", "[1]", "version must be an integer >= 0, not [1]"),
    ("version", "2", "checkpoint version 2 is newer than this code"),
    ("task", "7", "task must be a string, not 7"),
    ("config", "[]", "config must be an object, not []"),
    ("config", '{"data": {"frame": ["world"]}}', "config.data.frame must be a string"),
    ("world_size", "0", "world_size must be an integer >= 1, not 0"),
    ("init", '{"new": "head"}', "init.new must be a list of parameter names"),
    ("metrics", "NaN", "metrics is not a finite number (nan)"),
    ("model", DEEP, "JSON nested too deeply"),
])
def test_checkpoint_json_with_wrong_values_is_a_clear_error(ckpt, key, raw, message):
    cfg = ckpt / "config.json"
    cfg.write_text(_text_with(json.loads(cfg.read_text()), (key,), raw))
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(ckpt)
    text = str(err.value)
    assert text.startswith(f"{cfg}: ") and message in text and "\n" not in text, text


def test_checkpoint_latest_cannot_name_a_path(ckpt):
    (ckpt.parent / "latest").write_text("../../elsewhere\n")
    with pytest.raises(CheckpointError, match="does not name a checkpoint folder"):
        load_checkpoint(ckpt.parent.parent)


def _header(path: Path) -> tuple[dict, bytes]:
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    return json.loads(raw[8:8 + n]), raw[8 + n:]


def _with_header(header: dict, data: bytes) -> bytes:
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + data


def test_truncated_or_lying_safetensors_is_refused_without_allocating(ckpt):
    """safetensors checks the header (its length, each tensor's offsets against the
    file, shape times dtype against the offsets) before it maps a tensor."""
    f = ckpt / "model.safetensors"
    original = f.read_bytes()
    header, data = _header(f)
    name = next(k for k in header if k != "__metadata__")
    big = {**header, name: {**header[name], "shape": [1 << 28],
                            "data_offsets": [0, 4 << 28]}}  # claims 1 GiB in a tiny file
    cases = {
        "truncated data": original[:-4],
        "truncated header": original[:20],
        "empty": b"",
        "header length 2**62": struct.pack("<Q", 1 << 62) + original[8:],
        "1 GiB tensor": _with_header(big, data),
        "shape overflow": _with_header({**header, name: {**header[name],
                                                          "shape": [1 << 40, 1 << 40]}}, data),
        "deep header": struct.pack("<Q", len(DEEP)) + DEEP.encode() + data,
    }
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    for what, raw in cases.items():
        f.write_bytes(raw)
        with pytest.raises(CheckpointError) as err:
            load_checkpoint(ckpt)
        assert str(err.value).startswith(f"{f}: not a readable safetensors file ("), what
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak
    assert grown < 200 * 1024, f"peak memory grew by {grown} KiB"


def test_optimizer_metadata_is_checked(ckpt):
    from safetensors.torch import load_file, save_file

    f = ckpt / "optimizer.safetensors"
    tensors = load_file(str(f))
    for meta, message in (({"param_groups": "NaN"}, "param_groups: the top level is not a "
                           "finite number (nan)"),
                          ({"param_groups": DEEP}, "nested too deeply"),
                          ({"param_groups": '{"lr": 1}'}, "must be a list of objects"),
                          ({"param_groups": "[]", "scalars": "[1]"}, "an object of objects")):
        save_file(tensors, str(f), metadata=meta)
        with pytest.raises(CheckpointError, match=re.escape(message)):
            load_checkpoint(ckpt).optimizer_state()
    save_file({"junk": tensors[next(iter(tensors))]}, str(f), metadata={"param_groups": "[]"})
    with pytest.raises(CheckpointError, match="is not named state.<index>.<key>"):
        load_checkpoint(ckpt).optimizer_state()


@pytest.mark.parametrize("suffix, text, message", [
    (".toml", '[e]\nema = "no"\n', "[e]: ema must be true or false, not 'no'"),
    (".toml", "[e]\ncheckpoint = 5\n", "[e]: checkpoint must be a non-empty string, not 5"),
    (".toml", "[e]\nbatch_samples = 1" + "0" * 40 + "\n", "[e]: batch_samples must be an "
     "integer >= 1"),
    (".toml", "[e]\nbatch_samples = nan\n", "batch_samples must be an integer >= 1, not nan"),
    (".toml", "[e]\nx = " + "[" * 50_000 + "]" * 50_000 + "\n", "TOML nested too deeply"),
    (".json", '{"e": {"device": NaN}}', "e['device'] is not a finite number (nan)"),
    (".json", '{"e": ' + DEEP + "}", "JSON nested too deeply"),
    (".json", '{"e": [1]}', "[e] must be a table"),
])
def test_entries_file_values_are_checked(suffix, text, message, tmp_path, monkeypatch):
    path = tmp_path / f"entries{suffix}"
    path.write_text(text)
    monkeypatch.setenv(ENTRY_CONFIG_ENV, str(path))
    with pytest.raises(ValueError) as err:
        entry_config("e")
    assert message in str(err.value) and str(path) in str(err.value), str(err.value)
    assert "\n" not in str(err.value)


def test_entries_file_good_values_pass(tmp_path, monkeypatch):
    path = tmp_path / "entries.toml"
    path.write_text('[e]\ncheckpoint = "runs/e"\nema = false\nbatch_samples = 4\nnote = 1.5\n')
    monkeypatch.setenv(ENTRY_CONFIG_ENV, str(path))
    assert entry_config("e") == {"checkpoint": "runs/e", "ema": False, "batch_samples": 4,
                                 "note": 1.5}


def test_bench_run_with_a_damaged_checkpoint_is_one_line(dataset_dir, ckpt, tmp_path,
                                                         monkeypatch, caplog):
    """A trained entry whose checkpoint's config.json holds a wrong type: exit 1, one
    line naming the file and the key (an int() of a list raised TypeError before)."""
    cfg = ckpt / "config.json"
    cfg.write_text(json.dumps({**json.loads(cfg.read_text()), "version": [1]}))
    entries = tmp_path / "entries.toml"
    entries.write_text(f'[pointzero-reg]\ncheckpoint = "{ckpt}"\ndevice = "cpu"\n')
    for var in ("PZ_CHECKPOINT_REG", "POINTZERO_CHECKPOINT"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv(ENTRY_CONFIG_ENV, str(entries))
    caplog.set_level(logging.ERROR)
    assert pz(["bench", "run", str(dataset_dir), "--model", "pointzero-reg", "--split", "all",
               "--no-progress", "--out", str(tmp_path / "r.json")]) == 1
    assert f"{cfg}: version must be an integer >= 0, not [1]" in caplog.text
    assert not (tmp_path / "r.json").exists()


# --- split files ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pinned(dataset_dir) -> dict:
    return make_split_file(open_dataset(str(dataset_dir)), split="all", num_points=32,
                           samples=2)


def _rehash(split: dict) -> dict:
    split["hash"] = split_hash((e["episode_id"], e["checksum"]) for e in split["episodes"])
    return split


@pytest.mark.parametrize("damage, message", [
    (lambda s: _text_with(s, ("num_points",), "NaN"), "num_points is not a finite number"),
    (lambda s: _text_with(s, ("samples",), "1" + "0" * 400), "samples is an integer of 401"),
    (lambda s: _text_with(s, ("name",), DEEP), "JSON nested too deeply"),
    (lambda s: json.dumps(_set(s, ("num_points",), True)), "num_points must be a positive "
     "integer, not True"),
    (lambda s: json.dumps(_set(s, ("name",), ["x"])), "name must be a string of 1 to 200"),
    (lambda s: json.dumps(_rehash(_set(s, ("episodes", 0, "episode_id"), "../../x"))),
     "episodes[0]: episode id '../../x' must be"),
    (lambda s: json.dumps(_set(s, ("episodes", 0), "ep")), "episodes[0] must be an object"),
])
def test_split_file_values_are_checked(damage, message, pinned, tmp_path):
    path = tmp_path / "split.json"
    path.write_text(damage(pinned))
    with pytest.raises(SplitFileError) as err:
        load_split_file(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value), str(err.value)


def test_split_file_link_is_refused(pinned, tmp_path):
    real = tmp_path / "real.json"
    real.write_text(json.dumps(pinned))
    assert load_split_file(real) == pinned
    (tmp_path / "link.json").symlink_to(real)
    with pytest.raises(SplitFileError, match="a symbolic link"):
        load_split_file(tmp_path / "link.json")


def test_write_results_refuses_nan_and_writes_nothing(tmp_path):
    from benchmarks.harness import write_results

    out = tmp_path / "r.json"
    with pytest.raises(ValueError, match="NaN or infinite"):
        write_results({"summary": {"mde": float("nan")}}, out)
    assert not out.exists() and list(tmp_path.iterdir()) == []
