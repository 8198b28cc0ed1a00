"""docs/data.md: how the episodes are distributed, and the ``static`` entry beside the paper.

    python -m tools.docs.data_page DATA [DATA ...] [--out docs/data.md]
        [--img docs/img/data] [--split all] [--no-plots] [--json FILE]
    python -m tools.docs.data_page --from-json FILE [--out docs/data.md] ...
    make data-page        # generates the page's data first (the recipe below), then this

Reads one or more dataset folders (``pz generate`` output) and writes the page:

- per category and per subtype, over episodes: the per-point final displacement
  ``|tracks[T-1] - tracks[0]|`` (the episode's mean and median; pooled 50th, 90th and
  99th percentiles over every point), the fraction of moving points (final displacement
  above :data:`MOVING_M`), visibility (the fraction of (frame, point) pairs visible, and
  at the last frame), the conditioning tracks' final displacement, the object size (the
  largest side of the axis-aligned box of each instance's tracked points at frame 0: the
  *seen* extent, a lower bound of the object's) and the camera distance (from the camera
  centre at frame 0 to the centroid of the tracked points);
- the ``static`` analytic entry (every point stays where it is at frame 0) scored by the
  benchmark harness (``benchmarks.harness.run_model``: 1 sample, the scenes' benchmark
  points, final frame), per category, mean over scenes with a bootstrap 95 % interval
  (:func:`bootstrap_ci`, 10,000 resamples, seed 0), beside the paper's near-zero-motion
  row (GBND, Table 1 of the paper: "GBND often predicts zero motion") and the ratio of
  the two MDEs against the ±25 % band of issue 31;
- two plots (matplotlib, Agg): the distribution of per-point final displacement and of
  camera distance per category, as PNG under ``--img``.

``--json`` keeps the per-episode figures and the static scores so that ``--from-json``
can rewrite the page (say, after a wording change) without reading the data again.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.intervals import bootstrap_ci  # the toolkit's one bootstrap
from pz_dataset.files import write_text_atomic

log = logging.getLogger(__name__)

#: a point "moves" when its final displacement exceeds this [m]
MOVING_M = 0.01
#: the paper's GBND row (Table 1), per category: MDE, CD, EMD [cm] and MSE [1e-2 m^2]
PAPER_NEAR_STATIC = {
    "deformable": {"mde": 17.38, "mse": 6.15, "cd": 7.45, "emd": 16.47},
    "articulated": {"mde": 11.15, "mse": 6.46, "cd": 7.38, "emd": 11.11},
    "rigid": {"mde": 155.72, "mse": 759.93, "cd": 93.30, "emd": 154.44},
}
#: issue 31's band for the static entry's MDE against the paper's row
BAND = 0.25
CATEGORIES = ("deformable", "articulated", "rigid")
#: display scale per metric (results are in m and m^2): cm, and 1e-2 m^2 for MSE
SCALE = {"mde": 100.0, "cd": 100.0, "emd": 100.0, "mse": 100.0}
UNITS = {"mde": "cm", "cd": "cm", "emd": "cm", "mse": "1e-2 m^2"}
#: the results files' metric names
RESULT_KEY = {"mde": "mde", "cd": "chamfer", "emd": "emd", "mse": "mse"}


def episode_figures(ep) -> dict[str, Any]:
    """The per-episode figures of one :class:`pz_dataset.episode.Episode` (see the
    module docstring); the per-point final displacements travel as ``disp_m``."""
    tracks = np.asarray(ep.tracks, dtype=np.float64)
    visible = np.asarray(ep.visible, dtype=bool)
    cond = np.asarray(ep.cond_tracks, dtype=np.float64)
    inst = np.asarray(ep.point_instance)
    disp = np.linalg.norm(tracks[-1] - tracks[0], axis=-1)
    sizes = []
    for k in np.unique(inst):
        pts = tracks[0, inst == k]
        sizes.append(float((pts.max(axis=0) - pts.min(axis=0)).max()))
    cam = np.asarray(ep.cam_to_world, dtype=np.float64)[0, :3, 3]
    return {"episode_id": ep.meta["episode_id"], "category": ep.meta["category"],
            "subtype": ep.meta["subtype"], "num_points": int(tracks.shape[1]),
            "num_frames": int(tracks.shape[0]), "fps": float(ep.meta["fps"]),
            "disp_mean_m": float(disp.mean()), "disp_median_m": float(np.median(disp)),
            "moving_fraction": float((disp > MOVING_M).mean()),
            "visible_fraction": float(visible.mean()),
            "visible_last_fraction": float(visible[-1].mean()),
            "cond_disp_m": float(np.linalg.norm(cond[-1] - cond[0], axis=-1).mean()),
            "object_size_m": float(np.mean(sizes)),
            "camera_distance_m": float(np.linalg.norm(tracks[0].mean(axis=0) - cam)),
            "disp_m": disp.astype(np.float32).round(5).tolist()}


def read_folders(paths: list[Path], split: str) -> dict[str, Any]:
    """Per-episode figures of every episode of ``split`` in the folders, and the static
    entry's per-scene scores (``benchmarks.harness.run_model``)."""
    from benchmarks.harness import run_model
    from benchmarks.protocol import get_model
    from pz_dataset.io.reader import open_dataset

    episodes, scenes, sources = [], [], []
    for path in paths:
        ds = open_dataset(path)
        view = ds if split == "all" else ds.filter(split=split)
        log.info("%s: %d episodes", path, len(view))
        for ep in view:
            episodes.append(episode_figures(ep))
        res = run_model(get_model("static"), ds, split=split, samples=1, progress=False)
        scenes += [{"category": s["category"], "subtype": s["subtype"],
                    **{m: s["errors"][RESULT_KEY[m]][0] for m in SCALE}}
                   for s in res["scenes"]]
        sources.append({"path": str(path), "episodes": len(view)})
    return {"date": _dt.date.today().isoformat(), "split": split, "sources": sources,
            "episodes": episodes, "static_scenes": scenes}


