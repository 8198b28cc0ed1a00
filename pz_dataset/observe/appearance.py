"""Lighting, materials and shading of the ray-cast frames (nothing downloaded).

Shading runs in linear light and is encoded to sRGB at the end: albedo
textures are sRGB-encoded, so they are linearized first. One pixel's color is

    albedo * (ambient * hemisphere(n) * AO + (1 - ambient) * sum_l E_l * max(n.l, 0) * V_l)
    + (1 - ambient) * sum_l E_l * max(n.l, 0) * V_l * k_s * (s + 8) / 8 * max(n.h, 0) ** s

with point lights ``l`` of irradiance ``E_l`` at the scene center (falling off
with the squared distance), shadow visibility ``V_l`` from one shadow ray per
pixel towards a point jittered over the light's disk (soft edges), ambient
occlusion ``AO`` from a few cosine-weighted rays per pixel, and a normalized
Blinn-Phong lobe whose exponent ``s = 2 / roughness ** 4 - 2`` comes from each
object's randomized roughness. Shadow and AO rays query the same Warp BVH as
the camera rays. The per-pixel random numbers are drawn once per episode, so
a still surface keeps its noise pattern from frame to frame (no flicker), and
AO of still surfaces far from moving geometry is reused across frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Annotated

import numpy as np

from pz_dataset.config import (
    DISTRIBUTION,
    OMIT_DEFAULT,
    NonNegativeRange,
    PositiveInt,
    PositiveRange,
    Probability,
    ProbabilityRange,
    Range,
)
from pz_dataset.observe.render import Hits, SceneMesh
from pz_dataset.observe.scene import SceneTrajectory
from pz_dataset.observe.textures import (
    PATTERNS,
    folder_textures,
    image_paths,
    procedural_texture,
    random_palette,
)

__all__ = ["PATTERNS", "RAY_RANDOMS", "AppearanceConfig", "Lighting", "LightingConfig", "Shader",
           "apply_texture_dir", "background_colors", "encode_srgb8", "linear_to_srgb",
           "procedural_texture", "random_palette", "sample_materials", "srgb_to_linear"]

#: Smooth (interpolated) normals are used where they stay within this angle of
#: the face normal; beyond it (box edges) the face is shaded flat.
SMOOTH_MAX_DEG = 35.0

#: where the Warp shader's per-ray random numbers come from (``LightingConfig.ray_randoms``)
RAY_RANDOMS = ("auto", "host", "device")


@dataclass
class LightingConfig:
    """Randomized lights, sky and ambient occlusion. Ranges ``[low, high]`` are
    sampled uniformly per episode."""

    #: probability of one and of two point lights
    num_lights_probs: Annotated[tuple[float, float], DISTRIBUTION] = (0.5, 0.5)
    #: light elevation above the horizon, seen from the scene center [deg]
    elevation_deg: Range = (25.0, 85.0)
    #: light distance from the scene center [m]
    distance_m: PositiveRange = (1.2, 2.2)
    #: irradiance of the key light at the scene center (1 = the albedo at normal incidence)
    intensity: NonNegativeRange = (0.6, 1.1)
    #: the second light's irradiance as a fraction of the key light's
    fill_fraction: NonNegativeRange = (0.2, 0.6)
    #: saturation of each light's color (0 = white)
    light_saturation: ProbabilityRange = (0.0, 0.15)
    #: angular radius of each light seen from the scene center (soft shadows) [deg]
    light_radius_deg: NonNegativeRange = (0.5, 4.0)
    #: cast shadow rays (off: every light reaches every surface facing it)
    shadows: bool = True
    #: ambient (sky) fraction of the lighting
    ambient: ProbabilityRange = (0.2, 0.5)
    #: saturation of the sky's tint on the ambient term (0 = white)
    sky_saturation: ProbabilityRange = (0.0, 0.2)
    #: ambient from below (ground bounce) relative to ambient from above
    ground_ambient: NonNegativeRange = (0.5, 0.8)
    #: ambient-occlusion rays per pixel (0 = no AO); the main cost of shading
    ao_rays: int = 4
    #: how far an occluder darkens a surface by ambient occlusion [m]
    ao_radius_m: PositiveRange = (0.04, 0.15)
    #: exposure multiplier of the linear image before sRGB encoding
    exposure: PositiveRange = (0.9, 1.15)
    #: where the per-ray random numbers (soft-shadow jitter, AO directions) come from:
    #: ``host`` (numpy, the numpy shader's numbers: both shaders give the same image),
    #: ``device`` (Warp's counter-based RNG inside the Warp shader, seeded from the
    #: observer's generator: no host draws and uploads, other noise of the same
    #: distribution), ``auto`` (device for the Warp shader on a GPU, else host)
    ray_randoms: str = field(default="auto", metadata=OMIT_DEFAULT)

    def validate(self) -> None:
        if not 0 <= self.ao_rays <= 64:
            raise ValueError(f"lighting.ao_rays must lie in 0..64, got {self.ao_rays}")
        if self.ray_randoms not in RAY_RANDOMS:
            raise ValueError(f"lighting.ray_randoms must be one of {', '.join(RAY_RANDOMS)}, "
                             f"got {self.ray_randoms!r}")


@dataclass
class AppearanceConfig:
    """Materials the observer gives objects, and image textures from a folder."""

    #: folder of images (png, jpg, ...) to texture objects with; None = procedural only
    texture_dir: str | None = None
    #: probability that a textured object (support and surroundings included) gets an
    #: image from texture_dir instead of its procedural texture
    texture_prob: Probability = 0.5
    #: side of the square an image is resized to [px]
    texture_size: PositiveInt = 256
    #: roughness of an object without its own (0 = mirror-like highlight, 1 = matte)
    roughness: Range = (0.3, 0.9)
    #: specular reflectance of an object without its own
    specular: ProbabilityRange = (0.02, 0.25)

    def validate(self) -> None:
        if not (0.02 <= self.roughness[0] and self.roughness[1] <= 1):
            raise ValueError(f"appearance.roughness must lie in [0.02, 1], got "
                             f"{list(self.roughness)}")
        if self.texture_size < 4:
            raise ValueError(f"appearance.texture_size must be >= 4, got {self.texture_size}")
        if self.texture_dir is not None:
            image_paths(self.texture_dir)  # the folder exists and holds image files


def apply_texture_dir(scene: SceneTrajectory, config: AppearanceConfig,
                      rng: np.random.Generator) -> SceneTrajectory:
    """The scene with some textures swapped for images of ``config.texture_dir``.

    Each textured object (front and back texture alike) keeps its uv and gets a
    random image with probability ``texture_prob``; per-vertex colored objects
    are left alone. The input scene is not modified.

    Raises:
        FileNotFoundError: naming the folder, when it holds no readable image.
    """
    if config.texture_dir is None:
        return scene
    images = folder_textures(config.texture_dir, config.texture_size)
    objects = []
    for o in scene.objects:
        a = o.appearance
        if a.texture is not None and rng.random() < config.texture_prob:
            back = None if a.back_texture is None else images[int(rng.integers(len(images)))]
            o = replace(o, appearance=replace(a, texture=images[int(rng.integers(len(images)))],
                                              back_texture=back))
        objects.append(o)
    return replace(scene, objects=objects)


def sample_materials(scene: SceneTrajectory, config: AppearanceConfig,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Roughness and specular reflectance of every object, shape (objects,) each: the
    object's own where its appearance has them, else drawn from ``config``."""
    rough, spec = [], []
    for o in scene.objects:
        r, s = rng.uniform(*config.roughness), rng.uniform(*config.specular)
        a = o.appearance
        rough.append(r if a.roughness is None else a.roughness)
        spec.append(s if a.specular is None else a.specular)
    return np.array(rough), np.array(spec)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] to linear light (IEC 61966-2-1)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] (clipped) to sRGB-encoded values in [0, 1]."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def encode_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear light to 8-bit sRGB, same shape, uint8."""
    return (linear_to_srgb(linear) * 255.0 + 0.5).astype(np.uint8)


