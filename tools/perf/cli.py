"""Start-up time of the ``pz`` command: ``pz --help``, ``pz --version``, ``pz info``.

Usage: ``python -m tools.perf.cli [--data DIR] [--runs 7] [--no-write]
[--baseline-python PYTHON [--baseline-label TEXT]]``

Each command runs as a user runs it, in a fresh process, ``--runs`` times; the
table gives the median and the fastest wall time. *Warm* runs use the bytecode
cache Python keeps beside the sources; *cold* runs get an empty bytecode cache
each (``PYTHONPYCACHEPREFIX`` set to a new folder), so every module imported is
compiled from source, as on the first run after an install or upgrade (the
operating system's file cache is left alone: this machine is shared). Each row
also names the heavy libraries the command imported. Without ``--data`` it
generates a test-scene dataset of 8 episodes in a temporary folder. Writes the
``cli`` section of docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tools.perf.report import table, write_section

#: libraries whose import a fast command should not pay for
HEAVY = ("torch", "warp", "newton", "mujoco", "scipy", "matplotlib", "zarr", "numpy")

#: (label, arguments of pz; DATA stands for the dataset)
COMMANDS = (
    ("pz --help", ["--help"]),
    ("pz --version", ["--version"]),
    ("pz info DATA", ["info", "DATA"]),
    ("pz info DATA --json", ["info", "DATA", "--json"]),
    ("pz bench --help", ["bench", "--help"]),
    ("pz generate --help", ["generate", "--help"]),
)

_PROBE = """
import contextlib, io, json, sys
from pz_dataset.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
print(json.dumps(sorted(m for m in {heavy!r} if m in sys.modules)), file=sys.stderr)
"""


def _run(argv: list[str], env: dict[str, str], python: str | None = None) -> float:
    t = time.perf_counter()
    # pz_dataset.cli, not pz_dataset: a baseline checkout may predate python -m pz_dataset
    # from a neutral folder: python -m puts the working folder first on sys.path, and a
    # checkout there would shadow the environment's own installed packages
    proc = subprocess.run([python or sys.executable, "-m", "pz_dataset.cli", *argv], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"pz {' '.join(argv)} failed: {proc.stderr.strip()[-500:]}")
    return wall


def heavy_imports(argv: list[str]) -> list[str]:
    """The :data:`HEAVY` libraries ``pz argv`` imports."""
    proc = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY), *argv],
                          capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
    return json.loads(proc.stderr.strip().splitlines()[-1])


def measure(argv: list[str], runs: int, *, cold: bool, python: str | None = None
            ) -> list[float]:
    """Wall times [s] of ``runs`` runs of ``pz argv`` (with ``python``: another
    environment's interpreter, the baseline)."""
    times = []
    for _ in range(runs):
        env = dict(os.environ)
        with tempfile.TemporaryDirectory(prefix="pz-pycache-") as cache:
            if cold:
                env["PYTHONPYCACHEPREFIX"] = cache
            times.append(_run(argv, env, python))
    return times


def _dataset(folder: Path) -> str:
    out = folder / "data"
    subprocess.run([sys.executable, "-m", "pz_dataset", "generate", "test-scene", "--out",
                    str(out), "--num-episodes", "8", "--seed", "0", "--workers", "1",
                    "--no-progress"], check=True, stdout=subprocess.DEVNULL)
    return str(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", help="dataset for pz info (default: 8 generated test scenes)")
    ap.add_argument("--runs", type=int, default=7, help="runs per command and mode")
    ap.add_argument("--no-write", action="store_true", help="print, do not write the doc")
    ap.add_argument("--baseline-python", metavar="PYTHON",
                    help="also time the warm runs with this interpreter (another checkout's "
                    "environment, e.g. the commit before a change) for a 'before' column")
    ap.add_argument("--baseline-label", metavar="TEXT",
                    help="what the baseline is, for the doc (default: its interpreter's path)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pz-perf-cli-") as tmp:
        data = args.data or _dataset(Path(tmp))
        interp = []
        for _ in range(args.runs):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "pass"], check=True)
            interp.append(time.perf_counter() - t)
        rows = []
        figures = {}
        for label, cmd in COMMANDS:
            cmd = [data if a == "DATA" else a for a in cmd]
            warm = measure(cmd, args.runs, cold=False)
            cold = measure(cmd, args.runs, cold=True)
            figures[label] = {"warm_median_s": statistics.median(warm),
                              "cold_median_s": statistics.median(cold)}
            row = [f"`{label}`", f"{statistics.median(warm):.2f}", f"{min(warm):.2f}",
                   f"{statistics.median(cold):.2f}", f"{min(cold):.2f}",
                   ", ".join(heavy_imports(cmd)) or "none"]
            if args.baseline_python:
                try:
                    before = statistics.median(measure(cmd, args.runs, cold=False,
                                                       python=args.baseline_python))
                    row.append(f"{before:.2f}")
                    figures[label]["baseline_warm_median_s"] = before
                except RuntimeError:  # the baseline lacks the command (pz --version)
                    row.append("fails")
            rows.append(row)
            print(label, figures[label], file=sys.stderr)
    body = (
        f"Wall time of a fresh process [s], {args.runs} runs each; warm: bytecode cached, "
        "cold: empty bytecode cache (every imported module compiled). The interpreter "
        f"alone (`python -c pass`) takes {statistics.median(interp):.2f} s (median). "
        "Plugin subcommands (`generate`, `bench`, `train`, `sheet`) are loaded only when "
        "named, so `pz --help` imports none of them; `pz info` reads the info file and "
        "the manifest without opening a shard (no zarr)."
        + (f" The last column times the warm runs of the baseline, "
           f"{args.baseline_label or args.baseline_python}, the same way ('fails': it has "
           "no such command).\n\n" if args.baseline_python else "\n\n")
        + table(["command", "warm median", "warm min", "cold median", "cold min",
                 "heavy imports", *(["baseline warm median"] if args.baseline_python
                                    else [])], rows))
    if args.no_write:
        print(body)
    else:
        print("wrote", write_section("cli", "Command start-up", body), file=sys.stderr)
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