# -- tables ------------------------------------------------------------------------------

def _fmt(x: float, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x * scale:.{digits}f}"


def _group(episodes: list[dict], key: str) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for e in episodes:
        out.setdefault(e[key], []).append(e)
    return out


def distribution_rows(episodes: list[dict], key: str) -> list[list[str]]:
    """One table row per value of ``key`` ("category" or "subtype"), ordered by category
    then name: episodes, points, the displacement figures [cm], moving and visible
    fractions [%], conditioning displacement [cm], object size and camera distance [m]."""
    order = {c: i for i, c in enumerate(CATEGORIES)}
    groups = _group(episodes, key)
    rows = []
    for name, eps in sorted(groups.items(),
                            key=lambda kv: (order.get(kv[1][0]["category"], 9), kv[0])):
        pooled = np.concatenate([np.asarray(e["disp_m"]) for e in eps])
        p50, p90, p99 = np.percentile(pooled, [50, 90, 99])

        def mean(f: str, eps: list[dict] = eps) -> float:
            return float(np.mean([e[f] for e in eps]))

        label = name if key == "category" else f"{eps[0]['category']} / {name}"
        rows.append([label, str(len(eps)), f"{int(np.mean([e['num_points'] for e in eps]))}",
                     _fmt(mean("disp_mean_m"), 100), _fmt(mean("disp_median_m"), 100),
                     f"{_fmt(p50, 100)} / {_fmt(p90, 100)} / {_fmt(p99, 100)}",
                     _fmt(mean("moving_fraction"), 100, 0),
                     f"{_fmt(mean('visible_fraction'), 100, 0)} / "
                     f"{_fmt(mean('visible_last_fraction'), 100, 0)}",
                     _fmt(mean("cond_disp_m"), 100), _fmt(mean("object_size_m"), 1, 2),
                     _fmt(mean("camera_distance_m"), 1, 2)])
    return rows


