"""Randomized rooms around a scene: a floor or a table top, walls, a ceiling, distractors.

The observer adds these static meshes after sampling the camera and the lights
(so that the room encloses both) and renders and ray-casts them like the rest.
Every mesh added here has instance id 0: it is background, it never becomes a
tracked point, and the scene's own instance ids are untouched.

The generator's *support* is recognized as a static, horizontal, instance-0
mesh (the floor or table of the simulation). In a room it becomes either

- the room's floor: the same plane, stretched to the walls (same texture, same
  texel size), or
- a table top: a slab whose top is the support plane, covering every moving
  vertex's footprint over all frames plus a margin (never more than the
  original support), on four legs standing on a new room floor.

A support that moving geometry hangs below (cloth draping over the simulated
table's edge) always becomes a table of its own size.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Annotated, Literal

import numpy as np

from pz_dataset.config import NON_NEGATIVE, ORDERED, NonNegativeRange, PositiveRange, Probability
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.textures import procedural_texture

#: Texture families of room floors, walls, ceilings and distractors.
FLOOR_PATTERNS = ("wood", "wood", "marble", "fabric", "noise", "checker", "solid")
WALL_PATTERNS = ("solid", "solid", "solid", "noise", "stripes", "fabric", "marble")
CEILING_PATTERNS = ("solid",)


@dataclass
class SurroundingsConfig:
    """What surrounds the scene. Ranges ``[low, high]`` are sampled uniformly."""

    #: "room": floor or table, walls, ceiling and distractors; "none": the generator's
    #: support alone under a gradient backdrop (the look before issue 20)
    mode: Literal["room", "none"] = "room"
    #: probability that the support becomes a table top (else it is the room's floor)
    table_prob: Probability = 0.5
    #: height of the table top above the room floor [m]
    table_height_m: PositiveRange = (0.65, 0.8)
    #: margin of the table top around the moving geometry's footprint [m]
    table_margin_m: NonNegativeRange = (0.2, 0.6)
    #: thickness of the table top [m]
    table_thickness_m: PositiveRange = (0.02, 0.05)
    #: gap between each wall and the farthest of camera, lights and table on its side [m]
    wall_gap_m: PositiveRange = (0.2, 2.0)
    #: ceiling height above the room floor [m] (raised above the camera and lights if needed)
    room_height_m: PositiveRange = (2.4, 3.2)
    #: repeat length of wall, floor and ceiling textures [m]
    texture_tile_m: PositiveRange = (0.3, 1.5)
    #: number of static distractor objects on the support (background, never tracked)
    num_distractors: Annotated[tuple[int, int], ORDERED, NON_NEGATIVE] = (0, 3)
    #: distractor size: side of its bounding box [m]
    distractor_size_m: PositiveRange = (0.05, 0.2)


# -- small static meshes ------------------------------------------------------------------


def planar_uv(verts: np.ndarray, faces: np.ndarray, tile_m: float) -> np.ndarray:
    """Per-corner uv by projecting each face on the plane of its dominant normal axis,
    one texture repeat per ``tile_m`` metres, shape (F, 3, 2)."""
    tri = verts[faces]  # (F, 3, 3)
    n = np.abs(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    axis = n.argmax(axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # (F, 2) the two in-plane axes
    return np.take_along_axis(tri, keep[:, None, :], axis=2) / tile_m


def box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box from corner ``lo`` to ``hi``: vertices (8, 3), faces (12, 3)."""
    x = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], dtype=float)
    v = lo + x * (np.asarray(hi) - lo)
    f = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    return v, f


def quad_mesh(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A quad from four corners in order: vertices (4, 3), faces (2, 3)."""
    return np.asarray(corners, dtype=float), np.array([[0, 1, 2], [0, 2, 3]])


def cylinder_mesh(radius: float, height: float, segments: int = 24
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Closed cylinder on z = 0 around the z axis; caps have their own vertices (flat)."""
    a = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=-1)
    side = np.concatenate([np.c_[ring, np.zeros(segments)], np.c_[ring, np.full(segments, height)]])
    caps = np.concatenate([side, [[0, 0, 0], [0, 0, height]]])
    o = len(side)  # cap vertices start here
    verts = np.concatenate([side, caps])
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, segments + j], [i, segments + j, segments + i]]
        faces += [[o + j, o + i, o + 2 * segments], [o + segments + i, o + segments + j,
                                                     o + 2 * segments + 1]]
    return verts, np.array(faces)


def sphere_mesh(radius: float, rings: int = 12, segments: int = 24
                ) -> tuple[np.ndarray, np.ndarray]:
    """Latitude-longitude sphere centered at the origin."""
    th = np.pi * np.arange(1, rings) / rings
    ph = 2 * np.pi * np.arange(segments) / segments
    T, P = np.meshgrid(th, ph, indexing="ij")
    body = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, 1]], body, [[0, 0, -1]]]) * radius
    faces, last = [], len(verts) - 1

    def vid(r, s):
        return 1 + r * segments + s % segments

    for s in range(segments):
        faces.append([0, vid(0, s), vid(0, s + 1)])
        faces.append([last, vid(rings - 2, s + 1), vid(rings - 2, s)])
        for r in range(rings - 2):
            faces += [[vid(r, s), vid(r + 1, s), vid(r + 1, s + 1)],
                      [vid(r, s), vid(r + 1, s + 1), vid(r, s + 1)]]
    return verts, np.array(faces)


