"""Hostile datasets, part ids (issue 28, item 1): an id or name read from a dataset is
untrusted on every read path, no exporter writes outside ``--out`` or through a link,
and a failed ``pz convert --to zarr`` leaves no dataset behind.

The datasets are real ones (the test-scene generator), edited by hand as a stranger
would: a manifest line, a shard's own entries, an episode's meta or an MCAP file's
record names an id such as ``../../x`` or an absolute path.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import pz_dataset
from pz_dataset import cli
from pz_dataset.convert import ConversionError, convert
from pz_dataset.episode import Episode
from pz_dataset.errors import DatasetFormatError, ShardError
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.mcap_episodes import McapEpisodeError
from pz_dataset.validate import validate_dataset
from tests.factories import small_config
from tests.pz_dataset.faults import run_forked

BAD_IDS = ["../../x", "/abs/target", "a/b", "..", ".hidden", "", "x" * 201, "caf\u00e9",
           "new\nline", "back\\slash", "nul\0byte"]


# -- forging a dataset by hand --------------------------------------------------------

def _lines(d: Path) -> list[dict]:
    return [json.loads(ln) for ln in (d / "manifest.jsonl").read_text().splitlines()]


def _set_manifest(d: Path, i: int, **fields) -> None:
    """Change columns of manifest entry ``i`` (the file written as a stranger would)."""
    rows = _lines(d)
    rows[i + 1].update(fields)
    (d / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def _edit_json(path: Path, edit) -> None:
    node = json.loads(path.read_text())
    edit(node)
    path.write_text(json.dumps(node))


def _set_shard_entry(d: Path, entry: ManifestEntry, **fields) -> None:
    """Change fields of ``entry``'s line in its shard's own entries."""
    def edit(node):
        for e in node["attributes"]["pz"]["entries"]:
            if e["episode_id"] == entry.episode_id:
                e.update(fields)
    _edit_json(d / "shards" / entry.shard / "zarr.json", edit)


def _forge_ids(d: Path, new_ids: dict[int, str]) -> None:
    """Give episode ``i`` the id ``new_ids[i]`` everywhere, consistently: manifest line,
    shard entry, meta, checksums, and the group moved to where
    ``shards/<shard>/episodes/<new id>`` leads, so that a reader that trusts the id
    reads the episode in full."""
    ds = pz_dataset.open(d)
    episodes = {i: (ds.entries[i], ds.read_whole(i)) for i in new_ids}
    for i, new in new_ids.items():
        entry, ep = episodes[i]
        meta = dict(ep.meta, episode_id=new)
        checksum = Episode(meta, ep.arrays()).checksum()
        base = d / "shards" / entry.shard / "episodes"
        dst = Path(os.path.normpath(f"{base}/{new}"))
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(base / entry.episode_id, dst)
        _edit_json(dst / "zarr.json", lambda n, new=new: n["attributes"]["meta"].update(
            episode_id=new))
        _set_shard_entry(d, entry, episode_id=new, checksum=checksum)
        _set_manifest(d, i, episode_id=new, checksum=checksum)


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if not p.is_dir()}


def _one_error(caplog, *needles: str) -> str:
    """The single error a command logged (one line, no traceback), holding every
    needle; the records are cleared for the next command."""
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    caplog.clear()
    assert len(errors) == 1, [r.getMessage() for r in errors]
    message = errors[0].getMessage()
    assert errors[0].exc_info is None and "\n" not in message, message
    for needle in needles:
        assert needle in message, message
    return message


def _row(**over) -> dict:
    row = {"episode_id": "ep-0", "shard": "w0-000000.zarr", "category": "rigid",
           "subtype": "test_scene", "split": "train", "seed": 1, "T": 6, "H": 48, "W": 64,
           "N": 100, "Na": 1, "G": 0, "nbytes": 10, "checksum": "sha256:0"}
    row.update(over)
    return row


# -- the id rule on every parsed entry ------------------------------------------------

@pytest.mark.parametrize("bad", BAD_IDS + [7, None, ["x"]])
def test_manifest_entry_refuses_ids_that_could_be_paths(bad):
    with pytest.raises(DatasetFormatError) as err:
        ManifestEntry.from_dict(_row(episode_id=bad), "D/manifest.jsonl: line 2")
    message = str(err.value)
    assert message.startswith("D/manifest.jsonl: line 2: field 'episode_id'")
    assert "\n" not in message and len(message) < 300


@pytest.mark.parametrize("bad", ["../x.zarr", "/abs/w0.zarr", "w0.json", ".tmp-w0.zarr",
                                 "w0/000000.zarr", ".zarr"])
def test_manifest_entry_refuses_shard_names_that_could_be_paths(bad):
    with pytest.raises(DatasetFormatError, match=r"line 2: field 'shard'"):
        ManifestEntry.from_dict(_row(shard=bad), "line 2")


def test_manifest_entry_takes_valid_ids_and_64_bit_integers():
    e = ManifestEntry.from_dict(_row(episode_id="A-z_0.9", shard="t1.mcap",
                                     seed=(1 << 63) - 1, nbytes=(1 << 63) - 1))
    assert (e.episode_id, e.shard, e.seed) == ("A-z_0.9", "t1.mcap", (1 << 63) - 1)


@pytest.mark.parametrize("column", ["seed", "T", "N", "nbytes"])
@pytest.mark.parametrize("value", [1 << 63, 10**400, 10**5000, -(10**400)],
                         ids=["2**63", "10**400", "10**5000", "-10**400"])
def test_manifest_integer_beyond_64_bits_is_refused_in_one_short_line(column, value):
    with pytest.raises(DatasetFormatError) as err:
        ManifestEntry.from_dict(_row(**{column: value}), "line 2")
    message = str(err.value)
    assert message.startswith(f"line 2: field {column!r}") and "2**63-1" in message
    assert len(message) < 200


@pytest.mark.parametrize("bad", ["caf\u00e9", "x" * 201, "../x"])
def test_writers_refuse_every_id_the_readers_refuse(dataset_dir, tmp_path, bad):
    """One rule on both sides: a dataset the toolkit writes always reads back."""
    from pz_dataset.io.writer import DatasetWriter
    from pz_dataset.schema import SchemaError

    ep = pz_dataset.open(dataset_dir).read_whole(0)
    with DatasetWriter(tmp_path / "ds") as w, pytest.raises(SchemaError, match="ASCII"):
        w.write(Episode(dict(ep.meta, episode_id=bad), ep.arrays()))


def test_readers_refuse_a_dataset_whose_ids_are_paths(dataset_copy, tmp_path, caplog):
    from pz_dataset.loader import SampleReader

    _forge_ids(dataset_copy, {0: "../../x"})
    d = str(dataset_copy)
    with pytest.raises(DatasetFormatError, match=r"line 2: field 'episode_id'"):
        pz_dataset.open(d)
    with pytest.raises(DatasetFormatError, match=r"line 2: field 'episode_id'"):
        SampleReader(d, num_points=32, num_frames=2, image_size=None)
    for argv in (["info", d],
                 ["bench", "run", d, "--model", "static", "--split", "all", "--out",
                  str(tmp_path / "r.json"), "--no-progress"]):
        assert cli.main(argv) == 1
        _one_error(caplog, "manifest.jsonl: line 2: field 'episode_id'",
                   "'../../x'")
    assert not (tmp_path / "r.json").exists()
    report = validate_dataset(d)
    assert [(p.episode, p.field) for p in report.errors] == [("-", "manifest")]
    assert "line 2: field 'episode_id'" in report.errors[0].message


@pytest.mark.parametrize("column", ["T", "nbytes"])
def test_manifest_integer_of_400_digits_is_a_listed_problem(dataset_copy, capsys, caplog,
                                                           column):
    """It raised OverflowError in pz info and pz validate (the JSON parser refuses it
    now, naming the line: load_json reads integers of 64 bits at most)."""
    _set_manifest(dataset_copy, 0, **{column: 10**400})
    assert cli.main(["info", str(dataset_copy)]) == 1
    _one_error(caplog, "manifest.jsonl: line 2", "out of range")
    assert cli.main(["validate", str(dataset_copy), "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "[manifest]" in out and "line 2: integer of 401 digits" in out
    assert "Traceback" not in out


def test_shard_entry_whose_id_is_a_path_is_refused(dataset_copy):
    e = pz_dataset.open(dataset_copy).entries[0]
    _set_shard_entry(dataset_copy, e, episode_id="/abs/target")
    ds = pz_dataset.open(dataset_copy)  # the manifest is fine; the shard is not
    with pytest.raises(ShardError, match=r"field 'episode_id': episode id '/abs/target'"):
        ds[0].meta  # noqa: B018 (opening the episode reads its shard's entries)
    report = validate_dataset(str(dataset_copy), check_arrays=False)
    assert any(p.field == "shard" and e.shard in p.message
               and "episode id '/abs/target' must be" in p.message for p in report.errors)


def test_shard_entry_whose_shard_name_is_a_path_is_refused(dataset_copy):
    e = pz_dataset.open(dataset_copy).entries[0]
    _set_shard_entry(dataset_copy, e, shard="../../elsewhere.zarr")
    report = validate_dataset(str(dataset_copy), check_arrays=False)
    assert any(p.field == "shard" and "field 'shard'" in p.message for p in report.errors)


@pytest.mark.parametrize("meta_id", ["/abs/target", "test-scene-s0-000001"])
def test_episode_meta_naming_another_id_is_refused(dataset_copy, meta_id):
    ds = pz_dataset.open(dataset_copy)
    e = ds.entries[0]
    group = dataset_copy / "shards" / e.shard / "episodes" / e.episode_id / "zarr.json"
    _edit_json(group, lambda n: n["attributes"]["meta"].update(episode_id=meta_id))
    with pytest.raises(ShardError, match=f"its meta's episode_id is {meta_id!r}"):
        pz_dataset.open(dataset_copy)[0].meta  # noqa: B018
    report = validate_dataset(str(dataset_copy))
    assert any(p.episode == e.episode_id and f"episode_id is {meta_id!r}" in p.message
               for p in report.errors)


# -- MCAP episodes ---------------------------------------------------------------------

def _forged_mcap(dataset_dir: Path, folder: Path, name: str, episode_id: str | None) -> Path:
    """An MCAP episode file written by the toolkit's own writer, for an episode whose
    meta says ``episode_id`` (the writer's structure check skipped, as a stranger's
    tool would)."""
    from pz_dataset.io.mcap_episodes import _write_local

    ep = pz_dataset.open(dataset_dir).read_whole(0)
    meta = dict(ep.meta, episode_id=episode_id or ep.episode_id)
    forged = Episode(meta, ep.arrays())
    folder.mkdir(parents=True, exist_ok=True)
    _write_local(forged, str(folder / name), False, forged.checksum())
    return folder / name


def test_mcap_episode_whose_id_is_a_path_is_refused(dataset_dir, tmp_path, caplog):
    target = tmp_path / "abs" / "target"
    folder = tmp_path / "episodes"
    _forged_mcap(dataset_dir, folder, "innocent.mcap", str(target))
    with pytest.raises(McapEpisodeError, match="field 'episode_id'"):
        pz_dataset.open(folder)
    report = validate_dataset(str(folder))
    assert [(p.episode, p.field) for p in report.errors] == [("innocent.mcap", "shard")]
    assert "field 'episode_id'" in report.errors[0].message
    before = _files(tmp_path)
    out = tmp_path / "a" / "b" / "out"
    assert cli.main(["convert", str(folder), "--to", "tapvid3d", "--out", str(out),
                     "--no-progress"]) == 1
    _one_error(caplog, "innocent.mcap", "field 'episode_id'")
    assert _files(tmp_path) == before and not target.with_suffix(".npz").exists()


def test_mcap_file_name_must_follow_the_id_rule(dataset_dir, tmp_path):
    folder = tmp_path / "episodes"
    _forged_mcap(dataset_dir, folder, "ok.mcap", None)
    assert len(pz_dataset.open(folder)) == 1
    os.rename(folder / "ok.mcap", folder / "not ok.mcap")
    with pytest.raises(McapEpisodeError, match="shard name 'not ok.mcap' must be"):
        pz_dataset.open(folder)


def test_mcap_record_naming_another_id_than_its_meta_is_refused(dataset_dir, tmp_path):
    from pz_dataset.io.mcap_episodes import _write_local

    class Forged(Episode):  # the record's id is the episode's id property
        episode_id = "someone-else"

    ep = pz_dataset.open(dataset_dir).read_whole(0)
    forged = Forged(dict(ep.meta), ep.arrays())
    folder = tmp_path / "episodes"
    folder.mkdir()
    _write_local(forged, str(folder / "f.mcap"), False, forged.checksum())
    with pytest.raises(McapEpisodeError, match="says episode_id 'someone-else', its meta"):
        pz_dataset.open(folder)


def test_mcap_record_with_huge_integers_is_malformed(dataset_dir, tmp_path):
    """The record's JSON is read bounded: a 400-digit seed is one line, not a number."""
    folder = tmp_path / "episodes"
    ep = pz_dataset.open(dataset_dir).read_whole(0)
    from pz_dataset.io.mcap_episodes import _write_local

    forged = Episode(dict(ep.meta, seed=10**400), ep.arrays())
    folder.mkdir()
    _write_local(forged, str(folder / "big.mcap"), False, forged.checksum())
    with pytest.raises(McapEpisodeError, match="big.mcap.*integer of 401 digits"):
        pz_dataset.open(folder)


