"""The GPU kit's command: build it, check its travel size, print the device calls, collect.

    python -m tools.gpu.kit build            # wheels + short-run data (minutes)
    python -m tools.gpu.kit check            # refuses when a call would be > 64 MiB
    python -m tools.gpu.kit calls            # the device-tool call of each part (and of
                                             # each gen call folder, tools/gpu/gen.py)
    python -m tools.gpu.kit collect results-bench.tgz results-short.tgz \
        results-baselines.tgz

``preflight``, ``entrypoints`` and ``summary`` are run.sh's helpers on the GPU machine.
See docs/gpu.md.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from tools.gpu.layout import DEFAULT_ROOT, REPO, KitLayout

#: the parts run.sh runs, one device call each
PARTS = ("bench", "short", "baselines")
#: the gen part's call folders (tools/gpu/gen.py; one call each, back to back)
GEN_ROOT = DEFAULT_ROOT / "gen"
#: a device call's longest command [s]; run.sh keeps its budget (540 s) inside it
CALL_TIMEOUT_S = 600


def _carry_default() -> list[str]:
    return [KitLayout().carry.relative_to(REPO).as_posix()]


def device_call(part: str, *, lean: bool = False) -> dict:
    """The device tool's ``run`` arguments for one part."""
    env = "LEAN=1 " if lean else ""
    return {"command": f"{env}bash tools/gpu/run.sh {part}",
            "carry": _carry_default(), "timeout_s": CALL_TIMEOUT_S}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="download the wheels and build the data tarball")
    b.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="kit folder (ignored)")
    b.add_argument("--no-wheels", action="store_true", help="leave the wheels out")
    b.add_argument("--train", type=Path, help="pack this dataset as the training set "
                   "instead of generating the recipe (with --eval)")
    b.add_argument("--eval", type=Path, help="held-out dataset to pack (with --train)")
    b.add_argument("--note", help="how the packed data were made (short_run --describe)")
    c = sub.add_parser("check", help="size of a device call from this checkout")
    c.add_argument("--root", type=Path, default=REPO, help="the checkout that travels")
    c.add_argument("--carry", nargs="*", default=None,
                   help=f"carried paths, relative to --root (default {_carry_default()})")
    cl = sub.add_parser("calls", help="print the device tool's run arguments of each part")
    cl.add_argument("--lean", action="store_true", help="with LEAN=1 (smaller budget)")
    pf = sub.add_parser("preflight", help="(run.sh) describe the machine, check imports")
    pf.add_argument("--out", type=Path, required=True)
    pf.add_argument("--kit", type=Path, default=KitLayout().carry)
    pf.add_argument("--dry", action="store_true")
    pf.add_argument("--manifest", type=Path, help="a gen-manifest.json (the gen part's "
                    "distributions) instead of the kit's manifest.json")
    pf.add_argument("--modules", nargs="+", help="modules to import instead of the "
                    "bench/short/baselines ones")
    ep = sub.add_parser("entrypoints", help="(run.sh) write the project's entry-point "
                        "metadata into a folder for PYTHONPATH (the project is not installed)")
    ep.add_argument("--into", type=Path, required=True)
    s = sub.add_parser("summary", help="(run.sh) print a results folder's summary")
    s.add_argument("folder", type=Path)
    co = sub.add_parser("collect", help="unpack fetched results and write the docs sections")
    co.add_argument("tarballs", nargs="+", type=Path)
    co.add_argument("--into", type=Path, default=KitLayout().results,
                    help="where the results are unpacked (kept for inspection)")
    co.add_argument("--doc", type=Path, help="write the sections into this file instead "
                    "of docs/performance.md")
    co.add_argument("--allow-dry", action="store_true",
                    help="also collect a dry run's (CPU smoke test) results")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    if args.cmd == "build":
        from tools.gpu.build import build

        if (args.train is None) != (args.eval is None):
            p.error("--train and --eval go together")
        dirs = {"train": args.train, "eval": args.eval} if args.train else None
        manifest = build(KitLayout(args.root), wheels=not args.no_wheels, data_dirs=dirs,
                         note=args.note)
        d = manifest["data"]
        print(f"kit {KitLayout(args.root).carry}: {len(manifest['wheels'])} wheels, data "
              f"{d['bytes'] / 2**20:.1f} MiB ({d['episodes']} episodes, {d['files']} files, "
              f"generated and packed in {d.get('build_s', 0):.0f} s on {d.get('built')}); "
              f"this build took {sum(manifest['build_seconds'].values()):.0f} s")
        return 0
    if args.cmd == "check":
        from tools.gpu.travel import measure

        carry = _carry_default() if args.carry is None else args.carry
        rep = measure(args.root, carry)
        print(rep.text())
        return 0 if rep.ok else 1
    if args.cmd == "calls":
        for part in PARTS:
            print(f"{part}: {json.dumps(device_call(part, lean=args.lean))}")
        for folder in sorted(GEN_ROOT.glob("call*"), key=lambda p: int(p.name[4:] or 0)):
            call = {"command": "bash tools/gpu/run.sh gen",
                    "carry": [folder.relative_to(REPO).as_posix()], "timeout_s": CALL_TIMEOUT_S}
            print(f"gen {folder.name} (back to back): {json.dumps(call)}")
        return 0
    if args.cmd == "preflight":
        from tools.gpu.results import preflight

        path = args.manifest or args.kit / "manifest.json"
        try:
            manifest = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            print(f"preflight: no readable manifest {path} ({exc})", file=sys.stderr)
            manifest = {}
        wheels = [w["name"] for w in manifest.get("wheels", manifest.get("files", []))]
        return preflight(args.out, wheels=wheels, dry=args.dry,
                         modules=tuple(args.modules) if args.modules else None)
    if args.cmd == "entrypoints":
        from tools.gpu.results import write_entry_points

        print(f"entry points of the project in {write_entry_points(args.into)}")
        return 0
    if args.cmd == "summary":
        from tools.gpu.results import summary

        print(summary(args.folder))
        return 0
    from tools.gpu.results import CollectError, collect

    try:
        written = collect(args.tarballs, into=args.into, doc=args.doc,
                          allow_dry=args.allow_dry)
    except CollectError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"sections written: {', '.join(written) or 'none'}; results kept in {args.into}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
