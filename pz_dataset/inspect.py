"""Summaries of a dataset: the ``pz info`` table and the ``pz stats`` plots."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from pz_dataset.files import atomic_path
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.metadata import fingerprint
from pz_dataset.io.view import DatasetView
from pz_dataset.summary import split_counts


def info_table(ds: DatasetView) -> str:
    """Episodes, frames, points and stored bytes per category and subtype."""
    groups: dict[tuple[str, str], list[ManifestEntry]] = defaultdict(list)
    for e in ds.entries:
        groups[(e.category, e.subtype)].append(e)
    header = ("category", "subtype", "episodes", "frames", "points", "mean N", "bytes",
              "bytes/ep")
    rows = []

    def row(cat: str, sub: str, es: list[ManifestEntry]) -> tuple[str, ...]:
        n = len(es)
        pts = sum(e.N for e in es)
        nbytes = sum(e.nbytes for e in es)
        return (cat, sub, str(n), str(sum(e.T for e in es)), str(pts),
                f"{pts / n:.0f}" if n else "-", _human(nbytes), _human(nbytes / n) if n else "-")

    for (cat, sub), es in sorted(groups.items()):
        rows.append(row(cat, sub, es))
    rows.append(row("all", "", list(ds.entries)))
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    fmt = lambda r: "  ".join(c.ljust(w) if i < 2 else c.rjust(w)  # noqa: E731
                              for i, (c, w) in enumerate(zip(r, widths, strict=True)))
    splits = ", ".join(f"{s} {n}" for s, n in split_counts(ds.entries).items()) or "none"
    lines = [f"{ds.url}  (format {ds.info.format_version}, {len(ds)} episodes)",
             f"fingerprint: {fingerprint(ds.entries)}",
             f"splits: {splits}", fmt(header), fmt(tuple("-" * w for w in widths))]
    lines += [fmt(r) for r in rows[:-1]] + [fmt(tuple("-" * w for w in widths)), fmt(rows[-1])]
    return "\n".join(lines)


def info_summary(ds: DatasetView) -> dict:
    """What :func:`info_table` shows, as one JSON-ready dict: ``url``,
    ``format_version``, ``episodes``, ``fingerprint`` (of the listed episodes:
    :func:`~pz_dataset.io.metadata.fingerprint`), ``splits`` (episodes per split), ``groups`` (one
    per category and subtype: ``category``, ``subtype``, ``episodes``, ``frames``,
    ``points``, ``bytes``) and ``total`` (the same counts over every episode)."""
    groups: dict[tuple[str, str], list[ManifestEntry]] = defaultdict(list)
    for e in ds.entries:
        groups[(e.category, e.subtype)].append(e)

    def counts(es: list[ManifestEntry]) -> dict:
        return {"episodes": len(es), "frames": sum(e.T for e in es),
                "points": sum(e.N for e in es), "bytes": sum(e.nbytes for e in es)}

    return {"url": ds.url, "format_version": ds.info.format_version, "episodes": len(ds),
            "fingerprint": fingerprint(ds.entries), "splits": split_counts(ds.entries),
            "groups": [{"category": c, "subtype": s, **counts(es)}
                       for (c, s), es in sorted(groups.items())],
            "total": counts(list(ds.entries))}


def _human(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} TB"


def stats_figures(ds: DatasetView, *, max_episodes: int = 2000,
                  progress: bool = False) -> dict[str, Any]:
    """The ``pz stats`` plots as matplotlib figures: ``motion``, ``points`` and
    ``visibility`` (name -> Figure; close them, or let :func:`write_stats_plots`).

    Motion is each episode's mean final displacement of its tracked points [m];
    points is each episode's N; visibility is the fraction of tracked points visible
    at each frame. Count axes (episodes, points, frames) carry integer ticks only.

    Args:
        ds: the dataset.
        max_episodes: episodes read at most, evenly spaced over the dataset.
        progress: show a tqdm bar over the episodes read (on stderr).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from pz_dataset.progress import progress_bar

    if max_episodes < 1:
        raise ValueError(f"max_episodes must be >= 1, got {max_episodes}")
    n = len(ds)
    picks = np.unique(np.linspace(0, n - 1, min(n, max_episodes)).astype(int)) if n else []
    motion: dict[str, list[float]] = defaultdict(list)
    points: dict[str, list[int]] = defaultdict(list)
    vis: dict[str, list[np.ndarray]] = defaultdict(list)
    for i in progress_bar(picks, desc="stats", unit="ep", enabled=progress):
        entry = ds.entries[int(i)]
        ep = ds[int(i)]
        cat = entry.category
        tracks = ep.tracks
        motion[cat].append(float(np.linalg.norm(tracks[-1] - tracks[0], axis=-1).mean()))
        points[cat].append(entry.N)
        vis[cat].append(ep.visible.mean(axis=1))
    figures = {}

    for name, by_cat, scale, xlabel, title in [
        ("motion", motion, 100.0, "mean final displacement per episode [cm]",
         "Motion magnitude per category"),
        ("points", points, 1.0, "tracked points N per episode", "Points per episode"),
    ]:
        fig, ax = plt.subplots(figsize=(6, 4))
        for cat, vals in sorted(by_cat.items()):
            ax.hist(np.asarray(vals) * scale, bins=30, alpha=0.6, label=f"{cat} ({len(vals)})")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("episodes")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts of episodes
        if name == "points":
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # counts of points
        ax.set_title(title)
        if by_cat:
            ax.legend()
        figures[name] = fig

    fig, ax = plt.subplots(figsize=(6, 4))
    for cat, curves in sorted(vis.items()):
        T = min(len(c) for c in curves)
        stack = np.stack([c[:T] for c in curves])
        mean = stack.mean(axis=0)
        ax.plot(np.arange(T), mean, label=f"{cat} ({len(curves)})")
        ax.fill_between(np.arange(T), np.percentile(stack, 10, axis=0),
                        np.percentile(stack, 90, axis=0), alpha=0.2)
    ax.set_xlabel("frame")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # frame indices
    ax.set_ylabel("fraction of tracked points visible")
    ax.set_ylim(0, 1.02)
    ax.set_title("Visibility over time (mean, 10-90th percentile)")
    if vis:
        ax.legend()
    figures["visibility"] = fig
    return figures


def write_stats_plots(ds: DatasetView, out: str | os.PathLike[str], *,
                      max_episodes: int = 2000, progress: bool = False) -> list[Path]:
    """Write motion.png, points.png and visibility.png (:func:`stats_figures`) into
    ``out``, each atomically; returns the paths."""
    out = Path(out)
    figures = stats_figures(ds, max_episodes=max_episodes, progress=progress)
    out.mkdir(parents=True, exist_ok=True)  # (after the figures: a refused run makes no folder)
    return [_save(fig, out / f"{name}.png") for name, fig in figures.items()]


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
    return path
