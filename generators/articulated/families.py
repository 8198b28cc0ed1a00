"""Procedural PartNet-style articulated objects: furniture and appliances.

Every family returns an :class:`~generators.articulated.spec.ArticulatedSpec`
drawn from the episode's generator: dimensions, number and placement of parts,
panel edges (square or rounded), handle styles (bar on posts, arched pull,
knob, flat grip) and joint ranges. The round families (pots, kettles, bins,
lamps, ...) are in ``round_families.py``; :data:`FAMILIES` names them all.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from generators.articulated import pieces as pc
from generators.articulated import round_families as rf
from generators.articulated.spec import (
    ArticulatedSpec,
    PartSpec,
    carcass,
    door,
    drawer,
    flap,
    handle,
    lid,
)

__all__ = ["FAMILIES", "ArticulatedSpec", "PartSpec"]


def cabinet(rng: np.random.Generator) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.5), rng.uniform(0.5, 1.2), 0.02
    base = carcass(w, d, h, t)
    parts = []
    n_drawers = int(rng.integers(0, 3))
    dh = 0.15 if n_drawers else 0.0
    for i in range(n_drawers):
        parts.append(drawer(rng, f"drawer{i}", w - 2 * t, dh - 0.01, d * 0.8, 0.015, d / 2,
                            h - t - (i + 1) * dh))
    door_h = h - 2 * t - n_drawers * dh
    if rng.random() < 0.5 or door_h < 0.2:
        parts.append(door(rng, "door", w - 0.01, max(door_h, 0.15), 0.02, w / 2, t, d / 2, +1))
    else:
        hw = (w - 0.01) / 2
        parts.append(door(rng, "door_l", hw, door_h, 0.02, w / 2, t, d / 2, +1))
        parts.append(door(rng, "door_r", hw, door_h, 0.02, -w / 2, t, d / 2, -1))
    return ArticulatedSpec("cabinet", base, parts)


def dresser(rng) -> ArticulatedSpec:
    """A chest of drawers: a column of three to five drawers, each a front with
    handles and an open box, on short round feet."""
    w, d, t = rng.uniform(0.5, 1.0), rng.uniform(0.35, 0.5), 0.02
    n = int(rng.integers(3, 6))
    dh = rng.uniform(0.14, 0.22)
    foot = rng.uniform(0.03, 0.08)
    h = n * dh + 2 * t
    base = carcass(w, d, h, t, foot)
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = np.array([sx * (d / 2 - 0.04), sy * (w / 2 - 0.04)])
            base.append(pc.cylinder(0.02, [*c, 0.0], [*c, foot]))
    parts = [drawer(rng, f"drawer{i}", w - 2 * t, dh - 0.01, d * 0.85, 0.018, d / 2,
                    foot + t + i * dh + 0.005) for i in range(n)]
    return ArticulatedSpec("dresser", base, parts)


def refrigerator(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.55, 0.9), rng.uniform(0.55, 0.75), rng.uniform(1.4, 1.9), 0.04
    base = carcass(w, d, h, t)
    split = h * rng.uniform(0.55, 0.7)
    side = int(rng.choice([-1, 1]))
    hy = side * w / 2
    parts = [door(rng, "lower_door", w, split - 0.01, 0.05, hy, 0.0, d / 2, side),
             door(rng, "upper_door", w, h - split - 0.01, 0.05, hy, split, d / 2, side)]
    return ArticulatedSpec("refrigerator", base, parts)


def microwave(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.4, 0.6), rng.uniform(0.3, 0.45), rng.uniform(0.25, 0.35), 0.02
    dw = w * 0.72
    panel_y = -w / 2 + (w - dw) / 2  # the control panel beside the door
    base = carcass(w, d, h, t)
    for k, z in enumerate(np.linspace(0.3, 0.75, 2) * h):  # two round dials
        base.append(pc.cylinder(0.018 - 0.004 * k, [d / 2, panel_y, z], [d / 2 + 0.015,
                                                                         panel_y, z]))
    return ArticulatedSpec("microwave", base,
                           [door(rng, "door", dw, h - 0.02, 0.02, w / 2, 0.01, d / 2, +1)])


def oven(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.5, 0.8), rng.uniform(0.5, 0.65), rng.uniform(0.8, 0.95), 0.03
    base = carcass(w, d, h, t) + [pc.box([0.02, w / 2, 0.06], [d / 2 + 0.02, 0, h - 0.06])]
    for y in np.linspace(-0.3, 0.3, int(rng.integers(2, 5))) * w:  # knobs on the strip
        base.append(pc.cylinder(0.02, [d / 2 + 0.04, y, h - 0.06], [d / 2 + 0.065, y, h - 0.06]))
    parts = [flap(rng, "door", w - 0.02, h * 0.6, 0.04, d / 2, h * 0.15)]
    return ArticulatedSpec("oven", base, parts)


def dishwasher(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.45, 0.6), rng.uniform(0.55, 0.62), rng.uniform(0.8, 0.88), 0.03
    return ArticulatedSpec("dishwasher", carcass(w, d, h, t),
                           [flap(rng, "door", w - 0.01, h - 0.12, 0.05, d / 2, 0.1,
                                 max_deg=(70.0, 90.0))])


def washing_machine(rng) -> ArticulatedSpec:
    """A front loader: a box with a round porthole door (a disc in a ring rim)."""
    w, d, h, t = rng.uniform(0.55, 0.65), rng.uniform(0.5, 0.65), rng.uniform(0.8, 0.9), 0.03
    base = carcass(w, d, h, t, front=True) + [
        pc.box([0.02, w / 2, 0.08], [d / 2 + 0.02, 0, h - 0.08])]
    r = w * rng.uniform(0.28, 0.36)
    zc = h * rng.uniform(0.38, 0.46)
    hy = r + 0.02  # hinge at the door's +y edge
    c = np.array([0.03, -hy, 0.0])  # the door's centre in its frame
    rim = pc.ring(c, r - 0.012, 0.012, (0, 1, 0), (0, 0, 1), segments=16)
    glass = pc.cylinder(r - 0.015, c + [-0.015, 0, 0], c + [0.02, 0, 0])
    grip, point = handle(rng, c + [0.02, -(r - 0.04), 0], True, ("flat", "knob"))
    door_part = PartSpec("door", [*rim, glass, pc.box([0.01, 0.02, 0.03], [0.01, -0.02, 0]),
                                  *grip], "hinge", np.array([d / 2, hy, zc]),
                         np.array([0.0, 0.0, 1.0]), (0.0, np.deg2rad(rng.uniform(80, 120))),
                         point)
    return ArticulatedSpec("washing_machine", base, [door_part])


def safe(rng) -> ArticulatedSpec:
    """A safe: a thick box and a door carrying a spoked handle wheel (a part of the
    door, turning about its own axis)."""
    w, d, h, t = rng.uniform(0.35, 0.6), rng.uniform(0.35, 0.5), rng.uniform(0.35, 0.7), 0.04
    base = carcass(w, d, h, t)
    dt = 0.05
    parts = [door(rng, "door", w - 0.01, h - 2 * t, dt, w / 2, t, d / 2, +1,
                  max_deg=(60.0, 100.0))]
    R = rng.uniform(0.05, 0.08)  # the handle wheel: a ring on spokes round a hub
    spokes = [pc.capsule(0.007, [0.02, 0, 0], [0.02, R * np.cos(a), R * np.sin(a)])
              for a in np.linspace(0, 2 * np.pi, int(rng.integers(3, 6)), endpoint=False)]
    wheel = PartSpec("wheel", [pc.cylinder(0.02, [0, 0, 0], [0.03, 0, 0]), *spokes,
                               *pc.ring([0.02, 0, 0], R, 0.009, (0, 1, 0), (0, 0, 1))],
                     "hinge", np.array([0.0, -w * 0.45, (h - 2 * t) * 0.5]),
                     np.array([1.0, 0.0, 0.0]), (-2.5, 2.5), np.array([0.02, 0.0, R]),
                     parent="door")
    return ArticulatedSpec("safe", base, [*parts, wheel])


def suitcase(rng) -> ArticulatedSpec:
    """A rolling suitcase: a rounded shell on wheels with a telescoping handle."""
    w, d, h = rng.uniform(0.35, 0.5), rng.uniform(0.2, 0.3), rng.uniform(0.5, 0.75)
    wr = 0.03
    base = [pc.rounded_box([d / 2, w / 2, h / 2], [0, 0, 2 * wr + h / 2],
                           rng.uniform(0.03, 0.07))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = [sx * (d / 2 - wr), sy * (w / 2 - wr - 0.01)]
            base.append(pc.cylinder(wr, [c[0], c[1] - 0.012, wr], [c[0], c[1] + 0.012, wr]))
    gap = w * 0.3  # the two tubes of the handle, behind the shell
    x = -d / 2 - 0.009  # the tubes touch the shell's back
    tubes = [pc.cylinder(0.009, [x, k * gap, 2 * wr + 0.1], [x, k * gap, 2 * wr + h + 0.02])
             for k in (-1, 1)]
    bar = pc.capsule(0.014, [0, -gap - 0.01, 0.03], [0, gap + 0.01, 0.03])
    rods = [pc.cylinder(0.006, [0, k * gap, -h + 0.15], [0, k * gap, 0.02]) for k in (-1, 1)]
    top = 2 * wr + h + 0.03
    handle_part = PartSpec("handle", [bar, *rods], "slide", np.array([x, 0.0, top]),
                           np.array([0.0, 0.0, 1.0]), (0.0, h * rng.uniform(0.4, 0.7)),
                           np.array([0.0, 0.0, 0.03]), touches_parent=True)
    return ArticulatedSpec("suitcase", base + tubes, [handle_part])


def laptop(rng) -> ArticulatedSpec:
    w, d = rng.uniform(0.28, 0.4), rng.uniform(0.2, 0.28)
    t = rng.uniform(0.012, 0.02)
    base = [pc.rounded_box([d / 2, w / 2, t / 2], [0, 0, t / 2], t * 0.45)]
    screen = pc.rounded_box([d / 2, w / 2, 0.004], [d / 2, 0, 0.004], 0.0035)
    lid_part = PartSpec("lid", [screen], "hinge", np.array([-d / 2, 0.0, t]),
                        np.array([0.0, -1.0, 0.0]), (0.0, np.deg2rad(rng.uniform(70, 120))),
                        np.array([d, 0.0, 0.008]))
    return ArticulatedSpec("laptop", base, [lid_part])


def chest(rng) -> ArticulatedSpec:
    w, d, h, t = rng.uniform(0.3, 0.8), rng.uniform(0.25, 0.5), rng.uniform(0.2, 0.5), 0.02
    return ArticulatedSpec("chest", carcass(w, d, h, t, top=False, front=True),
                           [lid(rng, "lid", w, d, 0.025, h, -d / 2)])


def trash_can(rng) -> ArticulatedSpec:
    w = rng.uniform(0.22, 0.4)
    d, h, t = w * rng.uniform(0.8, 1.1), rng.uniform(0.35, 0.7), 0.015
    return ArticulatedSpec("trash_can", carcass(w, d, h, t, top=False, front=True),
                           [lid(rng, "lid", w + 0.01, d + 0.01, 0.02, h, -d / 2 - 0.005,
                                max_deg=(70.0, 110.0))])


def toilet(rng) -> ArticulatedSpec:
    """A toilet: a round bowl on a pedestal and a tank; a ring seat and a round lid
    hinged behind the bowl."""
    w = rng.uniform(0.34, 0.4)
    hb = rng.uniform(0.38, 0.42)
    r = w / 2  # the bowl's radius at the rim
    cx = rng.uniform(0.02, 0.06)
    base = [pc.frustum(r * 0.55, r, [cx, 0, 0], [cx, 0, hb]),  # bowl (solid)
            pc.rounded_box([0.09, w / 2, 0.19], [cx - r - 0.095, 0, hb + 0.2], 0.02)]  # tank
    back = cx - r + 0.05  # the seat's hinge; the lid's is behind it by the seat's thickness
    seat_max = np.deg2rad(rng.uniform(70, 82))  # the open lid leans beyond the open seat
    seat = PartSpec("seat", pc.ring([r - 0.04, 0.0, 0.018], r - 0.06, 0.015, segments=16)
                    + [pc.box([0.015, 0.04, 0.012], [0.015, 0, 0.018])], "hinge",
                    np.array([back, 0.0, hb]), np.array([0.0, -1.0, 0.0]),
                    (0.0, seat_max), np.array([2 * r - 0.1, 0, 0.03]))
    lid_part = PartSpec("lid", [pc.cylinder(r - 0.02, [r - 0.003, 0, 0.0], [r - 0.003, 0, 0.015]),
                                pc.box([0.012, 0.04, 0.0075], [0.012, 0, 0.0075])], "hinge",
                        np.array([back - 0.037, 0.0, hb + 0.037]), np.array([0.0, -1.0, 0.0]),
                        (0.0, seat_max + np.deg2rad(rng.uniform(3, 8))),
                        np.array([2 * r - 0.03, 0, 0.015]))
    return ArticulatedSpec("toilet", base, [seat, lid_part])


def table(rng) -> ArticulatedSpec:
    w, d, h = rng.uniform(0.8, 1.4), rng.uniform(0.5, 0.8), rng.uniform(0.7, 0.78)
    top_t, leg = 0.03, 0.03
    round_legs = rng.random() < 0.5
    base = [pc.rounded_box([d / 2, w / 2, top_t / 2], [0, 0, h - top_t / 2], 0.012)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = [sx * (d / 2 - leg), sy * (w / 2 - leg)]
            if round_legs:
                base.append(pc.cylinder(leg, [*c, 0.0], [*c, h - top_t]))
            else:
                base.append(pc.box([leg, leg, (h - top_t) / 2], [*c, (h - top_t) / 2]))
    n = int(rng.integers(1, 3))
    dw = (w - 0.2) / n
    parts = [drawer(rng, f"drawer{i}", dw - 0.02, 0.1, d * 0.7, 0.015, d / 2 - 0.02,
                    h - top_t - 0.11, -w / 2 + 0.1 + dw * (i + 0.5)) for i in range(n)]
    return ArticulatedSpec("table", base, parts)


def faucet(rng) -> ArticulatedSpec:
    """A mixer tap: a round column, a curved spout and a lever on a round cap."""
    hgt = rng.uniform(0.17, 0.3)
    reach = rng.uniform(0.1, 0.2)
    z = 0.6 * hgt  # the spout leaves the column's front there, below the lever
    base = [pc.cylinder(0.04, [0, 0, 0], [0, 0, 0.015]),
            pc.cylinder(0.018, [0, 0, 0.015], [0, 0, hgt])]
    if rng.random() < 0.5:  # a gooseneck: a bent tube up and over to the outlet
        R = reach / 2
        base += pc.arc([0.018 + R, 0, z], R, 0.012, 0.0, np.pi, (-1, 0, 0), (0, 0, 1),
                       segments=6)
        base.append(pc.cylinder(0.014, [0.018 + reach, 0, z - 0.03], [0.018 + reach, 0, z]))
    else:
        base.append(pc.capsule(0.013, [0, 0, z], [reach, 0, z - 0.02]))
    top = hgt
    L = rng.uniform(0.06, 0.12)
    lever = PartSpec("lever", [pc.cylinder(0.02, [0, 0, 0], [0, 0, 0.02]),
                               pc.capsule(0.007, [0, 0, 0.02], [-L, 0, 0.03])], "hinge",
                     np.array([0.0, 0.0, top + 0.002]), np.array([0.0, 0.0, 1.0]),
                     (np.deg2rad(-rng.uniform(40, 80)), np.deg2rad(rng.uniform(40, 80))),
                     np.array([-L, 0.0, 0.03]))
    return ArticulatedSpec("faucet", base, [lever])


def room_door(rng) -> ArticulatedSpec:
    w, h, t = rng.uniform(0.7, 0.95), rng.uniform(1.9, 2.1), 0.04
    f = 0.06
    base = [pc.box([0.06, f / 2, h / 2], [0, -w / 2 - f / 2, h / 2]),
            pc.box([0.06, f / 2, h / 2], [0, w / 2 + f / 2, h / 2]),
            pc.box([0.06, w / 2 + f, f / 2], [0, 0, h + f / 2])]
    side = int(rng.choice([-1, 1]))
    return ArticulatedSpec("room_door", base,
                           [door(rng, "door", w - 0.01, h - 0.01, t, side * w / 2, 0.005,
                                 -t / 2, side, max_deg=(60.0, 100.0))])


def sliding_window(rng) -> ArticulatedSpec:
    w, h = rng.uniform(0.8, 1.4), rng.uniform(0.6, 1.2)
    f, z0 = 0.05, rng.uniform(0.0, 0.1)
    base = [pc.box([0.04, w / 2 + f, f / 2], [0, 0, z0 + f / 2]),
            pc.box([0.04, w / 2 + f, f / 2], [0, 0, z0 + h + 1.5 * f]),
            pc.box([0.04, f / 2, h / 2 + f], [0, -w / 2 - f / 2, z0 + h / 2 + f]),
            pc.box([0.04, f / 2, h / 2 + f], [0, w / 2 + f / 2, z0 + h / 2 + f]),
            pc.box([0.01, w / 4, h / 2], [-0.02, w / 4, z0 + f + h / 2])]  # fixed pane
    grip, point = handle(rng, np.array([0.01, w / 4 - 0.05, h / 2]), True, ("bar", "flat"))
    pane = PartSpec("pane", [pc.box([0.01, w / 4, h / 2], [0, 0, h / 2]), *grip],
                    "slide", np.array([0.02, -w / 4, z0 + f]), np.array([0.0, 1.0, 0.0]),
                    (0.0, w / 2 * rng.uniform(0.5, 0.95)), point)
    return ArticulatedSpec("sliding_window", base, [pane])


FAMILIES: dict[str, Callable[[np.random.Generator], ArticulatedSpec]] = {
    "cabinet": cabinet, "dresser": dresser, "refrigerator": refrigerator,
    "microwave": microwave, "oven": oven, "dishwasher": dishwasher,
    "washing_machine": washing_machine, "safe": safe, "suitcase": suitcase, "laptop": laptop,
    "chest": chest, "trash_can": trash_can, "toilet": toilet, "table": table,
    "faucet": faucet, "room_door": room_door, "sliding_window": sliding_window,
    **rf.ROUND_FAMILIES,
}
