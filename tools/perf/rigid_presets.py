"""How far rigid episodes move under each preset: per-point final displacement and the
``static`` entry's MDE, against the paper's 155.7 cm.

Usage: ``python -m tools.perf.rigid_presets [--episodes 16] [--seed 5000] [--size 224]
[--presets tabletop,kubric,kubric:fps=12] [--set key=value ...]
[--out-json FILE | --from-json FILE] [--no-write]``

For each preset, episodes of the rigid generator from seeds ``seed, seed + 1, ...`` until
``episodes`` are accepted (rejected seeds are counted by reason), with images of
``size`` x ``size``. Per episode: the mean and the median over its tracked points of
``|track[T-1] - track[0]|``, and the ``static`` analytic entry's MDE as ``pz bench``
scores it (the scene's benchmark points, :func:`benchmarks.splits.benchmark_points`, the
prediction of :func:`baselines.analytic.static`, the MDE at the final frame as
:func:`benchmarks.harness.score_scene` takes it), and that MDE averaged over frames 1..T-1.
Figures are means over episodes (scene-mean, as the benchmark's tables) with a bootstrap
95 % interval over episodes (10,000 resamples).
The section goes into docs/performance.md (``rigid_presets``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.intervals import bootstrap_ci  # the toolkit's one bootstrap
from tools.perf.report import table, write_section

NAME = "rigid_presets"
TITLE = "Rigid presets: how far the objects move"
#: the paper's near-zero-motion baseline on rigid scenes [cm] (issue 31)
PAPER_STATIC_MDE_CM = 155.7


def episode_figures(ep) -> dict:
    """Mean and median per-point final displacement [m] and the static entry's MDE [m]."""
    from baselines.analytic import static
    from benchmarks.metrics import curves
    from benchmarks.splits import DEFAULT_NUM_POINTS, benchmark_points

    tracks = np.asarray(ep.tracks, dtype=np.float64)
    disp = np.linalg.norm(tracks[-1] - tracks[0], axis=-1)
    idx = benchmark_points(ep.episode_id, tracks.shape[1], DEFAULT_NUM_POINTS)
    gt = tracks[:, idx]
    pred = static(gt[0], np.asarray(ep.cond_tracks, dtype=np.float64))
    # the MDE curve: the metric at every frame; the harness scores its last frame
    # (benchmarks.harness.score_scene: mde(pred[-1], gt[-1])), the second figure
    # averages the frames after the first
    mde_curve = np.asarray(curves("mde", pred, gt))
    mde, mde_frames = float(mde_curve[-1]), float(mde_curve[1:].mean())
    return {"mean_m": float(disp.mean()), "median_m": float(np.median(disp)),
            "static_mde_m": float(mde), "static_mde_frames_m": mde_frames,
            "num_objects": len(ep.meta["physics"]["objects"])}


def measure_preset(spec: str, args: argparse.Namespace) -> dict:
    """The figures of one ``spec``: a preset name, optionally ``:key=value`` overrides of
    its own after it (``kubric:fps=12``)."""
    from generators.registry import Rejected
    from generators.rigid import GENERATOR, RigidConfig
    from pz_dataset.config import load_config

    preset, *own = spec.split(":")
    sets = [f"preset={preset}", f"observer.camera.height={args.size}",
            f"observer.camera.width={args.size}", *(args.set or []), *own]
    config = load_config(RigidConfig, overrides=sets)
    rows, rejected, seed = [], {}, args.seed
    t0 = time.perf_counter()
    while len(rows) < args.episodes and seed < args.seed + args.max_tries:
        try:
            ep = GENERATOR.generate(config, seed=seed, episode_id=f"rigid-{preset}-{seed}")
            rows.append({"seed": seed, **episode_figures(ep)})
        except Rejected as exc:
            rejected[exc.reason] = rejected.get(exc.reason, 0) + 1
        seed += 1
    return {"preset": spec, "sets": sets, "episodes": rows, "rejected": rejected,
            "tried": seed - args.seed, "num_frames": config.num_frames, "fps": config.fps,
            "seconds": time.perf_counter() - t0}


def summary(fig: dict) -> dict:
    out = {}
    for key in ("mean_m", "median_m", "static_mde_m", "static_mde_frames_m"):
        v = np.array([r[key] for r in fig["episodes"]])
        lo, hi = bootstrap_ci(v)
        out[key] = (float(v.mean()), lo, hi, float(np.median(v)))
    return out


def render(figs: list[dict], args_line: str) -> str:
    rows = []
    for fig in figs:
        s = summary(fig)

        def cm(key, s=s):
            m, lo, hi, _med = s[key]
            return f"{100 * m:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"

        rej = ", ".join(f"{k} {v}" for k, v in sorted(fig["rejected"].items())) or "none"
        mde = s["static_mde_m"][0] * 100
        name = fig["preset"].replace(":", ", ")
        rows.append([f"`{name}`", f"{len(fig['episodes'])} of {fig['tried']}", rej,
                     f"{fig['num_frames']} at {fig['fps']:g} fps", cm("mean_m"),
                     cm("median_m"), cm("static_mde_m"), cm("static_mde_frames_m"),
                     f"{mde / PAPER_STATIC_MDE_CM:.2f}"])
    header = ["preset", "episodes accepted of tried", "rejected", "frames",
              "mean final displacement [cm]", "median final displacement [cm]",
              "`static` MDE [cm]", "`static` MDE over frames 1..T-1 [cm]",
              "MDE / paper's 155.7 cm"]
    return (f"Rigid episodes per preset ({args_line}); every row tries the same "
            "seeds, in order. Per episode the mean and the median over its tracked points "
            "of the displacement from the first to the last frame, and the `static` "
            "entry's MDE as `pz bench` scores it (final frame, the scene's benchmark "
            "points), and that MDE averaged over the frames after the first (the "
            "benchmark's MDE curve); the table gives their means over episodes with a "
            "bootstrap 95 % interval (10,000 resamples of the episodes). The paper's "
            f"near-zero-motion baseline scores {PAPER_STATIC_MDE_CM} cm on its rigid scenes.\n\n"
            + table(header, rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=16, help="accepted episodes per preset")
    ap.add_argument("--seed", type=int, default=5000, help="first seed")
    ap.add_argument("--max-tries", type=int, default=200, help="most seeds tried per preset")
    ap.add_argument("--size", type=int, default=224, help="image height and width [px]")
    ap.add_argument("--presets", default="tabletop,kubric",
                    help="comma-separated presets, each optionally with :key=value "
                         "overrides of its own (kubric:fps=12)")
    ap.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="rigid config override for every preset (repeatable)")
    ap.add_argument("--out-json", type=Path, help="also write the figures here")
    ap.add_argument("--from-json", type=Path, help="write the section from these figures")
    ap.add_argument("--no-write", action="store_true", help="leave docs/performance.md alone")
    args = ap.parse_args()
    if args.from_json:
        data = json.loads(args.from_json.read_text())
    else:
        data = {"args": {"episodes": args.episodes, "seed": args.seed, "size": args.size,
                         "set": args.set or []},
                "figures": [measure_preset(p, args) for p in args.presets.split(",")]}
    if args.out_json:
        args.out_json.write_text(json.dumps(data, indent=1))
    a = data["args"]
    line = (f"{a['episodes']} accepted episodes each from seed {a['seed']} on, "
            f"{a['size']}x{a['size']} images"
            + (f", with {', '.join(a['set'])}" if a["set"] else ""))
    body = render(data["figures"], line)
    print(body)
    if not args.no_write:
        print("wrote", write_section(NAME, TITLE, body))


if __name__ == "__main__":
    main()
