"""PartNet-Mobility objects: ``mobility.urdf`` and its meshes, as an ``ArticulatedSpec``.

Layout of one object folder (as distributed)::

    <root>/<object_id>/mobility.urdf
    <root>/<object_id>/textured_objs/original-*.obj
    <root>/<object_id>/meta.json              {"model_cat": "StorageFurniture", ...}

The URDF is parsed here (links, visual meshes with their origins, joints with
origin, axis and limits). Links joined by ``fixed`` joints are merged into
their parent; ``revolute``, ``continuous`` and ``prismatic`` joints become
moving parts. Visual meshes are loaded with trimesh; their own textures are
not used (procedural textures replace them). No collision geometry is needed:
the generator moves joints kinematically.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from generators.articulated.spec import ArticulatedSpec, PartSpec
from generators.rigid.shapes import planar_uv
from pz_dataset.geometry import mujoco_matrix_to_quat, mujoco_quat_to_matrix


def find_objects(root: str | Path) -> list[Path]:
    """Object folders under ``root`` that hold a ``mobility.urdf``, sorted."""
    base = Path(root)
    if not base.is_dir():
        raise ValueError(f"PartNet-Mobility root {base} does not exist")
    found = sorted(p.parent for p in base.glob("*/mobility.urdf"))
    if not found:
        raise ValueError(f"no <id>/mobility.urdf under {base}")
    return found


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    o = el.find("origin") if el is not None else None
    if o is not None:
        T[:3, 3] = [float(x) for x in o.get("xyz", "0 0 0").split()]
        T[:3, :3] = _rpy_matrix(np.array([float(x) for x in o.get("rpy", "0 0 0").split()]))
    return T


@dataclass
class _Link:
    verts: list[np.ndarray] = field(default_factory=list)
    faces: list[np.ndarray] = field(default_factory=list)

    def add(self, v: np.ndarray, f: np.ndarray) -> None:
        """Add a piece; ``f`` indexes ``v``."""
        self.verts.append(np.asarray(v, dtype=np.float64))
        self.faces.append(np.asarray(f, dtype=np.int64))

    def mesh(self):
        if not self.verts:
            return None
        offsets = np.cumsum([0] + [len(v) for v in self.verts[:-1]])
        v = np.concatenate(self.verts)
        f = np.concatenate([f + o for f, o in zip(self.faces, offsets, strict=True)])
        return v, f, planar_uv(v, f, max(float(np.ptp(v, axis=0).max()), 1e-6))


def load_partnet(folder: str | Path, *, up: str = "y") -> ArticulatedSpec:
    """One PartNet-Mobility object as an ``ArticulatedSpec`` (lengths in the file's units).

    Args:
        up: the object's up axis in the file, ``"y"`` or ``"z"``; the result is
            rotated to z-up.
    """
    import trimesh

    folder = Path(folder)
    urdf = folder / "mobility.urdf"
    try:
        robot = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ValueError(f"{urdf}: cannot parse ({exc})") from exc
    links: dict[str, _Link] = {}
    for link in robot.findall("link"):
        L = _Link()
        for vis in link.findall("visual"):
            mesh_el = vis.find("geometry/mesh")
            if mesh_el is None:
                continue
            path = folder / mesh_el.get("filename", "")
            if not path.exists():
                raise ValueError(f"{urdf}: link {link.get('name')} refers to missing {path}")
            m = trimesh.load(str(path), force="mesh")
            T = _origin(vis)
            L.add(np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3], np.asarray(m.faces))
        links[link.get("name")] = L
    joints = robot.findall("joint")
    children = {j.find("child").get("link") for j in joints}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise ValueError(f"{urdf}: expected one root link, found {roots}")
    by_parent: dict[str, list] = {}
    for j in joints:
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)

    up_R = np.eye(3) if up == "z" else np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    base = _Link()
    parts: list[PartSpec] = []

    def attach(link: str, target: _Link, T: np.ndarray, part_name: str) -> None:
        """Merge ``link`` (at transform T in ``target``'s frame) and its fixed children."""
        L = links[link]
        for v, f in zip(L.verts, L.faces, strict=True):
            target.add(v @ T[:3, :3].T + T[:3, 3], f)
        for j in by_parent.get(link, []):
            child = j.find("child").get("link")
            O = T @ _origin(j)
            kind = j.get("type")
            if kind == "fixed":
                attach(child, target, O, part_name)
                continue
            if kind not in ("revolute", "continuous", "prismatic"):
                raise ValueError(f"{urdf}: joint {j.get('name')} has unsupported type {kind}")
            axis = np.array([float(x) for x in (j.find("axis").get("xyz") if j.find("axis")
                                                is not None else "1 0 0").split()])
            lim = j.find("limit")
            if kind == "continuous" or lim is None:
                rng = (-np.pi, np.pi)
            else:
                rng = (float(lim.get("lower", 0)), float(lim.get("upper", 0)))
            if rng[1] <= rng[0]:
                continue  # a joint that cannot move: skip its subtree's motion
            sub = _Link()
            name = f"{part_name}_{child}" if part_name != "base" else child
            attach(child, sub, np.eye(4), name)
            mesh = sub.mesh()
            if mesh is None:
                continue
            anchor = O[:3, 3]
            far = mesh[0][np.argmax(np.linalg.norm(mesh[0], axis=1))]
            parts.append(PartSpec(name, [], "slide" if kind == "prismatic" else "hinge",
                                  anchor, axis / np.linalg.norm(axis), rng, far,
                                  parent=part_name, quat=mujoco_matrix_to_quat(O[:3, :3]),
                                  mesh=mesh))

    attach(roots[0], base, np.eye(4), "base")
    if not parts:
        raise ValueError(f"{urdf}: no revolute or prismatic joint with a range")
    # z up, unit height, bottom on the floor; moving parts follow the same map
    bm = base.mesh()
    if bm is None:
        raise ValueError(f"{urdf}: the root link {roots[0]} has no visual mesh")
    lo, hi = (bm[0] @ up_R.T).min(axis=0), (bm[0] @ up_R.T).max(axis=0)
    s = 1.0 / max(float(hi[2] - lo[2]), 1e-6)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    for p in parts:
        v, f, uv = p.mesh
        p.mesh = (v * s, f, uv)
        p.handle = p.handle * s
        if p.joint_type == "slide":
            p.range = (p.range[0] * s, p.range[1] * s)
        if p.parent == "base":
            p.joint_pos = (up_R @ p.joint_pos + shift) * s
            p.quat = mujoco_matrix_to_quat(up_R @ mujoco_quat_to_matrix(p.quat))
        else:
            p.joint_pos = p.joint_pos * s
    bm = ((bm[0] @ up_R.T + shift) * s, bm[1], bm[2])
    category = "partnet"
    meta = folder / "meta.json"
    if meta.exists():
        try:
            category = str(json.loads(meta.read_text()).get("model_cat", category))
        except (OSError, json.JSONDecodeError):
            pass
    return ArticulatedSpec(f"partnet:{category}:{folder.name}", [], parts, base_mesh=bm)
