"""Procedural articulated objects with round bodies: pots, kettles, bins, lamps.

Round walls are tubes (drawn as one annulus, collided as boxes around it),
bails and handles bent rods (drawn swept, collided as capsules), lids discs,
domes and frusta (convex), knobs spheres and cylinders. Frames as in
``spec.py``: x out of the object's front, z up, the bottom at z = 0.
"""

from __future__ import annotations

import numpy as np

from generators.articulated import pieces as pc
from generators.articulated.spec import ArticulatedSpec, PartSpec

__all__ = ["ROUND_FAMILIES"]


def _vessel(r: float, h: float, t: float) -> list[pc.Piece]:
    """An open round container: a wall of outer radius r and height h on a disc."""
    return [pc.cylinder(r, [0, 0, 0], [0, 0, t]), *pc.tube(r - t, r, t, h, segments=20)]


def _side_handles(rng, r: float, z: float) -> list[pc.Piece]:
    """Two arched handles on the sides (+y and -y) of a round wall, or two lugs."""
    out: list[pc.Piece] = []
    for k in (-1, 1):
        if rng.random() < 0.6:
            out += pc.arc([0, k * (r + 0.005), z], 0.04, 0.008, 0.0, np.pi, (0, 0, 1),
                          (0, k, 0), segments=5)
        else:
            out.append(pc.rounded_box([0.04, 0.02, 0.01], [0, k * (r + 0.015), z], 0.008))
    return out


def pot(rng: np.random.Generator) -> ArticulatedSpec:
    """A cooking pot with side handles; its round lid with a knob lifts straight up."""
    r, h, t = rng.uniform(0.1, 0.18), rng.uniform(0.1, 0.2), 0.008
    base = _vessel(r, h, t) + _side_handles(rng, r, h - 0.05)
    dome = rng.uniform(0.01, 0.04)
    lid_pieces = [pc.cylinder(r + 0.006, [0, 0, 0], [0, 0, 0.008]),
                  pc.frustum(r, r * 0.4, [0, 0, 0.008], [0, 0, 0.008 + dome]),
                  pc.cylinder(0.008, [0, 0, 0.008 + dome], [0, 0, 0.025 + dome]),
                  pc.sphere(0.018, [0, 0, 0.035 + dome])]
    lid_part = PartSpec("lid", lid_pieces, "slide", np.array([0.0, 0.0, h]),
                        np.array([0.0, 0.0, 1.0]), (0.0, rng.uniform(0.08, 0.2)),
                        np.array([0.0, 0.0, 0.05 + dome]))
    return ArticulatedSpec("pot", base, [lid_part])


def kettle(rng) -> ArticulatedSpec:
    """A kettle: a round body narrowing to the top, a spout, a handle arched over
    the back; a round lid hinged at the back of the opening."""
    r, h = rng.uniform(0.07, 0.11), rng.uniform(0.15, 0.25)
    ro = r * rng.uniform(0.5, 0.7)  # the opening
    base = [pc.frustum(r, ro, [0, 0, 0], [0, 0, h]),
            pc.frustum(0.018, 0.009, [r * 0.7, 0, h * 0.35], [r + 0.08, 0, h * 0.8])]
    xc = -(r + 0.75 * (ro - r)) + 0.005  # the handle's ends sink into the back wall
    base += pc.arc([xc, 0, 0.5 * h], 0.25 * h, 0.011, -np.pi / 2, np.pi / 2,
                   (-1, 0, 0), (0, 0, 1), segments=6)
    lid_part = PartSpec("lid", [pc.cylinder(ro - 0.003, [ro, 0, 0], [ro, 0, 0.012]),
                                pc.sphere(0.012, [ro, 0, 0.02])], "hinge",
                        np.array([-ro + 0.003, 0.0, h]), np.array([0.0, -1.0, 0.0]),
                        (0.0, np.deg2rad(rng.uniform(60, 100))), np.array([ro, 0.0, 0.03]))
    return ArticulatedSpec("kettle", base, [lid_part])


def bucket(rng) -> ArticulatedSpec:
    """A bucket whose bail (a bent rod) turns on two lugs at the rim."""
    r, h, t = rng.uniform(0.1, 0.16), rng.uniform(0.18, 0.3), 0.008
    base = _vessel(r, h, t)
    z = h - 0.02
    R = r + 0.02
    for k in (-1, 1):
        base.append(pc.cylinder(0.012, [0, k * (r - 0.002), z], [0, k * (R - 0.004), z]))
    bail = pc.arc([0, 0, 0], R, 0.007, 0.0, np.pi, (0, 1, 0), (0, 0, 1), segments=8)
    bail += [pc.sphere(0.013, [0, k * R, 0]) for k in (-1, 1)]
    lo, hi = np.deg2rad(rng.uniform(60, 90)), np.deg2rad(rng.uniform(60, 90))
    part = PartSpec("bail", bail, "hinge", np.array([0.0, 0.0, z]), np.array([0.0, 1.0, 0.0]),
                    (-lo, hi), np.array([0.0, 0.0, R]), touches_parent=True)
    return ArticulatedSpec("bucket", base, [part])


