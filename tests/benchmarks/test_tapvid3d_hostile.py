"""``pz bench tapvid3d`` and the clip reader on hostile files: links, FIFOs, a .npy saved
as .npz, dtypes that are not plain arrays, deflate bombs and archives of many members;
the predictions hash. The clips are real ones (``pz convert --to tapvid3d``)."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import os
import shutil
import threading
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.tapvid3d_score import ClipScoringError, score_clips
from pz_dataset.cli import main as pz
from pz_dataset.tapvid3d import TapVid3DFormatError, read_npz
from pz_dataset.untrusted import LinkRefused
from pz_dataset.untrusted_npz import NpzError, read_npz_bounded

#: bytes of zeros behind a deflate bomb (it deflates to about 1/1000 of this)
BOMB_BYTES = 128 << 20
#: the most bytes a refused bomb may make Python allocate (tracemalloc's peak)
PEAK_LIMIT = 8 << 20


@pytest.fixture(scope="module")
def gt_dir(dataset_dir, tmp_path_factory) -> Path:
    """TAPVid-3D clips of the session dataset (40 points each); read-only."""
    out = tmp_path_factory.mktemp("t3d") / "gt"
    assert pz(["convert", str(dataset_dir), "--to", "tapvid3d", "--out", str(out),
               "--max-points", "40", "--no-progress"]) == 0
    return out


@pytest.fixture
def one_clip(gt_dir, tmp_path) -> Path:
    """A ground-truth folder holding only the first clip."""
    gt = tmp_path / "gt1"
    gt.mkdir()
    shutil.copy(sorted(gt_dir.glob("*.npz"))[0], gt)
    return gt


def _predictions(gt: Path, out: Path) -> Path:
    """Valid predictions of the clips in ``gt`` (twice the truth: a global scale)."""
    out.mkdir()
    for f in sorted(gt.glob("*.npz")):
        with np.load(f) as z:
            np.savez(out / f.name, tracks_XYZ=2.0 * z["tracks_XYZ"], visibility=z["visibility"])
    return out


def _shape(clip: Path) -> tuple[int, int]:
    with np.load(clip) as z:
        return z["visibility"].shape


def _problems(gt: Path, pred: Path) -> list[str]:
    with pytest.raises(ClipScoringError) as err:
        score_clips(gt, pred)
    return err.value.problems


def _cli_refuses(gt: Path, pred: Path, tmp_path: Path, caplog) -> str:
    """Run ``pz bench tapvid3d``: exit code 2, no results file, one error line; returns it."""
    out = tmp_path / "res.json"
    caplog.clear()
    caplog.set_level(logging.ERROR)
    assert pz(["bench", "tapvid3d", str(gt), str(pred), "--out", str(out)]) == 2
    assert not out.exists()
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and errors[0].exc_info is None
    assert "\n" not in errors[0].getMessage()
    return errors[0].getMessage()


def _bomb_member(zf: zipfile.ZipFile, key: str, shape: tuple[int, ...], *,
                 extra: int = 0) -> None:
    """A deflated member ``key`` whose .npy header declares ``shape`` (float64) and whose
    body is that many zeros (plus ``extra`` bytes), written in pieces (the test never
    holds the bomb)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": shape})
    left = 8 * math.prod(shape) + extra
    piece = bytes(1 << 20)
    with zf.open(f"{key}.npy", "w", force_zip64=True) as f:
        f.write(header.getvalue())
        while left > 0:
            f.write(piece[:left])
            left -= len(piece)


def _peak(fn) -> tuple[int, BaseException | None]:
    """tracemalloc's peak [bytes] while ``fn`` runs, and what it raised."""
    tracemalloc.start()
    raised = None
    try:
        fn()
    except BaseException as exc:  # noqa: BLE001 - returned for the test to judge
        raised = exc
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak, raised


# ------------------------------------------------------------------ links and files


def test_predictions_that_link_to_the_clips_are_refused(gt_dir, tmp_path, caplog):
    # the attack: links to the ground truth scored APD = OA = 3D-AJ = 1.0
    pred = tmp_path / "pred"
    pred.mkdir()
    for f in sorted(gt_dir.glob("*.npz")):
        (pred / f.name).symlink_to(f)
    problems = _problems(gt_dir, pred)
    assert len(problems) == len(list(gt_dir.glob("*.npz")))
    assert all("a symbolic link (links are not followed)" in p for p in problems)
    assert "symbolic link" in _cli_refuses(gt_dir, pred, tmp_path, caplog)


def test_a_predictions_folder_that_is_a_link_is_refused(gt_dir, tmp_path):
    real = _predictions(gt_dir, tmp_path / "real")
    assert score_clips(gt_dir, real)["num_clips"] > 0
    (tmp_path / "pred").symlink_to(real, target_is_directory=True)
    assert _problems(gt_dir, tmp_path / "pred") == [
        "the predictions folder is a symbolic link (links are not followed)"]


