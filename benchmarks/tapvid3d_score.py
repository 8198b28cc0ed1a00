"""Scoring TAPVid-3D clips: ``pz bench tapvid3d GT_DIR PRED_DIR``.

The route for data in TAPVid-3D's layout (ours after ``pz convert --to
tapvid3d``, or TAPVid-3D's own clips) is TAPVid-3D's own protocol: a folder of
ground-truth clips (:func:`pz_dataset.tapvid3d.read_npz`) and a folder of
predictions with the same file names, each a ``.npz`` with ``tracks_XYZ``
(T, N, 3) in the camera frame [m] and ``visibility`` (T, N) bool. Every clip is
scored with :func:`benchmarks.tapvid3d.tapvid3d_metrics` at the intrinsics of
its frames resized to a 256-pixel shorter side; the results hold every clip's
metrics and their mean over clips (TAPVid-3D averages over clips too).

A root in tapnet's layout (``pz convert --to tapvid3d --layout tapnet``: source
folders and ``splits.json``) is scored by :func:`score_layout`: the clips of one
split list per source, averaged per source and then over the sources, as tapnet's
``evaluate_model.py`` averages.

Unlike TAPVid-3D's script, a missing or malformed prediction is not scored as
zero: :class:`ClipScoringError` lists every such problem and no result is made.
Clips and predictions are untrusted files, read by
:func:`pz_dataset.untrusted_npz.read_npz_bounded` as ``pz bench score`` reads a
submission: no link or special file opened, each member's shape and dtype checked
from its ``.npy`` header against the clip before anything is decompressed, every
size bounded by the clip, members other than the expected ones ignored; the
results carry a sha256 of the prediction files read (``predictions_sha256``).
PointZero's models cannot be run on TAPVid-3D clips, because a clip has no depth
image and our models observe RGB-D; score their predictions on our episodes with
``pz bench run --tapvid3d`` instead.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import MetricInputError
from benchmarks.tapvid3d import SCALINGS, eval_intrinsics, tapvid3d_metrics
from pz_dataset.errors import UntrustedInputError
from pz_dataset.tapvid3d import NPZ_SUFFIX, TapVid3DFormatError, read_npz
from pz_dataset.untrusted import read_no_follow, regular_file
from pz_dataset.untrusted_npz import read_npz_bounded

__all__ = ["ClipScoringError", "prediction_max_bytes", "score_clips", "score_layout"]


class ClipScoringError(UntrustedInputError):
    """Predictions that cannot be scored; ``problems`` lists why."""

    def __init__(self, where: str, problems: list[str]):
        self.problems = problems
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more"
                                           if len(problems) > 5 else "")
        super().__init__(f"{where}: {len(problems)} problem(s): {shown}")


def _prediction_headers(shape: tuple[int, int]):
    """The header check of a prediction for a clip of (T, N) = ``shape``."""
    def check(headers) -> None:
        xyz, vis = headers["tracks_XYZ"], headers["visibility"]
        if xyz.shape != (*shape, 3):
            raise ValueError(f"tracks_XYZ has shape {xyz.shape}, the clip {(*shape, 3)}")
        if vis.shape != shape:
            raise ValueError(f"visibility has shape {vis.shape}, the clip {shape}")
        if xyz.dtype.kind not in "iuf" or xyz.dtype.itemsize > 8:
            raise ValueError(f"tracks_XYZ must be floats of at most 64 bits, got {xyz.dtype}")
        if vis.dtype.kind not in "biuf" or vis.dtype.itemsize > 8:
            raise ValueError(f"visibility must be boolean, got {vis.dtype}")
    return check


def prediction_max_bytes(shape: tuple[int, int]) -> int:
    """The most bytes a prediction file for a clip of (T, N) = ``shape`` may hold:
    twice its two arrays at 8 bytes per value, plus 1 MiB (zip and ``.npy`` headers,
    a few small extra members)."""
    return 2 * 8 * 4 * shape[0] * shape[1] + (1 << 20)


def _prediction(data: bytes, where: str, shape: tuple[int, int]
                ) -> tuple[np.ndarray, np.ndarray]:
    """tracks_XYZ (float64) and visibility (bool) of a prediction file's bytes, read
    with :func:`pz_dataset.untrusted_npz.read_npz_bounded` against the clip's shape."""
    T, N = shape
    try:
        z = read_npz_bounded(data, where, ("tracks_XYZ", "visibility"),
                             required=("tracks_XYZ", "visibility"),
                             check=_prediction_headers(shape), max_bytes=8 * 4 * T * N)
    except UntrustedInputError as exc:
        raise ValueError(str(exc).removeprefix(f"{where}: ")) from None
    xyz, vis = np.asarray(z["tracks_XYZ"], np.float64), z["visibility"]
    if vis.dtype != bool:
        if not np.isin(vis, (0, 1)).all():
            raise ValueError(f"visibility must be boolean, got {vis.dtype} values")
        vis = vis.astype(bool)
    if not np.isfinite(xyz).all():
        raise ValueError("tracks_XYZ holds NaN or infinite values")
    return xyz, vis


