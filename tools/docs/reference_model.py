"""The tables of ``docs/reference_model.md``, written from :mod:`reference_model.params`.

    python -m tools.docs.reference_model                                # print both tables
    python -m tools.docs.reference_model --write docs/reference_model.md    # (``make docs``)

``--write`` replaces the blocks between ``<!-- params:begin -->`` and
``<!-- params:end -->`` (parameter counts) and ``<!-- config:begin -->`` and
``<!-- config:end -->`` (every ``TrainConfig`` key) in the given file.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from reference_model.params import config_table, parameter_table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.docs.reference_model",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--write", metavar="FILE", help="replace the table blocks of FILE")
    args = parser.parse_args(argv)
    tables = {"params": parameter_table(), "config": config_table()}
    if not args.write:
        print("\n\n".join(tables.values()))
        return 0
    path = Path(args.write)
    text = path.read_text()
    for name, table in tables.items():
        begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
        pattern = re.compile(re.escape(begin) + ".*?" + re.escape(end), re.S)
        if not pattern.search(text):
            print(f"{path}: no {begin} ... {end} block", file=sys.stderr)
            return 1
        text = pattern.sub(lambda _, b=begin, e=end, t=table: f"{b}\n{t}\n{e}", text)
    path.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