DIST_HEAD = ["", "episodes", "points (mean)", "final displacement, episode mean [cm]",
             "episode median [cm]", "pooled p50 / p90 / p99 [cm]",
             f"moving points (> {MOVING_M * 100:g} cm) [%]",
             "visible: all frames / last frame [%]", "conditioning displacement [cm]",
             "seen object size [m]", "camera distance [m]"]


def static_rows(scenes: list[dict]) -> list[list[str]]:
    """Per category: the static entry's mean and 95 % interval per metric, the paper's
    near-zero-motion row, and the MDE ratio with its verdict against the band."""
    rows = []
    for cat in CATEGORIES:
        sc = [s for s in scenes if s["category"] == cat]
        if not sc:
            continue
        cells = [cat, str(len(sc))]
        for m in ("mde", "mse", "cd", "emd"):
            v = np.array([s[m] for s in sc]) * SCALE[m]
            lo, hi = bootstrap_ci(v)
            cells.append(f"{v.mean():.1f} [{lo:.1f}, {hi:.1f}] ({PAPER_NEAR_STATIC[cat][m]:g})")
        ratio = np.mean([s["mde"] for s in sc]) * 100 / PAPER_NEAR_STATIC[cat]["mde"]
        cells += [f"{ratio:.2f}", "yes" if abs(ratio - 1) <= BAND else "no",
                  f"{spread(sc):.2f} ({paper_spread(cat):.2f})"]
        rows.append(cells)
    return rows


STATIC_HEAD = ["category", "scenes", "MDE [cm] (paper)", "MSE [1e-2 m^2] (paper)",
               "CD [cm] (paper)", "EMD [cm] (paper)", "MDE / paper's",
               f"within ±{BAND:.0%}", "MSE / MDE² (paper)"]


def spread(scenes: list[dict]) -> float:
    """MSE / MDE² of the category's means (both over scenes): 1 when every point of every
    scene moves the same distance, larger when a share of the points stays still (a
    share f of points moving d and the rest still gives 1 / f)."""
    return float(np.mean([s["mse"] for s in scenes]) / np.mean([s["mde"] for s in scenes]) ** 2)


def paper_spread(category: str) -> float:
    """:func:`spread` of the paper's near-zero-motion row (its MSE is in 1e-2 m^2)."""
    row = PAPER_NEAR_STATIC[category]
    return (row["mse"] / 100) / (row["mde"] / 100) ** 2


def gap_factors(mde: float, mse: float) -> tuple[float, float]:
    """A static prediction's MDE [m] and MSE [m^2] as a share ``f`` of points moving a
    distance ``d`` (the rest still): MSE = f d^2 and MDE = f d, so d = MSE / MDE and
    f = MDE^2 / MSE. Returns ``(f, d)``."""
    if mde <= 0 or mse <= 0:
        return 0.0, 0.0
    return mde**2 / mse, mse / mde


#: per category, the generator choice each factor of the gap points at (the page states
#: the factor that is further from the paper's; docs/generators.md has the measurements)
GAP_CHOICES = {
    "deformable": {
        "share": "how much of the garment an action moves: ours is a dynamic simulation of "
                 "one or two grasped points (fold, lift, drop, push), where the paper's "
                 "frames are static equilibria under its action constraints; the "
                 "static_equilibrium mode is not the default yet (docs/generators.md)",
        "distance": "how far the grippers travel (actions.py's lift heights and fold "
                    "spans) in the recording",
    },
    "articulated": {
        "share": "the moving part's share of the object's visible surface",
        "distance": "how far a moving part travels: our procedural families' sizes "
                    "(scale 0.85-1.15 of each family's dimensions) and joint motions of "
                    "30-100 % of the range, against PartNet-Mobility's real-size objects "
                    "set to a random configuration of the joint's range (the paper's "
                    "path; source=partnet, not the offline default)",
    },
    "rigid": {
        "share": "how many tracked points belong to objects at rest: ours tracks only the "
                 "objects, and with the paper's 'up to 3 objects' the still ones are the "
                 "kubric preset's 0-2 static objects (within +-3.5 m, in a view of about "
                 "+-3.7 m at the origin; none in a third of the scenes), where MOVi has "
                 "10-20 (docs/generators.md, rigid presets)",
        "distance": "the toss and the clip: MOVi's velocities and 12 fps over T = 10",
    },
}