def _read_prediction(pred_root: Path, name: str, shape: tuple[int, int]) -> bytes:
    """The bytes of ``pred_root/name``, no link followed, at most
    :func:`prediction_max_bytes`."""
    try:
        regular_file(pred_root / name, name)  # names a link as one; the read refuses it too
        return read_no_follow(pred_root, name, prediction_max_bytes(shape))
    except FileNotFoundError:
        raise ValueError(f"no prediction {pred_root / name}") from None
    except UntrustedInputError as exc:
        raise ValueError(f"prediction {exc}") from None
    except OSError as exc:  # permissions, say
        raise ValueError(f"prediction {name}: cannot read ({exc.strerror})") from None


def score_clips(gt_dir: str | os.PathLike[str], pred_dir: str | os.PathLike[str], *,
                scaling: str = "median", resolution: int = 256) -> dict[str, Any]:
    """TAPVid-3D metrics of the predictions in ``pred_dir`` on the clips of ``gt_dir``.

    Both folders are untrusted: clips are read by
    :func:`pz_dataset.tapvid3d.read_npz`; each prediction is read once, without
    following a link (the predictions folder itself included) and up to
    :func:`prediction_max_bytes`, and its ``tracks_XYZ`` and ``visibility`` are
    checked against the clip from their ``.npy`` headers before they are
    decompressed (:func:`pz_dataset.untrusted_npz.read_npz_bounded`); other members
    are ignored. The bytes scored are the bytes hashed.

    Returns ``{"scaling", "resolution", "num_clips", "predictions",
    "predictions_sha256", "mean": {metric: value}, "clips": [{"name", "num_frames",
    "num_points", metric: value, ...}]}`` with the metric keys of
    :func:`benchmarks.tapvid3d.tapvid3d_metrics`; ``predictions_sha256`` is a sha256
    over every prediction file read, in clip order: its file name, size and bytes.

    Raises:
        ClipScoringError: no clips, or any prediction missing or malformed, or a
            clip whose metrics are undefined (no visible point); all are listed.
    """
    if scaling not in SCALINGS:
        raise ValueError(f"unknown scaling {scaling!r}; choose one of {', '.join(SCALINGS)}")
    gt_root, pred_root = Path(gt_dir), Path(pred_dir)
    if pred_root.is_symlink():
        raise ClipScoringError(os.fspath(pred_root), ["the predictions folder is a symbolic "
                                                      "link (links are not followed)"])
    for name, root in (("ground truth", gt_root), ("predictions", pred_root)):
        if not root.is_dir():
            raise ClipScoringError(os.fspath(root), [f"the {name} folder does not exist"])
    files = sorted(p for p in gt_root.iterdir() if p.suffix == NPZ_SUFFIX
                   and not p.name.startswith("."))
    if not files:
        raise ClipScoringError(os.fspath(gt_root), [f"no {NPZ_SUFFIX} clips in the folder"])
    problems: list[str] = []
    digest = hashlib.sha256()
    clips = _score_files([(p, p.name) for p in files], pred_root, scaling, resolution,
                         problems, digest)
    if problems:
        raise ClipScoringError(os.fspath(pred_root), problems)
    return {"scaling": scaling, "resolution": resolution, "num_clips": len(clips),
            "predictions": os.fspath(pred_root), "predictions_sha256": digest.hexdigest(),
            "mean": _mean(clips), "clips": clips}


def _mean(rows: list[dict[str, Any]]) -> dict[str, float]:
    keys = [k for k in rows[0] if k not in ("name", "source", "num_frames", "num_points")]
    return {k: float(np.mean([c[k] for c in rows])) for k in keys}


