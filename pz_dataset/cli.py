"""The ``pz`` command.

``pz_dataset`` owns ``info``, ``validate``, ``stats`` and ``repair``. Other
packages add subcommands through the ``pz.commands`` entry-point group (each
entry is a ``register(subparsers)`` function), so this module imports none of
them.
"""

from __future__ import annotations

import argparse
import logging
import sys
from importlib.metadata import entry_points

log = logging.getLogger("pz")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pz", description="PointZero toolkit: generate, validate, inspect and "
        "benchmark 3D point-track datasets")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("info", help="episodes, frames, points and bytes per category")
    p.add_argument("path", help="dataset folder or fsspec URL")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("validate", help="check schema, values, geometry and checksums")
    p.add_argument("path", help="dataset folder or fsspec URL")
    p.add_argument("--no-arrays", action="store_true",
                   help="check info, manifest and shards only, not episode arrays")
    p.add_argument("--max-rows", type=int, default=200, help="findings to print at most")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("stats", help="PNG plots of motion, points and visibility")
    p.add_argument("path", help="dataset folder or fsspec URL")
    p.add_argument("--out", required=True, help="folder for the PNG files")
    p.add_argument("--max-episodes", type=int, default=2000,
                   help="episodes to read at most (evenly spaced)")
    p.set_defaults(func=_cmd_stats)

    p = sub.add_parser("repair", help="adopt complete unlisted shards, drop unfinished "
                       "ones, refresh manifest and info")
    p.add_argument("path", help="dataset folder or fsspec URL")
    p.set_defaults(func=_cmd_repair)

    for ep in entry_points(group="pz.commands"):
        try:
            ep.load()(sub)
        except Exception as exc:  # a broken plugin must not break the other commands
            log.warning("pz: cannot load subcommand %r from %s: %s", ep.name, ep.value, exc)
    return parser


def main(argv: list[str] | None = None) -> int:
    args_list = sys.argv[1:] if argv is None else argv
    verbosity = sum(a.count("v") for a in args_list if a.startswith("-v") and set(a[1:]) == {"v"})
    verbosity += args_list.count("--verbose")
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(verbosity, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    parser = build_parser()
    args = parser.parse_args(args_list)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130
    except ImportError as exc:
        log.error("%s; install the extra that provides it, e.g. pip install "
                  "'pointzero-toolkit[viz]' for pz stats or '[gen]' for generators", exc)
        return 1
    except (OSError, RuntimeError, ValueError, KeyError) as exc:
        log.error("%s", exc)
        return 1


def _cmd_info(args: argparse.Namespace) -> int:
    from pz_dataset.inspect import info_table
    from pz_dataset.io.reader import open_dataset

    print(info_table(open_dataset(args.path)))
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pz_dataset.validate import validate_dataset

    report = validate_dataset(args.path, check_arrays=not args.no_arrays,
                              progress=lambda it: tqdm(it, desc="validate", unit="ep"))
    print(report.format(max_rows=args.max_rows))
    return 0 if report.ok else 1


def _cmd_stats(args: argparse.Namespace) -> int:
    from pz_dataset.inspect import write_stats_plots
    from pz_dataset.io.reader import open_dataset

    paths = write_stats_plots(open_dataset(args.path), args.out,
                              max_episodes=args.max_episodes)
    for p in paths:
        print(p)
    return 0


def _cmd_repair(args: argparse.Namespace) -> int:
    from pz_dataset.io.writer import DatasetWriter

    with DatasetWriter(args.path) as w:
        print(f"{args.path}: {w.num_committed} episodes committed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
