"""Ray-cast rendering of triangle meshes with Warp's BVH mesh queries.

One renderer for every category: each frame, the scene's meshes (rigid,
articulated or deforming) are gathered into one ``warp.Mesh`` whose BVH is
refit to that frame's vertices, and one ray per pixel (through the pixel
center, OpenCV convention) returns the hit face and its barycentric
coordinates. From those come z-depth, instance ids, the shaded color and, for
frame 0, the exact surface point each pixel sees. Warp runs on the CPU here
(and on CUDA devices when present); it is imported only when rendering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pz_dataset.observe.scene import SceneTrajectory

_KERNEL = None
_OCCLUSION_KERNEL = None


def _warp():
    """Warp, imported on first use and kept quiet."""
    from pz_dataset.observe.warp_init import quiet_warp

    return quiet_warp()  # no banner, no module-load lines, no missing-driver warning


def _kernel():
    """The ray-cast kernel, built (and cached by Warp on disk) on first use."""
    global _KERNEL
    if _KERNEL is None:
        wp = _warp()

        @wp.kernel
        def cast(mesh: wp.uint64, origin: wp.vec3, dirs: wp.array(dtype=wp.vec3),
                 max_t: float, face: wp.array(dtype=wp.int32), t: wp.array(dtype=wp.float32),
                 u: wp.array(dtype=wp.float32), v: wp.array(dtype=wp.float32),
                 sign: wp.array(dtype=wp.float32)):
            i = wp.tid()
            q = wp.mesh_query_ray(mesh, origin, dirs[i], max_t)
            if q.result:
                face[i] = q.face
                t[i] = q.t
                u[i] = q.u
                v[i] = q.v
                sign[i] = q.sign
            else:
                face[i] = -1
                t[i] = 0.0

        _KERNEL = cast
    return _KERNEL


def _occlusion_kernel():
    """The any-hit kernel (shadow and ambient-occlusion rays), built on first use."""
    global _OCCLUSION_KERNEL
    if _OCCLUSION_KERNEL is None:
        wp = _warp()

        @wp.kernel
        def occluded(mesh: wp.uint64, origins: wp.array(dtype=wp.vec3),
                     dirs: wp.array(dtype=wp.vec3), max_t: wp.array(dtype=wp.float32),
                     out: wp.array(dtype=wp.uint8)):
            i = wp.tid()
            q = wp.mesh_query_ray(mesh, origins[i], dirs[i], max_t[i])
            if q.result:
                out[i] = wp.uint8(1)
            else:
                out[i] = wp.uint8(0)

        _OCCLUSION_KERNEL = occluded
    return _OCCLUSION_KERNEL


@dataclass
class Hits:
    """Per-pixel ray hits of one frame, flattened row-major (H * W).

    ``face`` indexes the scene's concatenated faces (-1 = no hit); ``u``, ``v``
    are the barycentric weights of the face's first and second vertex; ``t``
    is the z-depth [m] (rays have unit camera-z component); ``sign`` > 0 for a
    hit on the front of the face.
    """

    face: np.ndarray
    t: np.ndarray
    u: np.ndarray
    v: np.ndarray
    sign: np.ndarray


class SceneMesh:
    """The scene's meshes as one triangle soup with per-face ids, for ray casting."""

    def __init__(self, scene: SceneTrajectory, device: str = "cpu"):
        wp = _warp()

        self.scene = scene
        faces, inst, part, obj = [], [], [], []
        self.vertex_offset = []
        offset = 0
        for k, o in enumerate(scene.objects):
            f = np.asarray(o.faces, dtype=np.int64)
            faces.append(f + offset)
            inst.append(np.full(len(f), o.instance, dtype=np.uint16))
            part.append(np.full(len(f), o.part, dtype=np.uint16))
            obj.append(np.full(len(f), k, dtype=np.int32))
            self.vertex_offset.append(offset)
            offset += o.vertices.shape[-2]
        self.faces = np.concatenate(faces)  # (F, 3) global vertex ids
        self.face_instance = np.concatenate(inst)
        self.face_part = np.concatenate(part)
        self.face_object = np.concatenate(obj)
        self.face_offset = np.cumsum([0] + [len(o.faces) for o in scene.objects])
        self.device = device
        self._points = wp.zeros(offset, dtype=wp.vec3, device=device)
        self._indices = wp.array(self.faces.astype(np.int32).ravel(), dtype=wp.int32,
                                 device=device)
        self._mesh = None
        self._frame: int | None = None
        self._wp = wp

    def _set_frame(self, t: int) -> None:
        """Move the BVH to frame ``t`` (refit), unless it is there already."""
        if self._frame == t:
            return
        self._points.assign(self.vertices(t).astype(np.float32))
        if self._mesh is None:
            self._mesh = self._wp.Mesh(points=self._points, indices=self._indices)
        else:
            self._mesh.refit()
        self._frame = t

    def vertices(self, t: int) -> np.ndarray:
        """All world vertices at frame ``t``, shape (V_total, 3), float64."""
        return np.concatenate([o.world_vertices(t) for o in self.scene.objects])

    def cast(self, t: int, origin: np.ndarray, dirs: np.ndarray) -> Hits:
        """Cast rays (dirs with unit camera-z component) against frame ``t``."""
        wp = self._wp
        self._set_frame(t)
        n = len(dirs)
        d = wp.array(dirs.astype(np.float32), dtype=wp.vec3, device=self.device)
        out = [wp.zeros(n, dtype=dt, device=self.device)
               for dt in (wp.int32, wp.float32, wp.float32, wp.float32, wp.float32)]
        wp.launch(_kernel(), dim=n, inputs=[self._mesh.id, wp.vec3(*origin.astype(np.float32)),
                                            d, 1.0e6], outputs=out, device=self.device)
        face, tt, u, v, sign = (a.numpy() for a in out)
        return Hits(face=face, t=tt, u=u, v=v, sign=sign)

    def occluded(self, t: int, origins: np.ndarray, dirs: np.ndarray,
                 max_t: np.ndarray | float) -> np.ndarray:
        """Whether each ray hits any face of frame ``t`` before ``max_t`` [m], bool (n,).

        ``origins`` and ``dirs`` are world arrays of shape (n, 3); ``dirs`` need
        not be unit (``max_t`` is in units of their length)."""
        wp = self._wp
        n = len(dirs)
        if n == 0:
            return np.zeros(0, dtype=bool)
        self._set_frame(t)
        o = wp.array(np.ascontiguousarray(origins, dtype=np.float32), dtype=wp.vec3,
                     device=self.device)
        d = wp.array(np.ascontiguousarray(dirs, dtype=np.float32), dtype=wp.vec3,
                     device=self.device)
        m = wp.array(np.broadcast_to(np.asarray(max_t, dtype=np.float32), (n,)).copy(),
                     dtype=wp.float32, device=self.device)
        out = wp.zeros(n, dtype=wp.uint8, device=self.device)
        wp.launch(_occlusion_kernel(), dim=n, inputs=[self._mesh.id, o, d, m], outputs=[out],
                  device=self.device)
        return out.numpy().astype(bool)

    def normals(self, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit face normals (F, 3) and area-weighted unit vertex normals (V_total, 3)
        of the vertex positions ``verts`` (one frame, shape (V_total, 3))."""
        tri = verts[self.faces]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
        face_n = cross / np.maximum(np.linalg.norm(cross, axis=-1, keepdims=True), 1e-20)
        idx = self.faces.ravel()
        vn = np.stack([np.bincount(idx, weights=np.repeat(cross[:, k], 3),
                                   minlength=len(verts)) for k in range(3)], axis=-1)
        vn /= np.maximum(np.linalg.norm(vn, axis=-1, keepdims=True), 1e-20)
        return face_n, vn

    def points_at(self, face: np.ndarray, u: np.ndarray, v: np.ndarray,
                  t: int, verts: np.ndarray | None = None) -> np.ndarray:
        """Surface points given by faces and barycentrics at frame ``t`` [m], (n, 3)."""
        V = self.vertices(t) if verts is None else verts
        tri = self.faces[face]  # (n, 3)
        w = np.stack([u, v, 1.0 - u - v], axis=-1).astype(np.float64)
        return np.einsum("nk,nkd->nd", w, V[tri])


def pixel_directions(K: np.ndarray, cam_to_world: np.ndarray, height: int,
                     width: int, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """World ray directions through pixel centers, unit camera-z, shape (H * W, 3).

    ``offset`` (du, dv) [px] moves every ray off the center within its pixel
    (supersampling of the color only)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    u += offset[0]
    v += offset[1]
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=-1)
    d_cam = pix @ np.linalg.inv(K).T
    d_cam /= d_cam[:, 2:3]
    return d_cam @ np.asarray(cam_to_world, dtype=np.float64)[:3, :3].T
