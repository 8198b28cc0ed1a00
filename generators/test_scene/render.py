"""Exact analytic ray casting of boxes, spheres and a floor square.

Every pixel's ray (through the pixel center, OpenCV convention) is intersected
with each shape in closed form; the nearest hit gives depth, instance id, the
surface point in the shape's local frame and a shaded color. No mesh, no
rasterization error: depth, mask and tracks agree exactly up to float32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Shape:
    """A rigid shape with a procedural two-color texture.

    ``kind`` is ``"box"`` (``extent`` = half edge lengths, shape (3,)) or
    ``"sphere"`` (``extent[0]`` = radius). Poses per frame: ``rotations``
    (T, 3, 3) local -> world, ``positions`` (T, 3) [m].
    """

    kind: str
    extent: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    colors: np.ndarray  # (2, 3) albedo in [0, 1]
    cells: float  # checker cells per unit of the face parameter
    pattern: str  # "checker" or "stripes"


@dataclass
class Floor:
    half_size: float
    colors: np.ndarray  # (2, 3)
    cell_m: float
    pattern: str


@dataclass
class Frame:
    depth: np.ndarray  # (H, W) float64, 0 = no surface
    instance: np.ndarray  # (H, W) uint16, 0 = floor or background
    local: np.ndarray  # (H, W, 3) hit point in the hit shape's local frame
    rgb: np.ndarray  # (H, W, 3) uint8


def pixel_rays(K: np.ndarray, cam_to_world: np.ndarray, height: int,
               width: int) -> tuple[np.ndarray, np.ndarray]:
    """Ray origin (3,) and directions (H*W, 3) with unit camera-z component.

    With that scaling, the ray parameter of a hit is its z-depth.
    """
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    Kinv = np.linalg.inv(K)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=-1)
    d_cam = pix @ Kinv.T
    d_cam /= d_cam[:, 2:3]
    return cam_to_world[:3, 3].copy(), d_cam @ cam_to_world[:3, :3].T


def _checker(a: np.ndarray, b: np.ndarray, pattern: str) -> np.ndarray:
    if pattern == "stripes":
        return (np.floor(a) % 2).astype(np.int64)
    return ((np.floor(a) + np.floor(b)) % 2).astype(np.int64)


def _hit_box(o: np.ndarray, d: np.ndarray, R: np.ndarray, p: np.ndarray,
             h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entry parameter t (inf = miss), local hit point, local face normal."""
    o_l = (o - p) @ R  # R^T (o - p)
    d_l = d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-h - o_l) / d_l
        t2 = (h - o_l) / d_l
    lo = np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2))
    hi = np.where(np.isnan(t1), np.inf, np.maximum(t1, t2))
    axis = np.argmax(lo, axis=1)
    tmin = lo[np.arange(len(d)), axis]
    tmax = hi.min(axis=1)
    hit = (tmax >= tmin) & (tmin > 1e-6)
    t = np.where(hit, tmin, np.inf)
    local = o_l + np.where(hit, tmin, 0.0)[:, None] * d_l
    normal = np.zeros_like(local)
    normal[np.arange(len(d)), axis] = -np.sign(d_l[np.arange(len(d)), axis])
    return t, local, normal


def _hit_sphere(o: np.ndarray, d: np.ndarray, R: np.ndarray, p: np.ndarray,
                r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    oc = o - p
    a = np.einsum("ij,ij->i", d, d)
    b = 2.0 * d @ oc
    c = oc @ oc - r * r
    disc = b * b - 4 * a * c
    hit = disc >= 0
    sq = np.sqrt(np.where(hit, disc, 0.0))
    t = (-b - sq) / (2 * a)
    hit &= t > 1e-6
    t = np.where(hit, t, np.inf)
    world = o + np.where(hit, t, 0.0)[:, None] * d
    local = (world - p) @ R
    normal = local / r
    return t, local, normal


def render(shapes: list[Shape], floor: Floor, frame: int, K: np.ndarray,
           cam_to_world: np.ndarray, height: int, width: int, light_dir: np.ndarray,
           ambient: float, background: np.ndarray) -> Frame:
    """Render one frame of the scene."""
    o, d = pixel_rays(K, cam_to_world, height, width)
    n_rays = len(d)
    best_t = np.full(n_rays, np.inf)
    inst = np.zeros(n_rays, dtype=np.uint16)
    local = np.zeros((n_rays, 3))
    albedo = np.tile(background, (n_rays, 1))
    normal_w = np.zeros((n_rays, 3))
    normal_w[:, 2] = 1.0

    # floor: the plane z = 0 inside a square
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
    pf = o + np.where(np.isfinite(tf), tf, 0.0)[:, None] * d
    inside = (np.abs(pf[:, 0]) <= floor.half_size) & (np.abs(pf[:, 1]) <= floor.half_size)
    tf = np.where(inside, tf, np.inf)
    hitf = tf < best_t
    best_t = np.where(hitf, tf, best_t)
    k = _checker(pf[:, 0] / floor.cell_m, pf[:, 1] / floor.cell_m, floor.pattern)
    albedo = np.where(hitf[:, None], floor.colors[k], albedo)

    for i, s in enumerate(shapes, start=1):
        R, p = s.rotations[frame], s.positions[frame]
        if s.kind == "box":
            t, loc, n_l = _hit_box(o, d, R, p, s.extent)
            # two face coordinates: the local axes other than the normal's
            ax = np.argmax(np.abs(n_l), axis=1)
            a_idx, b_idx = (ax + 1) % 3, (ax + 2) % 3
            rows = np.arange(n_rays)
            ua = loc[rows, a_idx] / s.extent[a_idx]
            ub = loc[rows, b_idx] / s.extent[b_idx]
        else:
            t, loc, n_l = _hit_sphere(o, d, R, p, float(s.extent[0]))
            ua = np.arctan2(loc[:, 1], loc[:, 0]) / np.pi
            ub = np.arcsin(np.clip(loc[:, 2] / s.extent[0], -1, 1)) / (0.5 * np.pi)
        closer = t < best_t
        best_t = np.where(closer, t, best_t)
        inst = np.where(closer, np.uint16(i), inst)
        local = np.where(closer[:, None], loc, local)
        kk = _checker(ua * s.cells, ub * s.cells, s.pattern)
        albedo = np.where(closer[:, None], s.colors[kk], albedo)
        normal_w = np.where(closer[:, None], n_l @ R.T, normal_w)

    hit_any = np.isfinite(best_t)
    depth = np.where(hit_any, best_t, 0.0)
    lambert = np.clip(normal_w @ light_dir, 0.0, 1.0)
    shade = np.where(hit_any, ambient + (1 - ambient) * lambert, 1.0)
    rgb = np.clip(albedo * shade[:, None] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return Frame(
        depth=depth.reshape(height, width),
        instance=inst.reshape(height, width),
        local=local.reshape(height, width, 3),
        rgb=rgb.reshape(height, width, 3),
    )