def _tint(rng: np.random.Generator, saturation: tuple[float, float]) -> np.ndarray:
    """A random color of the given saturation range with max channel 1, shape (3,)."""
    from pz_dataset.observe.textures import hsv

    return hsv(rng.random(), rng.uniform(*saturation), 1.0)


@dataclass
class Lighting:
    """One episode's lights and sky (all colors linear).

    Attributes:
        positions: world light positions [m], shape (L, 3).
        colors: light colors times irradiance at the scene center, shape (L, 3).
        ref_distance: distance of each light from the scene center [m], shape (L,).
        radius: radius of each light's disk [m], shape (L,).
        ambient: ambient fraction.
        sky, ground: ambient color from above and from below, shape (3,).
        background: top and bottom color of the backdrop behind everything, (2, 3).
        ao_radius: ambient-occlusion ray length [m]; exposure: image multiplier.
    """

    positions: np.ndarray
    colors: np.ndarray
    ref_distance: np.ndarray
    radius: np.ndarray
    ambient: float
    sky: np.ndarray
    ground: np.ndarray
    background: np.ndarray
    ao_radius: float = 0.1
    exposure: float = 1.0

    @classmethod
    def sample(cls, config: LightingConfig, rng: np.random.Generator,
               center: np.ndarray | None = None) -> Lighting:
        center = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64)
        p = np.asarray(config.num_lights_probs, dtype=float)
        n = int(rng.choice([1, 2], p=p / p.sum()))
        pos, col, dist, rad = [], [], [], []
        for k in range(n):
            el = np.deg2rad(rng.uniform(*config.elevation_deg))
            az = rng.uniform(0, 2 * np.pi)
            d = rng.uniform(*config.distance_m)
            pos.append(center + d * np.array([np.cos(el) * np.cos(az),
                                              np.cos(el) * np.sin(az), np.sin(el)]))
            e = rng.uniform(*config.intensity)
            if k > 0:
                e *= rng.uniform(*config.fill_fraction)
            col.append(e * _tint(rng, config.light_saturation))
            dist.append(d)
            rad.append(d * np.tan(np.deg2rad(rng.uniform(*config.light_radius_deg))))
        sky = _tint(rng, config.sky_saturation)
        ground = rng.uniform(*config.ground_ambient) * _tint(rng, config.sky_saturation)
        bg = srgb_to_linear(np.stack([rng.uniform(0.4, 1.0, 3), rng.uniform(0.2, 0.9, 3)]))
        return cls(np.array(pos), np.array(col), np.array(dist), np.array(rad),
                   float(rng.uniform(*config.ambient)), sky, ground, bg,
                   float(rng.uniform(*config.ao_radius_m)), float(rng.uniform(*config.exposure)))