# -- exporters: nothing outside --out, nothing through a link ----------------------------

@pytest.mark.parametrize("to", ["tapvid3d", "rerun"])
def test_convert_of_path_ids_writes_nothing_outside_out(dataset_copy, tmp_path, to):
    """The attack of the issue, run as a user runs ``pz``: these wrote <id>.npz /
    <id>.rrd where the id pointed (``../../x``, an absolute path), overwriting what
    was there."""
    if to == "rerun":
        pytest.importorskip("rerun")
    _forge_ids(dataset_copy, {0: "../../x", 1: str(tmp_path / "abs" / "target")})
    out = tmp_path / "a" / "b" / "out"
    out.parent.mkdir(parents=True)
    before = _files(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "pz_dataset", "convert", str(dataset_copy),
                           "--to", to, "--out", str(out), "--no-progress"],
                          capture_output=True, text=True)
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.startswith("ERROR pz: ") and proc.stderr.count("\n") == 1, proc.stderr
    assert "line 2: field 'episode_id': episode id '../../x'" in proc.stderr
    assert _files(tmp_path) == before  # nothing anywhere, --out included


def test_output_paths_refuse_ids_that_leave_out(tmp_path):
    """Entries made in code skip the manifest's checks: the exporter checks again."""
    from pz_dataset.convert import output_paths
    from pz_dataset.io.layout import Location
    from pz_dataset.untrusted import InvalidName

    good = ManifestEntry.from_dict(_row())
    assert output_paths(Location(tmp_path), [good], ".npz") == {
        "ep-0": str(tmp_path / "ep-0.npz")}
    for bad in ("../../x", "/abs/target", "a/b", ".."):
        entry = ManifestEntry(**{**_row(), "episode_id": bad})
        with pytest.raises(InvalidName, match="--out"):
            output_paths(Location(tmp_path), [good, entry], ".npz")


