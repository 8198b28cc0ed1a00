"""What a procedural articulated object is, and the parts many families share.

An :class:`ArticulatedSpec` is a fixed base and moving parts, each a list of
:class:`~generators.articulated.pieces.Piece` attached to its parent by one
revolute (``hinge``) or prismatic (``slide``) joint with a range, and a handle
point the gripper holds. Frames: x points out of the object's front, z up, the
base's bottom at z = 0; lengths in metres before the episode's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from generators.articulated import pieces as pc
from generators.articulated.pieces import Piece

__all__ = ["ArticulatedSpec", "PartSpec", "PieceLook", "carcass", "door", "drawer", "flap",
           "handle", "lid"]


@dataclass(frozen=True)
class PieceLook:
    """A mesh piece's own appearance (a PartNet-Mobility OBJ's material)."""

    #: sRGB albedo in [0, 1], (h, w, 3); a plain colour is a 2 x 2 image of it
    texture: np.ndarray
    #: texture coordinates of each face corner of the piece, (F, 3, 2)
    uv: np.ndarray


#: a piece of a part's mesh: its vertex range, its face range and its own look (or None)
PieceRange = tuple[int, int, int, int, "PieceLook | None"]


@dataclass
class PartSpec:
    name: str
    pieces: list[Piece]
    joint_type: str  # "hinge" or "slide"
    joint_pos: np.ndarray  # joint anchor in the parent frame (= the part frame origin)
    axis: np.ndarray  # joint axis in the parent frame (unit)
    range: tuple[float, float]  # [rad] or [m]; 0 = closed
    handle: np.ndarray  # handle point in the part frame
    parent: str = "base"
    #: rotation of the part frame in the parent frame (w, x, y, z)
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    #: a triangle mesh (vertices, faces, uv) in the part frame instead of the pieces'
    #: (PartNet-Mobility parts: drawn, never collided; None for a PartNet-Mobility link
    #: without visuals that carries other parts)
    mesh: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    #: the part overlaps its parent at the joint by design (a pin through a lug, a
    #: lamp's elbow): their contacts are not checked
    touches_parent: bool = False
    #: the mesh's pieces with looks of their own (empty: the part takes a procedural one)
    looks: tuple[PieceRange, ...] = ()
    #: the joint may be the one that moves (a revolute or prismatic joint with a usable
    #: range); else it only stands at a fixed value (a PartNet-Mobility continuous joint)
    movable: bool = True


@dataclass
class ArticulatedSpec:
    family: str
    base: list[Piece]
    parts: list[PartSpec] = field(default_factory=list)
    #: a triangle mesh (vertices, faces, uv) for the base instead of the pieces'
    base_mesh: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    #: the base mesh's pieces with looks of their own, as ``PartSpec.looks``
    base_looks: tuple[PieceRange, ...] = ()
    #: mesh files by the look they brought (``image``, ``colour``, ``none``); None for a
    #: procedural object
    looks: dict[str, int] | None = None


def carcass(w: float, d: float, h: float, t: float, z0: float = 0.0, *, top: bool = True,
            front: bool = False) -> list[Piece]:
    """An open-front box: width w (y), depth d (x), height h, wall thickness t
    (``top``: with a top panel; ``front``: closed in front too, a bin)."""
    out = [
        pc.box([t / 2, w / 2, h / 2], [-d / 2 + t / 2, 0, z0 + h / 2]),  # back
        pc.box([d / 2, t / 2, h / 2], [0, -w / 2 + t / 2, z0 + h / 2]),  # right side
        pc.box([d / 2, t / 2, h / 2], [0, w / 2 - t / 2, z0 + h / 2]),  # left side
        pc.box([d / 2, w / 2, t / 2], [0, 0, z0 + t / 2]),  # bottom
    ]
    if top:
        out.append(pc.box([d / 2, w / 2, t / 2], [0, 0, z0 + h - t / 2]))
    if front:
        out.append(pc.box([t / 2, w / 2, h / 2], [d / 2 - t / 2, 0, z0 + h / 2]))
    return out


HANDLE_STYLES = ("bar", "arch", "knob", "flat")


def handle(rng: np.random.Generator, at: np.ndarray, vertical: bool,
           styles: tuple[str, ...] = HANDLE_STYLES) -> tuple[list[Piece], np.ndarray]:
    """A handle on a front face (+x) at ``at``: a bar on two posts (cylinders), an
    arched pull (a bent rod), a round knob on a stem, or a flat rounded grip.
    Returns its pieces and the grip point."""
    at = np.asarray(at, dtype=np.float64)
    style = str(rng.choice(list(styles)))
    L = rng.uniform(0.06, 0.14)
    d = np.array([0.0, 0.0, 1.0]) if vertical else np.array([0.0, 1.0, 0.0])
    x = np.array([1.0, 0.0, 0.0])
    if style == "knob":
        r = rng.uniform(0.012, 0.02)
        return ([pc.cylinder(0.006, at, at + [0.018, 0, 0]),
                 pc.sphere(r, at + [0.018 + r * 0.8, 0, 0])], at + [0.018 + r, 0, 0])
    if style == "flat":
        half = [0.008, 0.011, L / 2] if vertical else [0.008, L / 2, 0.011]
        return [pc.rounded_box(half, at + [0.008, 0, 0], 0.006)], at + [0.016, 0, 0]
    if style == "arch":
        wire = 0.007
        return (pc.arc(at + wire * x, L / 2, wire, 0.0, np.pi, d, x),
                at + (L / 2 + wire) * x)
    r, s = 0.008, rng.uniform(0.02, 0.035)  # bar on two posts
    posts = [pc.cylinder(0.005, at + k * (L / 2 - 0.01) * d, at + k * (L / 2 - 0.01) * d
                         + (s - r) * x) for k in (-1, 1)]
    return posts + [pc.cylinder(r, at + s * x - L / 2 * d, at + s * x + L / 2 * d)], at + s * x


def _panel(rng, half, center) -> Piece:
    """A door or lid panel: a box, or a box with rounded edges."""
    if rng.random() < 0.5:
        return pc.box(half, center)
    return pc.rounded_box(half, center, float(min(half)) * rng.uniform(0.5, 1.0))


def door(rng, name: str, w: float, h: float, t: float, hinge_y: float, z0: float,
         front_x: float, side: int, max_deg=(70.0, 110.0)) -> PartSpec:
    """A door of width w (y), thickness t and height h whose back face sits at
    ``front_x`` when closed, hinged on a vertical axis at y = hinge_y on its front
    face (so that no point of it swings behind the hinge).

    ``side`` = +1 when the hinge is at the door's +y edge.
    """
    hinge = np.array([front_x + t, hinge_y, z0])  # on the front face: the door never
    panel = _panel(rng, [t / 2, w / 2, h / 2], [-t / 2, -side * w / 2, h / 2])  # swings in
    at = np.array([0.0, -side * (w - 0.06), h * rng.uniform(0.4, 0.6)])
    grip, point = handle(rng, at, True)
    axis = np.array([0.0, 0.0, float(side)])  # opening turns the free edge outwards (+x)
    return PartSpec(name, [panel, *grip], "hinge", hinge, axis,
                    (0.0, np.deg2rad(rng.uniform(*max_deg))), point)


def flap(rng, name: str, w: float, h: float, t: float, front_x: float, z0: float,
         max_deg=(60.0, 90.0)) -> PartSpec:
    """A door hinged at its bottom edge that opens downwards (ovens, dishwashers)."""
    hinge = np.array([front_x + t / 2, 0.0, z0])
    panel = _panel(rng, [t / 2, w / 2, h / 2], [0, 0, h / 2])
    grip, point = handle(rng, np.array([t / 2, 0.0, h * 0.85]), False, ("bar", "arch", "flat"))
    return PartSpec(name, [panel, *grip], "hinge", hinge,
                    np.array([0.0, 1.0, 0.0]), (0.0, np.deg2rad(rng.uniform(*max_deg))), point)


def lid(rng, name: str, w: float, d: float, t: float, z: float, back_x: float,
        max_deg=(60.0, 100.0)) -> PartSpec:
    """A flat lid hinged along the back top edge; opening lifts its front, which
    carries a pull."""
    hinge = np.array([back_x, 0.0, z])
    panel = _panel(rng, [d / 2, w / 2, t / 2], [d / 2, 0, t / 2])
    grip, point = handle(rng, np.array([d, 0.0, t / 2]), False, ("bar", "arch", "flat"))
    return PartSpec(name, [panel, *grip], "hinge", hinge, np.array([0.0, -1.0, 0.0]),
                    (0.0, np.deg2rad(rng.uniform(*max_deg))), point)


def drawer(rng, name: str, w: float, h: float, d: float, t: float, front_x: float,
           z0: float, y0: float = 0.0) -> PartSpec:
    """A drawer sliding out along +x: a front with a handle (or two) and an open box
    behind it; its front sits at ``front_x`` when closed, its centre at y = ``y0``."""
    pieces = [_panel(rng, [t / 2, w / 2, h / 2], [0, 0, h / 2]),  # front
              pc.box([d / 2, w / 2 - t, t / 2], [-d / 2 - t / 2, 0, t / 2]),  # bottom
              pc.box([d / 2, t / 2, h / 2 * 0.8], [-d / 2 - t / 2, -w / 2 + t, h * 0.4]),
              pc.box([d / 2, t / 2, h / 2 * 0.8], [-d / 2 - t / 2, w / 2 - t, h * 0.4]),
              pc.box([t / 2, w / 2 - t, h / 2 * 0.8], [-d - t / 2, 0, h * 0.4])]  # back
    if w > 0.5 and rng.random() < 0.6:  # wide drawers: two knobs or pulls
        grips = [handle(rng, np.array([t / 2, k * w / 4, h / 2]), False, ("knob", "arch"))
                 for k in (-1, 1)]
        pieces += grips[0][0] + grips[1][0]
        point = (grips[0][1] + grips[1][1]) / 2
    else:
        grip, point = handle(rng, np.array([t / 2, 0.0, h / 2]), False)
        pieces += grip
    return PartSpec(name, pieces, "slide", np.array([front_x + t / 2, y0, z0]),
                    np.array([1.0, 0.0, 0.0]), (0.0, d * rng.uniform(0.5, 0.9)), point)
