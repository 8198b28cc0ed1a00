"""The schema tables of ``docs/format.md``, written from :mod:`pz_dataset.schema`.

    python -m tools.docs.format                           # print the tables
    python -m tools.docs.format --write docs/format.md    # (``make docs``)

The tables (:func:`pz_dataset.schema.markdown_table`) sit between ``<!-- schema:begin -->``
and ``<!-- schema:end -->``; the text around them is left as it is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pz_dataset.files import write_text_atomic
from pz_dataset.schema import markdown_table

__all__ = ["write_docs"]

BEGIN, END = "<!-- schema:begin -->\n", "<!-- schema:end -->"


def write_docs(path: str | Path) -> None:
    """Replace the schema tables between the markers of a Markdown file.

    Raises:
        SystemExit: the file has no markers (the message names it).
    """
    text = Path(path).read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{path}: no {BEGIN.strip()} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    write_text_atomic(path, head + BEGIN + markdown_table() + END + tail)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.docs.format",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--write", metavar="FILE", help="replace the schema tables of FILE")
    args = ap.parse_args(argv)
    if args.write:
        write_docs(args.write)
    else:
        print(markdown_table(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
