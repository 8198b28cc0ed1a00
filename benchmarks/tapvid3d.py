"""TAPVid-3D's metrics (APD, occlusion accuracy, 3D-AJ) as pure array functions.

Definitions of TAPVid-3D (Koppula et al., NeurIPS 2024, Sec. 4; tapnet
``tapvid3d/evaluation/metrics.py``), written here from those definitions, for
ground-truth tracks ``G`` and predictions ``P`` of shape (T, N, 3) in the camera
frame of each frame [m], visibilities ``v`` (truth) and ``w`` (prediction) (T, N):

- **scale alignment** (``scaling``): ``P`` is multiplied by one factor before
  scoring. ``"median"`` (TAPVid-3D's default): median |G_tn| / median |P_tn| over
  the (t, n) visible in both truth and prediction (norms from the camera centre);
  ``"mean"``: the same with means; ``"per_trajectory"``: per track, G_z / P_z at
  its query frame; ``"none"``: 1. Without a point visible in both, the median and
  mean factors are undefined and no position counts as correct (as in TAPVid-3D).
- **depth-adaptive threshold**: for pixel threshold d in (1, 2, 4, 8, 16), a point
  is within d when |s P_tn - G_tn| < d * G_tn,z / sqrt(fx * fy), the distance that
  d pixels span at the point's true depth, with the intrinsics of frames resized
  so that their shorter side is 256 px (:func:`eval_intrinsics`).
- ``pts_within_d`` = #(within and v) / #v; **APD** (``average_pts_within_thresh``)
  is their mean over d.
- ``jaccard_d`` = TP / (#v + FP) with TP = #(within and v and w) and
  FP = #(w and (not v or not within)); **3D-AJ** (``average_jaccard``) is their mean.
- **OA** (``occlusion_accuracy``) = #(w == v) / (T N).

All are fractions in [0, 1]; higher is better. :func:`tapvid3d_metrics` returns
every key above, each of shape (...) for predictions (..., T, N, 3).

In ``pz bench`` (``--tapvid3d``) they are computed over all T frames of the
scored points, in the camera frame of each frame (:class:`TrackCamera`), with
median scaling; PointZero's models predict no occlusion, so every point counts
as predicted visible: OA is then the fraction of visible points, and points the
truth has occluded count as false positives in 3D-AJ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.errors import MetricInputError

__all__ = ["EVAL_RESOLUTION", "PIXEL_THRESHOLDS", "SCALINGS", "TrackCamera", "apd",
           "average_jaccard", "camera_metrics", "eval_intrinsics", "occlusion_accuracy",
           "tapvid3d_metrics"]

#: the pixel thresholds of TAPVid-3D's (and TAP-Vid's) average
PIXEL_THRESHOLDS = (1, 2, 4, 8, 16)
#: the shorter image side the thresholds are measured at
EVAL_RESOLUTION = 256
SCALINGS = ("median", "mean", "per_trajectory", "none")


def eval_intrinsics(fx_fy_cx_cy: Any, image_hw: tuple[int, int],
                    resolution: int = EVAL_RESOLUTION) -> np.ndarray:
    """Intrinsics (fx, fy, cx, cy) of the frames resized so that their shorter side
    is ``resolution`` pixels, as TAPVid-3D's evaluation uses them."""
    h, w = int(image_hw[0]), int(image_hw[1])
    if h < 1 or w < 1:
        raise MetricInputError(f"image_hw must be positive, got {image_hw}")
    return np.asarray(fx_fy_cx_cy, np.float64) * (resolution / min(h, w))


