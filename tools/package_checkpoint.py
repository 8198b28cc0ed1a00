"""Package a trained PointZero checkpoint as the toolkit's shipped one, with its card.

    python -m tools.package_checkpoint RUN --heldout DIR --describe TEXT \\
        [--out reference_model/checkpoints/pointzero-reg] [--max-mb 5]

Copies what inference needs from the run's latest checkpoint (``config.json``,
``model.safetensors``, ``ema.safetensors``; not the optimizer's or the random
generators' states) into ``--out``, scores it on every episode of the held-out
dataset beside the analytic ``static`` entry (the benchmark harness, one sample:
the regression entry is deterministic), and writes its card: ``card.json`` (read
by :mod:`reference_model.entry`, shown in every results JSON's ``card``) and
``CARD.md`` (the same for a reader). The card names the training data (``--describe``
and the training folder's fingerprint and episode count), the budget (steps, batch,
samples seen, wall time of the run), the checkpoint's size, the held-out scores
with 95 % paired-bootstrap intervals per category and overall
(:mod:`benchmarks.intervals`), and the commit and date.

The folder is written under a temporary name and renamed into place; a package
over ``--max-mb`` is refused (exit 1) and nothing is replaced.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "reference_model" / "checkpoints" / "pointzero-reg"
#: the files of a checkpoint folder that inference reads
INFERENCE_FILES = ("config.json", "model.safetensors", "ema.safetensors")
METRICS = ("mde", "emd")
#: benchmark points per held-out scene (tools.leaderboard_run's)
NUM_POINTS = 512


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, text=True,
                              capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def scores(checkpoint: Path, heldout: Path, num_points: int = NUM_POINTS) -> dict[str, Any]:
    """Held-out scores of the checkpoint and of ``static`` on every episode of ``heldout``
    (``num_points`` benchmark points a scene, the board's 512):
    per metric and group (category, overall) the mean with its 95 % interval, and the
    checkpoint's difference to ``static`` with its interval (m)."""
    from benchmarks.harness import run_model
    from benchmarks.intervals import group_bootstrap, scene_table
    from benchmarks.protocol import get_model
    from pz_dataset.io.reader import open_dataset
    from reference_model.entry import PointZeroEntry

    ds = open_dataset(str(heldout))
    ours = PointZeroEntry(checkpoint, objective="reg", device="cpu")
    runs = {name: run_model(model, ds, split="all", samples=1, progress=False,
                            num_points=num_points)
            for name, model in (("pointzero-reg", ours), ("static", get_model("static")))}
    out: dict[str, Any] = {"scenes": len(runs["static"]["scenes"]), "num_points": num_points,
                           "metrics": {}}
    for metric in METRICS:
        tables = {name: scene_table(r["scenes"], "first", metric, where=name)
                  for name, r in runs.items()}
        boot = group_bootstrap(tables)
        out["metrics"][metric] = {
            group: {"pointzero-reg": [pb.mean["pointzero-reg"], *pb.ci95["pointzero-reg"]],
                    "static": [pb.mean["static"], *pb.ci95["static"]],
                    "difference": [pb.diff[("pointzero-reg", "static")],
                                   *pb.diff_ci95[("pointzero-reg", "static")]],
                    "scenes": len(pb.scenes)}
            for group, pb in boot.items()}
    return out


def card_markdown(card: dict[str, Any]) -> str:
    """``CARD.md``: the card for a reader."""
    b, d = card["budget"], card["training_data"]
    lines = [f"# {card['name']}: the toolkit's packaged checkpoint", "",
             f"PointZero {card['size']} ({card['parameters']:,} parameters, objective "
             f"`{card['objective']}`, {card['frame']} frame), step {card['step']}; "
             f"{card['size_mb']:.2f} MB of weights. Packaged {card['date']} at commit "
             f"{card['commit']} by `python -m tools.package_checkpoint`.", "",
             f"**Data.** {d['description']} ({d['episodes']} episodes, fingerprint "
             f"`{d['fingerprint']}`).", "",
             f"**Budget.** {b['steps']} steps of batch {b['batch_size']} = "
             f"{b['samples']:,} samples of {b['num_points']} points"
             + (f", {b['train_minutes']:.1f} min of training" if b["train_minutes"] else "")
             + f" on {b['device']}.", "",
             f"**Held-out scores** ({card['scores']['heldout']}; {card['scores']['scenes']} "
             f"scenes of {card['scores']['num_points']} points, one sample, 95 % "
             "paired-bootstrap intervals over scenes, cm):", "",
             "| metric | group | scenes | pointzero-reg | static | difference |",
             "| --- | --- | --- | --- | --- | --- |"]

    def cm(v: list[float]) -> str:
        return f"{100 * v[0]:.2f} [{100 * v[1]:.2f}, {100 * v[2]:.2f}]"

    for metric, groups in card["scores"]["metrics"].items():
        for group, g in groups.items():
            lines.append(f"| {metric.upper()} | {group} | {g['scenes']} | "
                         f"{cm(g['pointzero-reg'])} | {cm(g['static'])} | "
                         f"{cm(g['difference'])} |")
    lines += ["", card["caveat"], ""]
    return "\n".join(lines)


def package(run: Path, heldout: Path, describe: str, out: Path = OUT, *,
            max_mb: float = 5.0, caveat: str = "", device: str = "cpu",
            train_minutes: float | None = None, num_points: int = NUM_POINTS
            ) -> dict[str, Any]:
    """Copy, score and card the run's latest checkpoint into ``out`` (atomically).

    Raises:
        ValueError: not a regression checkpoint, or over ``max_mb``.
    """
    from pz_dataset import open_dataset
    from pz_dataset.io.metadata import fingerprint
    from pz_train.checkpoint import load_checkpoint, resolve_checkpoint

    src = resolve_checkpoint(run)
    ckpt = load_checkpoint(src)
    cfg = ckpt.info.get("config", {})
    files = [src / n for n in INFERENCE_FILES if (src / n).is_file()]
    size_mb = sum(f.stat().st_size for f in files) / 1e6
    if size_mb > max_mb:
        raise ValueError(f"{src}: {size_mb:.2f} MB of weights, over the {max_mb} MB limit")
    train_dir = Path(cfg.get("data", {}).get("path", ""))
    ds = open_dataset(str(train_dir), split=None)
    from reference_model.entry import PointZeroEntry

    entry = PointZeroEntry(src, objective="reg", device="cpu")
    card: dict[str, Any] = {
        "name": "pointzero-reg", "parameters": entry.card["parameters"],
        "size": entry.card["size"], "objective": "reg", "frame": entry.frame,
        "step": ckpt.step, "size_mb": size_mb, "date": datetime.date.today().isoformat(),
        "commit": _commit(),
        "training_data": {"description": describe, "episodes": len(ds.entries),
                          "fingerprint": fingerprint(ds.entries)},
        "budget": {"steps": cfg.get("steps"), "batch_size": cfg.get("batch_size"),
                   "samples": int(cfg.get("steps", 0)) * int(cfg.get("batch_size", 0)),
                   "num_points": cfg.get("data", {}).get("num_points"),
                   "device": device, "train_minutes": train_minutes},
        "scores": {"heldout": str(heldout.name), **scores(src, heldout, num_points)},
        "caveat": caveat,
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for f in files:
            shutil.copyfile(f, tmp / f.name)
        (tmp / "card.json").write_text(json.dumps(card, indent=1) + "\n")
        (tmp / "CARD.md").write_text(card_markdown(card))
        for f in tmp.iterdir():  # package data: readable by everyone (mkdtemp's is 0700)
            f.chmod(0o644)
        tmp.chmod(0o755)
        old = out.with_name(f".{out.name}.old")
        if out.exists():
            out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return card


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a run folder or checkpoint folder")
    p.add_argument("--heldout", type=Path, required=True, help="held-out dataset to score on")
    p.add_argument("--describe", required=True, help="how the training data were made")
    p.add_argument("--caveat", default="", help="a sentence on what the card's reader "
                   "should know (what the data lack, say)")
    p.add_argument("--device", default="cpu", help="what the run trained on (for the card)")
    p.add_argument("--train-minutes", type=float, help="the run's wall time (for the card)")
    p.add_argument("--out", type=Path, default=OUT)
    p.add_argument("--max-mb", type=float, default=5.0)
    p.add_argument("--num-points", type=int, default=NUM_POINTS,
                   help="benchmark points per held-out scene")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        card = package(args.run, args.heldout, args.describe, args.out, max_mb=args.max_mb,
                       caveat=args.caveat, device=args.device,
                       train_minutes=args.train_minutes, num_points=args.num_points)
    except (ValueError, FileNotFoundError) as exc:
        print(f"package_checkpoint: {exc}", file=sys.stderr)
        return 1
    print(card_markdown(card))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