def gap_rows(scenes: list[dict]) -> tuple[list[list[str]], list[str]]:
    """Per category: the share f of moving points and their distance d implied by the
    static entry's MSE and MDE (:func:`gap_factors`), ours and the paper's, their ratios,
    and a sentence naming the factor further from the paper's and the choice behind it."""
    rows, notes = [], []
    for cat in CATEGORIES:
        sc = [s for s in scenes if s["category"] == cat]
        if not sc:
            continue
        f, d = gap_factors(float(np.mean([s["mde"] for s in sc])),
                           float(np.mean([s["mse"] for s in sc])))
        row = PAPER_NEAR_STATIC[cat]
        pf, pd = gap_factors(row["mde"] / 100, row["mse"] / 100)
        rf, rd = f / pf, d / pd
        rows.append([cat, f"{f:.2f} ({pf:.2f})", f"{d * 100:.1f} ({pd * 100:.1f})",
                     f"{rf:.2f}", f"{rd:.2f}"])
        ratio = f * d / (pf * pd)
        if abs(ratio - 1) <= BAND:
            notes.append(f"- **{cat}**: within the band (MDE {ratio:.2f} of the paper's).")
            continue
        if abs(np.log(rf)) >= abs(np.log(rd)):
            key, what, larger, other = "share", "the share of points that move", rf, rd
        else:
            key, what, larger, other = "distance", "how far the moving points move", rd, rf
        notes.append(f"- **{cat}**: MDE {ratio:.2f} of the paper's; the larger factor is "
                     f"{what} ({larger:.2f} of the paper's, the other {other:.2f}): "
                     f"{GAP_CHOICES[cat][key]}.")
    return rows, notes


GAP_HEAD = ["category", "moving share f (paper)", "moving distance d [cm] (paper)",
            "f / paper's", "d / paper's"]


# -- plots -------------------------------------------------------------------------------

def write_plots(episodes: list[dict], img: Path) -> list[Path]:
    """Histograms per category of per-point final displacement (log scale) and camera
    distance; returns the PNG paths (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img.mkdir(parents=True, exist_ok=True)
    groups = _group(episodes, "category")
    cats = [c for c in CATEGORIES if c in groups]
    out = []
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    bins = np.logspace(-4, 1.5, 56)
    for c in cats:
        pooled = np.concatenate([np.asarray(e["disp_m"]) for e in groups[c]])
        ax.hist(np.clip(pooled, 1e-4, None), bins=bins, histtype="step", density=True,
                label=f"{c} ({len(groups[c])} episodes)")
    ax.set_xscale("log")
    ax.set_xlabel("per-point final displacement [m]")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    out.append(_save(fig, img / "displacement.png"))
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=100)
    for c in cats:
        ax.hist([e["camera_distance_m"] for e in groups[c]], bins=20, histtype="step",
                label=c)
    ax.set_xlabel("camera distance to the tracked points' centroid [m]")
    ax.set_ylabel("episodes")
    ax.legend(fontsize=8)
    out.append(_save(fig, img / "camera_distance.png"))
    return out


def _save(fig, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` (through a temporary name) and close it."""
    import matplotlib.pyplot as plt

    from pz_dataset.files import atomic_path

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


# -- the page ----------------------------------------------------------------------------

