"""PartNet-Mobility objects: ``mobility.urdf`` and its meshes, as an ``ArticulatedSpec``.

Layout of one object folder (as distributed)::

    <root>/<object_id>/mobility.urdf
    <root>/<object_id>/textured_objs/original-*.obj   (+ original-*.mtl)
    <root>/<object_id>/images/texture_*.png|jpg        (the mtl files' map_Kd)
    <root>/<object_id>/meta.json              {"model_cat": "StorageFurniture", ...}

The URDF is parsed here (links, visual meshes with their origins, joints with
origin, axis and limits). Links joined by ``fixed`` joints are merged into
their parent; ``revolute``, ``continuous`` and ``prismatic`` joints become
moving parts, and the revolute and prismatic ones whose range is usable
(:data:`MIN_REVOLUTE_RANGE_RAD`, :data:`MIN_PRISMATIC_RANGE`) may be the one that
moves (``PartSpec.movable``). A moving link without visuals that carries other
moving links (a helper link on which a cap slides and turns) is a part without a
mesh: its children draw it. Visual meshes are loaded with trimesh with their
own materials: a ``map_Kd`` image and the mesh's uv, or a plain ``Kd`` colour
(:class:`PieceLook`); a mesh without either is drawn with a procedural texture.

The files are data: the URDF is read with a size bound and refused when it
declares a DTD (no entity expansion), every referenced file must lie inside the
object's folder and be no link, and no file is larger than :data:`MAX_FILE_BYTES`.
Every problem is a :class:`PartnetError` whose ``code`` names it
(``pz partnet check`` lists them).
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from generators.articulated.spec import ArticulatedSpec, PartSpec, PieceLook
from generators.rigid.shapes import planar_uv
from pz_dataset.errors import UntrustedInputError
from pz_dataset.geometry import mujoco_matrix_to_quat, mujoco_quat_to_matrix

__all__ = ["MAX_FILE_BYTES", "MAX_TEXTURE_PX", "MIN_PRISMATIC_RANGE", "MIN_REVOLUTE_RANGE_RAD",
           "PartnetError", "find_objects", "load_partnet"]

#: the largest file (URDF, OBJ, MTL, image) read from an object folder [bytes]
MAX_FILE_BYTES = 256 * 2**20
#: the largest URDF read [bytes]
MAX_URDF_BYTES = 4 * 2**20
#: textures are box-filtered down to at most this many pixels a side
MAX_TEXTURE_PX = 512
#: the smallest range of a revolute joint that may move [rad]
MIN_REVOLUTE_RANGE_RAD = float(np.deg2rad(2.0))
#: the smallest range of a prismatic joint that may move, in object heights
MIN_PRISMATIC_RANGE = 0.01
#: the smallest height of an object's base in the file, in the file's units
MIN_HEIGHT = 1e-4


class PartnetError(UntrustedInputError):
    """An object folder that cannot be used; ``code`` is a short key
    (``link``, ``no_urdf``, ``unsafe_urdf``, ``bad_urdf``, ``missing_mesh``,
    ``bad_mesh``, ``no_movable_joint``, ``no_base_mesh``, ``degenerate_size``)."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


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


def _inside(folder: Path, path: Path, what: str) -> Path:
    """``path`` if it is a plain file inside ``folder``, reached through no link, and
    at most :data:`MAX_FILE_BYTES` long."""
    folder = folder.resolve()
    full = Path(os.path.normpath(folder / path))
    if not full.is_relative_to(folder):
        raise PartnetError("bad_urdf", f"{what} {path} lies outside {folder}")
    rel = full.relative_to(folder)
    p = folder
    for name in rel.parts:
        p = p / name
        if p.is_symlink():
            raise PartnetError("bad_urdf", f"{what} {path} goes through a link ({p})")
    if not full.is_file():
        raise PartnetError("missing_mesh", f"{what} refers to missing {full}")
    if full.stat().st_size > MAX_FILE_BYTES:
        raise PartnetError("bad_mesh", f"{what} {full} is larger than {MAX_FILE_BYTES} bytes")
    return full