def jar(rng) -> ArticulatedSpec:
    """A jar or bottle with a screw cap that turns about its axis."""
    r, h = rng.uniform(0.04, 0.08), rng.uniform(0.1, 0.25)
    rn = r * rng.uniform(0.5, 0.9)  # the neck
    hn = rng.uniform(0.01, 0.03)
    base = [pc.cylinder(r, [0, 0, 0], [0, 0, h * 0.8]),
            pc.frustum(r, rn, [0, 0, h * 0.8], [0, 0, h]),
            pc.cylinder(rn * 0.92, [0, 0, h], [0, 0, h + hn])]
    ch = rng.uniform(0.015, 0.03)
    ribs = [pc.box([0.002, 0.002, ch / 2 * 0.9], [(rn + 0.004) * np.cos(a),
                                                  (rn + 0.004) * np.sin(a), ch / 2],
                   (np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)))
            for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)]
    cap = PartSpec("cap", [pc.cylinder(rn + 0.004, [0, 0, 0], [0, 0, ch]), *ribs], "hinge",
                   np.array([0.0, 0.0, h + hn]), np.array([0.0, 0.0, 1.0]),
                   (0.0, np.deg2rad(rng.uniform(120, 270))), np.array([rn, 0.0, ch / 2]))
    return ArticulatedSpec("jar", base, [cap])


def pedal_bin(rng) -> ArticulatedSpec:
    """A round pedal bin: its domed lid hinges at the back rim (the pedal in front of
    the foot is part of the body)."""
    r, h, t = rng.uniform(0.12, 0.18), rng.uniform(0.3, 0.5), 0.01
    base = _vessel(r, h, t) + [pc.box([0.02, 0.05, 0.015], [-r - 0.01, 0, h - 0.015]),
                               pc.rounded_box([0.04, 0.05, 0.008], [r + 0.04, 0, 0.03], 0.006)]
    dome = rng.uniform(0.01, 0.05)
    lid_part = PartSpec("lid", [pc.cylinder(r + 0.005, [r + 0.02, 0, 0], [r + 0.02, 0, 0.012]),
                                pc.frustum(r, r * 0.5, [r + 0.02, 0, 0.012],
                                           [r + 0.02, 0, 0.012 + dome])], "hinge",
                        np.array([-r - 0.02, 0.0, h]), np.array([0.0, -1.0, 0.0]),
                        (0.0, np.deg2rad(rng.uniform(70, 100))),
                        np.array([2 * r + 0.02, 0.0, 0.012]))
    return ArticulatedSpec("pedal_bin", base, [lid_part])


def desk_lamp(rng) -> ArticulatedSpec:
    """A desk lamp: a round foot, two arms (capsules) on elbow hinges and a conical
    shade on a head hinge; any of the three joints moves."""
    L1, L2 = rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.35)
    rb = rng.uniform(0.07, 0.1)
    base = [pc.cylinder(rb, [0, 0, 0], [0, 0, 0.02]),
            pc.cylinder(0.015, [0, 0, 0.02], [0, 0, 0.06])]
    y = np.array([0.0, 1.0, 0.0])
    arm1 = PartSpec("arm1", [pc.sphere(0.018, [0, 0, 0]), pc.capsule(0.01, [0, 0, 0.02],
                                                                     [0, 0, L1])], "hinge",
                    np.array([0.0, 0.0, 0.075]), y, (np.deg2rad(-20), np.deg2rad(30)),
                    np.array([0.0, 0.0, L1]), touches_parent=True)
    tilt = rng.uniform(0.2, 0.5)  # the forearm leans forward and down
    tip = L2 * np.array([np.cos(tilt), 0.0, np.sin(tilt)])
    arm2 = PartSpec("arm2", [pc.sphere(0.016, [0, 0, 0]), pc.capsule(0.009, [0, 0, 0], tip)],
                    "hinge", np.array([0.0, 0.0, L1]), y, (np.deg2rad(-30), np.deg2rad(30)),
                    tip, parent="arm1", touches_parent=True)
    rs = rng.uniform(0.05, 0.09)
    shade = PartSpec("shade", [pc.sphere(0.015, [0, 0, 0]),
                               pc.frustum(0.02, rs, [0.02, 0, -0.01], [0.05, 0, -0.1])],
                     "hinge", tip, y, (np.deg2rad(-35), np.deg2rad(35)),
                     np.array([0.04, 0.0, -0.08]), parent="arm2", touches_parent=True)
    return ArticulatedSpec("desk_lamp", base, [arm1, arm2, shade])


def globe(rng) -> ArticulatedSpec:
    """A desk globe: a sphere that spins about a tilted axis in a half-ring meridian
    on a round stand."""
    R = rng.uniform(0.1, 0.16)
    tilt = np.deg2rad(23.4)
    zc = R + rng.uniform(0.08, 0.15)
    base = [pc.cylinder(R * 0.6, [0, 0, 0], [0, 0, 0.02]),
            pc.cylinder(0.012, [0, 0, 0.02], [0, 0, zc - R - 0.02])]
    ax = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    perp = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    base += pc.arc([0, 0, zc], R + 0.02, 0.008, 0.0, np.pi, ax, -perp, segments=8)  # meridian
    base.append(pc.capsule(0.008, [0, 0, zc - R - 0.02], np.array([0, 0, zc]) - (R + 0.02) * ax))
    base += [pc.cylinder(0.006, [0, 0, zc] + k * (R - 0.01) * ax,
                         [0, 0, zc] + k * (R + 0.02) * ax) for k in (-1, 1)]
    quat = np.array([np.cos(tilt / 2), 0.0, np.sin(tilt / 2), 0.0])  # part z = the axis
    ball = PartSpec("globe", [pc.sphere(R, [0, 0, 0])], "hinge", np.array([0.0, 0.0, zc]),
                    np.array([0.0, 0.0, 1.0]), (-2.5, 2.5), np.array([R, 0.0, 0.0]),
                    quat=quat, touches_parent=True)
    return ArticulatedSpec("globe", base, [ball])


ROUND_FAMILIES = {"pot": pot, "kettle": kettle, "bucket": bucket, "jar": jar,
                  "pedal_bin": pedal_bin, "desk_lamp": desk_lamp, "globe": globe}