def _scale(gt: np.ndarray, pred: np.ndarray, both: np.ndarray, scaling: str,
           query_t: np.ndarray | None) -> np.ndarray:
    """The factor per prediction, broadcastable to pred (..., T, N, 3); NaN where
    undefined."""
    lead = pred.shape[:-3]
    if scaling == "none":
        return np.ones(lead + (1, 1, 1))
    if scaling == "per_trajectory":
        if query_t is None:
            raise MetricInputError("scaling='per_trajectory' needs query_t (N,)")
        n = np.arange(gt.shape[-2])
        g = np.maximum(gt[..., query_t, n, 2], 1e-12)
        p = np.maximum(pred[..., query_t, n, 2], 1e-12)
        return (g / p)[..., None, :, None]
    if scaling not in ("median", "mean"):
        raise MetricInputError(f"unknown scaling {scaling!r}; choose one of {', '.join(SCALINGS)}")
    reduce = np.median if scaling == "median" else np.mean
    gn = np.linalg.norm(np.broadcast_to(gt, pred.shape), axis=-1).reshape(-1, *pred.shape[-3:-1])
    pn = np.linalg.norm(pred, axis=-1).reshape(gn.shape)
    mask = both.reshape(gn.shape)
    out = np.full(len(gn), np.nan)
    for b in range(len(gn)):
        m = mask[b]
        if m.any():
            p = reduce(pn[b][m])
            out[b] = reduce(gn[b][m]) / p if p > 0 else np.nan
    return out.reshape(lead + (1, 1, 1))


def tapvid3d_metrics(gt_tracks: Any, gt_visible: Any, pred_tracks: Any,
                     pred_visible: Any, fx_fy_cx_cy: Any, *, scaling: str = "median",
                     query_t: Any = None) -> dict[str, np.ndarray]:
    """TAPVid-3D's metrics of predictions against one clip (module docstring).

    Args:
        gt_tracks: (T, N, 3) true positions, camera frame of each frame [m].
        gt_visible: (T, N) bool.
        pred_tracks: (..., T, N, 3) predicted positions, same frame [m].
        pred_visible: (..., T, N) bool, or None for a model that predicts no
            occlusion (every point then counts as predicted visible).
        fx_fy_cx_cy: (4,) intrinsics at the evaluation resolution
            (:func:`eval_intrinsics`).
        scaling: one of :data:`SCALINGS`.
        query_t: (N,) query frame of each track (``per_trajectory`` only).
    Returns:
        ``occlusion_accuracy``, ``pts_within_{d}``, ``jaccard_{d}`` for d in
        :data:`PIXEL_THRESHOLDS`, ``average_pts_within_thresh`` (APD) and
        ``average_jaccard`` (3D-AJ), each of shape (...).
    Raises:
        MetricInputError: shapes that do not match, non-finite values, no
            visible ground-truth point, a non-positive focal length.
    """
    gt = np.asarray(gt_tracks, np.float64)
    pred = np.asarray(pred_tracks, np.float64)
    vis = np.asarray(gt_visible)
    if gt.ndim != 3 or gt.shape[-1] != 3:
        raise MetricInputError(f"gt_tracks must have shape (T, N, 3), got {gt.shape}")
    if pred.shape[-3:] != gt.shape:
        raise MetricInputError(f"pred_tracks {pred.shape} must end in gt_tracks' shape "
                               f"{gt.shape}")
    if vis.shape != gt.shape[:2] or vis.dtype != bool:
        raise MetricInputError(f"gt_visible must be bool of shape {gt.shape[:2]}, got "
                               f"{vis.dtype} {vis.shape}")
    if pred_visible is None:
        pvis = np.ones(pred.shape[:-1], bool)
    else:
        pvis = np.asarray(pred_visible)
        if pvis.shape != pred.shape[:-1] or pvis.dtype != bool:
            raise MetricInputError(f"pred_visible must be bool of shape {pred.shape[:-1]}, "
                                   f"got {pvis.dtype} {pvis.shape}")
    for name, a in (("gt_tracks", gt), ("pred_tracks", pred)):
        if not np.isfinite(a).all():
            raise MetricInputError(f"{name} holds NaN or infinite values")
    intr = np.asarray(fx_fy_cx_cy, np.float64).reshape(-1)
    if intr.shape != (4,) or intr[0] <= 0 or intr[1] <= 0:
        raise MetricInputError(f"fx_fy_cx_cy must be 4 values with fx, fy > 0, got {intr}")
    num_visible = int(vis.sum())
    if num_visible == 0:
        raise MetricInputError("gt_visible has no visible point; the metrics are undefined")
    q = None if query_t is None else np.asarray(query_t, np.int64)
    if q is not None and (q.shape != (gt.shape[1],) or q.min() < 0 or q.max() >= gt.shape[0]):
        raise MetricInputError(f"query_t must be (N,) = ({gt.shape[1]},) frames in "
                               f"0..{gt.shape[0] - 1}")

    lead = pred.shape[:-3]
    out: dict[str, np.ndarray] = {}
    out["occlusion_accuracy"] = (pvis == vis).mean(axis=(-2, -1))
    s = _scale(gt, pred, vis & pvis, scaling, q)
    defined = np.isfinite(s)[..., 0]  # broadcasts to (..., T, N)
    aligned = pred * np.where(np.isfinite(s), s, 1.0)
    sq_err = ((aligned - gt) ** 2).sum(-1)
    unit = gt[..., 2] / np.sqrt(intr[0] * intr[1])  # metres per pixel at the true depth
    within_all, jac_all = [], []
    for d in PIXEL_THRESHOLDS:
        within = (sq_err < (d * unit) ** 2) & defined
        correct = within & vis
        frac = correct.sum(axis=(-2, -1)) / num_visible
        tp = (correct & pvis).sum(axis=(-2, -1))
        fp = (pvis & (~vis | ~within)).sum(axis=(-2, -1))
        jac = tp / (num_visible + fp)
        out[f"pts_within_{d}"] = frac
        out[f"jaccard_{d}"] = jac
        within_all.append(frac)
        jac_all.append(jac)
    out["average_pts_within_thresh"] = np.mean(within_all, axis=0)
    out["average_jaccard"] = np.mean(jac_all, axis=0)
    return {k: np.asarray(v, np.float64).reshape(lead) for k, v in out.items()}