def test_a_fifo_prediction_is_refused_without_blocking(one_clip, tmp_path):
    pred = tmp_path / "pred"
    pred.mkdir()
    os.mkfifo(pred / sorted(one_clip.glob("*.npz"))[0].name)
    found: list = []

    def score():
        try:
            score_clips(one_clip, pred)
        except ClipScoringError as exc:
            found.extend(exc.problems)

    t = threading.Thread(target=score, daemon=True)  # opening a FIFO to read blocks
    t.start()
    t.join(60)
    assert not t.is_alive(), "reading the prediction blocked on the FIFO"
    assert len(found) == 1 and "not a regular file" in found[0]


def test_a_clip_that_is_a_link_is_refused(gt_dir, tmp_path):
    gt = tmp_path / "gt"
    gt.mkdir()
    src = sorted(gt_dir.glob("*.npz"))[0]
    (gt / src.name).symlink_to(src)
    with pytest.raises(TapVid3DFormatError, match="a symbolic link"):
        read_npz(gt / src.name)
    pred = _predictions(gt_dir, tmp_path / "pred")
    assert any("a symbolic link" in p for p in _problems(gt, pred))


# ------------------------------------------------------------- what a member may be


def _write_prediction(pred: Path, name: str, shape: tuple[int, int], kind: str) -> None:
    T, N = shape
    xyz, vis = np.ones((T, N, 3)), np.ones((T, N), bool)
    if kind == "npy-as-npz":
        with open(pred / name, "wb") as f:
            np.save(f, xyz)
    elif kind == "structured":
        np.savez(pred / name, tracks_XYZ=np.zeros((T, N), [("x", "<f8"), ("y", "<f8"),
                                                           ("z", "<f8")]), visibility=vis)
    elif kind == "object":
        np.savez(pred / name, tracks_XYZ=xyz.astype(object), visibility=vis)
    elif kind == "fortran":
        np.savez(pred / name, tracks_XYZ=np.asfortranarray(xyz), visibility=vis)
    elif kind == "wrong-shape":
        np.savez(pred / name, tracks_XYZ=xyz[:, :-1], visibility=vis)
    elif kind == "bytes":
        np.savez(pred / name, tracks_XYZ=np.full((T, N, 3), b"1.0"), visibility=vis)
    elif kind == "unicode":
        np.savez(pred / name, tracks_XYZ=np.full((T, N, 3), "1.0"), visibility=vis)
    elif kind == "twice":
        with zipfile.ZipFile(pred / name, "w") as zf, warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # zipfile: "Duplicate name"
            zf.writestr("tracks_XYZ.npy", _npy(xyz))
            zf.writestr("tracks_XYZ.npy", _npy(xyz))
            zf.writestr("visibility.npy", _npy(vis))
    else:
        raise AssertionError(kind)


@pytest.mark.parametrize(("kind", "message"), [
    ("npy-as-npz", "a single .npy array saved under an .npz name"),
    ("structured", "tracks_XYZ: a structured dtype"),
    ("object", "tracks_XYZ: holds pickled Python objects"),
    ("fortran", "tracks_XYZ: stored in Fortran order"),
    ("wrong-shape", "tracks_XYZ has shape"),
    ("bytes", "tracks_XYZ must be floats"),
    ("unicode", "tracks_XYZ: dtype <U3 is not accepted"),
    ("twice", "tracks_XYZ is stored twice"),
])
def test_a_prediction_that_is_no_plain_array_is_a_listed_problem(one_clip, tmp_path, caplog,
                                                                 kind, message):
    clip = sorted(one_clip.glob("*.npz"))[0]
    pred = tmp_path / "pred"
    pred.mkdir()
    _write_prediction(pred, clip.name, _shape(clip), kind)
    problems = _problems(one_clip, pred)
    assert len(problems) == 1 and message in problems[0], problems
    assert problems[0].startswith(f"{clip.stem}: ")
    assert message in _cli_refuses(one_clip, pred, tmp_path, caplog)


def test_members_other_than_the_two_keys_are_ignored(one_clip, tmp_path):
    clip = sorted(one_clip.glob("*.npz"))[0]
    pred = _predictions(one_clip, tmp_path / "pred")
    want = score_clips(one_clip, pred)["mean"]
    with np.load(pred / clip.name) as z:
        arrays = {k: z[k] for k in z.files}
    # an object array (would unpickle) and a 64 MiB deflated member: never decompressed
    np.savez(pred / clip.name, junk=np.array([{"a": 1}], dtype=object), **arrays)
    with zipfile.ZipFile(pred / clip.name, "a", zipfile.ZIP_DEFLATED) as zf:
        _bomb_member(zf, "extra", (8 << 20,))
    peak, raised = _peak(lambda: score_clips(one_clip, pred))
    assert raised is None
    assert score_clips(one_clip, pred)["mean"] == pytest.approx(want)
    assert peak < PEAK_LIMIT