@pytest.mark.parametrize("to, suffix", [("tapvid3d", ".npz"), ("mcap", ".mcap"),
                                        ("rerun", ".rrd")])
def test_convert_refuses_an_output_that_is_a_link(dataset_dir, tmp_path, caplog, to, suffix):
    if to == "rerun":
        pytest.importorskip("rerun")
    ids = pz_dataset.open(dataset_dir).episode_ids
    victim = tmp_path / "victim"
    victim.write_bytes(b"keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / f"{ids[-1]}{suffix}").symlink_to(victim)
    rc = cli.main(["convert", str(dataset_dir), "--to", to, "--out", str(out),
                   "--no-progress"])
    _one_error(caplog, "symbolic link", ids[-1])
    assert rc == 2
    assert victim.read_bytes() == b"keep"
    assert [p.name for p in out.iterdir()] == [f"{ids[-1]}{suffix}"]  # checked up front
    assert (out / f"{ids[-1]}{suffix}").is_symlink()


def _writers():
    """Every exporter that writes one file: (name, suffix, write(episode, path))."""
    from pz_dataset.tapvid3d import episode_to_npz, write_npz

    out = [("tapvid3d", ".npz", lambda ep, p: write_npz(episode_to_npz(ep), p))]
    try:
        from pz_dataset.show import write_sheet, write_video

        out += [("sheet", ".png", write_sheet), ("video", ".mp4", write_video)]
    except ImportError:
        pass
    try:
        from pz_dataset.export.usd import export_usd

        out.append(("usd", ".usda", export_usd))
    except ImportError:
        pass
    try:
        import rerun  # noqa: F401

        from pz_dataset.export.rrd import export_rerun

        out.append(("rerun", ".rrd", export_rerun))
    except ImportError:
        pass
    return out


def test_exporters_never_write_through_a_link(dataset_dir, tmp_path):
    from pz_dataset.untrusted import InvalidName

    ep = pz_dataset.open(dataset_dir).read_whole(0)
    victim = tmp_path / "victim"
    victim.write_bytes(b"keep")
    for name, suffix, write in _writers():  # (their plain writes: test_show, test_usd, ...)
        link = tmp_path / f"{name}{suffix}"
        link.symlink_to(victim)
        with pytest.raises(InvalidName, match="symbolic link"):
            write(ep, link)
        assert link.is_symlink() and victim.read_bytes() == b"keep", name


def test_contact_sheet_never_writes_through_a_link(tmp_path):
    from generators.sheet import contact_sheet
    from generators.test_scene import GENERATOR
    from pz_dataset.untrusted import InvalidName

    victim = tmp_path / "victim.png"
    victim.write_bytes(b"keep")
    link = tmp_path / "sheet.png"
    link.symlink_to(victim)
    with pytest.raises(InvalidName, match="symbolic link"):
        contact_sheet(GENERATOR, small_config(), link)
    assert link.is_symlink() and victim.read_bytes() == b"keep"


@pytest.mark.parametrize("argv, flag", [
    (["show", "{d}", "--out", "{link}.png"], "--out"),
    (["show", "{d}", "--out", "{tmp}/fine.png", "--video", "{link}.mp4"], "--video"),
    (["export", "usd", "{d}", "--out", "{link}.usda"], "--out")])
def test_show_and_export_refuse_a_link_before_writing(dataset_dir, tmp_path, caplog, argv,
                                                      flag):
    victim = tmp_path / "victim"
    victim.write_bytes(b"keep")
    args = [a.format(d=dataset_dir, link=tmp_path / "link", tmp=tmp_path) for a in argv]
    Path(next(a for a in args if a.startswith(str(tmp_path / "link")))).symlink_to(victim)
    assert cli.main(args) == 2
    _one_error(caplog, flag, "symbolic link")
    assert victim.read_bytes() == b"keep" and not (tmp_path / "fine.png").exists()


# -- a failed pz convert --to zarr leaves nothing -----------------------------------------

def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in _files(root)}


