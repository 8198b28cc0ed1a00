"""tapnet's TAPVid-3D layout: ``pz convert --to tapvid3d --layout tapnet``, the split
lists and their reader.

The check of the converted tree is an independent reader written from what tapnet's
``tapnet/tapvid3d/evaluation/evaluate_model.py`` and README document (folder per
source, file names from the split lists, the keys it loads, their shapes and dtypes,
the JPEG of frame 0 it decodes for the image size, ``queries_xyt[..., ::-1]`` as
(t, y, x)); tests/benchmarks/test_tapnet_eval.py runs tapnet's own code where it is
importable.
"""

from __future__ import annotations

import io
import json
import os

import numpy as np
import pytest
from PIL import Image

from pz_dataset.cli import main as pz
from pz_dataset.errors import FormatError
from pz_dataset.io.reader import open_dataset
from pz_dataset.tapvid3d_layout import (
    MINIVAL_SIZE,
    SPLITS_FILE,
    TapnetLayoutError,
    assign_splits,
    clip_paths,
    read_splits,
    split_files,
    write_splits,
)
from pz_dataset.untrusted import InvalidName

#: the keys evaluate_model.py loads from a ground-truth clip
TAPNET_GT_KEYS = ("images_jpeg_bytes", "queries_xyt", "tracks_XYZ", "visibility",
                  "fx_fy_cx_cy")


def _convert(dataset_dir, out, *extra) -> int:
    return pz(["convert", str(dataset_dir), "--to", "tapvid3d", "--layout", "tapnet",
               "--out", str(out), "--max-points", "30", "--no-progress", *extra])


def test_convert_writes_tapnets_layout(dataset_dir, tmp_path, capsys):
    out = tmp_path / "tapvid3d_dataset"
    assert _convert(dataset_dir, out, "--minival-size", "2") == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ds = open_dataset(str(dataset_dir))
    ids = [e.episode_id for e in ds.entries]
    assert {e.category for e in ds.entries} == {"rigid"}  # the fixture's one category
    assert line == {"out": str(out), "to": "tapvid3d", "written": len(ids), "skipped": 0,
                    "minival": 2, "full_eval": len(ids) - 2}
    # the tree: one folder per source (category), the split lists beside them
    assert sorted(os.listdir(out)) == ["rigid", SPLITS_FILE]
    assert sorted(os.listdir(out / "rigid")) == sorted(f"{i}.npz" for i in ids)
    doc = json.loads((out / SPLITS_FILE).read_text())
    assert doc == {"version": 1, "minival": {"rigid": [f"{i}.npz" for i in ids[:2]]},
                   "full_eval": {"rigid": [f"{i}.npz" for i in ids[2:]]}}
    # read as evaluate_model.py reads it: per source, the split's names, each file's keys
    for split in ("minival", "full_eval"):
        for source, names in doc[split].items():
            for name in names:
                ep = ds[name.removesuffix(".npz")]
                with open(out / source / name, "rb") as f, np.load(f) as z:  # no pickles
                    assert set(TAPNET_GT_KEYS) <= set(z.files)
                    jpeg = z["images_jpeg_bytes"]
                    xyz, vis = z["tracks_XYZ"], z["visibility"]
                    q, intr = z["queries_xyt"], z["fx_fy_cx_cy"]
                T = ep.tracks.shape[0]
                assert jpeg.shape == (T,) and jpeg.dtype.kind == "S"
                assert xyz.shape == (T, 30, 3) and xyz.dtype == np.float64
                assert vis.shape == (T, 30) and vis.dtype == bool
                assert q.shape == (30, 3) and intr.shape == (4,)
                with Image.open(io.BytesIO(jpeg[0])) as im:  # the size it scales K by
                    assert np.asarray(im.convert("RGB")).shape[:2] == ep.rgb.shape[1:3]
                # queries_xyt[..., ::-1] is (t, y, x): a frame index where the point is
                # visible and the pixel of its projection there
                t, y, x = q[..., ::-1].T
                assert np.array_equal(t, np.round(t)) and t.min() >= 0 and t.max() < T
                ti = t.astype(int)
                n = np.arange(30)
                assert vis[ti, n].all()
                p = xyz[ti, n]
                np.testing.assert_allclose(intr[0] * p[:, 0] / p[:, 2] + intr[2], x, atol=1e-6)
                np.testing.assert_allclose(intr[1] * p[:, 1] / p[:, 2] + intr[3], y, atol=1e-6)
    assert not [p for p in out.rglob("*") if p.name.startswith(".tmp-")]
    # our reader of the layout agrees
    assert [p.name for p in split_files(out, "minival")["rigid"]] == doc["minival"]["rigid"]
    assert read_splits(out).sources == ("rigid",)