def page(data: dict[str, Any], plots: list[Path], out: Path) -> str:
    """The Markdown of docs/data.md."""
    from tools.perf.report import table

    eps = data["episodes"]
    frames = sorted({(e["num_frames"], e["fps"]) for e in eps})
    lines = [
        "# The data, measured",
        "",
        "<!-- written by `python -m tools.docs.data_page` (`make data-page`); do not edit -->",
        "",
        f"Measured {data['date']} on {len(eps)} episodes ({data['split']} split) of: "
        + "; ".join(f"`{s['path']}` ({s['episodes']})" for s in data["sources"])
        + ". Frames: " + ", ".join(f"T = {t} at {f:g} fps" for t, f in frames) + ".",
        "",
        "Per-point figures are over every tracked point of an episode (every foreground "
        "pixel of frame 0); a row averages its episodes, and the pooled percentiles take "
        "every point of every episode of the row. *Seen object size*: the largest side of "
        "the box around an instance's tracked points at frame 0 (only the visible surface, "
        "so a lower bound of the object's size). *Camera distance*: from the camera centre "
        "to the centroid of the tracked points at frame 0.",
        "",
        "## By category",
        "",
        table(DIST_HEAD, distribution_rows(eps, "category")),
        "",
        "## By subtype",
        "",
        table(DIST_HEAD, distribution_rows(eps, "subtype")),
        "",
    ]
    for p in plots:
        lines += [f"![{p.stem.replace('_', ' ')}]({Path(p).relative_to(out.parent)})", ""]
    lines += [
        "## The `static` entry beside the paper's near-zero-motion row",
        "",
        "The `static` entry predicts no motion. The paper's GBND row (its Table 1) is the "
        "nearest it reports (the paper notes that GBND often predicts zero motion), so the "
        "two should be close when our motion is distributed like the paper's. Ours: mean "
        "over scenes with a bootstrap 95 % interval (10,000 resamples, seed 0), scored as "
        "`pz bench run DATA --model static` scores it (final frame, the scenes' benchmark "
        "points); the paper's value in parentheses. Target (issue 31): our MDE within "
        f"±{BAND:.0%} of the paper's. *MSE / MDE²* compares the shape of the motion "
        "rather than its size: a static prediction's MSE is the mean squared displacement "
        "and its MDE the mean displacement, so the ratio is 1 when every point moves "
        "alike and about 1 / f when a share f of the points moves and the rest stays "
        "still; the paper's values follow from its table.",
        "",
        table(STATIC_HEAD, static_rows(data["static_scenes"])),
        "",
    ]
    rows, notes = gap_rows(data["static_scenes"])
    lines += [
        "## Where the gap is",
        "",
        "A static prediction's MDE and MSE read as a share f of points that move a "
        "distance d while the rest stays still (MSE = f d², MDE = f d, so d = MSE / MDE "
        "and f = MDE² / MSE) split each category's gap into how many points move and how "
        "far. The factor further from the paper's is the one to change; the choice "
        "behind it follows the table. With a handful of scenes per category the "
        "intervals above are wide: a small sample can move a row in or out of the band.",
        "",
        table(GAP_HEAD, rows),
        "",
        *notes,
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from tools.perf.report import table  # noqa: F401  (fail early when tools is absent)

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", nargs="*", type=Path, help="dataset folders")
    p.add_argument("--split", default="all", help="split to describe (default: all)")
    p.add_argument("--out", type=Path, default=Path("docs/data.md"))
    p.add_argument("--img", type=Path, default=Path("docs/img/data"))
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", type=Path, help="also write the figures here")
    p.add_argument("--from-json", type=Path, help="write the page from these figures")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.from_json:
        data = json.loads(args.from_json.read_text())
    elif args.data:
        data = read_folders(args.data, args.split)
    else:
        p.error("give dataset folders or --from-json")
    if not data["episodes"]:
        p.error(f"no episodes in the {data['split']} split of the folders")
    if args.json:
        write_text_atomic(args.json, json.dumps(data) + "\n")
    plots = [] if args.no_plots else write_plots(data["episodes"], args.img)
    text = page(data, plots, args.out)
    write_text_atomic(args.out, text + "\n")
    print(text)
    print("wrote", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