def test_failed_convert_to_zarr_leaves_no_new_folder(dataset_copy, tmp_path, caplog):
    _set_manifest(dataset_copy, 0, checksum="sha256:" + "0" * 64)  # a damaged source
    out = tmp_path / "new" / "deeper" / "ds"
    assert cli.main(["convert", str(dataset_copy), "--to", "zarr", "--out", str(out),
                     "--no-progress"]) == 1
    _one_error(caplog, "checksum")
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("fault", ["interrupt:1", "full:2"])
def test_convert_to_zarr_failing_in_the_writer_leaves_no_new_folder(dataset_dir, tmp_path,
                                                                   fault):
    """The writer fails before its first episode is committed (Ctrl-C at its first
    rename, a disk that fills at its second write): the folder it created goes."""
    out = tmp_path / "new" / "ds"
    outcome = run_forked(lambda: convert(dataset_dir, out, to="zarr", progress=False), fault)
    assert outcome.status == 1 and outcome.error
    assert outcome.trace["renames"] or outcome.trace["writes"]  # the writer did start
    assert not (tmp_path / "new").exists()


def test_failed_convert_leaves_an_existing_target_as_it_was(dataset_dir, dataset_copy,
                                                            tmp_path):
    ids = pz_dataset.open(dataset_dir).episode_ids
    target = tmp_path / "target"
    assert convert(dataset_dir, target, to="zarr", episodes=ids[:2],
                   progress=False)["written"] == 2
    before = _tree(target)
    _set_manifest(dataset_copy, 2, checksum="sha256:" + "0" * 64)
    with pytest.raises(ConversionError, match=ids[2]):
        convert(dataset_copy, target, to="zarr", progress=False)
    assert _tree(target) == before
    # nothing to convert: nothing written either (not even a new manifest revision)
    assert convert(dataset_dir, target, to="zarr", episodes=ids[:2], progress=False) == {
        "written": 0, "skipped": 2}
    assert _tree(target) == before


def test_convert_to_zarr_failing_after_an_episode_keeps_it(dataset_copy, tmp_path):
    ids = pz_dataset.open(dataset_copy).episode_ids
    _set_manifest(dataset_copy, 1, checksum="sha256:" + "0" * 64)
    out = tmp_path / "ds"
    with pytest.raises(ConversionError, match=ids[1]):
        convert(dataset_copy, out, to="zarr", progress=False)
    assert pz_dataset.open(out).episode_ids == ids[:1]
    assert validate_dataset(str(out)).ok
