"""Pictures of one episode: ``pz show`` contact sheets (PNG) and videos (MP4).

A contact sheet is a grid of the episode's frames with the 2D projections of a
seeded subsample of its 3D tracks drawn on top, the conditioning tracks
highlighted, followed by a depth panel and an instance-mask panel of frame 0,
under a title with the episode's facts::

    +--------------------------------------------------------------+
    | episode id / category, subtype, fps, T, N, ... / legend      |
    +----------+----------+----------+----------+-----------------+
    | frame 0  | frame 1  | frame 2  | frame 3  |   (columns are  |
    +----------+----------+----------+----------+    chosen to    |
    | frame 4  |  depth 0 | instance | (empty)  |    fill rows)   |
    +----------+----------+----------+----------+-----------------+

Each frame tile ``t`` shows every drawn track (at most :data:`DEFAULT_MAX_TRACKS`
by default, a seeded subsample) as a thin polyline from frame 0 to frame ``t``,
blended at :data:`TRAIL_ALPHA` so that the frame stays readable under it, with an
opaque dot at its position at ``t``. Segments with an occluded or out-of-view end
are drawn fainter (blended at :data:`DIM_ALPHA`), so a trail stays traceable
behind an occluder. The depth panel's colormap spans the depths of the objects
(:func:`depth_range` over the pixels of nonzero instance id), not the room behind
them. Conditioning tracks are drawn thicker and opaque in :data:`HIGHLIGHT`
(magenta) over a dark outline, with a disc at frame ``t`` (a diamond for an
actuator path, ``cond_idx = -1``; an open ring while the point is occluded).
Actuator paths carry no visibility, so they are always drawn solid.

Geometry follows docs/format.md: world -> camera is the inverse of
``cam_to_world[t]``, OpenCV pinhole with pixel centers at integer (u, v).
Images of ``scale`` times the episode's resolution put source pixel ``(u, v)``
at ``((u + 0.5) * scale - 0.5, (v + 0.5) * scale - 0.5)``.

Drawing uses OpenCV (anti-aliased lines at 1/16 px precision, Hershey text,
its colormaps as lookup tables); compositing is numpy. Everything is
deterministic: the same episode and options give the same bytes.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from pz_dataset.episode import Episode
from pz_dataset.files import atomic_path
from pz_dataset.geometry import project
from pz_dataset.palette import instance_color, instance_colors
from pz_dataset.untrusted import path_inside

log = logging.getLogger(__name__)

__all__ = [
    "COLOR_BY",
    "DEFAULT_MAX_TRACKS",
    "DEPTH_MARGIN",
    "DEPTH_PERCENTILES",
    "DIM_ALPHA",
    "HIGHLIGHT",
    "NO_DEPTH",
    "SheetLayout",
    "TRAIL_ALPHA",
    "contact_sheet",
    "depth_colors",
    "depth_range",
    "project",
    "select_frames",
    "select_tracks",
    "sheet_layout",
    "track_colors",
    "video_frames",
    "write_sheet",
    "write_video",
]

#: Ways to color the tracks: by frame along the trail, or by displacement from frame 0.
COLOR_BY = ("time", "displacement")
#: RGB color of conditioning tracks and their markers.
HIGHLIGHT = (255, 0, 255)
#: RGB color of depth pixels without a surface (depth 0).
NO_DEPTH = (128, 128, 128)
#: Opacity of track segments whose both ends are visible (the trails stay light).
TRAIL_ALPHA = 0.6
#: Opacity of track segments with an occluded end.
DIM_ALPHA = 0.25
#: Tracks drawn at most by default (``max_tracks``, ``pz show --max-tracks``).
DEFAULT_MAX_TRACKS = 80
#: Percentiles of the foreground depths that span the depth colormap.
DEPTH_PERCENTILES = (2.0, 98.0)
#: How far the depth colormap reaches beyond those percentiles, as fractions of
#: their span (near side, far side), so that the farthest object is not drawn in
#: the colormap's black end, where clipped background lies.
DEPTH_MARGIN = (0.05, 0.25)
#: Color levels of the track colormaps (segments of one level are drawn in one call).
LEVELS = 64

_BACKGROUND = (255, 255, 255)
_INK = (20, 20, 20)
_OUTLINE = (20, 20, 20)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_SHIFT = 4  # fractional bits of OpenCV drawing coordinates (1/16 px)
_NEAR_Z = 1e-3  # points closer to the camera plane than this [m] are not drawn
_TARGET_PX = 256  # small images are upscaled until their longer side reaches this
_PAD = 6
_CMAPS = {"time": cv2.COLORMAP_VIRIDIS, "displacement": cv2.COLORMAP_TURBO,
          "depth": cv2.COLORMAP_INFERNO}


@cache
def _lut(name: str) -> np.ndarray:
    """OpenCV colormap ``name`` as an RGB lookup table, shape (256, 3) uint8."""
    ramp = np.arange(256, dtype=np.uint8).reshape(256, 1)
    lut = cv2.applyColorMap(ramp, _CMAPS[name])[:, 0, ::-1]
    lut = np.ascontiguousarray(lut)
    lut.setflags(write=False)
    return lut


def _level_lut(name: str) -> np.ndarray:
    """The colormap sampled at :data:`LEVELS` levels, shape (LEVELS, 3) uint8."""
    return _lut(name)[np.round(np.linspace(0, 255, LEVELS)).astype(int)]


# ---------------------------------------------------------------------------- selection

def select_frames(num_frames: int, frames: int | Sequence[int] | None = None) -> np.ndarray:
    """Frame indices to show.

    Args:
        num_frames: frames T of the episode.
        frames: ``None`` for all frames, an int K for K evenly spaced frames
            (first and last included), or explicit frame indices.

    Returns:
        Sorted unique frame indices, shape (F,) int64.
    """
    if frames is None:
        return np.arange(num_frames)
    if isinstance(frames, int | np.integer):
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        return np.unique(np.round(np.linspace(0, num_frames - 1, min(int(frames), num_frames)))
                         .astype(np.int64))
    idx = np.unique(np.asarray(list(frames), dtype=np.int64))
    if idx.size == 0 or idx.min() < 0 or idx.max() >= num_frames:
        raise ValueError(f"frame indices must lie in [0, {num_frames - 1}], got {list(frames)}")
    return idx


def select_tracks(num_points: int, max_tracks: int, seed: int = 0) -> np.ndarray:
    """A seeded subsample of the tracked points.

    Args:
        num_points: tracked points N.
        max_tracks: points to keep at most (all when N <= max_tracks).
        seed: seed of the ``numpy.random.Generator`` that picks them.

    Returns:
        Sorted point indices into N, shape (n,) int64, n = min(N, max_tracks).
    """
    if max_tracks < 0:
        raise ValueError(f"max_tracks must be >= 0, got {max_tracks}")
    if num_points <= max_tracks:
        return np.arange(num_points)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(num_points, size=max_tracks, replace=False))


# ---------------------------------------------------------------------------- colors

def track_colors(tracks: np.ndarray, color_by: str = "time") -> tuple[np.ndarray, float]:
    """Colors of tracked points per frame.

    By ``"time"``, frame t takes the viridis color at ``t / (T - 1)``; by
    ``"displacement"``, point i at frame t takes the turbo color at
    ``|tracks[t, i] - tracks[0, i]| / max_disp``, with ``max_disp`` the largest
    displacement of any given point at any frame. Colors are quantized to
    :data:`LEVELS` levels.

    Args:
        tracks: world positions [m], shape (T, n, 3).
        color_by: one of :data:`COLOR_BY`.

    Returns:
        ``(colors, max_disp)``: RGB colors, shape (T, n, 3) uint8, and the
        displacement mapped to the top of the colormap [m] (0 for ``"time"``).
    """
    level, max_disp = _color_levels(np.asarray(tracks), color_by)
    return _level_lut(color_by)[level], max_disp


def _color_levels(tracks: np.ndarray, color_by: str) -> tuple[np.ndarray, float]:
    """Colormap level per frame and point, shape (T, n) int64, and max displacement [m]."""
    if color_by not in COLOR_BY:
        raise ValueError(f"color_by must be one of {COLOR_BY}, got {color_by!r}")
    T, n = tracks.shape[:2]
    if color_by == "time":
        frac = np.arange(T, dtype=np.float64) / max(T - 1, 1)
        return np.broadcast_to(np.round(frac * (LEVELS - 1)).astype(np.int64)[:, None],
                               (T, n)), 0.0
    disp = np.linalg.norm(tracks.astype(np.float64) - tracks[:1], axis=-1)  # (T, n) m
    disp = np.where(np.isfinite(disp), disp, 0.0)
    max_disp = float(disp.max()) if disp.size else 0.0
    frac = disp / max_disp if max_disp > 0 else np.zeros_like(disp)
    return np.round(frac * (LEVELS - 1)).astype(np.int64), max_disp


def depth_range(depth: np.ndarray, instance: np.ndarray | None = None, *,
                percentiles: tuple[float, float] = DEPTH_PERCENTILES,
                margin: tuple[float, float] = DEPTH_MARGIN) -> tuple[float, float]:
    """Near and far ends of the depth colormap [m]: robust percentiles of the
    depths of the foreground, widened by ``margin``.

    The foreground is every valid (> 0, finite) depth pixel whose instance id is
    nonzero, so that far walls, floor and other background (id 0) do not stretch
    the map and flatten the objects into one color; where no pixel is
    foreground (or ``instance`` is None) every valid pixel counts.

    Args:
        depth: z-depth [m], shape (..., H, W); 0 (or non-finite) where no surface.
        instance: instance ids of the same shape (uint16), 0 = background; None to
            use every valid pixel.
        percentiles: (low, high) percentiles in [0, 100] of those depths.
        margin: (near, far) fractions of the percentiles' span added beyond them
            (``near`` stops at 0 m).

    Returns:
        ``(near, far)`` with ``far > near``; ``(0, 1)`` when no depth is valid.

    Raises:
        ValueError: ``instance`` does not have the shape of ``depth``, the
            percentiles are not ``0 <= low < high <= 100``, or a margin is negative.
    """
    d = np.asarray(depth)
    lo, hi = percentiles
    if not 0.0 <= lo < hi <= 100.0:
        raise ValueError(f"depth percentiles must satisfy 0 <= low < high <= 100, got "
                         f"{percentiles}")
    if min(margin) < 0:
        raise ValueError(f"depth margins must be >= 0, got {margin}")
    valid = np.isfinite(d) & (d > 0)
    if instance is not None:
        inst = np.asarray(instance)
        if inst.shape != d.shape:
            raise ValueError(f"instance shape {inst.shape} differs from depth shape {d.shape}")
        fg = valid & (inst > 0)
        if fg.any():
            valid = fg
    values = d[valid]
    if values.size == 0:
        return 0.0, 1.0
    near, far = np.percentile(values, [lo, hi])
    if far <= near:
        far = near + 1e-3
    span = far - near
    return float(max(near - margin[0] * span, 0.0)), float(far + margin[1] * span)


def depth_colors(depth: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth as an inferno color map: near -> bright end, far -> dark end.

    Args:
        depth: z-depth [m], shape (H, W); 0 (or non-finite) where no surface.
        near, far: depths mapped to the bright and the dark end [m]; depths
            beyond are clipped.

    Returns:
        RGB image, shape (H, W, 3) uint8; pixels without a surface are :data:`NO_DEPTH`.
    """
    d = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    frac = (far - np.where(valid, d, far)) / max(far - near, 1e-12)
    idx = np.round(np.clip(frac, 0.0, 1.0) * 255).astype(np.uint8)
    out = _lut("depth")[idx]
    out[~valid] = NO_DEPTH
    return out


