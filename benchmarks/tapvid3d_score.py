"""Scoring TAPVid-3D clips: ``pz bench tapvid3d GT_DIR PRED_DIR``.

The route for data in TAPVid-3D's layout (ours after ``pz convert --to
tapvid3d``, or TAPVid-3D's own clips) is TAPVid-3D's own protocol: a folder of
ground-truth clips (:func:`pz_dataset.tapvid3d.read_npz`) and a folder of
predictions with the same file names, each a ``.npz`` with ``tracks_XYZ``
(T, N, 3) in the camera frame [m] and ``visibility`` (T, N) bool. Every clip is
scored with :func:`benchmarks.tapvid3d.tapvid3d_metrics` at the intrinsics of
its frames resized to a 256-pixel shorter side; the results hold every clip's
metrics and their mean over clips (TAPVid-3D averages over clips too).

Unlike TAPVid-3D's script, a missing or malformed prediction is not scored as
zero: :class:`ClipScoringError` lists every such problem and no result is made.
PointZero's models cannot be run on TAPVid-3D clips, because a clip has no depth
image and our models observe RGB-D; score their predictions on our episodes with
``pz bench run --tapvid3d`` instead.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import MetricInputError
from benchmarks.tapvid3d import SCALINGS, eval_intrinsics, tapvid3d_metrics
from pz_dataset.tapvid3d import NPZ_SUFFIX, TapVid3DFormatError, read_npz

__all__ = ["ClipScoringError", "score_clips"]


class ClipScoringError(ValueError):
    """Predictions that cannot be scored; ``problems`` lists why."""

    def __init__(self, where: str, problems: list[str]):
        self.problems = problems
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more"
                                           if len(problems) > 5 else "")
        super().__init__(f"{where}: {len(problems)} problem(s): {shown}")


def _prediction(path: Path, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("tracks_XYZ", "visibility") if k not in z.files]
            if missing:
                raise ValueError(f"no key {missing[0]!r} (has {', '.join(sorted(z.files))})")
            xyz, vis = np.asarray(z["tracks_XYZ"], np.float64), np.asarray(z["visibility"])
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"unreadable ({exc})") from None
    if xyz.shape != (*shape, 3):
        raise ValueError(f"tracks_XYZ has shape {xyz.shape}, the clip {(*shape, 3)}")
    if vis.shape != shape:
        raise ValueError(f"visibility has shape {vis.shape}, the clip {shape}")
    if vis.dtype != bool:
        if not np.isin(vis, (0, 1)).all():
            raise ValueError(f"visibility must be boolean, got {vis.dtype} values")
        vis = vis.astype(bool)
    if not np.isfinite(xyz).all():
        raise ValueError("tracks_XYZ holds NaN or infinite values")
    return xyz, vis


def score_clips(gt_dir: str | os.PathLike[str], pred_dir: str | os.PathLike[str], *,
                scaling: str = "median", resolution: int = 256) -> dict[str, Any]:
    """TAPVid-3D metrics of the predictions in ``pred_dir`` on the clips of ``gt_dir``.

    Returns ``{"scaling", "resolution", "num_clips", "mean": {metric: value},
    "clips": [{"name", "num_frames", "num_points", metric: value, ...}]}`` with
    the metric keys of :func:`benchmarks.tapvid3d.tapvid3d_metrics`.

    Raises:
        ClipScoringError: no clips, or any prediction missing or malformed, or a
            clip whose metrics are undefined (no visible point); all are listed.
    """
    if scaling not in SCALINGS:
        raise ValueError(f"unknown scaling {scaling!r}; choose one of {', '.join(SCALINGS)}")
    gt_root, pred_root = Path(gt_dir), Path(pred_dir)
    for name, root in (("ground truth", gt_root), ("predictions", pred_root)):
        if not root.is_dir():
            raise ClipScoringError(os.fspath(root), [f"the {name} folder does not exist"])
    files = sorted(p for p in gt_root.iterdir() if p.suffix == NPZ_SUFFIX
                   and not p.name.startswith("."))
    if not files:
        raise ClipScoringError(os.fspath(gt_root), [f"no {NPZ_SUFFIX} clips in the folder"])
    problems: list[str] = []
    clips = []
    for path in files:
        try:
            clip = read_npz(path)
        except TapVid3DFormatError as exc:
            problems.append(str(exc))
            continue
        pred_path = pred_root / path.name
        if not pred_path.is_file():
            problems.append(f"{clip.name}: no prediction {pred_path}")
            continue
        try:
            xyz, vis = _prediction(pred_path, clip.visibility.shape)
            intr = eval_intrinsics(clip.fx_fy_cx_cy, clip.image_hw(), resolution)
            q = np.rint(clip.queries_xyt[:, 2]).astype(np.int64)
            m = tapvid3d_metrics(clip.tracks_xyz, clip.visibility, xyz, vis, intr,
                                 scaling=scaling,
                                 query_t=q if scaling == "per_trajectory" else None)
        except (ValueError, MetricInputError) as exc:
            problems.append(f"{clip.name}: {exc}")
            continue
        clips.append({"name": clip.name, "num_frames": clip.num_frames,
                      "num_points": clip.num_points, **{k: float(v) for k, v in m.items()}})
    if problems:
        raise ClipScoringError(os.fspath(pred_root), problems)
    keys = [k for k in clips[0] if k not in ("name", "num_frames", "num_points")]
    return {"scaling": scaling, "resolution": resolution, "num_clips": len(clips),
            "mean": {k: float(np.mean([c[k] for c in clips])) for k in keys}, "clips": clips}