def test_an_archive_of_many_members_is_refused_before_it_is_parsed(one_clip, tmp_path):
    clip = sorted(one_clip.glob("*.npz"))[0]
    pred = _predictions(one_clip, tmp_path / "pred")
    with zipfile.ZipFile(pred / clip.name, "a") as zf:
        for i in range(200):
            zf.writestr(f"pad{i}.txt", b"")
    problems = _problems(one_clip, pred)
    assert len(problems) == 1 and "at most 64 are accepted" in problems[0]


# ------------------------------------------------------------------- deflate bombs


def test_a_deflate_bomb_prediction_is_refused_from_its_header(one_clip, tmp_path):
    # 128 MiB of zeros in a ~128 KiB member whose header declares them as tracks_XYZ
    clip = sorted(one_clip.glob("*.npz"))[0]
    T, N = _shape(clip)
    pred = tmp_path / "pred"
    pred.mkdir()
    with zipfile.ZipFile(pred / clip.name, "w", zipfile.ZIP_DEFLATED) as zf:
        _bomb_member(zf, "tracks_XYZ", (BOMB_BYTES // (8 * 3 * N), N, 3))
        zf.writestr("visibility.npy", _npy(np.ones((T, N), bool)))
    assert (pred / clip.name).stat().st_size < BOMB_BYTES // 100
    peak, raised = _peak(lambda: score_clips(one_clip, pred))
    assert isinstance(raised, ClipScoringError)
    assert "tracks_XYZ has shape" in raised.problems[0]
    assert peak < PEAK_LIMIT, f"peak {peak:,} bytes while refusing a deflate bomb"


def test_a_deflate_bomb_clip_is_refused_beyond_its_bound(tmp_path):
    path = tmp_path / "bomb.npz"
    T, N = 4, BOMB_BYTES // (8 * 3 * 4)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        _bomb_member(zf, "tracks_XYZ", (T, N, 3))
        for key, arr in (("visibility", np.ones((T, N), bool)),
                         ("queries_xyt", np.zeros((N, 3))),
                         ("fx_fy_cx_cy", np.ones(4)),
                         ("images_jpeg_bytes", np.array([b"x"] * T))):
            zf.writestr(f"{key}.npy", _npy(arr))
    peak, raised = _peak(lambda: read_npz(path, max_bytes=64 << 20))
    assert isinstance(raised, TapVid3DFormatError)
    assert "at most 67,108,864 expected" in str(raised) and str(path) in str(raised)
    assert peak < PEAK_LIMIT, f"peak {peak:,} bytes while refusing a deflate bomb"


def test_a_member_longer_than_its_header_is_refused(tmp_path):
    path = tmp_path / "long.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        _bomb_member(zf, "a", (2,), extra=4 << 20)
    with pytest.raises(NpzError, match="the zip entry holds 4,194,448 bytes"):
        read_npz_bounded(path, "long.npz", ["a"], max_bytes=1 << 30)


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


# ------------------------------------------------------------------ the hash


def test_the_results_hold_a_hash_of_the_predictions_read(gt_dir, tmp_path, capsys):
    pred = _predictions(gt_dir, tmp_path / "pred")
    (pred / "notes.txt").write_text("not read, not hashed")
    h = hashlib.sha256()
    for f in sorted(gt_dir.glob("*.npz")):
        data = (pred / f.name).read_bytes()
        h.update(f"{f.name}\0{len(data)}\0".encode())
        h.update(data)
    res = score_clips(gt_dir, pred)
    assert res["predictions_sha256"] == h.hexdigest()
    assert res["predictions"] == str(pred)
    out = tmp_path / "res.json"
    capsys.readouterr()
    assert pz(["bench", "tapvid3d", str(gt_dir), str(pred), "--out", str(out)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["predictions_sha256"] == h.hexdigest()
    assert json.loads(out.read_text())["predictions_sha256"] == h.hexdigest()
    # another prediction, another hash
    first = sorted(pred.glob("*.npz"))[0]
    with np.load(first) as z:
        np.savez(first, tracks_XYZ=3.0 * z["tracks_XYZ"], visibility=z["visibility"])
    assert score_clips(gt_dir, pred)["predictions_sha256"] != h.hexdigest()


def test_read_npz_bounded_refuses_a_path_that_is_a_link(tmp_path):
    np.savez(tmp_path / "a.npz", x=np.zeros(3))
    (tmp_path / "b.npz").symlink_to(tmp_path / "a.npz")
    assert read_npz_bounded(tmp_path / "a.npz", "a", ["x"], max_bytes=24)["x"].shape == (3,)
    with pytest.raises(LinkRefused, match="a symbolic link"):
        read_npz_bounded(tmp_path / "b.npz", "b", ["x"], max_bytes=24)
    with pytest.raises(NpzError, match="declare 24 bytes, at most 23"):
        read_npz_bounded(tmp_path / "a.npz", "a", ["x"], max_bytes=23)