# ---------------------------------------------------------------------------- layout

@dataclass(frozen=True)
class SheetLayout:
    """Pixel layout of a sheet (or of one video frame).

    Attributes:
        scale: integer upscale factor of the episode's images.
        tile_h, tile_w: size of one upscaled image [px].
        band_h: label band under each image [px].
        header_h: title block above the grid [px].
        rows, columns: grid size in cells.
        font_scale: Hershey font scale of labels.
    """

    scale: int
    tile_h: int
    tile_w: int
    band_h: int
    header_h: int
    rows: int
    columns: int
    font_scale: float

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of the whole image, (height, width, 3)."""
        return (self.header_h + self.rows * (self.tile_h + self.band_h + _PAD) + _PAD,
                _PAD + self.columns * (self.tile_w + _PAD), 3)

    def tile_origin(self, i: int) -> tuple[int, int]:
        """Top-left pixel (row, column) of the image of cell ``i`` (row-major)."""
        r, c = divmod(i, self.columns)
        return (self.header_h + _PAD + r * (self.tile_h + self.band_h + _PAD),
                _PAD + c * (self.tile_w + _PAD))


def sheet_layout(height: int, width: int, num_tiles: int, *, columns: int | None = None,
                 scale: int | None = None) -> SheetLayout:
    """Layout of ``num_tiles`` images of ``height x width`` px in a grid.

    Args:
        height, width: episode image size [px].
        num_tiles: cells (shown frames + 2 panels for a sheet).
        columns: grid columns; by default the count in
            ``[ceil(sqrt(num_tiles)), ceil(sqrt(num_tiles)) + 2]`` that leaves the
            fewest empty cells (the smallest on ties).
        scale: upscale factor; by default the smallest integer that makes the
            longer image side at least 256 px (1 for images that large).
    """
    if num_tiles < 1:
        raise ValueError("a sheet needs at least one tile")
    if scale is None:
        scale = max(1, math.ceil(_TARGET_PX / max(height, width)))
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    if columns is None:
        lo = math.ceil(math.sqrt(num_tiles))
        columns = min(range(lo, lo + 3), key=lambda c: (-num_tiles % c, c))
        columns = min(columns, num_tiles)
    if columns < 1:
        raise ValueError(f"columns must be >= 1, got {columns}")
    tile_h, tile_w = height * scale, width * scale
    fs = float(np.clip(tile_w / 560.0, 0.35, 0.6))
    line = _line_height(fs)
    band_h = line + _bar_height(fs) + 8
    title = _line_height(1.3 * fs)
    return SheetLayout(scale=scale, tile_h=tile_h, tile_w=tile_w, band_h=band_h,
                       header_h=title + 2 * line + _PAD, rows=-(-num_tiles // columns),
                       columns=columns, font_scale=fs)


def _line_height(fs: float) -> int:
    (_, h), base = cv2.getTextSize("Ag", _FONT, fs, 1)
    return h + base + 6


def _bar_height(fs: float) -> int:
    return max(6, round(14 * fs))


# ---------------------------------------------------------------------------- drawing

@dataclass
class _Overlay:
    """Everything needed to draw tracks on any frame of one episode (scaled pixels)."""

    pts: np.ndarray  # (T, n, 2) float64, positions in the upscaled image [px]
    ok: np.ndarray  # (T, n) bool, in front of the camera and finite
    vis: np.ndarray  # (T, n) bool
    level: np.ndarray  # (T, n) int64, colormap level
    lut: np.ndarray  # (LEVELS, 3) uint8
    cond_pts: np.ndarray  # (T, Na, 2)
    cond_ok: np.ndarray  # (T, Na)
    cond_vis: np.ndarray  # (T, Na)
    cond_actuator: np.ndarray  # (Na,) bool, cond_idx == -1
    max_disp: float
    num_drawn: int
    line_w: int  # trail width [px]
    cond_w: int  # conditioning track width [px]


def _prepare(ep: Episode, *, color_by: str, max_tracks: int, seed: int, scale: int) -> _Overlay:
    K, c2w = ep.K, ep.cam_to_world
    T, N = ep.dims["T"], ep.dims["N"]
    sel = select_tracks(N, max_tracks, seed)
    tracks = ep.tracks[:, sel]  # (T, n, 3) m
    cond_idx = np.asarray(ep.cond_idx)

    def to_pixels(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uv, z = zip(*(project(points[t], K, c2w[t]) for t in range(T)), strict=True)
        uv, z = np.stack(uv), np.stack(z)
        ok = (z > _NEAR_Z) & np.isfinite(uv).all(axis=-1)
        return (uv + 0.5) * scale - 0.5, ok

    pts, ok = to_pixels(tracks)
    cond_pts, cond_ok = to_pixels(ep.cond_tracks)
    visible = ep.visible
    cond_vis = np.ones(cond_ok.shape, dtype=bool)
    dense = cond_idx >= 0
    cond_vis[:, dense] = visible[:, cond_idx[dense]]
    level, max_disp = _color_levels(tracks, color_by)
    return _Overlay(pts=pts, ok=ok, vis=visible[:, sel], level=level,
                    lut=_level_lut(color_by), cond_pts=cond_pts, cond_ok=cond_ok,
                    cond_vis=cond_vis, cond_actuator=~dense, max_disp=max_disp,
                    num_drawn=len(sel), line_w=max(1, round(ep.dims["W"] * scale / 640)),
                    cond_w=max(1, round(ep.dims["W"] * scale / 400)) + 2)


def _fixed(p: np.ndarray) -> np.ndarray:
    """Float pixel coordinates to OpenCV fixed point (``_SHIFT`` fractional bits)."""
    return np.round(np.clip(p, -1e6, 1e6) * (1 << _SHIFT)).astype(np.int32)


def _polylines(img: np.ndarray, segs: np.ndarray, color, width: int) -> None:
    if len(segs):
        cv2.polylines(img, list(segs), False, tuple(int(c) for c in color), width,
                      cv2.LINE_AA, _SHIFT)


def _draw_segments(img: np.ndarray, segs: np.ndarray, solid: np.ndarray, dim: np.ndarray,
                   colors: list[tuple[np.ndarray, np.ndarray]], width: int,
                   outline: bool = False, alpha: float = 1.0) -> None:
    """Draw segments (M, 2, 2) fixed point: ``dim`` ones blended at :data:`DIM_ALPHA`,
    ``solid`` ones at ``alpha`` (1: opaque).

    ``colors`` pairs a color with a mask over the M segments.
    """
    for mask, a in ((dim, DIM_ALPHA), (solid, alpha)):
        if not mask.any():
            continue
        layer = img.copy() if a < 1.0 else img
        if outline and mask is solid:
            _polylines(layer, segs[mask], _OUTLINE, width + 2)
        for color, m in colors:
            _polylines(layer, segs[mask & m], color, width)
        if a < 1.0:
            cv2.addWeighted(layer, a, img, 1.0 - a, 0.0, dst=img)


def _segments(pts: np.ndarray, ok: np.ndarray, vis: np.ndarray, t: int):
    """Segments k -> k + 1 for k < t: fixed-point ends (t*n, 2, 2) and solid / dim masks."""
    a, b = pts[:t], pts[1:t + 1]
    segs = _fixed(np.stack([a, b], axis=2)).reshape(-1, 2, 2)
    drawable = (ok[:t] & ok[1:t + 1]).reshape(-1)
    solid = drawable & (vis[:t] & vis[1:t + 1]).reshape(-1)
    return segs, solid, drawable & ~solid


def _draw_frame_tracks(img: np.ndarray, ov: _Overlay, t: int) -> None:
    """Draw tracks (frames 0..t) and conditioning tracks on an upscaled frame in place."""
    lw = ov.line_w
    if t > 0 and ov.num_drawn:
        segs, solid, dim = _segments(ov.pts, ov.ok, ov.vis, t)
        lev = ov.level[1:t + 1].reshape(-1)
        colors = [(ov.lut[q], lev == q) for q in np.unique(lev)]
        _draw_segments(img, segs, solid, dim, colors, lw, alpha=TRAIL_ALPHA)
    heads = np.flatnonzero(ov.ok[t] & ov.vis[t])
    centers = _fixed(ov.pts[t, heads])
    r = round((lw + 0.5) * (1 << _SHIFT))
    for i, c in zip(heads, centers, strict=True):
        color = tuple(int(x) for x in ov.lut[ov.level[t, i]])
        cv2.circle(img, (int(c[0]), int(c[1])), r, color, -1, cv2.LINE_AA, _SHIFT)

    cw = ov.cond_w
    if t > 0:
        segs, solid, dim = _segments(ov.cond_pts, ov.cond_ok, ov.cond_vis, t)
        _draw_segments(img, segs, solid, dim, [(HIGHLIGHT, np.ones(len(segs), bool))], cw,
                       outline=True)
    for a in np.flatnonzero(ov.cond_ok[t]):
        u, v = ov.cond_pts[t, a]
        _marker(img, float(u), float(v), cw + 3, ov.cond_actuator[a], bool(ov.cond_vis[t, a]))


def _marker(img: np.ndarray, u: float, v: float, r: int, diamond: bool, filled: bool) -> None:
    """Conditioning marker at (u, v): disc or diamond of radius r [px], white-rimmed."""
    if diamond:
        poly = _fixed(np.array([[u, v - r], [u + r, v], [u, v + r], [u - r, v]]))[None]
        if filled:
            cv2.fillPoly(img, poly, HIGHLIGHT, cv2.LINE_AA, _SHIFT)
        cv2.polylines(img, poly, True, (255, 255, 255) if filled else HIGHLIGHT, 1,
                      cv2.LINE_AA, _SHIFT)
        return
    c = tuple(int(x) for x in _fixed(np.array([u, v])))
    if filled:
        cv2.circle(img, c, r << _SHIFT, HIGHLIGHT, -1, cv2.LINE_AA, _SHIFT)
    cv2.circle(img, c, r << _SHIFT, (255, 255, 255) if filled else HIGHLIGHT, 1,
               cv2.LINE_AA, _SHIFT)


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    if scale == 1:
        return np.ascontiguousarray(img)
    h, w = img.shape[:2]
    return cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)


# ---------------------------------------------------------------------------- text

def _text(img: np.ndarray, s: str, x: int, y: int, fs: float, color=_INK) -> int:
    """Put text with its baseline at y; returns its width [px]."""
    cv2.putText(img, s, (int(x), int(y)), _FONT, fs, color, 1, cv2.LINE_AA)
    return cv2.getTextSize(s, _FONT, fs, 1)[0][0]


def _text_width(s: str, fs: float) -> int:
    return cv2.getTextSize(s, _FONT, fs, 1)[0][0]


def _bar(img: np.ndarray, x: int, y: int, w: int, h: int, lut: np.ndarray,
         reverse: bool = False) -> None:
    """A horizontal colorbar of ``lut`` (L, 3) at top-left (x, y)."""
    idx = np.round(np.linspace(0, len(lut) - 1, w)).astype(int)
    if reverse:
        idx = idx[::-1]
    idx = idx[:max(0, img.shape[1] - x)]  # a bar past the right edge is cut there
    img[y:y + h, x:x + len(idx)] = lut[idx][None]
    cv2.rectangle(img, (x - 1, y - 1), (x + w, y + h), _INK, 1)


def _items_width(items: list[tuple], fs: float) -> int:
    gap = _text_width(" ", fs)
    return sum(_text_width(it[1], fs) + gap if it[0] == "text"
               else it[2] + (3 if it[0] == "bar" else 1) * gap for it in items)


def _draw_items(img: np.ndarray, items: list[tuple], x: int, y: int, fs: float) -> None:
    """Draw legend items left to right, baseline y: ("text", s), ("bar", lut, w),
    ("line", color, w)."""
    gap = _text_width(" ", fs)
    h = _bar_height(fs)
    for it in items:
        if it[0] == "text":
            x += _text(img, it[1], x, y, fs) + gap
        elif it[0] == "bar":
            _bar(img, x + gap, y - h, it[2], h, it[1])
            x += it[2] + 3 * gap
        else:
            yy = y - h // 2
            cv2.line(img, (x, yy), (x + it[2], yy), _OUTLINE, 5, cv2.LINE_AA)
            cv2.line(img, (x, yy), (x + it[2], yy), it[1], 3, cv2.LINE_AA)
            x += it[2] + gap


def _fit(lines: list[list[tuple]], fs: float, width: int) -> float:
    """The largest font scale <= fs at which every line fits ``width``."""
    while fs > 0.25 and max(_items_width(li, fs) for li in lines) > width:
        fs *= 0.92
    return fs


def _header(img: np.ndarray, ep: Episode, lay: SheetLayout, ov: _Overlay, color_by: str,
            extra: str = "") -> None:
    m, d = ep.meta, ep.dims
    fs = lay.font_scale
    n_act = int(ov.cond_actuator.sum())
    facts = (f"{m.get('category', '?')} / {m.get('subtype', '?')}   {float(m['fps']):g} fps   "
             f"T {d['T']}   N {d['N']}   {d['H']}x{d['W']} px   cond {d['Na']}"
             + (f" ({n_act} actuator path{'s' * (n_act != 1)})" if n_act else "")
             + (f"   G {d['G']}" if d["G"] else "") + f"   split {m.get('split', '?')}" + extra)
    if color_by == "time":
        scale_items = [("text", "frame 0"), ("bar", ov.lut, 90), ("text", f"{d['T'] - 1}")]
    else:
        scale_items = [("text", "0"), ("bar", ov.lut, 90),
                       ("text", f"{ov.max_disp * 100:.1f} cm displacement")]
    legend = [("text", f"{ov.num_drawn} of {d['N']} tracks by {color_by}:"), *scale_items,
              ("text", "  occluded: dimmed  "), ("line", HIGHLIGHT, 28),
              ("text", "conditioning")]
    width = img.shape[1] - 2 * _PAD
    title_fs = _fit([[("text", ep.episode_id)]], 1.3 * fs, width)
    fs = _fit([[("text", facts)], legend], fs, width)
    y = _line_height(1.3 * lay.font_scale) - 6
    _text(img, ep.episode_id, _PAD, y, title_fs)
    y += _line_height(lay.font_scale)
    _text(img, facts, _PAD, y, fs)
    y += _line_height(lay.font_scale)
    _draw_items(img, legend, _PAD, y, fs)


def _canvas(lay: SheetLayout) -> np.ndarray:
    img = np.empty(lay.shape, dtype=np.uint8)
    img[:] = _BACKGROUND
    return img


def _place(img: np.ndarray, lay: SheetLayout, i: int, tile: np.ndarray) -> tuple[int, int]:
    y, x = lay.tile_origin(i)
    img[y:y + lay.tile_h, x:x + lay.tile_w] = tile
    return y + lay.tile_h, x  # top-left of the label band


def _frame_cell(img, lay, i, ep, ov, t, rgb_t, fps) -> None:
    tile = _upscale(rgb_t, lay.scale)
    _draw_frame_tracks(tile, ov, t)
    y, x = _place(img, lay, i, tile)
    vis = float(ep.visible[t].mean()) * 100
    label = f"frame {t}   {t / fps:.2f} s   visible {vis:.0f}%"
    _text(img, label, x, y + _line_height(lay.font_scale) - 4,
          _fit([[("text", label)]], lay.font_scale, lay.tile_w))


def _depth_cell(img, lay, i, depth_t, t, near, far) -> None:
    y, x = _place(img, lay, i, _upscale(depth_colors(depth_t, near, far), lay.scale))
    fs = lay.font_scale
    h = _bar_height(fs)
    _bar(img, x + 1, y + 4, lay.tile_w - 2, h, _lut("depth"), reverse=True)
    yb = y + 4 + h + _line_height(fs) - 6
    left, mid, right = f"{near:.2f} m", f"depth {t} (objects)", f"{far:.2f} m"
    fs2 = _fit([[("text", left), ("text", mid), ("text", right)]], fs, lay.tile_w)
    _text(img, left, x, yb, fs2)
    _text(img, mid, x + (lay.tile_w - _text_width(mid, fs2)) // 2, yb, fs2)
    _text(img, right, x + lay.tile_w - _text_width(right, fs2), yb, fs2)


def _instance_cell(img, lay, i, instance_t, t) -> None:
    y, x = _place(img, lay, i, _upscale(instance_colors(instance_t, background=0), lay.scale))
    fs = lay.font_scale
    ids = [int(k) for k in np.unique(instance_t) if k > 0]
    items = [("text", f"instance {t}:")]
    for k in ids[:12]:
        items += [("line", instance_color(k), 14),
                  ("text", str(k))]
    if len(ids) > 12:
        items.append(("text", "..."))
    _draw_items(img, items, x, y + _line_height(fs) + 2, _fit([items], fs, lay.tile_w))


# ---------------------------------------------------------------------------- public API

def contact_sheet(episode: Episode, *, color_by: str = "time",
                  max_tracks: int = DEFAULT_MAX_TRACKS,
                  frames: int | Sequence[int] | None = None, columns: int | None = None,
                  scale: int | None = None, seed: int = 0) -> np.ndarray:
    """A contact sheet of one episode (see the module docstring for what it shows).

    Args:
        episode: the episode (arrays are read as needed).
        color_by: ``"time"`` or ``"displacement"`` (see :func:`track_colors`).
        max_tracks: tracks drawn at most, a seeded subsample (:func:`select_tracks`);
            the default :data:`DEFAULT_MAX_TRACKS` keeps the frames readable.
        frames: frames to show: all (``None``), K evenly spaced (int) or indices.
        columns: grid columns (default: see :func:`sheet_layout`).
        scale: integer upscale factor (default: longer side >= 256 px).
        seed: seed of the track subsample.

    Returns:
        RGB image, shape ``sheet_layout(H, W, F + 2, ...).shape`` uint8, F the
        number of shown frames; the cells are the F frames in order, then the
        depth and the instance panel of frame 0.
    """
    d = episode.dims
    shown = select_frames(d["T"], frames)
    lay = sheet_layout(d["H"], d["W"], len(shown) + 2, columns=columns, scale=scale)
    ov = _prepare(episode, color_by=color_by, max_tracks=max_tracks, seed=seed,
                  scale=lay.scale)
    img = _canvas(lay)
    _header(img, episode, lay, ov, color_by)
    rgb, fps = episode.rgb, float(episode.meta["fps"])
    for i, t in enumerate(shown):
        _frame_cell(img, lay, i, episode, ov, int(t), rgb[t], fps)
    depth0, instance0 = episode.depth[0], episode.instance[0]
    _depth_cell(img, lay, len(shown), depth0, 0, *depth_range(depth0, instance0))
    _instance_cell(img, lay, len(shown) + 1, instance0, 0)
    return img


def video_frames(episode: Episode, *, color_by: str = "time",
                 max_tracks: int = DEFAULT_MAX_TRACKS,
                 scale: int | None = None, seed: int = 0) -> Iterator[np.ndarray]:
    """The frames of :func:`write_video`: per episode frame t, the frame with the
    tracks drawn up to t, the depth map and the instance mask of frame t side by
    side, under the sheet's title. The depth colormap spans the objects' depths over
    all frames (:func:`depth_range`).

    Yields:
        T RGB images of one shape (height, width, 3) uint8, both sizes even.
    """
    d = episode.dims
    lay = sheet_layout(d["H"], d["W"], 3, columns=3, scale=scale)
    ov = _prepare(episode, color_by=color_by, max_tracks=max_tracks, seed=seed,
                  scale=lay.scale)
    base = _canvas(lay)
    _header(base, episode, lay, ov, color_by)
    rgb, depth, instance = episode.rgb, episode.depth, episode.instance
    near, far = depth_range(depth, instance)
    fps = float(episode.meta["fps"])
    h, w = lay.shape[:2]
    for t in range(d["T"]):
        img = base.copy()
        _frame_cell(img, lay, 0, episode, ov, t, rgb[t], fps)
        _depth_cell(img, lay, 1, depth[t], t, near, far)
        _instance_cell(img, lay, 2, instance[t], t)
        if h % 2 or w % 2:  # most MPEG-4 encoders want even sizes
            img = np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), constant_values=255)
        yield img


def write_sheet(episode: Episode, out: str | os.PathLike[str], **kw) -> Path:
    """Write :func:`contact_sheet` as an image file (PNG, or any format OpenCV
    encodes by the extension), atomically: the file appears complete or not at all.

    Args:
        episode: the episode.
        out: the image path; its folder is created.
        **kw: options of :func:`contact_sheet`.

    Returns:
        The written path.

    Raises:
        InvalidName: ``out`` is a symbolic link (it is never written through).
    """
    out = Path(out)
    out = path_inside(out.parent, out.name)
    img = contact_sheet(episode, **kw)
    params = [cv2.IMWRITE_PNG_COMPRESSION, 6] if out.suffix.lower() == ".png" else []
    try:
        ok, buf = cv2.imencode(out.suffix or ".png", img[..., ::-1], params)
    except cv2.error as exc:
        raise ValueError(f"cannot encode an image as {out.suffix!r}: {exc}") from exc
    if not ok:
        raise ValueError(f"cannot encode an image as {out.suffix!r}")
    with atomic_path(out) as tmp:
        tmp.write_bytes(buf.tobytes())
    log.info("wrote %s (%d x %d px, %d bytes)", out, img.shape[1], img.shape[0], buf.size)
    return out


def write_video(episode: Episode, out: str | os.PathLike[str], *, fps: float | None = None,
                **kw) -> Path:
    """Write :func:`video_frames` as an MPEG-4 video (OpenCV, fourcc ``mp4v``), atomically.

    Args:
        episode: the episode.
        out: the video path (``.mp4``); its folder is created.
        fps: video frame rate [1/s]; default the episode's ``meta["fps"]``.
        **kw: options of :func:`video_frames`.

    Returns:
        The written path.

    Raises:
        RuntimeError: OpenCV cannot write this container or codec, or the
            written file does not hold T frames.
        InvalidName: ``out`` is a symbolic link (it is never written through).
    """
    out = Path(out)
    out = path_inside(out.parent, out.name)
    fps = float(episode.meta["fps"] if fps is None else fps)
    if not fps > 0:
        raise ValueError(f"video fps must be > 0, got {fps}")
    frames = video_frames(episode, **kw)
    first = next(frames)
    h, w = first.shape[:2]
    with atomic_path(out) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV cannot write an mp4v video to {out} "
                               "(is its FFmpeg backend available?)")
        count = 0
        try:
            for img in (first, *frames):
                writer.write(np.ascontiguousarray(img[..., ::-1]))
                count += 1
        finally:
            writer.release()
        cap = cv2.VideoCapture(str(tmp))
        written = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else -1
        cap.release()
        if written != count:
            raise RuntimeError(f"{out}: the video holds {written} frames, expected {count}")
    log.info("wrote %s (%d frames of %d x %d px at %g fps)", out, count, w, h, fps)
    return out