@dataclass(frozen=True)
class TrackCamera:
    """What TAPVid-3D's metrics need of a scene beyond the world tracks.

    Attributes:
        cam_to_world: (T, 4, 4) camera pose per frame.
        fx_fy_cx_cy: (4,) intrinsics at the evaluation resolution
            (:func:`eval_intrinsics`).
        gt_visible: (T, N) bool, the true visibility of the scored points.
        pred_visible: (S, T, N) bool predicted visibility, or None: a prediction
            without occlusion, every point predicted visible (PointZero's models
            predict positions only).
    """

    cam_to_world: np.ndarray
    fx_fy_cx_cy: np.ndarray
    gt_visible: np.ndarray
    pred_visible: np.ndarray | None = None

    @classmethod
    def of_episode(cls, ep: Any, idx: np.ndarray) -> TrackCamera:
        """The camera facts of episode ``ep`` for its points ``idx``."""
        K = np.asarray(ep.K, np.float64)
        hw = tuple(ep.depth.shape[1:3])  # the shape only, not the frames
        return cls(np.asarray(ep.cam_to_world, np.float64),
                   eval_intrinsics([K[0, 0], K[1, 1], K[0, 2], K[1, 2]], hw),
                   np.asarray(ep.visible)[:, idx].astype(bool))


def camera_metrics(pred: Any, gt: Any, camera: TrackCamera, *,
                   scaling: str = "median") -> dict[str, np.ndarray]:
    """:func:`tapvid3d_metrics` of world tracks: predictions (..., T, N, 3) and truth
    (T, N, 3) [m] go into the camera frame of every frame first."""
    from pz_dataset.tapvid3d import world_to_camera

    gt = np.asarray(gt, np.float64)
    if gt.ndim != 3:
        gt = gt.reshape(-1, *gt.shape[-3:])[0]  # broadcast copies of one truth
    return tapvid3d_metrics(world_to_camera(gt, camera.cam_to_world), camera.gt_visible,
                            world_to_camera(pred, camera.cam_to_world), camera.pred_visible,
                            camera.fx_fy_cx_cy, scaling=scaling)


def apd(pred: Any, gt: Any, camera: TrackCamera) -> np.ndarray:
    """TAPVid-3D's APD (average fraction within the depth-adaptive thresholds)."""
    return camera_metrics(pred, gt, camera)["average_pts_within_thresh"]


def occlusion_accuracy(pred: Any, gt: Any, camera: TrackCamera) -> np.ndarray:
    """TAPVid-3D's occlusion accuracy."""
    return camera_metrics(pred, gt, camera)["occlusion_accuracy"]


def average_jaccard(pred: Any, gt: Any, camera: TrackCamera) -> np.ndarray:
    """TAPVid-3D's 3D-AJ (average Jaccard over the thresholds)."""
    return camera_metrics(pred, gt, camera)["average_jaccard"]
