"""The whole frame in Warp kernels: ray casts, shading, supersampling and sRGB encoding.

The same image model as :class:`pz_dataset.observe.appearance.Shader` (its module
docstring gives the formula), computed per pixel on a Warp device instead of in
numpy on the host. Per episode the vertices of every frame, the per-face ids, the
materials, the textures (packed into one array, per-object offsets and sizes), the
lights and the per-ray random numbers are uploaded once; per frame the kernels

1. copy the frame's vertices into the mesh and refit its BVH,
2. compute area-weighted vertex normals (each vertex sums its faces in a fixed
   order: no atomics, so a GPU gives the same bytes run after run),
3. cast every color ray (S x S subpixel rays, or the pixel-center ray when S = 1)
   and shade its hit: two-sided smooth normal with the ``SMOOTH_MAX_DEG`` fallback,
   bilinear wrapping texture or vertex-color albedo (sRGB -> linear), one jittered
   any-hit shadow ray per light, diffuse + normalized Blinn-Phong specular,
   cosine-weighted stratified AO rays mirrored above the face, hemisphere ambient,
   and the background gradient for misses,
4. average the subpixel colors, apply the exposure and encode 8-bit sRGB.

Depth, instance ids and the frame-0 hits come from the pixel-center rays. Nothing
crosses to the host until the episode's frames are done: one copy each of rgb,
depth, instance and the frame-0 hits. Unlike the numpy shader nothing is cached
per pixel: every frame is shaded whole.

The random numbers are drawn on the host exactly as ``Shader._cache`` draws them
(same generator, same order, same shapes), and the observer's ``rng`` advances by
the same single draw, so tracks, visibility and gates see the same random stream
on both paths. The kernels compute in float32 (numpy: float64): colors differ from
the numpy shader by rounding, and a shadow or AO ray grazing an edge can flip.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from pz_dataset.observe.appearance import SMOOTH_MAX_DEG, Lighting, LightingConfig
from pz_dataset.observe.render import Hits, SceneMesh
from pz_dataset.observe.warp_init import quiet_warp

wp = quiet_warp()

__all__ = ["FrameArrays", "WarpFrames", "draw_ray_randoms", "ray_randoms_on_device"]

#: albedo source of an object (column 0 of the per-object table)
_PLAIN, _TEXTURE, _COLORS = 0, 1, 2


@wp.func
def _wrap(i: int, n: int) -> int:
    r = i % n
    if r < 0:
        r += n
    return r


@wp.func
def _bilinear(tex: wp.array(dtype=wp.vec3), off: int, h: int, w: int, uv: wp.vec2) -> wp.vec3:
    """``sample_bilinear``: wrapping, v up."""
    x = (uv[0] - wp.floor(uv[0])) * float(w) - 0.5
    y = (1.0 - (uv[1] - wp.floor(uv[1]))) * float(h) - 0.5
    xf = wp.floor(x)
    yf = wp.floor(y)
    fx = x - xf
    fy = y - yf
    x0 = _wrap(int(xf), w)
    x1 = _wrap(int(xf) + 1, w)
    y0 = _wrap(int(yf), h)
    y1 = _wrap(int(yf) + 1, h)
    top = tex[off + y0 * w + x0] * (1.0 - fx) + tex[off + y0 * w + x1] * fx
    bottom = tex[off + y1 * w + x0] * (1.0 - fx) + tex[off + y1 * w + x1] * fx
    return top * (1.0 - fy) + bottom * fy


@wp.func
def _to_linear1(c: float) -> float:
    if c <= 0.04045:
        return c / 12.92
    return wp.pow((c + 0.055) / 1.055, 2.4)


@wp.func
def _to_linear(c: wp.vec3) -> wp.vec3:
    return wp.vec3(_to_linear1(c[0]), _to_linear1(c[1]), _to_linear1(c[2]))


@wp.func
def _to_srgb8(c: float) -> wp.uint8:
    """``encode_srgb8`` of one channel."""
    x = wp.clamp(c, 0.0, 1.0)
    s = x * 12.92
    if x > 0.0031308:
        s = 1.055 * wp.pow(x, 1.0 / 2.4) - 0.055
    return wp.uint8(int(s * 255.0 + 0.5))


@wp.func
def _unit(a: wp.vec3, floor_len: float) -> wp.vec3:
    return a / wp.max(wp.length(a), floor_len)


@wp.kernel
def _vertex_normals(points: wp.array(dtype=wp.vec3), indices: wp.array(dtype=wp.int32),
                    vf_start: wp.array(dtype=wp.int32), vf_face: wp.array(dtype=wp.int32),
                    normals: wp.array(dtype=wp.vec3)):
    """Area-weighted unit vertex normals (``SceneMesh.normals``), faces summed in order."""
    v = wp.tid()
    s = wp.vec3(0.0)
    for k in range(vf_start[v], vf_start[v + 1]):
        f = vf_face[k]
        a = points[indices[3 * f]]
        s += wp.cross(points[indices[3 * f + 1]] - a, points[indices[3 * f + 2]] - a)
    normals[v] = _unit(s, 1.0e-20)


@wp.func
def _store_hit(frame: int, hw: int, i: int, hit: bool, face: int, t: float, u: float, v: float,
               sign: float, face_instance: wp.array(dtype=wp.int32),
               depth: wp.array(dtype=wp.float32), instance: wp.array(dtype=wp.uint16),
               hit_face: wp.array(dtype=wp.int32), hit_t: wp.array(dtype=wp.float32),
               hit_u: wp.array(dtype=wp.float32), hit_v: wp.array(dtype=wp.float32),
               hit_sign: wp.array(dtype=wp.float32)):
    """Depth and instance of pixel ``i`` at ``frame``; its hit too at frame 0."""
    j = frame * hw + i
    if hit:
        depth[j] = t
        instance[j] = wp.uint16(face_instance[face])
    else:
        depth[j] = 0.0
        instance[j] = wp.uint16(0)
    if frame == 0:
        if hit:
            hit_face[i] = face
            hit_t[i] = t
            hit_u[i] = u
            hit_v[i] = v
            hit_sign[i] = sign
        else:
            hit_face[i] = -1
            hit_t[i] = 0.0
            hit_u[i] = 0.0
            hit_v[i] = 0.0
            hit_sign[i] = 0.0


@wp.kernel
def _cast_center(mesh: wp.uint64, origin: wp.vec3, dirs: wp.array(dtype=wp.vec3), frame: int,
                 hw: int, face_instance: wp.array(dtype=wp.int32),
                 depth: wp.array(dtype=wp.float32), instance: wp.array(dtype=wp.uint16),
                 hit_face: wp.array(dtype=wp.int32), hit_t: wp.array(dtype=wp.float32),
                 hit_u: wp.array(dtype=wp.float32), hit_v: wp.array(dtype=wp.float32),
                 hit_sign: wp.array(dtype=wp.float32)):
    """Pixel-center rays of a supersampled frame: depth, instance, frame-0 hits."""
    i = wp.tid()
    q = wp.mesh_query_ray(mesh, origin, dirs[i], 1.0e6)
    _store_hit(frame, hw, i, q.result, q.face, q.t, q.u, q.v, q.sign, face_instance, depth,
               instance, hit_face, hit_t, hit_u, hit_v, hit_sign)


@wp.kernel
def _shade(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), indices: wp.array(dtype=wp.int32),
           vnormals: wp.array(dtype=wp.vec3), origin: wp.vec3, dirs: wp.array(dtype=wp.vec3),
           width: int, height: int, row_offset: wp.array(dtype=wp.float32),
           face_object: wp.array(dtype=wp.int32), uvs: wp.array(dtype=wp.vec2),
           vcolors: wp.array(dtype=wp.vec3), tex: wp.array(dtype=wp.vec3),
           objects: wp.array2d(dtype=wp.int32), exponent: wp.array(dtype=wp.float32),
           specular: wp.array(dtype=wp.float32), light_pos: wp.array(dtype=wp.vec3),
           light_col: wp.array(dtype=wp.vec3), light_ref: wp.array(dtype=wp.float32),
           light_rad: wp.array(dtype=wp.float32), jitter: wp.array2d(dtype=wp.vec3),
           ao_u: wp.array2d(dtype=wp.vec2), rng_seed: int, device_rng: int, ao_rays: int,
           ao_radius: float, shadows: int,
           ambient: float, sky: wp.vec3, ground: wp.vec3, bg_top: wp.vec3, bg_bottom: wp.vec3,
           cos_smooth: float, hits_batch: int, frame: int, face_instance: wp.array(dtype=wp.int32),
           color: wp.array(dtype=wp.vec3), depth: wp.array(dtype=wp.float32),
           instance: wp.array(dtype=wp.uint16), hit_face: wp.array(dtype=wp.int32),
           hit_t: wp.array(dtype=wp.float32), hit_u: wp.array(dtype=wp.float32),
           hit_v: wp.array(dtype=wp.float32), hit_sign: wp.array(dtype=wp.float32)):
    """Linear color of ray ``r`` = batch * H * W + pixel (``Shader._shade_hits``).
    ``device_rng`` 0: the ray's random numbers are ``jitter[r]`` and ``ao_u[r]`` (drawn on
    the host); else drawn here from Warp's RNG at (``rng_seed``, r), the same for every
    frame: the lights' jitter directions in light order, then the AO uniforms."""
    r = wp.tid()
    state = wp.rand_init(rng_seed, r)
    hw = width * height
    b = r // hw
    i = r - b * hw
    d = dirs[r]
    q = wp.mesh_query_ray(mesh, origin, d, 1.0e6)
    if b == hits_batch:
        _store_hit(frame, hw, i, q.result, q.face, q.t, q.u, q.v, q.sign, face_instance, depth,
                   instance, hit_face, hit_t, hit_u, hit_v, hit_sign)
    if not q.result:
        row = float(i // width) + row_offset[b]
        s = wp.clamp(row / float(wp.max(height - 1, 1)), 0.0, 1.0)
        color[r] = bg_top * (1.0 - s) + bg_bottom * s
        return
    f = q.face
    u = q.u
    v = q.v
    w = 1.0 - u - v
    ia = indices[3 * f]
    ib = indices[3 * f + 1]
    ic = indices[3 * f + 2]
    pa = points[ia]
    ng = _unit(wp.cross(points[ib] - pa, points[ic] - pa), 1.0e-20)
    ns = _unit(vnormals[ia] * u + vnormals[ib] * v + vnormals[ic] * w, 1.0e-12)
    if wp.dot(ng, d) > 0.0:  # two-sided: the normal faces the camera
        ng = -ng
        ns = -ns
    if not (wp.dot(ns, ng) > cos_smooth):
        ns = ng
    view = -wp.normalize(d)
    p = origin + d * q.t

    o = face_object[f]
    mode = objects[o, 0]
    albedo = wp.vec3(0.7)
    if mode == 1:
        uv = uvs[3 * f] * u + uvs[3 * f + 1] * v + uvs[3 * f + 2] * w
        if q.sign < 0.0 and objects[o, 4] >= 0:
            albedo = _bilinear(tex, objects[o, 4], objects[o, 5], objects[o, 6], uv)
        else:
            albedo = _bilinear(tex, objects[o, 1], objects[o, 2], objects[o, 3], uv)
    elif mode == 2:
        albedo = vcolors[ia] * u + vcolors[ib] * v + vcolors[ic] * w
    albedo = _to_linear(albedo)
    expo = exponent[o]
    ks = specular[o]
    eps = 1.0e-3 + 2.0e-4 * q.t
    start = p + ng * eps

    irr = wp.vec3(0.0)
    spec = wp.vec3(0.0)
    for k in range(light_pos.shape[0]):
        jd = wp.vec3(0.0)
        if device_rng != 0:
            jd = wp.sample_unit_sphere_surface(state)
        else:
            jd = _unit(jitter[r, k], 1.0e-12)
        to_l = light_pos[k] + jd * light_rad[k] - p
        dist = wp.length(to_l)
        ldir = to_l / dist
        ndl = wp.max(wp.dot(ns, ldir), 0.0)
        if wp.dot(ng, ldir) <= 0.0:  # behind the face itself
            ndl = 0.0
        if shadows != 0 and ndl > 0.0:
            qs = wp.mesh_query_ray(mesh, start, ldir, dist - 2.0 * eps)
            if qs.result:
                ndl = 0.0
        rl = wp.max(wp.length(light_pos[k] - p), 1.0e-3)
        fall = light_ref[k] / rl
        e = light_col[k] * (ndl * fall * fall)
        irr += e
        h = _unit(ldir + view, 1.0e-12)
        ndh = wp.clamp(wp.dot(ns, h), 0.0, 1.0)
        spec += e * (ks * (expo + 8.0) / 8.0 * wp.pow(ndh, expo))

    ao = wp.float32(1.0)
    if ao_rays > 0:
        a = wp.vec3(0.0, 1.0, 0.0)
        if wp.abs(ns[0]) < 0.9:
            a = wp.vec3(1.0, 0.0, 0.0)
        t1 = wp.normalize(wp.cross(ns, a))
        t2 = wp.cross(ns, t1)
        blocked = wp.int32(0)
        for j in range(ao_rays):
            uu = wp.vec2(0.0)
            if device_rng != 0:
                uu = wp.vec2(wp.randf(state), wp.randf(state))
            else:
                uu = ao_u[r, j]
            rad = wp.sqrt(uu[0])
            phi = 2.0 * wp.pi * (float(j) + uu[1]) / float(ao_rays)  # stratified in azimuth
            z = wp.sqrt(wp.max(1.0 - uu[0], 0.0))
            ray = t1 * (rad * wp.cos(phi)) + t2 * (rad * wp.sin(phi)) + ns * z
            ray = ray - ng * (2.0 * wp.min(wp.dot(ray, ng), 0.0))  # mirror above the face
            qa = wp.mesh_query_ray(mesh, start, ray, ao_radius)
            if qa.result:
                blocked += 1
        ao = 1.0 - float(blocked) / float(ao_rays)
    up = 0.5 + 0.5 * ns[2]
    hemi = ground + (sky - ground) * up
    direct = 1.0 - ambient
    lit = hemi * (ambient * ao) + irr * direct
    color[r] = wp.cw_mul(albedo, lit) + spec * direct


@wp.kernel
def _encode(color: wp.array(dtype=wp.vec3), batches: int, hw: int, exposure: float, frame: int,
            rgb: wp.array2d(dtype=wp.uint8)):
    """Mean of the subpixel colors, times the exposure, as 8-bit sRGB."""
    i = wp.tid()
    c = wp.vec3(0.0)
    for b in range(batches):
        c += color[b * hw + i]
    c = c / float(batches) * exposure
    j = frame * hw + i
    rgb[j, 0] = _to_srgb8(c[0])
    rgb[j, 1] = _to_srgb8(c[1])
    rgb[j, 2] = _to_srgb8(c[2])


def draw_ray_randoms(rng: np.random.Generator, n: int, num_lights: int, ao_rays: int, *,
                     normalize: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """One ray batch's random numbers, drawn as ``Shader._cache`` draws them: light
    jitter unit vectors (n, L, 3), then AO uniforms (n, ao_rays, 2). ``normalize=False``
    leaves the jitter vectors as drawn (the shading kernel normalizes them: a few ms of
    host time less per 224^2 episode)."""
    jit = rng.standard_normal((n, num_lights, 3))
    if normalize:
        jit /= np.maximum(np.linalg.norm(jit, axis=-1, keepdims=True), 1e-12)
    return jit, rng.random((n, ao_rays, 2))


def ray_randoms_on_device(config: LightingConfig, device: str) -> bool:
    """Whether the Warp shader draws its per-ray random numbers on ``device``
    (``config.ray_randoms``: ``auto`` = on a CUDA device, numpy's on the CPU)."""
    if config.ray_randoms == "auto":
        return wp.get_device(device).is_cuda
    return config.ray_randoms == "device"


@dataclass
class FrameArrays:
    """An episode's rendered frames (the observer's arrays) and its frame-0 hits.

    Attributes:
        rgb: 8-bit sRGB, shape (T, H, W, 3), uint8.
        depth: z-depth [m] (0 = no hit), shape (T, H, W), float32.
        instance: instance id per pixel (0 = background), shape (T, H, W), uint16.
        hits0: the pixel-center hits of frame 0.
    """

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    hits0: Hits


def _packed_appearance(mesh: SceneMesh) -> tuple[np.ndarray, ...]:
    """Per-object table (albedo source, front texture offset/h/w, back offset/h/w; -1 =
    none), per-corner uv (3 F, 2), per-vertex colors (V, 3) and the packed texels (n, 3)."""
    objects = np.full((len(mesh.scene.objects), 7), -1, dtype=np.int32)
    uvs = np.zeros((len(mesh.faces) * 3, 2), dtype=np.float32)
    colors = np.zeros((sum(o.vertices.shape[-2] for o in mesh.scene.objects), 3),
                      dtype=np.float32)
    texels: list[np.ndarray] = []
    size = 0

    def pack(img: np.ndarray) -> tuple[int, int, int]:
        nonlocal size
        img = np.asarray(img, dtype=np.float32)
        h, w = img.shape[:2]
        texels.append(img[..., :3].reshape(-1, 3))
        size += h * w
        return size - h * w, h, w

    for k, o in enumerate(mesh.scene.objects):
        a = o.appearance
        f0, f1 = mesh.face_offset[k], mesh.face_offset[k + 1]
        v0 = mesh.vertex_offset[k]
        if a.texture is not None:
            objects[k, 0] = _TEXTURE
            objects[k, 1:4] = pack(a.texture)
            if a.back_texture is not None:
                objects[k, 4:7] = pack(a.back_texture)
            uvs[3 * f0:3 * f1] = np.asarray(a.uv, dtype=np.float32).reshape(-1, 2)
        elif a.colors is not None:
            objects[k, 0] = _COLORS
            colors[v0:v0 + len(a.colors)] = a.colors
        else:
            objects[k, 0] = _PLAIN
    tex = np.concatenate(texels) if texels else np.zeros((1, 3), dtype=np.float32)
    return objects, uvs, colors, tex


class WarpFrames:
    """Renders one episode's frames on a Warp device (see the module docstring).

    Args:
        mesh: the scene's ray-cast mesh (faces and ids; its own device arrays unused).
        verts: all vertices of every frame [m], shape (T, V_total, 3).
        lighting: the episode's lights; roughness, specular: per object, (objects,).
        config: shadows and AO settings.
        rng: the observer's generator; one draw seeds the per-ray random numbers, as
            :class:`~pz_dataset.observe.appearance.Shader` does.
        origin: camera center [m], (3,); dirs: pixel-center directions, (H * W, 3).
        sub_dirs: the subpixel directions of each of the S x S batches (empty: S = 1).
        row_offsets: each color batch's vertical subpixel offset [px] (for the
            background gradient), one per batch.
        height, width: image size [px]; device: a Warp device (``"cpu"``, ``"cuda:0"``).
    """

    def __init__(self, mesh: SceneMesh, verts: np.ndarray, lighting: Lighting,
                 roughness: np.ndarray, specular: np.ndarray, config: LightingConfig,
                 rng: np.random.Generator, *, origin: np.ndarray, dirs: np.ndarray,
                 sub_dirs: list[np.ndarray], row_offsets: list[float], height: int, width: int,
                 device: str):
        self.device, self.H, self.W = device, height, width
        self.light, self.config = lighting, config
        shader_rng = np.random.default_rng(int(rng.integers(2 ** 63)))
        color_dirs = sub_dirs if sub_dirs else [dirs]
        if len(row_offsets) != len(color_dirs):
            raise ValueError(f"{len(row_offsets)} row offsets for {len(color_dirs)} ray batches")
        self.batches = len(color_dirs)
        hw, L, k = height * width, len(lighting.positions), config.ao_rays
        self.device_rng = ray_randoms_on_device(config, device)
        # host: the random numbers are drawn in a thread (numpy fills arrays without the
        # GIL) while this one packs and uploads the rest; the same numbers either way.
        # device: the shading kernel draws them; one seed from the shader's generator
        self._rng_seed = int(shader_rng.integers(2 ** 31 - 1)) if self.device_rng else 0
        draws: list[tuple[np.ndarray, np.ndarray]] = []
        drawer = None if self.device_rng else threading.Thread(target=lambda: draws.extend(
            draw_ray_randoms(shader_rng, hw, L, k, normalize=False) for _ in color_dirs))
        if drawer is not None:
            drawer.start()

        def up(a, dtype, shape=None):
            a = np.ascontiguousarray(a, dtype=_NUMPY[dtype])
            return wp.array(a if shape is None else a.reshape(shape), dtype=dtype, device=device)

        verts = np.asarray(verts)
        self.T, V = verts.shape[0], verts.shape[1]
        self.V = V
        self._all_points = up(verts.reshape(-1, 3), wp.vec3)
        self._points = wp.zeros(V, dtype=wp.vec3, device=device)
        faces = mesh.faces.astype(np.int32)
        self._indices = up(faces.ravel(), wp.int32)
        order = np.argsort(faces.ravel(), kind="stable")  # each vertex's faces in face order
        self._vf_face = up((order // 3).astype(np.int32), wp.int32)
        self._vf_start = up(np.concatenate([[0], np.cumsum(np.bincount(faces.ravel(),
                                                                        minlength=V))]), wp.int32)
        self._vnormals = wp.zeros(V, dtype=wp.vec3, device=device)
        objects, uvs, colors, tex = _packed_appearance(mesh)
        self._objects = up(objects, wp.int32)
        self._uvs = up(uvs, wp.vec2)
        self._colors = up(colors, wp.vec3)
        self._tex = up(tex, wp.vec3)
        self._face_object = up(mesh.face_object, wp.int32)
        self._face_instance = up(mesh.face_instance.astype(np.int32), wp.int32)
        self._exponent = up(2.0 / np.asarray(roughness, dtype=np.float64) ** 4 - 2.0, wp.float32)
        self._specular = up(specular, wp.float32)
        self._light_pos = up(lighting.positions, wp.vec3)
        self._light_col = up(lighting.colors, wp.vec3)
        self._light_ref = up(lighting.ref_distance, wp.float32)
        self._light_rad = up(lighting.radius, wp.float32)
        if drawer is None:  # placeholders: the kernel reads neither
            self._jitter = wp.zeros((1, max(L, 1)), dtype=wp.vec3, device=device)
            self._ao_u = wp.zeros((1, max(k, 1)), dtype=wp.vec2, device=device)
        else:
            drawer.join()
            if len(draws) != self.batches:
                raise RuntimeError("drawing the per-ray random numbers failed")
            jit, aou = zip(*draws, strict=True)
            self._jitter = up(np.concatenate(jit), wp.vec3, (self.batches * hw, L, 3))
            ao = np.concatenate(aou) if k else np.zeros((self.batches * hw, 1, 2))
            self._ao_u = up(ao, wp.vec2, (self.batches * hw, max(k, 1), 2))
        self._dirs = up(np.concatenate(color_dirs), wp.vec3)
        self._center = up(dirs, wp.vec3) if sub_dirs else None
        self._row_offset = up(row_offsets, wp.float32)
        self._origin = wp.vec3(*np.asarray(origin, dtype=np.float32))
        self._color = wp.zeros(self.batches * hw, dtype=wp.vec3, device=device)
        self._rgb = wp.zeros((self.T * hw, 3), dtype=wp.uint8, device=device)
        self._depth = wp.zeros(self.T * hw, dtype=wp.float32, device=device)
        self._instance = wp.zeros(self.T * hw, dtype=wp.uint16, device=device)
        self._hits = [wp.zeros(hw, dtype=dt, device=device)
                      for dt in (wp.int32, wp.float32, wp.float32, wp.float32, wp.float32)]
        self._mesh = None

    def _set_frame(self, t: int) -> None:
        """Copy frame ``t``'s vertices into the mesh (on the device) and refit its BVH."""
        wp.copy(self._points, self._all_points, src_offset=t * self.V, count=self.V)
        if self._mesh is None:
            self._mesh = wp.Mesh(points=self._points, indices=self._indices)
        else:
            self._mesh.refit()

    def _launches(self) -> list:
        """The frame's kernel launches, recorded once (Warp packs their arguments once;
        each frame then sets its ``frame`` and launches): (launch, takes a frame)."""
        H, W, dev = self.H, self.W, self.device
        hw, light, cfg = H * W, self.light, self.config
        out = [self._depth, self._instance, *self._hits]
        cmds = [(wp.launch(_vertex_normals, dim=self.V, device=dev, record_cmd=True,
                           inputs=[self._points, self._indices, self._vf_start, self._vf_face],
                           outputs=[self._vnormals]), False)]
        if self._center is not None:
            cmds.append((wp.launch(_cast_center, dim=hw, device=dev, record_cmd=True,
                                   inputs=[self._mesh.id, self._origin, self._center, 0, hw,
                                           self._face_instance], outputs=out), True))
        cmds.append((wp.launch(_shade, dim=self.batches * hw, device=dev, record_cmd=True,
                               inputs=[
            self._mesh.id, self._points, self._indices, self._vnormals, self._origin,
            self._dirs, W, H, self._row_offset, self._face_object, self._uvs, self._colors,
            self._tex, self._objects, self._exponent, self._specular, self._light_pos,
            self._light_col, self._light_ref, self._light_rad, self._jitter, self._ao_u,
            self._rng_seed, int(self.device_rng), int(cfg.ao_rays), float(light.ao_radius),
            int(bool(cfg.shadows)),
            float(light.ambient), wp.vec3(*light.sky), wp.vec3(*light.ground),
            wp.vec3(*light.background[0]), wp.vec3(*light.background[1]),
            float(np.cos(np.deg2rad(SMOOTH_MAX_DEG))),
            -1 if self._center is not None else 0, 0, self._face_instance],
            outputs=[self._color, *out]), True))
        cmds.append((wp.launch(_encode, dim=hw, device=dev, record_cmd=True,
                               inputs=[self._color, self.batches, hw, float(light.exposure), 0],
                               outputs=[self._rgb]), True))
        return cmds

    def render(self) -> FrameArrays:
        """Every frame's rgb, depth and instance, and the frame-0 hits."""
        H, W, T = self.H, self.W, self.T
        cmds = None
        for t in range(T):
            self._set_frame(t)
            if cmds is None:  # the mesh (its id) exists from the first frame on
                cmds = self._launches()
            for cmd, takes_frame in cmds:
                if takes_frame:
                    cmd.set_param_by_name("frame", t)
                cmd.launch()
        face, tt, u, v, sign = (a.numpy() for a in self._hits)
        return FrameArrays(rgb=self._rgb.numpy().reshape(T, H, W, 3),
                           depth=self._depth.numpy().reshape(T, H, W),
                           instance=self._instance.numpy().reshape(T, H, W),
                           hits0=Hits(face=face, t=tt, u=u, v=v, sign=sign))


#: the numpy dtype of each Warp dtype uploaded
_NUMPY = {wp.float32: np.float32, wp.vec2: np.float32, wp.vec3: np.float32, wp.int32: np.int32}
