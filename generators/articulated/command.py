"""``pz partnet check DIR``: which objects of a local PartNet-Mobility copy are usable.

Registered through the ``pz.commands`` entry point ``partnet``. Prints one line per
object (``usable`` or ``unusable <reason>: <message>``) and a summary, or with
``--json`` one JSON object (:meth:`~generators.articulated.check.PartnetCheck.to_json`).
Exit status: 0 when at least one object is usable, 1 when none is, 2 when DIR is not
a folder.
"""

from __future__ import annotations

import argparse
import json

from pz_dataset.cli_common import help_line, print_result
from pz_dataset.errors import EXIT_ERROR, EXIT_OK, UsageError

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Check a local PartNet-Mobility copy: which objects the articulated generator can use."""
    p = subparsers.add_parser("partnet", help=help_line(register.__doc__),
                              description=help_line(register.__doc__))
    sub = p.add_subparsers(dest="partnet_command", metavar="COMMAND", required=True)
    c = sub.add_parser("check", help="list the objects of DIR (<id>/mobility.urdf) that are "
                       "usable, and why the others are not",
                       description="Load every object folder under DIR as the articulated "
                       "generator does and say whether it is usable and why not. Exit status: "
                       "0 at least one object usable, 1 none, 2 DIR is not a folder.")
    c.add_argument("data", metavar="DIR", help="the PartNet-Mobility folder (<id>/mobility.urdf)")
    c.add_argument("--up", choices=("y", "z"), default="y",
                   help="the files' up axis (partnet.up; default y)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=run_check)


def _shown(text: str) -> str:
    """A name or message from the files, one printable line."""
    return "".join(c if c.isprintable() else "?" for c in text)


def run_check(args: argparse.Namespace) -> int:
    from pathlib import Path

    from generators.articulated.check import check_partnet

    if not Path(args.data).is_dir():
        raise UsageError(f"PartNet-Mobility root {args.data} is not a folder")
    report = check_partnet(args.data, up=args.up)
    if args.json:
        print_result(json.dumps(report.to_json(), sort_keys=True))
    else:
        for o in report.objects:
            name = _shown(o.object_id)
            if o.usable:
                extra = ", ".join(f"{n} {k}" for k, n in o.joints.items())
                notes = f" ({', '.join(o.notes)})" if o.notes else ""
                print_result(f"{name}: usable, {_shown(o.category)}, {extra}{notes}")
            else:
                print_result(f"{name}: unusable, {o.reason}: {_shown(o.message)}")
        reasons = ", ".join(f"{k} {n}" for k, n in report.reasons().items())
        print_result(f"{report.usable} of {len(report.objects)} objects usable"
                     + (f"; unusable: {reasons}" if reasons else ""))
    return EXIT_OK if report.usable else EXIT_ERROR
