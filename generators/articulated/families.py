"""Procedural PartNet-style articulated objects, built from boxes.

Every family returns an :class:`ArticulatedSpec`: a fixed base made of boxes
and moving parts, each attached to its parent by one revolute (``hinge``) or
prismatic (``slide``) joint with a range, and a handle point. Dimensions,
number and placement of parts, handle styles and joint ranges are drawn from
the episode's generator. Frames: x points out of the object's front, z up,
the base's bottom at z = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

Box = tuple[np.ndarray, np.ndarray]  # (half extent (3,), center (3,)) in the owner's frame


@dataclass
class PartSpec:
    name: str
    boxes: list[Box]
    joint_type: str  # "hinge" or "slide"
    joint_pos: np.ndarray  # joint anchor in the parent frame (= the part frame origin)
    axis: np.ndarray  # joint axis in the parent frame (unit)
    range: tuple[float, float]  # [rad] or [m]; 0 = closed
    handle: np.ndarray  # handle point in the part frame
    parent: str = "base"
    #: rotation of the part frame in the parent frame (w, x, y, z)
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    #: a triangle mesh (vertices, faces, uv) in the part frame instead of boxes
    mesh: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


@dataclass
class ArticulatedSpec:
    family: str
    base: list[Box]
    parts: list[PartSpec] = field(default_factory=list)
    #: a triangle mesh (vertices, faces, uv) for the base instead of boxes
    base_mesh: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def height(self) -> float:
        return float(max(c[2] + h[2] for h, c in self.base))


def _b(half, center) -> Box:
    return np.asarray(half, dtype=float), np.asarray(center, dtype=float)


def _carcass(w: float, d: float, h: float, t: float, z0: float = 0.0) -> list[Box]:
    """An open-front box: width w (y), depth d (x), height h, wall thickness t."""
    return [
        _b([t / 2, w / 2, h / 2], [-d / 2 + t / 2, 0, z0 + h / 2]),  # back
        _b([d / 2, t / 2, h / 2], [0, -w / 2 + t / 2, z0 + h / 2]),  # right side
        _b([d / 2, t / 2, h / 2], [0, w / 2 - t / 2, z0 + h / 2]),  # left side
        _b([d / 2, w / 2, t / 2], [0, 0, z0 + t / 2]),  # bottom
        _b([d / 2, w / 2, t / 2], [0, 0, z0 + h - t / 2]),  # top
    ]


def _handle(rng: np.random.Generator, at: np.ndarray, vertical: bool) -> list[Box]:
    """A bar or knob handle centered at ``at`` on a front face (+x)."""
    style = str(rng.choice(["bar", "knob", "flat"]))
    L = rng.uniform(0.04, 0.12)
    if style == "knob":
        return [_b([0.012, 0.012, 0.012], at + [0.012, 0, 0])]
    if style == "flat":
        half = [0.006, 0.01, L / 2] if vertical else [0.006, L / 2, 0.01]
        return [_b(half, at + [0.006, 0, 0])]
    half = [0.008, 0.008, L / 2] if vertical else [0.008, L / 2, 0.008]
    return [_b(half, at + [0.025, 0, 0]), _b([0.012, 0.005, 0.005], at + [0.012, 0, 0])]


def _door(rng, name: str, w: float, h: float, t: float, hinge_y: float, z0: float,
          front_x: float, side: int, max_deg=(70.0, 110.0)) -> PartSpec:
    """A door of width w (y) and height h, hinged at y = hinge_y on a vertical axis.

    ``side`` = +1 when the hinge is at the door's +y edge.
    """
    hinge = np.array([front_x + t / 2, hinge_y, z0])
    panel = _b([t / 2, w / 2, h / 2], [0, -side * w / 2, h / 2])
    at = np.array([t / 2, -side * (w - 0.05), h * rng.uniform(0.4, 0.6)])
    axis = np.array([0.0, 0.0, float(side)])  # opening turns the free edge outwards (+x)
    return PartSpec(name, [panel, *_handle(rng, at, True)], "hinge", hinge, axis,
                    (0.0, np.deg2rad(rng.uniform(*max_deg))), at)


def _flap(rng, name: str, w: float, h: float, t: float, front_x: float, z0: float,
          max_deg=(60.0, 90.0)) -> PartSpec:
    """A door hinged at its bottom edge that opens downwards (ovens, dishwashers)."""
    hinge = np.array([front_x + t / 2, 0.0, z0])
    panel = _b([t / 2, w / 2, h / 2], [0, 0, h / 2])
    at = np.array([t / 2, 0.0, h * 0.85])
    return PartSpec(name, [panel, *_handle(rng, at, False)], "hinge", hinge,
                    np.array([0.0, 1.0, 0.0]), (0.0, np.deg2rad(rng.uniform(*max_deg))), at)


def _lid(rng, name: str, w: float, d: float, t: float, z: float, back_x: float,
         max_deg=(60.0, 100.0)) -> PartSpec:
    """A lid hinged along the back top edge; opening lifts its front."""
    hinge = np.array([back_x, 0.0, z])
    panel = _b([d / 2, w / 2, t / 2], [d / 2, 0, t / 2])
    at = np.array([d, 0.0, t])
    return PartSpec(name, [panel, *_handle(rng, at - [0.01, 0, -0.005], False)], "hinge",
                    hinge, np.array([0.0, -1.0, 0.0]), (0.0, np.deg2rad(rng.uniform(*max_deg))),
                    at)


def _drawer(rng, name: str, w: float, h: float, d: float, t: float, front_x: float,
            z0: float) -> PartSpec:
    """A drawer sliding out along +x; its front sits at ``front_x`` when closed."""
    boxes = [_b([t / 2, w / 2, h / 2], [0, 0, h / 2]),  # front
             _b([d / 2, w / 2 - t, t / 2], [-d / 2, 0, t / 2]),  # bottom
             _b([d / 2, t / 2, h / 2 * 0.8], [-d / 2, -w / 2 + t, h * 0.4]),
             _b([d / 2, t / 2, h / 2 * 0.8], [-d / 2, w / 2 - t, h * 0.4])]
    at = np.array([t / 2, 0.0, h / 2])
    return PartSpec(name, boxes + _handle(rng, at, False), "slide",
                    np.array([front_x + t / 2, 0.0, z0]), np.array([1.0, 0.0, 0.0]),
                    (0.0, d * rng.uniform(0.5, 0.9)), at)


def cabinet(rng: np.random.Generator) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.5), rng.uniform(0.5, 1.2), 0.02
    base = _carcass(w, d, h, t)
    parts = []
    n_drawers = int(rng.integers(0, 3))
    dh = 0.15 if n_drawers else 0.0
    for i in range(n_drawers):
        parts.append(_drawer(rng, f"drawer{i}", w - 2 * t, dh - 0.01, d * 0.8, 0.015, d / 2,
                             h - t - (i + 1) * dh))
    door_h = h - 2 * t - n_drawers * dh
    if rng.random() < 0.5 or door_h < 0.2:
        parts.append(_door(rng, "door", w - 0.01, max(door_h, 0.15), 0.02, w / 2, t, d / 2, +1))
    else:
        hw = (w - 0.01) / 2
        parts.append(_door(rng, "door_l", hw, door_h, 0.02, w / 2, t, d / 2, +1))
        parts.append(_door(rng, "door_r", hw, door_h, 0.02, -w / 2, t, d / 2, -1))
    return ArticulatedSpec("cabinet", base, parts)


def refrigerator(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.55, 0.9), rng.uniform(0.55, 0.75), rng.uniform(1.4, 1.9), 0.04
    base = _carcass(w, d, h, t)
    split = h * rng.uniform(0.55, 0.7)
    side = int(rng.choice([-1, 1]))
    hy = side * w / 2
    parts = [_door(rng, "lower_door", w, split - 0.01, 0.05, hy, 0.0, d / 2, side),
             _door(rng, "upper_door", w, h - split - 0.01, 0.05, hy, split, d / 2, side)]
    return ArticulatedSpec("refrigerator", base, parts)


def microwave(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.4, 0.6), rng.uniform(0.3, 0.45), rng.uniform(0.25, 0.35), 0.02
    base = _carcass(w, d, h, t) + [_b([0.01, 0.05, 0.006], [d / 2 + 0.01, -w / 2 + 0.06,
                                                               0.2 * h])]  # panel feet
    return ArticulatedSpec("microwave", base,
                           [_door(rng, "door", w * 0.75, h - 0.02, 0.02, w / 2, 0.01, d / 2, +1)])


def oven(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.5, 0.8), rng.uniform(0.5, 0.65), rng.uniform(0.8, 0.95), 0.03
    base = _carcass(w, d, h, t) + [_b([0.02, w / 2, 0.06], [d / 2 - 0.02, 0, h - 0.06])]
    return ArticulatedSpec("oven", base, [_flap(rng, "door", w - 0.02, h * 0.6, 0.04, d / 2,
                                                h * 0.15)])


def dishwasher(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.45, 0.6), rng.uniform(0.55, 0.62), rng.uniform(0.8, 0.88), 0.03
    return ArticulatedSpec("dishwasher", _carcass(w, d, h, t),
                           [_flap(rng, "door", w - 0.01, h - 0.12, 0.05, d / 2, 0.1,
                                  max_deg=(70.0, 90.0))])


def washing_machine(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.55, 0.65), rng.uniform(0.5, 0.65), rng.uniform(0.8, 0.9), 0.03
    base = _carcass(w, d, h, t) + [_b([0.02, w / 2, 0.08], [d / 2 - 0.02, 0, h - 0.08])]
    dw = w * rng.uniform(0.55, 0.7)
    z0 = h * rng.uniform(0.25, 0.35)
    return ArticulatedSpec("washing_machine", base,
                           [_door(rng, "door", dw, dw, 0.04, dw / 2, z0, d / 2, +1,
                                  max_deg=(80.0, 120.0))])


def laptop(rng) -> ArticulatedSpec:
    w, d = rng.uniform(0.28, 0.4), rng.uniform(0.2, 0.28)
    t = rng.uniform(0.012, 0.02)
    base = [_b([d / 2, w / 2, t / 2], [0, 0, t / 2])]
    lid = PartSpec("lid", [_b([d / 2, w / 2, 0.004], [d / 2, 0, 0.004])], "hinge",
                   np.array([-d / 2, 0.0, t]), np.array([0.0, -1.0, 0.0]),
                   (0.0, np.deg2rad(rng.uniform(70, 120))), np.array([d, 0.0, 0.008]))
    return ArticulatedSpec("laptop", base, [lid])


def _bin(rng, w, d, h, t) -> list[Box]:
    return _carcass(w, d, h, t)[:4] + [_b([t / 2, w / 2, h / 2], [d / 2 - t / 2, 0, h / 2])]


def chest(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.3, 0.8), rng.uniform(0.25, 0.5), rng.uniform(0.2, 0.5), 0.02
    return ArticulatedSpec("chest", _bin(rng, w, d, h, t),
                           [_lid(rng, "lid", w, d, 0.025, h, -d / 2)])


def trash_can(rng) -> ArticulatedSpec:
    w = rng.uniform(0.22, 0.4)
    d, h, t = w * rng.uniform(0.8, 1.1), rng.uniform(0.35, 0.7), 0.015
    return ArticulatedSpec("trash_can", _bin(rng, w, d, h, t),
                           [_lid(rng, "lid", w + 0.01, d + 0.01, 0.02, h, -d / 2 - 0.005,
                                 max_deg=(70.0, 110.0))])


def toilet(rng) -> ArticulatedSpec:
    w, d = rng.uniform(0.35, 0.42), rng.uniform(0.5, 0.65)
    hb = rng.uniform(0.38, 0.42)
    base = [_b([d * 0.3, w * 0.35, hb / 2], [0.05, 0, hb / 2]),  # bowl block
            _b([0.09, w / 2, 0.2], [-d / 2 + 0.09, 0, hb + 0.2])]  # tank
    back = -d / 2 + 0.18
    seat = PartSpec("seat", [_b([(d - 0.2) / 2, w / 2, 0.015], [(d - 0.2) / 2, 0, 0.015])],
                    "hinge", np.array([back, 0.0, hb]), np.array([0.0, -1.0, 0.0]),
                    (0.0, np.deg2rad(rng.uniform(80, 100))), np.array([d - 0.2, 0, 0.03]))
    lid = PartSpec("lid", [_b([(d - 0.2) / 2, w / 2, 0.012], [(d - 0.2) / 2, 0, 0.012])],
                   "hinge", np.array([back, 0.0, hb + 0.03]), np.array([0.0, -1.0, 0.0]),
                   (0.0, np.deg2rad(rng.uniform(85, 105))), np.array([d - 0.2, 0, 0.024]))
    return ArticulatedSpec("toilet", base, [seat, lid])


def table(rng) -> ArticulatedSpec:
    w, d, h = rng.uniform(0.8, 1.4), rng.uniform(0.5, 0.8), rng.uniform(0.7, 0.78)
    top_t, leg = 0.03, 0.03
    base = [_b([d / 2, w / 2, top_t / 2], [0, 0, h - top_t / 2])]
    for sx in (-1, 1):
        for sy in (-1, 1):
            base.append(_b([leg, leg, (h - top_t) / 2],
                           [sx * (d / 2 - leg), sy * (w / 2 - leg), (h - top_t) / 2]))
    base.append(_b([d / 2 - 0.05, 0.01, 0.06], [0, w / 2 - 0.06, h - top_t - 0.06]))
    n = int(rng.integers(1, 3))
    dw = (w - 0.2) / n
    parts = [_drawer(rng, f"drawer{i}", dw - 0.02, 0.1, d * 0.7, 0.015, d / 2 - 0.02,
                     h - top_t - 0.11) for i in range(n)]
    for i, p in enumerate(parts):
        p.joint_pos = p.joint_pos + [0, -w / 2 + 0.1 + dw * (i + 0.5), 0]
    return ArticulatedSpec("table", base, parts)


def faucet(rng) -> ArticulatedSpec:
    hgt = rng.uniform(0.15, 0.3)
    reach = rng.uniform(0.1, 0.2)
    base = [_b([0.04, 0.04, 0.01], [0, 0, 0.01]), _b([0.015, 0.015, hgt / 2], [0, 0, hgt / 2]),
            _b([reach / 2, 0.013, 0.013], [reach / 2, 0, hgt])]
    L = rng.uniform(0.06, 0.12)
    lever = PartSpec("lever", [_b([L / 2, 0.01, 0.006], [-L / 2, 0, 0.006])], "hinge",
                     np.array([-0.02, 0.0, hgt + 0.015]), np.array([0.0, 0.0, 1.0]),
                     (np.deg2rad(-rng.uniform(40, 80)), np.deg2rad(rng.uniform(40, 80))),
                     np.array([-L, 0.0, 0.012]))
    return ArticulatedSpec("faucet", base, [lever])


def room_door(rng) -> ArticulatedSpec:
    w, h, t = rng.uniform(0.7, 0.95), rng.uniform(1.9, 2.1), 0.04
    f = 0.06
    base = [_b([0.06, f / 2, h / 2], [0, -w / 2 - f / 2, h / 2]),
            _b([0.06, f / 2, h / 2], [0, w / 2 + f / 2, h / 2]),
            _b([0.06, w / 2 + f, f / 2], [0, 0, h + f / 2])]
    side = int(rng.choice([-1, 1]))
    return ArticulatedSpec("room_door", base,
                           [_door(rng, "door", w - 0.01, h - 0.01, t, side * w / 2, 0.005,
                                  -t / 2, side, max_deg=(60.0, 100.0))])


def sliding_window(rng) -> ArticulatedSpec:
    w, h = rng.uniform(0.8, 1.4), rng.uniform(0.6, 1.2)
    f, z0 = 0.05, rng.uniform(0.0, 0.1)
    base = [_b([0.04, w / 2 + f, f / 2], [0, 0, z0 + f / 2]),
            _b([0.04, w / 2 + f, f / 2], [0, 0, z0 + h + 1.5 * f]),
            _b([0.04, f / 2, h / 2 + f], [0, -w / 2 - f / 2, z0 + h / 2 + f]),
            _b([0.04, f / 2, h / 2 + f], [0, w / 2 + f / 2, z0 + h / 2 + f]),
            _b([0.01, w / 4, h / 2], [-0.02, w / 4, z0 + f + h / 2])]  # fixed pane
    pane = PartSpec("pane", [_b([0.01, w / 4, h / 2], [0, 0, h / 2]),
                             _b([0.012, 0.01, 0.06], [0.012, w / 4 - 0.04, h / 2])],
                    "slide", np.array([0.02, -w / 4, z0 + f]), np.array([0.0, 1.0, 0.0]),
                    (0.0, w / 2 * rng.uniform(0.5, 0.95)), np.array([0.012, w / 4 - 0.04, h / 2]))
    return ArticulatedSpec("sliding_window", base, [pane])


FAMILIES: dict[str, Callable[[np.random.Generator], ArticulatedSpec]] = {
    "cabinet": cabinet, "refrigerator": refrigerator, "microwave": microwave, "oven": oven,
    "dishwasher": dishwasher, "washing_machine": washing_machine, "laptop": laptop,
    "chest": chest, "trash_can": trash_can, "toilet": toilet, "table": table,
    "faucet": faucet, "room_door": room_door, "sliding_window": sliding_window,
}