def _static(name: str, verts: np.ndarray, faces: np.ndarray, T: int,
            appearance: Appearance) -> MeshObject:
    return MeshObject(name, np.asarray(faces, dtype=np.int64), np.asarray(verts, dtype=float),
                      np.tile(np.eye(4), (T, 1, 1)), instance=0, appearance=appearance)


def _textured(rng: np.random.Generator, verts: np.ndarray, faces: np.ndarray,
              patterns: tuple[str, ...], tile_m: float) -> Appearance:
    return Appearance(texture=procedural_texture(rng, patterns=patterns),
                      uv=planar_uv(verts, faces, tile_m))


# -- the room -----------------------------------------------------------------------------


def is_support(o: MeshObject) -> bool:
    """Static, horizontal, instance-0 mesh: the generator's floor or table."""
    if o.instance != 0:
        return False
    return bool(np.ptp(o.world_vertices(0)[:, 2]) <= 1e-6) and o.is_static


def _texel_tile(o: MeshObject) -> float | None:
    """Metres per texture repeat of a textured planar support (affine fit of its uv)."""
    a = o.appearance
    if a.texture is None:
        return None
    xy = o.world_vertices(0)[np.asarray(o.faces)][..., :2].reshape(-1, 2)
    uv = np.asarray(a.uv).reshape(-1, 2)
    A, *_ = np.linalg.lstsq(np.c_[xy, np.ones(len(xy))], uv, rcond=None)
    det = abs(np.linalg.det(A[:2, :2]))
    return float(1.0 / np.sqrt(det)) if det > 1e-12 else None


def _like(o: MeshObject, verts: np.ndarray, faces: np.ndarray, tile_m: float, T: int,
          name: str) -> MeshObject:
    """A static mesh with the material of support ``o`` (texture at its texel size)."""
    a = o.appearance
    if a.texture is not None:
        app = replace(a, uv=planar_uv(verts, faces, tile_m), back_texture=None)
    else:
        color = np.asarray(a.colors).mean(axis=0) if a.colors is not None else np.full(3, 0.7)
        app = replace(a, colors=np.tile(color, (len(verts), 1)), uv=None)
    return _static(name, verts, faces, T, app)


