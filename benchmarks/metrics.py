"""The benchmark's metrics as pure array functions: MSE, MDE, Chamfer, EMD.

Every function takes a prediction ``pred`` and a ground truth ``gt`` of the same
shape ``(..., N, 3)`` (points in world units, meters in our data), numpy arrays or
torch tensors, and returns one value per leading index, shape ``(...)``, of the
same kind (a torch result sits on the input's device). Definitions follow the
paper's appendix, for corresponding, equal-size point sets P (pred) and G (gt):

- ``mse``: (1/N) sum_i |P_i - G_i|^2 [m^2] (squared norm, summed over x, y, z);
- ``mde``: (1/N) sum_i |P_i - G_i| [m];
- ``chamfer``: (1/2N) sum_p min_g |p - g| + (1/2N) sum_g min_p |g - p| [m]
  (bi-directional, distances not squared; ignores correspondence);
- ``emd``: min over permutations s of (1/N) sum_i |P_i - G_s(i)| [m], exact to a
  certified relative gap of 1e-4 (``benchmarks/emd.py`` on the CPU, the batched
  auction of ``benchmarks/emd_torch.py`` for torch tensors on a GPU; ``emd(...,
  return_bound=True)`` also returns the proven lower bounds).

``curves(metric, pred_tracks, gt_tracks)`` evaluates a metric at every timestep
of tracks shaped ``(..., T, N, 3)``. Bad input (shapes that differ, no points,
a last axis other than 3, NaN or infinity) raises :class:`MetricInputError`
naming the argument.

:data:`METRICS` is the one registry of the benchmark's metrics: per name (the key
of results files), the function, its SI unit and how tables show it (display
scale and unit, short label, LaTeX and HTML units, whether higher is better).
The harness, the tables and the leaderboard read it; none has a table of its own.
:data:`RANK_METRIC` names the metric whose overall column ranks the entries.
:data:`DISPLAY_UNITS` names the other units a metric may be shown in (MSE in cm^2,
the paper's real-world tables, beside 1e-2 m^2); :func:`shown_in` gives the metric
with that unit's scale and labels. Values in results files stay in SI units.

After the paper's four, the registry holds TAPVid-3D's metrics
(:mod:`benchmarks.tapvid3d`): ``tapvid3d_apd``, ``tapvid3d_oa`` and
``tapvid3d_aj``, fractions where higher is better, computed over whole tracks
(..., T, N, 3) and needing the scene's camera and visibility
(``needs_camera``: ``fn(pred, gt, camera)``). The harness computes them only
when asked (``pz bench run --tapvid3d``); tables show the metrics their results
hold.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from benchmarks.errors import MetricInputError
from benchmarks.tapvid3d import apd, average_jaccard, occlusion_accuracy

__all__ = ["CAMERA_METRICS", "DISPLAY_UNITS", "METRICS", "PAPER_METRICS", "RANK_METRIC",
           "Metric", "MetricInputError", "chamfer", "curves", "display_units", "emd", "mde",
           "mse", "shown_in"]


def _is_torch(a: Any) -> bool:
    return type(a).__module__.startswith("torch")


def _check(pred: Any, gt: Any) -> None:
    if _is_torch(pred) != _is_torch(gt):
        raise MetricInputError("pred and gt must both be numpy arrays or both torch tensors")
    for name, a in (("pred", pred), ("gt", gt)):
        shape = tuple(a.shape)
        if len(shape) < 2 or shape[-1] != 3:
            raise MetricInputError(f"{name} must have shape (..., N, 3), got {shape}")
        if shape[-2] == 0:
            raise MetricInputError(f"{name} has no points (N = 0)")
    if tuple(pred.shape) != tuple(gt.shape):
        raise MetricInputError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} differ "
                               "in shape; the metrics compare equal-size point sets")
    for name, a in (("pred", pred), ("gt", gt)):
        finite = bool(a.isfinite().all()) if _is_torch(a) else bool(np.isfinite(a).all())
        if not finite:
            raise MetricInputError(f"{name} holds NaN or infinite values")


def mse(pred: Any, gt: Any) -> Any:
    """Mean squared point error [m^2], shape (...)."""
    _check(pred, gt)
    return ((pred - gt) ** 2).sum(-1).mean(-1)


def mde(pred: Any, gt: Any) -> Any:
    """Mean distance error [m], shape (...)."""
    _check(pred, gt)
    d = pred - gt
    return (d * d).sum(-1).sqrt().mean(-1) if _is_torch(d) else \
        np.sqrt((d * d).sum(-1)).mean(-1)


def chamfer(pred: Any, gt: Any) -> Any:
    """Bi-directional Chamfer distance [m], shape (...): exact nearest neighbours
    (SciPy's cKDTree for numpy; ``torch.cdist`` in chunks for torch)."""
    _check(pred, gt)
    if _is_torch(pred):
        return _chamfer_torch(pred, gt)
    from scipy.spatial import cKDTree

    lead = pred.shape[:-2]
    p = np.asarray(pred, dtype=np.float64).reshape(-1, *pred.shape[-2:])
    g = np.asarray(gt, dtype=np.float64).reshape(-1, *gt.shape[-2:])
    out = np.empty(len(p))
    for b in range(len(p)):
        d_pg, _ = cKDTree(g[b]).query(p[b], k=1)
        d_gp, _ = cKDTree(p[b]).query(g[b], k=1)
        out[b] = 0.5 * (d_pg.mean() + d_gp.mean())
    return out.reshape(lead).astype(np.result_type(pred.dtype, np.float32))


def _chamfer_torch(pred: Any, gt: Any, chunk_elems: int = 1 << 26) -> Any:
    import torch

    lead = pred.shape[:-2]
    n = pred.shape[-2]
    p = pred.reshape(-1, n, 3)
    g = gt.reshape(-1, n, 3)
    out = torch.empty(len(p), dtype=pred.dtype, device=pred.device)
    step = max(1, chunk_elems // (n * n))
    for s in range(0, len(p), step):
        d = torch.cdist(p[s:s + step].double(), g[s:s + step].double())
        out[s:s + step] = (0.5 * (d.min(-1).values.mean(-1) +
                                  d.min(-2).values.mean(-1))).to(pred.dtype)
    return out.reshape(lead)


def emd(pred: Any, gt: Any, *, return_bound: bool = False, rel_tol: float = 1e-4,
        backend: str = "auto") -> Any:
    """Earth Mover's Distance [m], shape (...): the mean distance of the optimal
    one-to-one matching, exact to a certified relative gap ``rel_tol``.

    With ``return_bound``, returns ``(value, lower)``: ``lower`` is a proven lower
    bound of the optimum and ``value`` the cost of a real permutation.

    ``backend`` picks the solver: ``"cpu"`` is the numba auction of
    ``benchmarks/emd.py``, one problem at a time in float64; ``"torch"`` is the
    batched auction of ``benchmarks/emd_torch.py`` on the input's device (numpy input
    goes to a CPU tensor), all leading indices solved together; ``"auto"`` (default)
    takes ``"torch"`` for torch tensors on a CUDA device and ``"cpu"`` otherwise.
    Results come back as the input's kind, dtype and device."""
    _check(pred, gt)
    if backend not in ("auto", "cpu", "torch"):
        raise ValueError(f"backend must be 'auto', 'cpu' or 'torch', got {backend!r}")
    torch_in = _is_torch(pred)
    if backend == "auto":
        backend = "torch" if torch_in and pred.device.type == "cuda" else "cpu"
    if backend == "torch":
        return _emd_torch(pred, gt, return_bound, rel_tol, torch_in)
    from benchmarks.emd import emd_assignment

    p = pred.detach().cpu().double().numpy() if torch_in else np.asarray(pred, np.float64)
    g = gt.detach().cpu().double().numpy() if torch_in else np.asarray(gt, np.float64)
    lead = p.shape[:-2]
    p = p.reshape(-1, *p.shape[-2:])
    g = g.reshape(-1, *g.shape[-2:])
    val = np.empty(len(p))
    low = np.empty(len(p))
    for b in range(len(p)):
        r = emd_assignment(p[b], g[b], rel_tol=rel_tol)
        val[b], low[b] = r.value, r.lower
    val, low = val.reshape(lead), low.reshape(lead)
    if torch_in:
        import torch

        val = torch.as_tensor(val, dtype=pred.dtype, device=pred.device)
        low = torch.as_tensor(low, dtype=pred.dtype, device=pred.device)
    else:
        dtype = np.result_type(pred.dtype, np.float32)
        val, low = val.astype(dtype), low.astype(dtype)
    return (val, low) if return_bound else val


def _emd_torch(pred: Any, gt: Any, return_bound: bool, rel_tol: float, torch_in: bool) -> Any:
    import torch

    from benchmarks.emd_torch import emd_batched

    p = pred.detach() if torch_in else torch.from_numpy(np.asarray(pred, np.float64))
    g = gt.detach() if torch_in else torch.from_numpy(np.asarray(gt, np.float64))
    lead = tuple(p.shape[:-2])
    n = p.shape[-2]
    val, low = emd_batched(p.reshape(-1, n, 3), g.reshape(-1, n, 3), rel_tol=rel_tol)
    val, low = val.reshape(lead), low.reshape(lead)
    if torch_in:
        val, low = val.to(pred.dtype), low.to(pred.dtype)
    else:
        dtype = np.result_type(pred.dtype, np.float32)
        val, low = val.numpy().astype(dtype), low.numpy().astype(dtype)
    return (val, low) if return_bound else val


@dataclass(frozen=True)
class Metric:
    """One benchmark metric: its function and every fact about its unit and labels.

    Calling a :class:`Metric` calls its function.

    Attributes:
        name: the key of the metric in results files (``"mse"``, ...).
        fn: ``fn(pred, gt)`` (see the module docstring).
        unit: the SI unit of ``fn``'s values, as results files record it (``"m"``).
        scale: factor from ``unit`` to the display unit (100: m -> cm).
        label: short name in table headers (``"MDE"``).
        display_unit: the display unit in plain text (``"cm"``, ``"1e-2 m^2"``).
        html_unit: the display unit for a web page (``"1e-2 m²"``).
        latex_unit: the display unit in LaTeX (``$10^{-2}\\,\\mathrm{m}^2$``).
        default_curves: whether the harness records its per-timestep curve by
            default (EMD's costs an exact matching per frame, so it is opt-in).
        higher_is_better: True for scores (TAPVid-3D's fractions), False for errors;
            the oracle statistic and the tables' marks and ranks follow it.
        needs_camera: ``fn(pred, gt, camera)`` of whole tracks (..., T, N, 3) with a
            :class:`benchmarks.tapvid3d.TrackCamera`, instead of ``fn(pred, gt)`` of
            final-frame points; no per-timestep curve.
    """

    name: str
    fn: Callable[[Any, Any], Any]
    unit: str
    scale: float
    label: str
    display_unit: str
    html_unit: str
    latex_unit: str
    default_curves: bool = True
    higher_is_better: bool = False
    needs_camera: bool = False

    def __call__(self, pred: Any, gt: Any, camera: Any = None) -> Any:
        if self.needs_camera:
            if camera is None:
                raise MetricInputError(f"{self.name} needs the scene's camera (a "
                                       "benchmarks.tapvid3d.TrackCamera)")
            return self.fn(pred, gt, camera)
        return self.fn(pred, gt)

    @property
    def column(self) -> str:
        """The plain-text column header: label and display unit, ``"MDE [cm]"``."""
        return f"{self.label} [{self.display_unit}]"


_CM = {"scale": 100.0, "display_unit": "cm", "html_unit": "cm", "latex_unit": "cm"}

#: metric name -> :class:`Metric`, in the paper's table order. MSE is shown in
#: 1e-2 m^2 (the paper's unit for synthetic data), the distances in cm.
METRICS: dict[str, Metric] = {m.name: m for m in (
    Metric("mse", mse, "m^2", 100.0, "MSE", "1e-2 m^2", "1e-2 m²", r"$10^{-2}\,\mathrm{m}^2$"),
    Metric("mde", mde, "m", label="MDE", **_CM),
    Metric("chamfer", chamfer, "m", label="CD", **_CM),
    Metric("emd", emd, "m", label="EMD", default_curves=False, **_CM),
    *(Metric(name, fn, "1", 100.0, label, "%", "%", r"\%", default_curves=False,
             higher_is_better=True, needs_camera=True)
      for name, fn, label in (("tapvid3d_apd", apd, "APD"),
                              ("tapvid3d_oa", occlusion_accuracy, "OA"),
                              ("tapvid3d_aj", average_jaccard, "3D-AJ"))),
)}
#: the paper's metrics, computed on every run
PAPER_METRICS: tuple[str, ...] = tuple(n for n, m in METRICS.items() if not m.needs_camera)
#: TAPVid-3D's metrics, computed on request (``pz bench run --tapvid3d``)
CAMERA_METRICS: tuple[str, ...] = tuple(n for n, m in METRICS.items() if m.needs_camera)

#: metric -> display unit -> (scale from the SI unit, HTML unit, LaTeX unit): the units a
#: metric may be shown in besides its own (``Metric.display_unit``, the default). MSE in
#: cm^2 is the paper's unit for real recordings; 1e-2 m^2 its unit for synthetic data.
DISPLAY_UNITS: dict[str, dict[str, tuple[float, str, str]]] = {
    "mse": {"cm^2": (1e4, "cm²", r"$\mathrm{cm}^2$")},
}


def display_units(metric: str) -> tuple[str, ...]:
    """The units ``metric`` may be shown in, its default (``Metric.display_unit``) first."""
    return (METRICS[metric].display_unit, *DISPLAY_UNITS.get(metric, {}))


def shown_in(metric: str, unit: str | None = None) -> Metric:
    """``METRICS[metric]`` with the scale and labels of display ``unit`` (one of
    :func:`display_units`; None or the default: the metric itself).

    Raises:
        ValueError: a unit the metric is not shown in."""
    m = METRICS[metric]
    if unit is None or unit == m.display_unit:
        return m
    if unit not in DISPLAY_UNITS.get(metric, {}):
        raise ValueError(f"{metric} is shown in {' or '.join(display_units(metric))}, "
                         f"not {unit!r}")
    scale, html_unit, latex_unit = DISPLAY_UNITS[metric][unit]
    return replace(m, scale=scale, display_unit=unit, html_unit=html_unit,
                   latex_unit=latex_unit)


#: the metric whose overall column orders the tables and the leaderboard by default
#: (MDE: the paper's first column and the number its text quotes)
RANK_METRIC = "mde"


def curves(metric: str | Callable[[Any, Any], Any], pred_tracks: Any, gt_tracks: Any) -> Any:
    """A metric at every timestep: tracks (..., T, N, 3) -> values (..., T).

    ``metric`` is a name of :data:`METRICS` or a function of (pred, gt)."""
    fn = METRICS[metric] if isinstance(metric, str) else metric
    if getattr(fn, "needs_camera", False):
        raise MetricInputError(f"{fn.name} scores whole tracks; it has no per-timestep curve")
    if len(tuple(pred_tracks.shape)) < 3:
        raise MetricInputError(f"tracks must have shape (..., T, N, 3), got "
                               f"{tuple(pred_tracks.shape)}")
    return fn(pred_tracks, gt_tracks)