def read_urdf(folder: Path) -> ET.Element:
    """The parsed ``mobility.urdf`` of ``folder``: at most :data:`MAX_URDF_BYTES`, no DTD.

    Raises:
        PartnetError: ``no_urdf``, ``unsafe_urdf`` or ``bad_urdf``.
    """
    urdf = folder / "mobility.urdf"
    if urdf.is_symlink() or not urdf.is_file():
        raise PartnetError("no_urdf", f"{folder}: no mobility.urdf")
    if urdf.stat().st_size > MAX_URDF_BYTES:
        raise PartnetError("bad_urdf", f"{urdf}: larger than {MAX_URDF_BYTES} bytes")
    data = urdf.read_bytes()
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise PartnetError("unsafe_urdf", f"{urdf}: declares a DTD or entities (refused)")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise PartnetError("bad_urdf", f"{urdf}: cannot parse ({exc})") from exc
    if root.tag != "robot":
        raise PartnetError("bad_urdf", f"{urdf}: the root element is <{root.tag}>, not <robot>")
    return root


def _resolver(folder: Path, obj: Path):
    """A trimesh resolver for the files an OBJ names (its mtl, their images): relative
    to the OBJ's folder, inside the object's ``folder`` only (:func:`_inside`)."""
    from trimesh.resolvers import FilePathResolver

    root = str(folder.resolve())  # (``obj`` is a path under the resolved folder: _inside)

    class Confined(FilePathResolver):
        #: the names served (an OBJ's own material came from its files only if one is)
        served: list[str]

        def get(self, name: str) -> bytes:
            rel = Path(os.path.relpath(os.path.abspath(os.path.join(self.parent, name.strip())),
                                       root))
            data = _inside(folder, rel, f"{obj.name}: material file").read_bytes()
            self.served.append(name.strip())
            return data

    out = Confined(str(obj), allow_anywhere=True)
    out.served = []
    return out


