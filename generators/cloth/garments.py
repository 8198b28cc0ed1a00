"""Procedural garment meshes: towels, t-shirts and shorts as flat triangulated outlines.

Each garment is a parametric 2D outline (meters, x across, y along its length)
whose corners are rounded by Chaikin corner cutting (after cutting the edges
into pieces of the corner radius, so only corners round), resampled at the target
edge length and filled with a triangular lattice of the same spacing, then
triangulated (Delaunay, SciPy) and clipped to the outline. The result is one
flat, single-layer sheet: a two-manifold with one boundary loop, no degenerate
triangles, near-uniform edges and UVs from the 2D coordinates. Parameter
ranges follow the spirit of the procedural cloth of Lips et al. (2024); they
are fields of :class:`GarmentConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.mathutil import uniform
from pz_dataset.config import NonNegativeInt, PositiveRange, Range

KINDS = ("towel", "tshirt", "shorts")


@dataclass
class GarmentConfig:
    """Ranges ``[low, high]`` of the garment parameters [m, deg]."""

    #: target triangle edge length [m] (used when target_vertices is 0)
    edge_length_m: float = 0.02
    #: if > 0, choose the edge length per garment so the mesh has about this many
    #: vertices (simulation cost grows with the vertex count, not the garment size)
    target_vertices: int = 0
    #: towel width and length
    towel_width_m: PositiveRange = (0.3, 0.7)
    towel_aspect: PositiveRange = (1.0, 2.0)
    #: t-shirt: body width at the waist and at the chest, body length
    tshirt_waist_m: PositiveRange = (0.4, 0.55)
    tshirt_chest_m: PositiveRange = (0.42, 0.6)
    tshirt_length_m: PositiveRange = (0.55, 0.75)
    #: t-shirt: shoulder width, neck width and depth
    tshirt_shoulder_m: PositiveRange = (0.36, 0.5)
    tshirt_neck_m: PositiveRange = (0.14, 0.2)
    tshirt_neck_depth_m: PositiveRange = (0.04, 0.1)
    #: t-shirt: sleeve length and width, and sleeve angle below horizontal [deg]
    tshirt_sleeve_length_m: PositiveRange = (0.12, 0.25)
    tshirt_sleeve_width_m: PositiveRange = (0.12, 0.18)
    tshirt_sleeve_angle_deg: Range = (10.0, 45.0)
    #: shorts: waist width, crotch height, leg length and leg width at the hem
    shorts_waist_m: PositiveRange = (0.35, 0.5)
    shorts_crotch_m: PositiveRange = (0.2, 0.3)
    shorts_leg_length_m: PositiveRange = (0.1, 0.3)
    shorts_leg_width_m: PositiveRange = (0.18, 0.3)
    #: shorts: outward angle of the legs [deg]
    shorts_leg_angle_deg: Range = (0.0, 12.0)
    #: corner radius: the outline is cut into pieces this long, then rounded [m]
    corner_radius_m: PositiveRange = (0.01, 0.04)
    #: corner rounding passes (Chaikin)
    rounding: NonNegativeInt = 3

    def validate(self) -> None:
        if not 0.003 <= self.edge_length_m <= 0.1:
            raise ValueError(f"edge_length_m must lie in [0.003, 0.1], got {self.edge_length_m}")
        if self.target_vertices < 0 or 0 < self.target_vertices < 20:
            raise ValueError(f"target_vertices must be 0 or >= 20, got {self.target_vertices}")


@dataclass
class Garment:
    kind: str
    vertices: np.ndarray  # (V, 3), flat at z = 0 [m]
    faces: np.ndarray  # (F, 3), counter-clockwise seen from +z
    uv: np.ndarray  # (F, 3, 2)
    outline: np.ndarray  # (B, 2) the smoothed outline
    params: dict[str, float]

    @property
    def boundary_vertices(self) -> np.ndarray:
        """Indices of the vertices on the outline."""
        e = np.sort(np.concatenate([self.faces[:, [0, 1]], self.faces[:, [1, 2]],
                                    self.faces[:, [2, 0]]]), axis=1)
        uniq, counts = np.unique(e, axis=0, return_counts=True)
        return np.unique(uniq[counts == 1])


def towel_outline(c: GarmentConfig, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    w = uniform(rng, c.towel_width_m)
    length = w * uniform(rng, c.towel_aspect)
    pts = np.array([[-w / 2, 0], [w / 2, 0], [w / 2, length], [-w / 2, length]])
    return pts, {"width_m": w, "length_m": length}


def tshirt_outline(c: GarmentConfig, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    waist, chest = uniform(rng, c.tshirt_waist_m), uniform(rng, c.tshirt_chest_m)
    L, sh = uniform(rng, c.tshirt_length_m), uniform(rng, c.tshirt_shoulder_m)
    neck, nd = uniform(rng, c.tshirt_neck_m), uniform(rng, c.tshirt_neck_depth_m)
    sl, sw = uniform(rng, c.tshirt_sleeve_length_m), uniform(rng, c.tshirt_sleeve_width_m)
    ang = np.deg2rad(uniform(rng, c.tshirt_sleeve_angle_deg))
    sh = max(sh, neck + 0.06)
    armpit_y = L - sw / np.cos(ang) * 0.9
    d = np.array([np.cos(ang), -np.sin(ang)])  # sleeve direction (right side)
    n = np.array([np.sin(ang), np.cos(ang)])  # its upward normal
    shoulder = np.array([sh / 2, L])
    armpit = np.array([chest / 2, armpit_y])
    cuff_top = shoulder + d * sl
    cuff_bottom = cuff_top - n * sw
    right = [np.array([waist / 2, 0.0]), armpit, cuff_bottom, cuff_top, shoulder,
             np.array([neck / 2, L])]
    neck_pts = [np.array([neck / 2 * np.cos(t), L - nd * np.sin(t)])
                for t in np.linspace(0, np.pi, 9)[1:-1]]
    left = [p * [-1, 1] for p in reversed(right)]
    pts = np.array([*right, *neck_pts, *left])
    return pts, {"waist_m": waist, "chest_m": chest, "length_m": L, "shoulder_m": sh,
                 "neck_m": neck, "neck_depth_m": nd, "sleeve_length_m": sl,
                 "sleeve_width_m": sw, "sleeve_angle_deg": float(np.rad2deg(ang))}


def shorts_outline(c: GarmentConfig, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    waist, crotch = uniform(rng, c.shorts_waist_m), uniform(rng, c.shorts_crotch_m)
    ll, lw = uniform(rng, c.shorts_leg_length_m), uniform(rng, c.shorts_leg_width_m)
    ang = np.deg2rad(uniform(rng, c.shorts_leg_angle_deg))
    top = crotch + ll
    hem_in = np.array([0.02, 0.0])
    outer_top = np.array([waist / 2, top])
    outer_hem = np.array([max(lw + 0.02, waist / 2) + ll * np.tan(ang), 0.0])
    inner_hem = hem_in + [ll * np.tan(ang) * 0.3, 0.0]
    crotch_pt = np.array([0.0, ll])
    right = [crotch_pt, inner_hem, outer_hem, outer_top]
    left = [p * [-1, 1] for p in reversed(right[1:])]
    pts = np.array([*right, *left])
    return pts, {"waist_m": waist, "crotch_m": crotch, "leg_length_m": ll, "leg_width_m": lw,
                 "leg_angle_deg": float(np.rad2deg(ang))}


def _densify(pts: np.ndarray, step: float) -> np.ndarray:
    """Insert points every ``step`` along each edge, keeping the corners."""
    out = []
    for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + (b - a) * (np.arange(n) / n)[:, None])
    return np.concatenate(out)


def _chaikin(pts: np.ndarray, passes: int) -> np.ndarray:
    for _ in range(passes):
        nxt = np.roll(pts, -1, axis=0)
        pts = np.stack([0.75 * pts + 0.25 * nxt, 0.25 * pts + 0.75 * nxt], axis=1).reshape(-1, 2)
    return pts


def _resample(pts: np.ndarray, h: float) -> np.ndarray:
    closed = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(np.ceil(s[-1] / h)), 8)
    t = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=-1)


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, vectorized over points."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cond = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (cond & (x < xc)).sum(axis=1) % 2 == 1


def _segment_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("pmd,md->pm", points[:, None] - a, ab) / np.einsum("md,md->m", ab, ab),
                0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - closest, axis=-1).min(axis=1)


def triangulate(outline: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Near-uniform triangles of edge length about ``h`` filling a closed outline."""
    from scipy.spatial import Delaunay

    boundary = _resample(outline, h)
    lo, hi = boundary.min(axis=0), boundary.max(axis=0)
    ys = np.arange(lo[1] + h * 0.5, hi[1], h * np.sqrt(3) / 2)
    rows = []
    for i, y in enumerate(ys):  # a triangular lattice: odd rows shifted by h / 2
        xs = np.arange(lo[0] + (0.5 * h if i % 2 else 0.0), hi[0], h)
        rows.append(np.stack([xs, np.full_like(xs, y)], axis=-1))
    grid = np.concatenate(rows) if rows else np.zeros((0, 2))
    keep = _inside(grid, boundary)
    grid = grid[keep]
    grid = grid[_segment_distance(grid, boundary) > 0.6 * h]
    pts = np.concatenate([boundary, grid])
    tri = Delaunay(pts).simplices
    centroid = pts[tri].mean(axis=1)
    tri = tri[_inside(centroid, boundary)]
    # drop slivers along the outline (three boundary points in a row)
    p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    area = 0.5 * np.abs((p1 - p0)[:, 0] * (p2 - p0)[:, 1] - (p1 - p0)[:, 1] * (p2 - p0)[:, 0])
    tri = tri[area > 0.05 * h * h]
    # counter-clockwise seen from +z
    p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    cross = (p1 - p0)[:, 0] * (p2 - p0)[:, 1] - (p1 - p0)[:, 1] * (p2 - p0)[:, 0]
    tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
    used = np.unique(tri)
    remap = -np.ones(len(pts), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return pts[used], remap[tri]


def make_garment(kind: str, config: GarmentConfig, rng: np.random.Generator) -> Garment:
    """A random garment of ``kind`` (towel, tshirt, shorts), flat at z = 0, centered."""
    config.validate()
    builders = {"towel": towel_outline, "tshirt": tshirt_outline, "shorts": shorts_outline}
    if kind not in builders:
        raise ValueError(f"unknown garment {kind!r}; known: {', '.join(KINDS)}")
    outline, params = builders[kind](config, rng)
    radius = uniform(rng, config.corner_radius_m)
    params["corner_radius_m"] = radius
    outline = _chaikin(_densify(outline, radius), config.rounding)
    h = config.edge_length_m
    if config.target_vertices:
        x, y = outline[:, 0], outline[:, 1]
        area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        # a triangular lattice of spacing h has 2 / (sqrt(3) h^2) vertices per unit area
        h = float(np.sqrt(2.0 * area / (np.sqrt(3.0) * config.target_vertices)))
    params["edge_length_m"] = h
    v2, faces = triangulate(outline, h)
    center = (v2.min(axis=0) + v2.max(axis=0)) / 2
    v2 = v2 - center
    outline = outline - center
    span = np.maximum(v2.max(axis=0) - v2.min(axis=0), 1e-9)
    uv = ((v2 - v2.min(axis=0)) / span.max())[faces]
    verts = np.concatenate([v2, np.zeros((len(v2), 1))], axis=1)
    return Garment(kind, verts, faces.astype(np.int64), uv, outline, params)
