"""Procedural textures, lighting and shading, made on the fly (nothing downloaded)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pz_dataset.config import check_ranges
from pz_dataset.observe.render import Hits, SceneMesh

PATTERNS = ("solid", "checker", "stripes", "noise", "dots")


def random_palette(rng: np.random.Generator) -> np.ndarray:
    """Two contrasting albedos in [0, 1], shape (2, 3)."""
    a = rng.uniform(0.05, 0.95, 3)
    b = np.clip(1.0 - a + rng.normal(0, 0.15, 3), 0.05, 0.95)
    return np.stack([a, b])


def procedural_texture(rng: np.random.Generator, size: int = 128,
                       patterns: tuple[str, ...] = PATTERNS) -> np.ndarray:
    """A random texture image in [0, 1], shape (size, size, 3)."""
    kind = str(rng.choice(list(patterns)))
    c = random_palette(rng)
    y, x = np.mgrid[0:size, 0:size] / size
    if kind == "solid":
        mask = np.zeros((size, size))
    elif kind == "checker":
        n = int(rng.integers(2, 9))
        mask = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(float)
    elif kind == "stripes":
        n = int(rng.integers(2, 12))
        ang = rng.uniform(0, np.pi)
        mask = (np.floor((x * np.cos(ang) + y * np.sin(ang)) * n) % 2).astype(float)
    elif kind == "dots":
        n = int(rng.integers(3, 8))
        fx, fy = (x * n) % 1 - 0.5, (y * n) % 1 - 0.5
        mask = (fx * fx + fy * fy < rng.uniform(0.04, 0.16)).astype(float)
    else:  # smooth value noise: a coarse random grid, bilinearly upsampled
        g = int(rng.integers(3, 9))
        grid = rng.random((g + 1, g + 1))
        gx, gy = x * g, y * g
        i, j = np.floor(gx).astype(int), np.floor(gy).astype(int)
        fx, fy = gx - i, gy - j
        mask = (grid[j, i] * (1 - fx) * (1 - fy) + grid[j, i + 1] * fx * (1 - fy)
                + grid[j + 1, i] * (1 - fx) * fy + grid[j + 1, i + 1] * fx * fy)
    img = c[0] * (1 - mask[..., None]) + c[1] * mask[..., None]
    grain = rng.uniform(0.0, 0.06)
    img = img * (1 + grain * rng.standard_normal((size, size, 1)))
    return np.clip(img, 0.0, 1.0)


@dataclass
class LightingConfig:
    """Randomized light: one directional light plus ambient."""

    #: light elevation above the horizon [deg]
    elevation_deg: tuple[float, float] = (25.0, 85.0)
    #: directional intensity
    intensity: tuple[float, float] = (0.6, 1.1)
    #: ambient fraction
    ambient: tuple[float, float] = (0.2, 0.5)

    def validate(self) -> None:
        check_ranges(self, "elevation_deg", "intensity", "ambient")


@dataclass
class Lighting:
    direction: np.ndarray  # (3,) unit, towards the light
    intensity: float
    ambient: float
    background: np.ndarray  # (2, 3) top and bottom colors of the backdrop

    @classmethod
    def sample(cls, config: LightingConfig, rng: np.random.Generator) -> Lighting:
        el = np.deg2rad(rng.uniform(*config.elevation_deg))
        az = rng.uniform(0, 2 * np.pi)
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        bg = np.stack([rng.uniform(0.4, 1.0, 3), rng.uniform(0.2, 0.9, 3)])
        return cls(d, float(rng.uniform(*config.intensity)), float(rng.uniform(*config.ambient)),
                   bg)


def shade(mesh: SceneMesh, hits: Hits, verts: np.ndarray, dirs: np.ndarray,
          light: Lighting, height: int, width: int) -> np.ndarray:
    """Color of one frame, uint8 (H, W, 3): albedo x (ambient + Lambert), two-sided."""
    n = len(hits.face)
    hit = hits.face >= 0
    rows = np.arange(height).repeat(width) / max(height - 1, 1)
    color = (light.background[0] * (1 - rows[:, None]) + light.background[1] * rows[:, None])
    f = hits.face[hit]
    u, v = hits.u[hit].astype(np.float64), hits.v[hit].astype(np.float64)
    w = np.stack([u, v, 1.0 - u - v], axis=-1)
    tri = mesh.faces[f]
    p0, p1, p2 = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    facing = np.einsum("nd,nd->n", normal, dirs[hit]) > 0
    normal[facing] *= -1  # two-sided: the normal faces the camera
    albedo = np.empty((len(f), 3))
    obj = mesh.face_object[f]
    for k in np.unique(obj):
        sel = obj == k
        o = mesh.scene.objects[k]
        a = o.appearance
        local_face = f[sel] - mesh.face_offset[k]
        if a.texture is not None:
            uv = np.einsum("nk,nkd->nd", w[sel], a.uv[local_face])
            back = hits.sign[hit][sel] < 0
            albedo[sel] = _sample(a.texture, uv)
            if a.back_texture is not None and back.any():
                idx = np.nonzero(sel)[0][back]
                albedo[idx] = _sample(a.back_texture, uv[back])
        elif a.colors is not None:
            vid = o.faces[local_face]  # (m, 3) local vertex ids
            albedo[sel] = np.einsum("nk,nkd->nd", w[sel], a.colors[vid])
        else:
            albedo[sel] = 0.7
    lam = np.clip(normal @ light.direction, 0.0, 1.0)
    color[hit] = albedo * (light.ambient + (1 - light.ambient) * light.intensity * lam)[:, None]
    out = np.clip(color * 255.0 + 0.5, 0, 255).astype(np.uint8)
    assert out.shape == (n, 3)
    return out.reshape(height, width, 3)


def _sample(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Nearest texel of ``uv`` in [0, 1] (wrapping), shape (n, 3)."""
    h, w = texture.shape[:2]
    x = np.floor((uv[:, 0] % 1.0) * w).astype(np.int64) % w
    y = np.floor((1.0 - uv[:, 1] % 1.0) * h).astype(np.int64) % h
    return texture[y, x]
