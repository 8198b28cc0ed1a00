"""What the PartNet-Mobility collision check between parts costs, by the other part's size.

Usage: ``python -m tools.perf.partnet_overlap [--faces 1280,5120,20480,81920]
[--points 400] [--frames 10] [--repeats 3] [--no-write]``

For each face count, a closed sphere of that many triangles (trimesh's icosphere,
radius 0.5 m) stands for the part that does not move, and the moving part's
``--points`` surface points (an icosphere's, radius 0.2 m) pass through it over
``--frames`` frames, every point within the still part's bounding box (the worst
case: no point is skipped by the box test). The time is that of
:meth:`generators.articulated.overlap.PartOverlap.check` over all frames plus the
rest pose (best of ``--repeats``), its Warp meshes' builds included, as one
episode's check costs with one other part;
an object's cost is the sum over its other parts near the moving one. The section
goes into docs/performance.md (``partnet_overlap``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tools.perf.report import table, write_section

NAME = "partnet_overlap"
TITLE = "PartNet-Mobility collision check between parts"


def _sphere(faces: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    sub = int(round(np.log(faces / 20) / np.log(4)))
    m = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return np.asarray(m.vertices), np.asarray(m.faces)


def measure(faces: int, points: int, frames: int, repeats: int) -> dict:
    """Seconds of one episode's check against one still part of ``faces`` triangles."""
    from generators.articulated.overlap import PartOverlap, surface_points

    still = _sphere(faces, 0.5)
    mover = _sphere(320, 0.2)
    pts = surface_points(*mover, points)
    check = PartOverlap(1, ("base", "door"), pts, (still, None))
    poses = np.tile(np.eye(4), (frames, 2, 1, 1))
    poses[:, 1, 0, 3] = np.linspace(0.0, 0.25, frames)  # inside the sphere's box all along
    rest = poses[0]
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        check.check(poses, rest, 1000.0)  # (a limit no motion exceeds: every frame runs)
        best = min(best, time.perf_counter() - t)
    return {"faces": len(still[1]), "episode_s": best, "frame_ms": best / (frames + 1) * 1e3}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--faces", default="1280,5120,20480,81920")
    p.add_argument("--points", type=int, default=400)
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-write", action="store_true")
    args = p.parse_args()
    rows = []
    for f in (int(x) for x in args.faces.split(",")):
        r = measure(f, args.points, args.frames, args.repeats)
        rows.append([f"{r['faces']:,}", f"{r['frame_ms']:.1f}", f"{r['episode_s']:.2f}"])
        print(rows[-1], flush=True)
    body = (f"One episode's check with `partnet.overlap_points` = {args.points} and T = "
            f"{args.frames} (the frames and the rest pose), against one still part of the "
            "given size, every point inside that part's bounding box (no point skipped by "
            "the box test; points outside it cost nothing), the Warp meshes (BVH with "
            "winding-number data) built once per check included. An object's check sums "
            "this over its other parts near the moving one; Warp's CPU kernel runs on one "
            "core.\n\n"
            + table(["still part's triangles", "ms per frame", "s per episode"], rows))
    print(body)
    if not args.no_write:
        print("wrote", write_section(NAME, TITLE, body))


if __name__ == "__main__":
    main()