def test_default_minival_size_is_tapnets_and_a_rerun_lists_what_it_wrote(dataset_dir, tmp_path):
    out = tmp_path / "t"
    assert _convert(dataset_dir, out) == 0
    lists = read_splits(out)
    n = len(open_dataset(str(dataset_dir)))
    assert MINIVAL_SIZE == 50 and len(lists.files("minival", "rigid")) == n
    assert lists.files("full_eval", "rigid") == ()
    first = lists.files("minival", "rigid")[0]
    assert _convert(dataset_dir, out, "--index", "1", "--minival-size", "0") == 0
    lists = read_splits(out)
    assert lists.files("minival", "rigid") == ()
    assert len(lists.files("full_eval", "rigid")) == 1
    assert (out / "rigid" / first).is_file()  # an earlier clip stays, in no list


def test_options_that_do_not_apply_are_refused(dataset_dir, tmp_path):
    for args in (["--to", "mcap", "--layout", "tapnet"],
                 ["--to", "tapvid3d", "--minival-size", "3"],
                 ["--to", "tapvid3d", "--layout", "flat", "--minival-size", "3"],
                 ["--to", "tapvid3d", "--layout", "tapnet", "--minival-size", "-1"]):
        out = tmp_path / "x"
        assert pz(["convert", str(dataset_dir), "--out", str(out), "--no-progress",
                   *args]) == 2, args
        assert not out.exists(), args


def test_assign_splits_keeps_order_and_is_disjoint():
    lists = assign_splits({"a": ["1.npz", "2.npz", "3.npz"], "b": ["9.npz"]}, minival_size=2)
    assert lists.files("minival", "a") == ("1.npz", "2.npz")
    assert lists.files("full_eval", "a") == ("3.npz",)
    assert lists.files("minival", "b") == ("9.npz",) and lists.files("full_eval", "b") == ()
    assert lists.sources == ("a", "b")
    with pytest.raises(ValueError, match="twice"):
        assign_splits({"a": ["1.npz", "1.npz"]})
    with pytest.raises(ValueError, match="minival_size"):
        assign_splits({}, minival_size=-1)
    with pytest.raises(ValueError, match="unknown split"):
        lists.files("test", "a")


def test_clip_paths_refuse_names_that_could_be_paths_and_links(tmp_path):
    assert clip_paths(tmp_path, {"e1": "rigid"}) == {"e1": tmp_path / "rigid" / "e1.npz"}
    for source in ("../up", "a/b", ".hidden", ""):
        with pytest.raises(InvalidName, match="source"):
            clip_paths(tmp_path, {"e1": source})
    with pytest.raises(InvalidName, match="episode id"):
        clip_paths(tmp_path, {"../e1": "rigid"})
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "linked").symlink_to(elsewhere)
    with pytest.raises(InvalidName, match="symbolic link"):
        clip_paths(tmp_path, {"e1": "linked"})
    (tmp_path / "rigid").mkdir()
    (tmp_path / "rigid" / "e2.npz").symlink_to(elsewhere / "x.npz")
    with pytest.raises(InvalidName, match="symbolic link"):
        clip_paths(tmp_path, {"e2": "rigid"})