def _texture(image) -> np.ndarray:
    """A PIL image as an sRGB albedo in [0, 1], (h, w, 3) float32, at most
    :data:`MAX_TEXTURE_PX` a side."""
    img = image.convert("RGB")
    k = -(-max(img.size) // MAX_TEXTURE_PX)
    if k > 1:
        img = img.reduce(k)
    return np.asarray(img, dtype=np.float32) / 255.0


def _look(mesh, served: list[str]) -> tuple[PieceLook | None, str]:
    """A loaded mesh's own appearance and its kind: its material's image on its uv
    (``image``), its material's plain colour (``colour``), or none (``none``).
    ``served``: the material files the resolver read for it; a material that came
    from none of them is trimesh's placeholder (an OBJ with uv but no readable mtl)."""
    visual = getattr(mesh, "visual", None)
    if getattr(visual, "kind", None) != "texture" or visual.material is None or not served:
        return None, "none"
    faces = np.asarray(mesh.faces)
    image = getattr(visual.material, "image", None)
    if image is not None and image.info.get("file_path") is None:
        image = None  # (not read from a map_Kd)
    uv = getattr(visual, "uv", None)
    if image is not None and uv is not None and len(uv) == len(mesh.vertices):
        try:
            texture = _texture(image)
        except Exception:  # an image PIL cannot convert is data: the plain colour then
            texture = None
        if texture is not None:
            return PieceLook(texture, np.asarray(uv, dtype=np.float64)[faces]), "image"
    color = getattr(visual.material, "main_color", None)
    if color is None:
        return None, "none"
    tex = np.tile(np.asarray(color[:3], dtype=np.float32) / 255.0, (2, 2, 1))
    return PieceLook(tex, np.full((len(faces), 3, 2), 0.5)), "colour"


@dataclass
class _Link:
    verts: list[np.ndarray] = field(default_factory=list)
    faces: list[np.ndarray] = field(default_factory=list)
    looks: list[PieceLook | None] = field(default_factory=list)

    def add(self, v: np.ndarray, f: np.ndarray, look: PieceLook | None = None) -> None:
        """Add a piece; ``f`` indexes ``v``."""
        self.verts.append(np.asarray(v, dtype=np.float64))
        self.faces.append(np.asarray(f, dtype=np.int64))
        self.looks.append(look)

    def mesh(self):
        if not self.verts:
            return None
        offsets = np.cumsum([0] + [len(v) for v in self.verts[:-1]])
        v = np.concatenate(self.verts)
        f = np.concatenate([f + o for f, o in zip(self.faces, offsets, strict=True)])
        return v, f, planar_uv(v, f, max(float(np.ptp(v, axis=0).max()), 1e-6))

    def pieces(self) -> tuple[tuple[int, int, int, int, PieceLook | None], ...]:
        """Each piece's vertex and face ranges in :meth:`mesh` and its look; empty when
        no piece has a look of its own (the whole part then takes a procedural one)."""
        if not any(look is not None for look in self.looks):
            return ()
        out, nv, nf = [], 0, 0
        for v, f, look in zip(self.verts, self.faces, self.looks, strict=True):
            out.append((nv, nv + len(v), nf, nf + len(f), look))
            nv, nf = nv + len(v), nf + len(f)
        return tuple(out)


def load_partnet(folder: str | Path, *, up: str = "y") -> ArticulatedSpec:
    """One PartNet-Mobility object as an ``ArticulatedSpec`` (z up, unit height, its
    bottom at z = 0), its meshes with their own looks.

    Args:
        up: the object's up axis in the file, ``"y"`` or ``"z"``; the result is
            rotated to z-up.

    Raises:
        PartnetError: the folder cannot be used (its ``code`` says why).
    """
    import trimesh

    folder = Path(folder)
    if folder.is_symlink():
        raise PartnetError("link", f"{folder} is a link (not followed)")
    urdf = folder / "mobility.urdf"
    robot = read_urdf(folder)
    looks: dict[str, int] = {"image": 0, "colour": 0, "none": 0}
    links: dict[str, _Link] = {}
    for link in robot.findall("link"):
        L = _Link()
        for vis in link.findall("visual"):
            mesh_el = vis.find("geometry/mesh")
            if mesh_el is None:
                continue
            where = f"{urdf}: link {link.get('name')}"
            path = _inside(folder, Path(mesh_el.get("filename", "")), where)
            resolver = _resolver(folder, path)
            try:
                m = trimesh.load(str(path), force="mesh", resolver=resolver)
            except PartnetError:
                raise
            except Exception as exc:  # a malformed mesh file is data, not a crash
                raise PartnetError("bad_mesh", f"{where}: cannot read {path} ({exc})") from exc
            if not hasattr(m, "faces") or len(m.faces) == 0:
                raise PartnetError("bad_mesh", f"{where}: {path} has no triangles")
            look, kind = _look(m, resolver.served)
            looks[kind] += 1
            try:
                T = _origin(vis)
            except ValueError as exc:
                raise PartnetError("bad_urdf", f"{where}: bad origin ({exc})") from exc
            L.add(np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3], np.asarray(m.faces), look)
        links[str(link.get("name"))] = L
    joints = robot.findall("joint")
    for j in joints:
        for tag in ("parent", "child"):
            el = j.find(tag)
            if el is None or el.get("link") not in links:
                raise PartnetError("bad_urdf", f"{urdf}: joint {j.get('name')} has no known "
                                   f"{tag} link")
    children = {j.find("child").get("link") for j in joints}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise PartnetError("bad_urdf", f"{urdf}: expected one root link, found {roots}")
    by_parent: dict[str, list] = {}
    for j in joints:
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)

    up_R = np.eye(3) if up == "z" else np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    base = _Link()
    parts: list[PartSpec] = []
    seen: set[str] = set()

    def attach(link: str, target: _Link, T: np.ndarray, part_name: str) -> None:
        """Merge ``link`` (at transform T in ``target``'s frame) and its fixed children."""
        if link in seen:
            raise PartnetError("bad_urdf", f"{urdf}: link {link} is reached twice (a cycle)")
        seen.add(link)
        L = links[link]
        for v, f, look in zip(L.verts, L.faces, L.looks, strict=True):
            target.add(v @ T[:3, :3].T + T[:3, 3], f, look)
        for j in by_parent.get(link, []):
            child = j.find("child").get("link")
            try:
                O = T @ _origin(j)
            except ValueError as exc:
                raise PartnetError("bad_urdf", f"{urdf}: joint {j.get('name')}: bad origin "
                                   f"({exc})") from exc
            kind = j.get("type")
            if kind == "fixed":
                attach(child, target, O, part_name)
                continue
            if kind not in ("revolute", "continuous", "prismatic"):
                raise PartnetError("bad_urdf", f"{urdf}: joint {j.get('name')} has "
                                   f"unsupported type {kind}")
            try:
                axis = np.array([float(x) for x in (j.find("axis").get("xyz", "1 0 0")
                                 if j.find("axis") is not None else "1 0 0").split()])
                lim = j.find("limit")
                if kind == "continuous" or lim is None:
                    rng = (-np.pi, np.pi)
                else:
                    rng = (float(lim.get("lower", 0)), float(lim.get("upper", 0)))
            except ValueError as exc:
                raise PartnetError("bad_urdf", f"{urdf}: joint {j.get('name')}: bad axis or "
                                   f"limit ({exc})") from exc
            if axis.shape != (3,) or not np.isfinite(axis).all() or not np.any(axis) \
                    or not np.isfinite(rng).all():
                raise PartnetError("bad_urdf", f"{urdf}: joint {j.get('name')}: bad axis "
                                   "or limit")
            if rng[1] <= rng[0]:
                attach(child, target, O, part_name)  # a joint that cannot move: fixed
                continue
            sub = _Link()
            name = f"{part_name}_{child}" if part_name != "base" else child
            attach(child, sub, np.eye(4), name)
            mesh = sub.mesh()
            if mesh is None and not any(p.parent == name for p in parts):
                continue  # nothing to draw and nothing that hangs on it
            # (a link without visuals that carries other moving links, a "helper" on
            # which a cap slides and turns: a body of its own, drawn by its children)
            anchor = O[:3, 3]
            far = (np.zeros(3) if mesh is None
                   else mesh[0][np.argmax(np.linalg.norm(mesh[0], axis=1))])
            part = PartSpec(name, [], "slide" if kind == "prismatic" else "hinge",
                            anchor, axis / np.linalg.norm(axis), rng, far,
                            parent=part_name, quat=mujoco_matrix_to_quat(O[:3, :3]),
                            mesh=mesh, looks=sub.pieces())
            part.movable = kind != "continuous"
            parts.append(part)

    attach(roots[0], base, np.eye(4), "base")
    if not parts:
        raise PartnetError("no_movable_joint", f"{urdf}: no revolute or prismatic joint with "
                           "a range")
    # z up, unit height, bottom on the floor; moving parts follow the same map
    bm = base.mesh()
    if bm is None:
        raise PartnetError("no_base_mesh", f"{urdf}: the root link {roots[0]} has no visual "
                           "mesh")
    lo, hi = (bm[0] @ up_R.T).min(axis=0), (bm[0] @ up_R.T).max(axis=0)
    if not np.isfinite(bm[0]).all() or float(hi[2] - lo[2]) < MIN_HEIGHT:
        raise PartnetError("degenerate_size", f"{urdf}: the base is {float(hi[2] - lo[2]):.3g} "
                           f"tall along {up} (at least {MIN_HEIGHT} needed)")
    s = 1.0 / float(hi[2] - lo[2])
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    for p in parts:
        if p.mesh is not None:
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
        span = p.range[1] - p.range[0]
        if span < (MIN_REVOLUTE_RANGE_RAD if p.joint_type == "hinge" else MIN_PRISMATIC_RANGE):
            p.movable = False
    if not any(p.movable for p in parts):
        raise PartnetError("no_movable_joint", f"{urdf}: no revolute or prismatic joint with "
                           "a usable range (at least 2 degrees, or 1 % of the height)")
    bm = ((bm[0] @ up_R.T + shift) * s, bm[1], bm[2])
    category = "partnet"
    meta = folder / "meta.json"
    if meta.is_file() and not meta.is_symlink() and meta.stat().st_size < MAX_URDF_BYTES:
        try:
            category = str(json.loads(meta.read_text()).get("model_cat", category))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            pass
    if not category.replace("_", "").isalnum():
        category = "partnet"  # (a name from a file becomes part of the subtype)
    return ArticulatedSpec(f"partnet:{category}:{folder.name}", [], parts, base_mesh=bm,
                           base_looks=base.pieces(), looks=looks)