def add_surroundings(scene: SceneTrajectory, config: SurroundingsConfig, cam: np.ndarray,
                     light_positions: np.ndarray, rng: np.random.Generator) -> SceneTrajectory:
    """The scene in a random room; the input scene is not modified.

    Args:
        scene: the generator's scene.
        config: room settings (``mode == "none"`` returns ``scene`` itself).
        cam: camera-to-world pose (4, 4); the room encloses the camera.
        light_positions: world light positions [m], shape (L, 3); the room encloses them.
        rng: the episode's generator.
    """
    if config.mode == "none":
        return scene
    T = scene.num_frames
    supports = [o for o in scene.objects if is_support(o)]
    others = [o for o in scene.objects if not any(o is s for s in supports)]
    moving = np.concatenate([o.world_vertices(t) for o in others for t in range(T)]) \
        if others else np.zeros((1, 3)) + scene.center
    z0 = float(max(s.world_vertices(0)[0, 2] for s in supports)) if supports \
        else float(moving[:, 2].min()) - 0.01
    lo, hi = moving[:, :2].min(axis=0), moving[:, :2].max(axis=0)
    hangs = bool(supports) and moving[:, 2].min() < z0 - 0.005
    table = bool(supports) and (hangs or rng.random() < config.table_prob)
    support = max(supports, key=lambda s: np.ptp(s.world_vertices(0)[:, 0])) if supports \
        else None
    tile = (_texel_tile(support) if support is not None else None) \
        or float(rng.uniform(*config.texture_tile_m))
    new: list[MeshObject] = []
    z_top = float(moving[:, 2].max())
    enclose = [cam[:3, 3], *np.asarray(light_positions).reshape(-1, 3),
               np.array([*lo, z_top]), np.array([*hi, z_top])]

    if table:
        sv = support.world_vertices(0)
        s_lo, s_hi = sv[:, :2].min(axis=0), sv[:, :2].max(axis=0)
        m = rng.uniform(*config.table_margin_m)
        t_lo = s_lo if hangs else np.maximum(s_lo, lo - m)
        t_hi = s_hi if hangs else np.minimum(s_hi, hi + m)
        floor_z = z0 - rng.uniform(*config.table_height_m)
        thick = rng.uniform(*config.table_thickness_m)
        v, f = box_mesh(np.array([*t_lo, z0 - thick]), np.array([*t_hi, z0]))
        new.append(_like(support, v, f, tile, T, "table_top"))
        leg = rng.uniform(0.03, 0.06)
        inset = min(0.05, 0.25 * float(min(t_hi - t_lo)))
        leg_app = support
        for cx, cy in ((0, 0), (0, 1), (1, 0), (1, 1)):
            x = t_lo[0] + inset if cx == 0 else t_hi[0] - inset - leg
            y = t_lo[1] + inset if cy == 0 else t_hi[1] - inset - leg
            v, f = box_mesh(np.array([x, y, floor_z]), np.array([x + leg, y + leg, z0 - thick]))
            new.append(_like(leg_app, v, f, tile, T, "table_leg"))
        enclose += [np.array([*t_lo, z0]), np.array([*t_hi, z0])]
        floor_tile = float(rng.uniform(*config.texture_tile_m))
        floor_app = None  # the room floor gets its own material
    else:
        floor_z = z0
        floor_tile, floor_app = tile, support

    # the room: a box around everything, turned by a random yaw about the scene center
    c = np.asarray(scene.center, dtype=float)[:2]
    yaw = rng.uniform(0, np.pi / 2)
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    local = (np.array(enclose)[:, :2] - c) @ R  # room-frame xy
    r_lo = local.min(axis=0) - rng.uniform(*config.wall_gap_m, 2)
    r_hi = local.max(axis=0) + rng.uniform(*config.wall_gap_m, 2)
    top_need = max(p[2] for p in enclose) + 0.3
    ceil_z = max(floor_z + rng.uniform(*config.room_height_m), top_need)
    corners = np.array([[r_lo[0], r_lo[1]], [r_hi[0], r_lo[1]], [r_hi[0], r_hi[1]],
                        [r_lo[0], r_hi[1]]]) @ R.T + c
    floor_v = np.c_[corners, np.full(4, floor_z)]
    v, f = quad_mesh(floor_v)
    if floor_app is not None:
        new.append(_like(floor_app, v, f, floor_tile, T, "room_floor"))
    else:
        new.append(_static("room_floor", v, f, T, _textured(rng, v, f, FLOOR_PATTERNS,
                                                            floor_tile)))
    wall_tile = float(rng.uniform(*config.texture_tile_m))
    wall_app_tex = procedural_texture(rng, patterns=WALL_PATTERNS)
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        v, f = quad_mesh([[*a, floor_z], [*b, floor_z], [*b, ceil_z], [*a, ceil_z]])
        tex = wall_app_tex if rng.random() < 0.75 else procedural_texture(rng,
                                                                           patterns=WALL_PATTERNS)
        new.append(_static(f"wall{k}", v, f, T, Appearance(texture=tex,
                                                           uv=planar_uv(v, f, wall_tile))))
    v, f = quad_mesh(np.c_[corners, np.full(4, ceil_z)][::-1])
    new.append(_static("ceiling", v, f, T, _textured(rng, v, f, CEILING_PATTERNS, wall_tile)))

    # distractors on the support, away from the moving geometry and the line of sight
    top_lo, top_hi = (new[0].vertices.min(axis=0)[:2], new[0].vertices.max(axis=0)[:2]) \
        if table else (corners.min(axis=0) + 0.2, corners.max(axis=0) - 0.2)
    n = int(rng.integers(config.num_distractors[0], config.num_distractors[1] + 1))
    placed: list[tuple[np.ndarray, float]] = []
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    reach = float(np.linalg.norm(half))
    cam_xy = cam[:2, 3]
    for i in range(n):
        size = rng.uniform(*config.distractor_size_m)
        r = 0.5 * size * np.sqrt(2)
        for _ in range(20):
            p = rng.uniform(top_lo + r, np.maximum(top_hi - r, top_lo + r + 1e-6))
            if (np.abs(p - mid) < half + r + 0.03).all():
                continue  # on the moving geometry's footprint
            if _segment_distance(p, cam_xy, mid) < reach + r:
                continue  # between the camera and the scene
            if any(np.linalg.norm(p - q) < r + rq + 0.02 for q, rq in placed):
                continue
            break
        else:
            continue
        placed.append((p, r))
        kind = rng.integers(3)
        h = size * rng.uniform(0.5, 1.5)
        if kind == 0:
            v, f = box_mesh(np.array([-size / 2, -size / 2, 0.0]),
                            np.array([size / 2, size / 2, h]))
        elif kind == 1:
            v, f = cylinder_mesh(size / 2, h)
        else:
            v, f = sphere_mesh(size / 2)
            v = v + [0, 0, size / 2]
        a = rng.uniform(0, 2 * np.pi)
        Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        v = v @ Rz.T + [p[0], p[1], z0]
        new.append(_static(f"distractor{i}", v, f, T,
                           _textured(rng, v, f, tuple(FLOOR_PATTERNS + WALL_PATTERNS),
                                     float(rng.uniform(0.05, 0.3)))))
    return replace(scene, objects=others + new)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``-``b`` (2D)."""
    ab = b - a
    s = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))