def _score_files(files: list[tuple[Path, str]], pred_root: Path, scaling: str,
                 resolution: int, problems: list[str], digest) -> list[dict[str, Any]]:
    """Every clip's metrics: ``files`` are (clip path, the prediction's path relative to
    ``pred_root``); problems are appended to ``problems``, the predictions' name, size
    and bytes to ``digest``."""
    clips = []
    for path, rel in files:
        try:
            clip = read_npz(path)
        except TapVid3DFormatError as exc:
            problems.append(str(exc))
            continue
        shape = clip.visibility.shape
        try:
            data = _read_prediction(pred_root, rel, shape)
            digest.update(f"{rel}\0{len(data)}\0".encode())
            digest.update(data)
            xyz, vis = _prediction(data, rel, shape)
            intr = eval_intrinsics(clip.fx_fy_cx_cy, clip.image_hw(), resolution)
            q = np.rint(clip.queries_xyt[:, 2]).astype(np.int64)
            m = tapvid3d_metrics(clip.tracks_xyz, clip.visibility, xyz, vis, intr,
                                 scaling=scaling,
                                 query_t=q if scaling == "per_trajectory" else None)
        except TapVid3DFormatError as exc:  # the clip's frames, named by the clip
            problems.append(str(exc))
            continue
        except (ValueError, MetricInputError) as exc:
            problems.append(f"{clip.name}: {exc}")
            continue
        clips.append({"name": clip.name, "num_frames": clip.num_frames,
                      "num_points": clip.num_points, **{k: float(v) for k, v in m.items()}})
    return clips


def score_layout(gt_root: str | os.PathLike[str], pred_root: str | os.PathLike[str], *,
                 split: str = "minival", sources: list[str] | None = None,
                 scaling: str = "median", resolution: int = 256) -> dict[str, Any]:
    """TAPVid-3D metrics on clips in tapnet's layout, as tapnet's ``evaluate_model.py``
    averages them: per source over the clips ``split`` lists, then over the sources.

    ``gt_root`` holds ``splits.json`` and ``<source>/<clip>.npz``
    (:mod:`pz_dataset.tapvid3d_layout`); ``pred_root`` the same subfolders and file
    names. Files are read as :func:`score_clips` reads them (no link followed, on the
    way into a source folder either).

    Returns ``{"layout": "tapnet", "split", "sources": {source: {"num_clips", "mean"}},
    "scaling", "resolution", "num_clips", "predictions", "predictions_sha256", "mean",
    "clips"}``: ``mean`` over the sources' means, ``clips`` with their ``source``;
    ``predictions_sha256`` hashes each prediction as ``<source>/<file>``, size, bytes.

    Raises:
        ClipScoringError: the layout unreadable (:class:`TapnetLayoutError`'s
            problems), or any prediction missing or malformed; all are listed.
    """
    from pz_dataset.tapvid3d_layout import TapnetLayoutError, split_files

    if scaling not in SCALINGS:
        raise ValueError(f"unknown scaling {scaling!r}; choose one of {', '.join(SCALINGS)}")
    gt, pred = Path(gt_root), Path(pred_root)
    for name, root in (("ground truth", gt), ("predictions", pred)):
        if root.is_symlink() or not root.is_dir():
            raise ClipScoringError(os.fspath(root), [f"the {name} folder does not exist "
                                                     "or is a symbolic link"])
    try:
        by_source = split_files(gt, split, sources)
    except TapnetLayoutError as exc:
        raise ClipScoringError(os.fspath(gt), exc.problems) from None
    problems: list[str] = []
    digest = hashlib.sha256()
    per_source: dict[str, dict[str, Any]] = {}
    clips: list[dict[str, Any]] = []
    for source, paths in by_source.items():
        rows = _score_files([(p, f"{source}/{p.name}") for p in paths], pred, scaling,
                            resolution, problems, digest)
        if rows:
            per_source[source] = {"num_clips": len(rows), "mean": _mean(rows)}
        clips += [{"source": source, **r} for r in rows]
    if problems:
        raise ClipScoringError(os.fspath(pred), problems)
    means = [v["mean"] for v in per_source.values()]
    return {"layout": "tapnet", "split": split, "sources": per_source, "scaling": scaling,
            "resolution": resolution, "num_clips": len(clips),
            "predictions": os.fspath(pred), "predictions_sha256": digest.hexdigest(),
            "mean": {k: float(np.mean([m[k] for m in means])) for k in means[0]},
            "clips": clips}