@dataclass
class _RayCache:
    """Per ray batch: random numbers drawn once per episode, and the last color of
    each ray whose hit no moving geometry can change (see :meth:`Shader.shade`)."""

    light_jitter: np.ndarray  # (n, L, 3) unit vectors
    ao_u: np.ndarray  # (n, ao_rays, 2) uniforms
    color: np.ndarray  # (n, 3) linear
    face: np.ndarray  # (n,) the face that color belongs to, -1 = none
    clean: np.ndarray  # (n,) bool: that color did not depend on moving geometry
    ao: np.ndarray  # (n,) the last ambient occlusion
    ao_clean: np.ndarray  # (n,) bool: that AO did not depend on moving geometry


class Shader:
    """Shades ray hits of one episode's frames (linear color).

    A ray that hits a still object, on the same face as in an earlier frame,
    whose AO rays stay clear of every moving object's box (grown by the AO
    radius) and whose shadow rays miss every moving object's box, gets its
    earlier color back: nothing that moved can change it. Only the rest is
    shaded, so frames after the first cost in proportion to the moving parts,
    their shadows and their surroundings.

    Args:
        mesh: the scene's ray-cast mesh.
        lighting: the episode's lights.
        roughness, specular: per scene object, shape (objects,).
        config: shadows and AO settings.
        rng: seeds the shader's own generator (one draw), which draws the per-pixel
            random numbers once per ray batch; so ``rng`` advances by the same
            amount whatever the supersampling.
    """

    def __init__(self, mesh: SceneMesh, lighting: Lighting, roughness: np.ndarray,
                 specular: np.ndarray, config: LightingConfig, rng: np.random.Generator):
        self.mesh, self.light, self.config = mesh, lighting, config
        self.rng = np.random.default_rng(int(rng.integers(2 ** 63)))
        self.exponent = 2.0 / np.asarray(roughness, dtype=np.float64) ** 4 - 2.0
        self.specular = np.asarray(specular, dtype=np.float64)
        self._caches: dict[int, _RayCache] = {}
        self._static = np.array([o.is_static for o in mesh.scene.objects], dtype=bool)
        self._frame: int | None = None
        self._normals: tuple[np.ndarray, np.ndarray] | None = None
        self._boxes = np.zeros((0, 2, 3))  # moving objects' boxes at the frame

    def _cache(self, batch: int, n: int) -> _RayCache:
        c = self._caches.get(batch)
        if c is None:
            L = len(self.light.positions)
            jit = self.rng.standard_normal((n, L, 3))
            jit /= np.maximum(np.linalg.norm(jit, axis=-1, keepdims=True), 1e-12)
            c = _RayCache(jit, self.rng.random((n, self.config.ao_rays, 2)), np.zeros((n, 3)),
                          np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool), np.ones(n),
                          np.zeros(n, dtype=bool))
            self._caches[batch] = c
        return c

    def _prepare(self, t: int, verts: np.ndarray) -> None:
        if self._frame == t:
            return
        self._normals = self.mesh.normals(verts)
        boxes = []
        for k, o in enumerate(self.mesh.scene.objects):
            if not self._static[k]:
                a = self.mesh.vertex_offset[k]
                v = verts[a:a + o.vertices.shape[-2]]
                boxes.append([v.min(axis=0) - 1e-3, v.max(axis=0) + 1e-3])
        self._boxes = np.array(boxes, dtype=np.float64).reshape(-1, 2, 3)
        self._frame = t

    def _touched_by_motion(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whether moving geometry may change the AO at points ``p`` (n, 3) (inside a
        moving box grown by the AO radius) and their shadows (the segment to a light
        passes within a moving box's bounding sphere plus the light's radius, which
        covers every jittered shadow ray). Two bool arrays, shape (n,)."""
        near = np.zeros(len(p), dtype=bool)
        shadow = np.zeros(len(p), dtype=bool)
        grow = self.light.ao_radius if self.config.ao_rays > 0 else 0.0
        for lo, hi in self._boxes:
            near |= ((p >= lo - grow) & (p <= hi + grow)).all(axis=-1)
            if not self.config.shadows:
                continue
            c, R = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
            for L, r_l in zip(self.light.positions, self.light.radius, strict=True):
                shadow |= _segment_near_point(p, L, c, R + r_l)
        return near, shadow

    def shade(self, t: int, hits: Hits, origin: np.ndarray, dirs: np.ndarray,
              verts: np.ndarray, background: np.ndarray, batch: int = 0) -> np.ndarray:
        """Linear color of each ray, shape (n, 3).

        Args:
            t: frame; hits: the rays' hits at frame ``t``; origin: camera center (3,);
            dirs: the rays' world directions with unit camera-z, (n, 3);
            verts: all vertices at frame ``t``, (V_total, 3);
            background: linear color of each ray that misses, (n, 3);
            batch: which ray set this is (0 = pixel centers, 1.. = supersamples), so
                that its random numbers and cached colors stay its own.
        """
        mesh, light = self.mesh, self.light
        cache = self._cache(batch, len(hits.face))
        self._prepare(t, verts)
        color = np.array(background, dtype=np.float64, copy=True)
        idx = np.nonzero(hits.face >= 0)[0]
        if len(idx) == 0:
            return color
        f = hits.face[idx]
        p = origin + dirs[idx] * hits.t[idx, None].astype(np.float64)
        targets = light.positions[None] + light.radius[None, :, None] * cache.light_jitter[idx]
        static = self._static[mesh.face_object[f]]
        near = np.ones(len(idx), dtype=bool)  # moving hits count as touched
        shadow = np.ones(len(idx), dtype=bool)
        near[static], shadow[static] = self._touched_by_motion(p[static])
        same = static & (cache.face[idx] == f)
        keep = same & ~near & ~shadow & cache.clean[idx]
        color[idx[keep]] = cache.color[idx[keep]]
        todo = np.nonzero(~keep)[0]
        if len(todo):
            j = idx[todo]
            ao_keep = (same & ~near & cache.ao_clean[idx])[todo]
            c, ao = self._shade_hits(t, hits, j, dirs[j], p[todo], targets[todo],
                                     cache.ao_u[j], np.where(ao_keep, cache.ao[j], np.nan))
            color[j] = c
            cache.color[j] = c
            cache.face[j] = f[todo]
            cache.clean[j] = (static & ~near & ~shadow)[todo]
            cache.ao[j] = ao
            cache.ao_clean[j] = (static & ~near)[todo]
        return color

    def _shade_hits(self, t: int, hits: Hits, idx: np.ndarray, d: np.ndarray, p: np.ndarray,
                    targets: np.ndarray, uu: np.ndarray, ao_known: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Linear color (n, 3) and AO (n,) of the hits ``idx`` at points ``p`` seen along
        ``d``, with light targets (n, L, 3), AO uniforms ``uu`` (n, k, 2) and the AO
        already known (NaN where not) ``ao_known`` (n,)."""
        mesh, light, cfg = self.mesh, self.light, self.config
        face_n, vert_n = self._normals
        f = hits.face[idx]
        u, v = hits.u[idx].astype(np.float64), hits.v[idx].astype(np.float64)
        w = np.stack([u, v, 1.0 - u - v], axis=-1)
        ng = face_n[f]
        ns = np.einsum("nk,nkd->nd", w, vert_n[mesh.faces[f]])
        ns /= np.maximum(np.linalg.norm(ns, axis=-1, keepdims=True), 1e-12)
        flip = np.einsum("nd,nd->n", ng, d) > 0
        ng[flip] *= -1  # two-sided: the normal faces the camera
        ns[flip] *= -1
        smooth_ok = np.einsum("nd,nd->n", ns, ng) > np.cos(np.deg2rad(SMOOTH_MAX_DEG))
        ns[~smooth_ok] = ng[~smooth_ok]
        view = -d / np.linalg.norm(d, axis=-1, keepdims=True)
        albedo = srgb_to_linear(self.albedo(hits, idx, w))
        obj = mesh.face_object[f]
        expo, ks = self.exponent[obj], self.specular[obj]
        eps = 1e-3 + 2e-4 * hits.t[idx].astype(np.float64)
        start = p + ng * eps[:, None]

        irr = np.zeros((len(idx), 3))
        spec = np.zeros((len(idx), 3))
        for k in range(len(light.positions)):
            to_l = targets[:, k] - p
            dist = np.linalg.norm(to_l, axis=-1)
            ldir = to_l / dist[:, None]
            ndl = np.clip(np.einsum("nd,nd->n", ns, ldir), 0.0, None)
            ndl[np.einsum("nd,nd->n", ng, ldir) <= 0] = 0.0  # behind the face itself
            lit = np.nonzero(ndl > 0)[0]
            if cfg.shadows and len(lit):
                blocked = mesh.occluded(t, start[lit], ldir[lit], dist[lit] - 2 * eps[lit])
                ndl[lit[blocked]] = 0.0
            r = np.maximum(np.linalg.norm(light.positions[k] - p, axis=-1), 1e-3)
            e = (ndl * (light.ref_distance[k] / r) ** 2)[:, None] * light.colors[k]
            irr += e
            h = ldir + view
            h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
            ndh = np.clip(np.einsum("nd,nd->n", ns, h), 0.0, 1.0)
            spec += e * (ks * (expo + 8.0) / 8.0 * ndh ** expo)[:, None]

        ao = ao_known.copy()
        new = np.nonzero(np.isnan(ao))[0]
        ao[new] = self._ambient_occlusion(t, uu[new], start[new], ns[new], ng[new])
        up = 0.5 + 0.5 * ns[:, 2]
        hemi = light.ground + (light.sky - light.ground) * up[:, None]
        direct = 1.0 - light.ambient
        return (albedo * (light.ambient * hemi * ao[:, None] + direct * irr) + direct * spec,
                ao)

    def _ambient_occlusion(self, t: int, uu: np.ndarray, start: np.ndarray, ns: np.ndarray,
                           ng: np.ndarray) -> np.ndarray:
        """Unoccluded fraction of cosine-weighted rays about ``ns`` from ``start``; ``uu``
        are the rays' uniforms (n, k, 2). Shape (n,)."""
        k = uu.shape[1]
        if k == 0 or len(start) == 0:
            return np.ones(len(start))
        a = np.where(np.abs(ns[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t1 = np.cross(ns, a)
        t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
        t2 = np.cross(ns, t1)
        r = np.sqrt(uu[..., 0])
        phi = 2 * np.pi * (np.arange(k) + uu[..., 1]) / k  # stratified in azimuth
        z = np.sqrt(np.maximum(1.0 - uu[..., 0], 0.0))
        rays = ((r * np.cos(phi))[..., None] * t1[:, None] + (r * np.sin(phi))[..., None]
                * t2[:, None] + z[..., None] * ns[:, None])  # (n, k, 3)
        below = np.einsum("nkd,nd->nk", rays, ng)
        rays -= 2 * np.minimum(below, 0.0)[..., None] * ng[:, None]  # mirror above the face
        hit = self.mesh.occluded(t, np.repeat(start, k, axis=0), rays.reshape(-1, 3),
                                 self.light.ao_radius).reshape(-1, k)
        return 1.0 - hit.mean(axis=1)

    def albedo(self, hits: Hits, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
        """sRGB albedo of the hits ``idx`` with barycentrics ``w``, shape (len(idx), 3)."""
        mesh = self.mesh
        f = hits.face[idx]
        out = np.empty((len(f), 3))
        obj = mesh.face_object[f]
        for k in np.unique(obj):
            sel = obj == k
            o = mesh.scene.objects[k]
            a = o.appearance
            local_face = f[sel] - mesh.face_offset[k]
            if a.texture is not None:
                uv = np.einsum("nk,nkd->nd", w[sel], a.uv[local_face])
                out[sel] = sample_bilinear(a.texture, uv)
                if a.back_texture is not None:
                    back = hits.sign[idx][sel] < 0
                    if back.any():
                        out[np.nonzero(sel)[0][back]] = sample_bilinear(a.back_texture, uv[back])
            elif a.colors is not None:
                vid = o.faces[local_face]  # (m, 3) local vertex ids
                out[sel] = np.einsum("nk,nkd->nd", w[sel], a.colors[vid])
            else:
                out[sel] = 0.7
        return out


def _segment_near_point(a: np.ndarray, b: np.ndarray, c: np.ndarray, radius: float
                        ) -> np.ndarray:
    """Whether each segment from ``a`` (n, 3) to the point ``b`` (3,) passes within
    ``radius`` of the point ``c`` (3,), shape (n,)."""
    ab = b - a  # (n, 3)
    ac = c - a
    s = np.clip(np.einsum("nd,nd->n", ac, ab) / np.maximum(np.einsum("nd,nd->n", ab, ab),
                                                           1e-12), 0.0, 1.0)
    gap = ac - s[:, None] * ab
    return np.einsum("nd,nd->n", gap, gap) <= radius * radius


def background_colors(light: Lighting, height: int, width: int, rows: np.ndarray | None = None
                      ) -> np.ndarray:
    """Linear backdrop color of each pixel (vertical gradient), shape (H * W, 3); ``rows``
    gives each ray's image row instead (subpixel rays)."""
    if rows is None:
        rows = np.arange(height).repeat(width).astype(np.float64)
    s = np.clip(rows / max(height - 1, 1), 0.0, 1.0)[:, None]
    return light.background[0] * (1 - s) + light.background[1] * s


def sample_bilinear(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear texel lookup of ``uv`` (wrapping; v up), shape (n, 3)."""
    h, w = texture.shape[:2]
    x = (uv[:, 0] % 1.0) * w - 0.5
    y = (1.0 - uv[:, 1] % 1.0) * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, x1, y0, y1 = x0 % w, (x0 + 1) % w, y0 % h, (y0 + 1) % h
    return ((texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx) * (1 - fy)
            + (texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx) * fy)
