"""The ``pz`` command.

``pz_dataset`` owns ``info``, ``validate``, ``stats``, ``repair``, ``convert``,
``export``, ``show`` and ``import``. Other packages add subcommands through the
``pz.commands`` entry-point group: each entry is a ``register(subparsers)``
function named like the subcommand it adds, whose docstring's first line is that
subcommand's one-line help. This module imports none of them, and ``pz`` loads a
plugin only when its subcommand is asked for (``pz --help`` lists the others
from their entry points' docstrings, read without importing their packages'
heavy modules), so that ``pz --help`` and ``pz info`` start fast.

Every command takes the dataset as its first positional argument, ``DATA``;
results go to stdout, everything else (logs, progress) to stderr.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import EntryPoint, entry_points

from pz_dataset.cli_common import (
    COUNT,
    NON_NEGATIVE_INT,
    OutPathError,
    PzParser,
    add_dataset_argument,
    add_episode_options,
    add_out_option,
    check_out,
    configure_logging,
    episode_keys,
    help_line,
    positive_number,
    print_result,
    progress_allowed,
    results_to_stdout_only,
)
from pz_dataset.errors import EXIT_OK, UsageError, exit_code

log = logging.getLogger("pz")

#: the subcommands this module defines
BUILTIN_COMMANDS = ("info", "validate", "stats", "repair", "convert", "export", "show",
                    "import")


def _add_builtin_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="episodes, frames, points and bytes per split, category "
                       "and subtype")
    add_dataset_argument(p)
    p.add_argument("--json", action="store_true", help="print one JSON object instead of "
                   "the tables")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("validate", help="check schema, values, geometry and checksums")
    add_dataset_argument(p)
    p.add_argument("--no-arrays", action="store_true",
                   help="check info, manifest and shards only, not episode arrays")
    p.add_argument("--max-rows", type=NON_NEGATIVE_INT, default=200,
                   help="findings to print at most")
    p.add_argument("--json", action="store_true", help="print one JSON object (counts and "
                   "every finding) instead of the report")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("stats", help="PNG plots of motion, points and visibility")
    add_dataset_argument(p)
    add_out_option(p, kind="folder", what="where the PNG files go (created)")
    p.add_argument("--max-episodes", type=COUNT, default=2000,
                   help="episodes to read at most (evenly spaced)")
    p.add_argument("--json", action="store_true", help="print one JSON object naming the "
                   "files instead of one path a line")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (off anyway "
                   "when stderr is not a terminal)")
    p.set_defaults(func=_cmd_stats)

    p = sub.add_parser("repair", help="adopt complete unlisted shards, drop unfinished "
                       "ones and unlisted episode groups, drop repeated manifest lines, "
                       "rebuild a damaged or stale info.json, recompute stats.json and "
                       "the README.md dataset card")
    add_dataset_argument(p)
    p.set_defaults(func=_cmd_repair)

    p = sub.add_parser("convert", help="convert between zarr datasets and folders of MCAP "
                       "episodes (lossless), or to TAPVid-3D .npz clips, Rerun .rrd "
                       "recordings or RGB-D recording folders")
    add_dataset_argument(p, help="dataset folder, folder of MCAP episodes, or fsspec URL")
    p.add_argument("--to", required=True, choices=("mcap", "rerun", "rgbd", "tapvid3d", "zarr"),
                   help="container to write")
    add_out_option(p, kind="folder", what="a folder of MCAP episodes (--to mcap), a zarr "
                   "dataset folder (--to zarr), created or extended, a folder of "
                   "TAPVid-3D <episode_id>.npz clips (--to tapvid3d) or of Rerun "
                   "<episode_id>.rrd recordings (--to rerun) or of RGB-D recording folders "
                   "<episode_id>/ that pz import rgbd reads (--to rgbd)")
    add_episode_options(p, multiple=True, what="only this episode")
    p.add_argument("--no-viewing", action="store_true",
                   help="MCAP: arrays and metadata only, no Foxglove topics")
    p.add_argument("--episodes-per-shard", type=int, default=None,
                   help="zarr: shard size (default: 64)")
    p.add_argument("--max-points", type=int, default=None,
                   help="tapvid3d, rerun: keep at most this many points per episode (a "
                   "uniform random subset; default: all)")
    p.add_argument("--layout", choices=("flat", "tapnet"), default=None,
                   help="tapvid3d: flat (default: every clip in --out) or tapnet "
                   "(tapnet's evaluate_model.py layout: <category>/<episode_id>.npz and "
                   "the split lists splits.json)")
    p.add_argument("--minival-size", type=int, default=None, metavar="K",
                   help="tapvid3d --layout tapnet: clips per source in the minival list, "
                   "the rest in full_eval (default: 50, tapnet's)")
    p.add_argument("--max-tracks", type=int, default=None, metavar="N",
                   help="rerun: points drawn as trails (line strips), the first N "
                   "(default: 300)")
    p.add_argument("--color-by", choices=("instance", "rgb"), default=None,
                   help="rerun: point and trail colors (default: instance)")
    p.add_argument("--depth-mm", action="store_true", help="rgbd: depth as uint16 "
                   "millimetres, as RGB-D cameras write it (default: float32 metres)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser("import", help="make episodes from recordings (real RGB-D frames with "
                       "2D point tracks)")
    imp = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    p = imp.add_parser("rgbd", help="RGB-D frames, intrinsics, optional poses and 2D point "
                       "tracks with visibility (CoTracker, TAPIR), one sub-folder per episode "
                       "(docs/real_world.md): tracks lifted to 3D through each frame's depth")
    p.add_argument("src", metavar="DIR", help="folder of recordings, one sub-folder per "
                   "episode holding episode.json, rgbd.npz and tracks.npz")
    add_out_option(p, kind="folder", what="the dataset folder to write, created or extended")
    p.add_argument("--split", default="test", choices=("train", "val", "test"),
                   help="split of the episodes whose episode.json names none")
    p.add_argument("--episodes-per-shard", type=int, default=64, help="shard size")
    p.add_argument("--max-bytes", type=COUNT, default=8 << 30,  # rgbd.MAX_RECORDING_BYTES
                   help="refuse an rgbd.npz or tracks.npz whose arrays declare more bytes "
                   "(each array is allocated at its declared size)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_import_rgbd)

    p = sub.add_parser("export", help="write one episode for other tools (USD)")
    export = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    p = export.add_parser("usd", help="one episode as a USD stage: animated points, "
                          "conditioning tracks, actuators, camera (needs usd-core)")
    add_dataset_argument(p)
    add_episode_options(p, what="the episode to export (default: the first)")
    add_out_option(p, kind="file", what="the USD stage to write: .usda (text), .usdc / .usd "
                   "(binary) or .usdz")
    p.add_argument("--color-by", choices=("instance", "displacement", "rgb"),
                   default="instance", help="point colors")
    p.add_argument("--point-width", type=float, default=None,
                   help="point diameter [m] (default: median neighbour spacing at frame 0)")
    p.set_defaults(func=_cmd_export_usd)

    p = sub.add_parser("show", help="contact sheet (PNG), video (MP4) or Rerun recording "
                       "(.rrd) of one episode: frames with tracks, conditioning tracks, "
                       "depth, instances")
    add_dataset_argument(p)
    add_episode_options(p, what="the episode to draw (default: the first)")
    add_out_option(p, kind="file", what="contact sheet image to write (.png, or any "
                   "format OpenCV encodes)", required=False)
    add_out_option(p, kind="file", what="video to write (opencv, mp4v)", required=False,
                   flag="--video", suffixes=(".mp4",))
    add_out_option(p, kind="file", what="Rerun recording to write (needs the rerun extra); "
                   "open it with the rerun viewer", required=False, flag="--rerun",
                   suffixes=(".rrd",))
    p.add_argument("--frames", type=COUNT, metavar="K",
                   help="sheet: K evenly spaced frames (default: all)")
    p.add_argument("--max-tracks", type=NON_NEGATIVE_INT, default=80,  # show.DEFAULT_MAX_TRACKS
                   metavar="N",
                   help="tracks drawn at most: a seeded subsample on the sheet and "
                   "video, the first N points' trails in the Rerun recording")
    p.add_argument("--color-by", choices=("time", "displacement"), default="time",
                   help="track colors along the trail")
    p.add_argument("--video-fps", type=positive_number, metavar="FPS",
                   help="video frame rate (default: the episode's)")
    p.add_argument("--seed", type=NON_NEGATIVE_INT, default=0,
                   help="seed of the track subsample")
    p.set_defaults(func=_cmd_show)


def _summary(ep: EntryPoint) -> str:
    """A plugin subcommand's one-line help: its register function's docstring's first
    line, read from the module's source without importing the module or its package."""
    import ast
    import importlib.util
    from pathlib import Path

    module, _, attr = ep.value.partition(":")
    top, *rest = module.strip().split(".")
    try:
        spec = importlib.util.find_spec(top)  # a top-level name: found, not imported
        if spec is None:
            return ""
        if rest:
            base = Path(next(iter(spec.submodule_search_locations or ()))).joinpath(*rest)
            path = base.with_suffix(".py") if base.with_suffix(".py").is_file() \
                else base / "__init__.py"
        else:
            path = Path(spec.origin or "")
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (ImportError, OSError, SyntaxError, ValueError, StopIteration):
        return ""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == attr.strip():
            return help_line(ast.get_docstring(node))
    return ""


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names: its first argument that is not an option (the top
    level's options take no values)."""
    for a in argv:
        if a == "--":
            return None
        if not a.startswith("-"):
            return a
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``pz`` parser. With ``argv``, only the plugin whose subcommand ``argv`` names
    is loaded (every other plugin subcommand is a stub that lists it in the help);
    without, every plugin is."""
    from pz_dataset.version import __version__

    parser = PzParser(
        prog="pz", top_level=True,
        description="PointZero toolkit: generate, validate, inspect and benchmark 3D "
        "point-track datasets. Results go to stdout, logs and progress to stderr; every "
        "command takes the dataset as its first argument (DATA).")
    parser.add_argument("--version", action="version", version=f"pz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_builtin_commands(sub)
    wanted = None if argv is None else _command_in(argv)
    plugins = list(entry_points(group="pz.commands"))
    if wanted is not None and wanted not in BUILTIN_COMMANDS and wanted not in {
            ep.name for ep in plugins}:
        argv = None  # a plugin may name its subcommand otherwise: load them all
    for ep in plugins:
        if ep.name in BUILTIN_COMMANDS:
            log.warning("pz: plugin %s may not replace the built-in %r", ep.value, ep.name)
            continue
        if argv is not None and wanted != ep.name:  # listed, not loaded
            stub = sub.add_parser(ep.name, help=_summary(ep), add_help=False)
            stub.set_defaults(func=None)
            continue
        try:
            ep.load()(sub)
        except Exception as exc:  # a broken plugin must not break the other commands
            log.warning("pz: cannot load subcommand %r from %s: %s", ep.name, ep.value, exc)
    return parser


def main(argv: list[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    # logging for what parsing says (a deprecated flag), before the exact levels are known
    configure_logging(0, quiet=bool({"-q", "--quiet"} & set(args_list)))
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    configure_logging(args.verbose, args.quiet)
    if hasattr(args, "no_progress") and (args.quiet or not progress_allowed()):
        args.no_progress = True
    return run_command(args.func, args)


def run_command(func: Callable[[argparse.Namespace], int | None],
                args: argparse.Namespace) -> int:
    """Run a parsed subcommand and return its exit status: what it returns, or for an
    exception :func:`pz_dataset.errors.exit_code`'s code, the error logged as one line
    (``pz`` and ``python -m pz_train.cli`` run every command through this)."""
    try:
        with results_to_stdout_only():
            return int(func(args) or EXIT_OK)
    except BrokenPipeError:  # stdout closed early (pz info DATA | head): not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except BaseException as exc:
        code = exit_code(exc)
        if code is None:  # a bug, or SystemExit: let it through
            raise
        if isinstance(exc, KeyboardInterrupt):
            log.error("interrupted")
        elif isinstance(exc, ImportError) and "pointzero-toolkit[" not in str(exc):
            log.error("%s; %s", exc, install_hint(exc))
        elif isinstance(exc, KeyError) and exc.args:
            log.error("%s", exc.args[0])
        else:  # (an ImportError's message names its extra already)
            log.error("%s", exc)
        return code


#: the extra of pyproject.toml that installs a missing module
_EXTRA_OF = {"s3fs": "s3", "gcsfs": "gcs", "matplotlib": "viz", "cv2": "viz", "mcap": "export",
             "foxglove": "export", "pxr": "export", "warp": "gen", "newton": "gen",
             "mujoco": "gen", "trimesh": "gen", "torch": "torch", "ray": "ray",
             "numba": "bench", "scipy": "bench", "ot": "bench", "PIL": "export",
             "rerun": "rerun"}


def install_hint(exc: ImportError) -> str:
    """What to install for a missing module, naming the extra that provides it."""
    import re

    for module, extra in _EXTRA_OF.items():
        if exc.name == module or re.search(rf"(?<![\w.]){module}(?![\w])", str(exc)):
            return f"pip install 'pointzero-toolkit[{extra}]' provides {module}"
    return ("install the extra that provides it, e.g. pip install 'pointzero-toolkit[viz]' "
            "for pz stats or '[gen]' for generators")


def _cmd_info(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.inspect import info_summary, info_table
    from pz_dataset.summary import open_listing

    ds = open_listing(args.data)  # info and manifest only: no shard opened, no zarr
    print_result(json.dumps(info_summary(ds)) if args.json else info_table(ds))
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.progress import progress_bar
    from pz_dataset.validate import validate_dataset

    report = validate_dataset(args.data, check_arrays=not args.no_arrays,
                              progress=lambda it: progress_bar(
                                  it, desc="validate", unit="ep",
                                  enabled=not args.no_progress))
    if args.json:
        print_result(json.dumps({
            "path": args.data, "ok": report.ok, "episodes_checked": report.episodes_checked,
            "errors": len(report.errors), "warnings": len(report.warnings),
            "problems": [{"episode": p.episode, "field": p.field, "severity": p.severity,
                          "message": p.message} for p in report.problems]}))
    else:
        print_result(report.format(max_rows=args.max_rows))
    return 0 if report.ok else 1


def _cmd_stats(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.inspect import write_stats_plots
    from pz_dataset.io.reader import open_dataset

    check_out(args.out, kind="folder")
    paths = write_stats_plots(open_dataset(args.data), args.out,
                              max_episodes=args.max_episodes, progress=not args.no_progress)
    if args.json:
        print_result(json.dumps({"out": str(args.out), "files": [str(p) for p in paths]}))
    else:
        for p in paths:
            print_result(p)
    return 0


def _cmd_repair(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.io.folder import repair_folder
    from pz_dataset.io.layout import INFO_FILE, MANIFEST_FILE, SHARDS_DIR, Location

    loc = Location(args.data)
    if not any(loc.exists(n) for n in (INFO_FILE, MANIFEST_FILE, SHARDS_DIR)):
        raise UsageError(f"{args.data}: not a dataset folder (no {INFO_FILE}, {MANIFEST_FILE} "
                         f"or {SHARDS_DIR}/); nothing to repair")
    report = repair_folder(loc)
    print_result(json.dumps({"path": args.data, "episodes": report.episodes,
                             "repaired": report.repaired()}))
    return 0


def select_episode_ids(ds, args: argparse.Namespace, *, default_first: bool = True
                       ) -> list[str] | None:
    """The episode ids ``--episode`` / ``--index`` select in ``ds`` (the first episode
    when neither is given and ``default_first``, else None: all). Raises KeyError
    naming what exists for an id or index the dataset does not have."""
    from pz_dataset.summary import contents

    keys = episode_keys(args)
    if keys is None:
        if not default_first:
            return None
        if len(ds) == 0:
            raise KeyError(f"{ds.url}: the dataset has no episodes")
        keys = [0]
    ids = ds.episode_ids
    out = []
    for k in keys:
        if isinstance(k, int):
            if not -len(ids) <= k < len(ids):
                raise KeyError(f"--index {k}: out of range; {ds.url} has "
                               f"{contents(ds.entries)} (indices 0 to {len(ids) - 1})")
            out.append(ids[k])
        elif k in ds:
            out.append(k)
        else:
            some = ", ".join(ids[:3]) + (", ..." if len(ids) > 3 else "")
            raise KeyError(f"no episode {k!r} in {ds.url}, which has {contents(ds.entries)} "
                           f"(ids {some or 'none'}); pass one of its ids or --index I")
    return out


def _check_not_link(path: str | None, flag: str = "--out") -> None:
    """Refuse an output file that is a symbolic link, before anything is read: no file
    is written through a link (the writers check it again; docs/cli.md)."""
    if path is not None and "://" not in path and os.path.islink(path):
        raise OutPathError(f"{flag} {path}: is a symbolic link; pz writes no file through "
                           "a link (give the path of its target, or remove the link)")


def _cmd_export_usd(args: argparse.Namespace) -> int:
    from pz_dataset.export.usd import UsdExportError, export_usd
    from pz_dataset.io.reader import open_dataset

    check_out(args.out, kind="file")  # (export_usd names the extensions it writes)
    _check_not_link(args.out)
    ds = open_dataset(args.data)
    try:
        (eid,) = select_episode_ids(ds, args)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    try:
        out = export_usd(ds[eid], args.out, color_by=args.color_by,
                         point_width=args.point_width)
    except UsdExportError as exc:
        raise UsageError(str(exc)) from exc
    print_result(out)
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from pz_dataset.io.reader import open_dataset

    if not (args.out or args.video or args.rerun):
        raise UsageError("pz show: give --out FILE.png, --video FILE.mp4 and/or --rerun FILE.rrd")
    check_out(args.out, kind="file")
    check_out(args.video, kind="file", flag="--video", suffixes=(".mp4",))
    check_out(args.rerun, kind="file", flag="--rerun", suffixes=(".rrd",))
    for flag, path in (("--out", args.out), ("--video", args.video), ("--rerun", args.rerun)):
        _check_not_link(path, flag)
    if args.rerun:
        from pz_dataset.export.rrd import import_rerun

        import_rerun()  # a missing extra is said before anything is read
    ds = open_dataset(args.data)
    try:
        (eid,) = select_episode_ids(ds, args)
    except KeyError as exc:
        raise UsageError(exc.args[0]) from None
    ep = ds[eid]
    opts = {"color_by": args.color_by, "max_tracks": args.max_tracks, "seed": args.seed}
    if args.out or args.video:  # (OpenCV, the viz extra; --rerun alone does without)
        from pz_dataset.show import write_sheet, write_video
    if args.out:
        print_result(write_sheet(ep, args.out, frames=args.frames, **opts))
    if args.video:
        print_result(write_video(ep, args.video, fps=args.video_fps, **opts))
    if args.rerun:
        from pz_dataset.export.rrd import export_rerun

        print_result(export_rerun(ep, args.rerun, max_tracks=args.max_tracks))
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.convert import check_options, convert

    check_out(args.out, kind="folder")
    viewing = False if args.no_viewing else None  # None: not given (check_options)
    try:
        depth_mm = True if args.depth_mm else None  # None: not given (check_options)
        check_options(args.to, args.out, viewing=viewing,
                      episodes_per_shard=args.episodes_per_shard, max_points=args.max_points,
                      max_tracks=args.max_tracks, color_by=args.color_by, depth_mm=depth_mm)
        episodes = None
        if episode_keys(args) is not None:
            from pz_dataset.io.reader import open_dataset

            episodes = select_episode_ids(open_dataset(args.data), args)
        counts = convert(args.data, args.out, to=args.to, episodes=episodes,
                         viewing=viewing,
                         episodes_per_shard=args.episodes_per_shard,
                         progress=not args.no_progress, max_points=args.max_points,
                         max_tracks=args.max_tracks, color_by=args.color_by,
                         depth_mm=depth_mm, layout=args.layout,
                         minival_size=args.minival_size)
    except (KeyError, ValueError) as exc:
        raise UsageError(exc.args[0]) from exc
    print_result(json.dumps({"out": args.out, "to": args.to, **counts}))
    return 0


def _cmd_import_rgbd(args: argparse.Namespace) -> int:
    import json

    from pz_dataset.errors import PZError
    from pz_dataset.rgbd import import_rgbd

    check_out(args.out, kind="folder")
    try:
        counts = import_rgbd(args.src, args.out, split=args.split,
                             episodes_per_shard=args.episodes_per_shard,
                             max_bytes=args.max_bytes, progress=not args.no_progress)
    except PZError:  # a recording refused (exit 1), a conflict, the writer's own errors
        raise
    except ValueError as exc:
        raise UsageError(exc.args[0]) from exc
    print_result(json.dumps({"out": args.out, **counts}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