@pytest.mark.parametrize(("doc", "match"), [
    ("not json", "not valid JSON"),
    ("[]", "must be a JSON object"),
    ('{"minival": {}}', "'full_eval' must be an object"),
    ('{"minival": [], "full_eval": {}}', "'minival' must be an object"),
    ('{"minival": {"../x": []}, "full_eval": {}}', "source"),
    ('{"minival": {"a": "b.npz"}, "full_eval": {}}', "must be a list"),
    ('{"minival": {"a": ["../b.npz"]}, "full_eval": {}}', "file name"),
    ('{"minival": {"a": ["b.txt"]}, "full_eval": {}}', "must end with .npz"),
    ('{"minival": {"a": ["b.npz"]}, "full_eval": {"a": ["b.npz"]}}', "listed twice"),
    ('{"version": 2, "minival": {}, "full_eval": {}}', "newer"),
    ('{"version": "1", "minival": {}, "full_eval": {}}', "positive integer"),
])
def test_read_splits_names_what_is_wrong(tmp_path, doc, match):
    (tmp_path / SPLITS_FILE).write_text(doc)
    with pytest.raises(TapnetLayoutError, match=match) as err:
        read_splits(tmp_path)
    assert isinstance(err.value, FormatError) and SPLITS_FILE in str(err.value)


def test_split_files_list_every_missing_or_linked_clip(tmp_path):
    with pytest.raises(TapnetLayoutError, match="missing"):
        read_splits(tmp_path)
    write_splits(tmp_path, assign_splits({"a": ["1.npz", "2.npz"], "b": ["3.npz"]}))
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "1.npz").write_bytes(b"x")
    (tmp_path / "a" / "2.npz").symlink_to(tmp_path / "a" / "1.npz")
    with pytest.raises(TapnetLayoutError, match="2 problem") as err:
        split_files(tmp_path, "minival")
    assert err.value.problems == [
        f"{tmp_path / 'a' / '2.npz'}: not a regular file (links are not followed)",
        f"{tmp_path / 'b'}: missing"]
    (tmp_path / "b").mkdir()
    with pytest.raises(TapnetLayoutError, match="3.npz: listed in minival but missing"):
        split_files(tmp_path, "minival", ["b"])
    with pytest.raises(TapnetLayoutError, match="no clip in full_eval"):
        split_files(tmp_path, "full_eval", ["a"])
    with pytest.raises(TapnetLayoutError, match="'c' is in no split list .they name a, b"):
        split_files(tmp_path, "minival", ["c"])
    (tmp_path / "a" / "2.npz").unlink()
    (tmp_path / "a" / "2.npz").write_bytes(b"y")
    assert {s: [p.name for p in ps] for s, ps in split_files(tmp_path, "minival",
                                                              ["a", "a"]).items()} \
        == {"a": ["1.npz", "2.npz"]}
    os.remove(tmp_path / SPLITS_FILE)
    (tmp_path / SPLITS_FILE).symlink_to(tmp_path / "a" / "1.npz")
    with pytest.raises(TapnetLayoutError, match="link"):
        read_splits(tmp_path)


def _set_category(data, category: str) -> str:
    """Give the first manifest entry another category; returns its episode id."""
    lines = (data / "manifest.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    row["category"] = category
    lines[1] = json.dumps(row)
    (data / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    return row["episode_id"]


def test_a_category_that_could_be_a_path_writes_nothing(dataset_copy, tmp_path, caplog):
    _set_category(dataset_copy, "../up")
    out = tmp_path / "t"
    assert _convert(dataset_copy, out) == 2
    assert "source (category) '../up'" in caplog.text
    assert not out.exists() and not (tmp_path / "up").exists()


def test_a_category_other_than_the_episodes_is_refused(dataset_copy, tmp_path, caplog):
    episode_id = _set_category(dataset_copy, "articulated")
    out = tmp_path / "t"
    assert _convert(dataset_copy, out) == 1
    assert f"{episode_id}: the manifest says category 'articulated'" in caplog.text
    assert not (out / SPLITS_FILE).exists()


def test_a_linked_splits_file_is_refused_before_any_clip(dataset_dir, tmp_path, caplog):
    out = tmp_path / "t"
    out.mkdir()
    (out / SPLITS_FILE).symlink_to(tmp_path / "elsewhere.json")
    assert _convert(dataset_dir, out) == 2
    assert "symbolic link" in caplog.text
    assert sorted(os.listdir(out)) == [SPLITS_FILE] and not (tmp_path / "elsewhere.json").exists()
