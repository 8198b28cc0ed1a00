"""Every `pz` subcommand over hostile folders and bad arguments (issue 28, item 9).

Each run must end with the documented exit code (0 success, 1 an error while running
or a failed check, 2 a usage error), one error on one line and no traceback, and
must write nothing outside its ``--out`` (for the commands that write into the
dataset itself, ``pz repair`` and ``pz generate``, outside the dataset): the whole
test folder is snapshotted before and after, without following links, so a write
through a link, a path from an episode id or a deleted link target shows.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import stat
import struct
from pathlib import Path

import google_crc32c
import pytest

from pz_dataset.cli import main as pz
from pz_dataset.io.layout import LOCK_FILE, SHARDS_DIR

DEEP = "[" * 50_000 + "]" * 50_000


def _first_entry(data: Path) -> dict:
    return json.loads((data / "manifest.jsonl").read_text().splitlines()[1])


def _edit_manifest(data: Path, **fields) -> None:
    lines = (data / "manifest.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    row.update(fields)
    text = json.dumps(row)
    for value in fields.values():  # "RAW:<json>": text json.dumps cannot make
        if isinstance(value, str) and value.startswith("RAW:"):
            text = text.replace(json.dumps(value), value[4:])
    lines[1] = text
    (data / "manifest.jsonl").write_text("\n".join(lines) + "\n")


def _bomb(data: Path) -> None:
    """A Zstandard frame of RLE blocks declaring no size (9.6 kB -> 300 MiB) as the first
    rgb chunk of the first episode, with a valid crc32c."""
    e = _first_entry(data)
    array = data / SHARDS_DIR / e["shard"] / "episodes" / e["episode_id"] / "rgb"
    meta = json.loads((array / "zarr.json").read_text())
    meta["codecs"] = [{"name": "bytes"}, {"name": "zstd", "configuration": {"level": 3}},
                      {"name": "crc32c"}]
    (array / "zarr.json").write_text(json.dumps(meta))
    frame = struct.pack("<IB", 0xFD2FB528, 0x00) + bytes([0x58])
    for i in range(2400):
        frame += struct.pack("<I", int(i == 2399) | (1 << 1) | (1 << 17 << 3))[:3] + b"\0"
    (array / "c" / "0" / "0" / "0" / "0").write_bytes(
        frame + struct.pack("<I", google_crc32c.value(frame)))


def _link_shards(data: Path, outside: Path) -> None:
    os.rename(data / SHARDS_DIR, outside / "real-shards")
    (data / SHARDS_DIR).symlink_to(outside / "real-shards")


def _link_lock(data: Path, outside: Path) -> None:
    victim = outside / "victim.txt"
    victim.write_text("precious\n")
    (data / LOCK_FILE).unlink(missing_ok=True)
    (data / LOCK_FILE).symlink_to(victim)


#: hostile folder -> how to make it from a copy of a good dataset (``None``: no dataset)
HOSTILE = {
    "missing": None,
    "a-file": None,
    "empty": None,
    "deep-info": lambda d, o: (d / "info.json").write_text(DEEP),
    "nan-stats": lambda d, o: (d / "stats.json").write_text('{"T": {"min": [NaN]}}'),
    "deep-shard-json": lambda d, o: (d / SHARDS_DIR / _first_entry(d)["shard"]
                                     / "zarr.json").write_text(DEEP),
    "path-id": lambda d, o: _edit_manifest(d, episode_id="../../escape"),
    "abs-id": lambda d, o: _edit_manifest(d, episode_id=str(o / "abs-escape")),
    "path-category": lambda d, o: _edit_manifest(d, category="../../escape"),
    "huge-int": lambda d, o: _edit_manifest(d, N="RAW:1" + "0" * 400),
    "shards-link": _link_shards,
    "lock-link": _link_lock,
    "bomb": lambda d, o: _bomb(d),
}

#: commands that read DATA and write into OUT (a fresh, empty folder)
READERS = {
    "info": ["info", "{data}"],
    "info-json": ["info", "{data}", "--json"],
    "validate": ["validate", "{data}", "--no-progress"],
    "stats": ["stats", "{data}", "--out", "{out}/plots", "--no-progress"],
    "convert-mcap": ["convert", "{data}", "--to", "mcap", "--out", "{out}/mcap",
                     "--no-progress"],
    "convert-zarr": ["convert", "{data}", "--to", "zarr", "--out", "{out}/zarr",
                     "--no-progress"],
    "convert-tapvid3d": ["convert", "{data}", "--to", "tapvid3d", "--out", "{out}/clips",
                         "--no-progress"],
    "convert-rerun": ["convert", "{data}", "--to", "rerun", "--out", "{out}/rrd",
                      "--no-progress"],
    "convert-tapnet": ["convert", "{data}", "--to", "tapvid3d", "--layout", "tapnet",
                       "--out", "{out}/t3d", "--no-progress"],
    "convert-rgbd": ["convert", "{data}", "--to", "rgbd", "--depth-mm", "--out", "{out}/rec",
                     "--no-progress"],
    # a dataset folder is no folder of recordings: its "shards" has no episode.json
    "import-rgbd": ["import", "rgbd", "{data}", "--out", "{out}/imported", "--no-progress"],
    "export-usd": ["export", "usd", "{data}", "--out", "{out}/ep.usdc"],
    "show": ["show", "{data}", "--out", "{out}/sheet.png"],
    "bench-run": ["bench", "run", "{data}", "--model", "static", "--split", "all",
                  "--samples", "1", "--out", "{out}/r.json", "--no-progress"],
    "bench-predict": ["bench", "predict", "{data}", "--model", "static", "--split", "all",
                      "--samples", "1", "--out", "{out}/p.zarr", "--no-progress"],
    "bench-split": ["bench", "split", "{data}", "--split", "all", "--name", "x",
                    "--out", "{out}/s.json"],
}
#: commands that write into DATA itself
WRITERS = {
    "repair": ["repair", "{data}"],
    "generate": ["generate", "test-scene", "--out", "{data}", "--num-episodes", "1",
                 "--seed", "9", "--set", "num_frames=6", "--set",
                 "observer.camera.height=48", "--set", "observer.camera.width=64",
                 "--no-progress"],
}
#: what no reader can read: a missing or malformed dataset, ids that are paths
UNREADABLE = {"missing", "a-file", "empty", "deep-info", "path-id", "abs-id", "huge-int"}
#: the readers that read episodes' arrays or their shard's metadata
ARRAY_READERS = {"validate", "stats", "convert-mcap", "convert-zarr", "convert-tapvid3d",
                 "convert-tapnet", "convert-rerun", "convert-rgbd", "export-usd", "show",
                 "bench-run", "bench-predict"}


def _must_fail(name: str, kind: str) -> bool:
    """Whether ``name`` must fail on folder ``kind``; the others may also succeed (a
    mendable file, a damage the command does not read: ``pz info`` reads no array)."""
    if name == "repair":  # mends info.json and stats.json whatever they hold
        return kind in UNREADABLE - {"deep-info", "empty"} or kind.endswith("-link")
    if name == "generate":  # creates a missing or empty folder; refuses what it cannot extend
        return kind in UNREADABLE - {"missing", "empty"} or kind.endswith("-link")
    if kind in UNREADABLE or name == "import-rgbd":
        return True
    if kind == "path-category":  # a category names a folder in tapnet's layout only
        return name == "convert-tapnet"
    if (name, kind) in (("export-usd", "bomb"), ("stats", "bomb")):
        return False  # the bomb is an rgb chunk; these read tracks and cameras only
    return name in ARRAY_READERS and kind in ("bomb", "shards-link", "deep-shard-json")


def _snapshot(root: Path, skip: list[Path]) -> dict[str, tuple]:
    """Every entry under ``root`` (links not followed) outside ``skip``: kind, size and a
    digest of regular files, the target of links."""
    out: dict[str, tuple] = {}
    skipped = {os.fspath(p) for p in skip}
    for top, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if os.path.join(top, d) not in skipped]
        for name in dirs + files:
            path = os.path.join(top, name)
            if path in skipped:
                continue
            st = os.lstat(path)
            if stat.S_ISLNK(st.st_mode):
                out[path] = ("link", os.readlink(path))
            elif stat.S_ISREG(st.st_mode):
                with open(path, "rb") as f:
                    out[path] = ("file", st.st_size, hashlib.sha256(f.read()).hexdigest())
            elif stat.S_ISDIR(st.st_mode):
                out[path] = ("dir",)
    return out


def _build(kind: str, good: Path, root: Path) -> tuple[Path, Path]:
    """A hostile folder ``root/data`` (and ``root/outside`` for what it points at)."""
    data, outside = root / "data", root / "outside"
    outside.mkdir(parents=True)
    if kind == "a-file":
        data.write_text("not a dataset\n")
    elif kind == "empty":
        data.mkdir()
    elif kind != "missing":
        shutil.copytree(good, data)
        HOSTILE[kind](data, outside)
    return data, outside


def _run(argv: list[str], caplog, capsys) -> tuple[int, list[str], str, str]:
    caplog.clear()
    capsys.readouterr()
    try:
        rc = pz(argv)
    except SystemExit as exc:  # argparse's usage errors
        rc = exc.code if isinstance(exc.code, int) else 1
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, captured.err
    records = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert not any(r.exc_info for r in records), [r.getMessage() for r in records]
    errors = [r.getMessage() for r in records]
    errors += [ln for ln in captured.err.splitlines() if ": error: " in ln]
    return rc, errors, captured.out, captured.err


def _check_failure(name: str, rc: int, errors: list[str], out: str) -> None:
    assert rc in (1, 2), (name, rc)
    if name == "validate" and rc == 1 and not errors:  # the report lists the problems
        assert "ERROR" in out
        return
    assert len(errors) == 1, errors
    assert "\n" not in errors[0]


@pytest.mark.parametrize("kind", sorted(HOSTILE))
@pytest.mark.parametrize("name", sorted(READERS) + sorted(WRITERS))
def test_every_command_on_every_hostile_folder(dataset_dir, tmp_path, caplog, capsys, kind,
                                               name):
    caplog.set_level(logging.WARNING)
    data, _ = _build(kind, dataset_dir, tmp_path / "world")
    out = tmp_path / "world" / "out"
    out.mkdir()
    writes_data = name in WRITERS
    before = _snapshot(tmp_path, [out] + ([data] if writes_data else []))
    template = (WRITERS | READERS)[name]
    argv = [a.format(data=data, out=out) for a in template]
    rc, errors, stdout, _ = _run(argv, caplog, capsys)
    after = _snapshot(tmp_path, [out] + ([data] if writes_data else []))
    assert after == before, {k: (before.get(k), after.get(k))
                             for k in set(before) | set(after) if before.get(k) != after.get(k)}
    if rc != 0 or _must_fail(name, kind):
        _check_failure(name, rc, errors, stdout)
    if rc != 0 and not writes_data:  # a failed command leaves no partial output
        leftovers = [p for p in out.rglob("*") if p.is_file() and not p.name.endswith(
            (".mcap", ".npz", ".rrd"))]  # per-episode files written before the failure stay
        assert not [p for p in leftovers if p.name.startswith(".tmp-")], leftovers


#: bad arguments: each a usage error (exit 2) found before anything is written
BAD_ARGUMENTS = {
    "no-data": ["info"],
    "unknown-option": ["info", "{data}", "--bogus"],
    "limit-negative": ["bench", "run", "{data}", "--model", "static", "--limit", "-1",
                       "--out", "{out}/r.json"],
    "limit-text": ["bench", "run", "{data}", "--model", "static", "--limit", "x",
                   "--out", "{out}/r.json"],
    "samples-zero": ["bench", "run", "{data}", "--model", "static", "--samples", "0",
                     "--out", "{out}/r.json"],
    "unknown-model": ["bench", "run", "{data}", "--model", "no-such-model",
                      "--out", "{out}/r.json"],
    "num-points-zero": ["bench", "split", "{data}", "--num-points", "0", "--name", "x",
                        "--out", "{out}/s.json"],
    "max-episodes-negative": ["stats", "{data}", "--max-episodes", "-1", "--out",
                              "{out}/plots"],
    "unknown-target": ["convert", "{data}", "--to", "nope", "--out", "{out}/c"],
    "depth-mm-not-rgbd": ["convert", "{data}", "--to", "mcap", "--depth-mm", "--out",
                          "{out}/c"],
    "import-bad-split": ["import", "rgbd", "{data}", "--split", "all", "--out", "{out}/i"],
    "out-is-a-folder": ["bench", "run", "{data}", "--model", "static", "--out", "{out}"],
    "wrong-extension": ["export", "usd", "{data}", "--out", "{out}/ep.txt"],
    "missing-results": ["bench", "table", "{out}/missing.json"],
    "num-episodes-negative": ["generate", "test-scene", "--out", "{out}/g",
                              "--num-episodes", "-3"],
    "workers-zero": ["generate", "test-scene", "--out", "{out}/g", "--num-episodes", "1",
                     "--workers", "0"],
    "unknown-key": ["generate", "test-scene", "--out", "{out}/g", "--num-episodes", "1",
                    "--set", "no_such_key=1"],
    "probability-above-one": ["generate", "rigid", "--out", "{out}/g", "--num-episodes", "1",
                              "--set", "throw_probability=1.5"],
    "probabilities-not-summing": ["generate", "rigid", "--out", "{out}/g",
                                  "--num-episodes", "1", "--set",
                                  "num_objects_probs=[0.9,0.9,0.9]"],
    "unknown-generator": ["generate", "no-such-generator", "--out", "{out}/g"],
    "unknown-episode": ["show", "{data}", "--episode", "no-such-episode", "--out",
                        "{out}/s.png"],
}


@pytest.mark.parametrize("name", sorted(BAD_ARGUMENTS))
def test_bad_arguments_are_usage_errors_that_write_nothing(dataset_dir, tmp_path, caplog,
                                                           capsys, name):
    caplog.set_level(logging.WARNING)
    out = tmp_path / "out"
    out.mkdir()
    before = _snapshot(tmp_path, [])
    argv = [a.format(data=dataset_dir, out=out) for a in BAD_ARGUMENTS[name]]
    rc, errors, _, stderr = _run(argv, caplog, capsys)
    assert rc == 2, (argv, rc, errors)
    assert len(errors) == 1 and "\n" not in errors[0], errors
    assert "usage:" not in stderr  # one line, not argparse's usage block
    assert _snapshot(tmp_path, []) == before
