"""What every ``pz`` command shares: its parser class, the dataset, episode and
``--out`` arguments and their checks, where results are printed, logging.

Every parser of the ``pz`` tree is a :class:`PzParser` (``add_subparsers`` hands
its class down, so the plugin packages' parsers are too): each accepts ``-v`` and
``--quiet`` after its subcommand as well, and its help shows the defaults. This
module imports only the standard library, so that building the parser stays fast.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, TextIO

from pz_dataset.errors import UsageError
from pz_dataset.progress import PROGRESS_LOGGER

__all__ = ["COUNT", "NON_NEGATIVE_INT", "OutPathError", "PzHelpFormatter",
           "PzParser", "PzRawHelpFormatter", "add_dataset_argument", "add_episode_options",
           "add_out_option", "check_out", "configure_logging", "episode_keys", "help_line",
           "int_in", "plain_text", "positive_number", "print_result", "progress_allowed",
           "results_stream", "results_to_stdout_only"]

log = logging.getLogger("pz")

#: the release in which the deprecated ``--data`` flag goes (the dataset is the first
#: positional argument of every command since 0.2)
DATA_FLAG_REMOVED_IN = "0.3"


_ROLE = re.compile(r":(?:[a-z]+:)?[a-z]+:`~?([^`<]*?)(?:\s*<[^>]*>)?`")


def plain_text(text: str) -> str:
    """``text`` without reStructuredText markup: ``` ``x`` ``` and
    ``:role:`x` `` become ``x`` (docstrings double as help texts)."""
    return _ROLE.sub(r"\1", text).replace("``", "")


def help_line(doc: str | None) -> str:
    """A docstring's first line as a one-line help: plain text, first letter lowercase,
    no final full stop."""
    line = plain_text((doc or "").strip()).splitlines()[0].strip() if (doc or "").strip() \
        else ""
    if len(line) > 1 and line[0].isupper() and not line[1].isupper():
        line = line[0].lower() + line[1:]
    return line.rstrip(".")


class PzHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default where it has one worth showing (not None, False or
    an empty list) and its help does not already say it; prints reStructuredText
    markup of docstrings as plain text."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        d = action.default
        if "default" in text or d is None or d is False or (isinstance(d, list | tuple)
                                                             and not d):
            return text
        return super()._get_help_string(action)

    def _expand_help(self, action: argparse.Action) -> str:
        return plain_text(super()._expand_help(action))

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain_text(text))


class PzRawHelpFormatter(PzHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """:class:`PzHelpFormatter` that keeps the description's and epilog's lines."""


_FORMATTERS = {argparse.HelpFormatter: PzHelpFormatter,
               argparse.RawDescriptionHelpFormatter: PzRawHelpFormatter,
               argparse.ArgumentDefaultsHelpFormatter: PzHelpFormatter}


class PzParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` for the ``pz`` tree.

    Differences: a usage error is one line on stderr (exit 2); the help shows
    defaults; ``-v``/``--verbose`` and ``-q``/``--quiet``
    are accepted by every (sub)command (``log_options=False`` leaves them out; only
    the ``top_level`` parser gives them defaults, 0 and False);
    ``epilog`` may be a callable, called when the help is printed (a subcommand
    whose epilog needs a heavy import builds it only then); and after parsing, the
    dataset argument of :func:`add_dataset_argument` is resolved.
    """

    def __init__(self, *args: Any, log_options: bool = True, top_level: bool = False,
                 epilog: str | Callable[[], str] | None = None, **kwargs: Any) -> None:
        fmt = kwargs.get("formatter_class", argparse.HelpFormatter)
        kwargs["formatter_class"] = _FORMATTERS.get(fmt, fmt)
        self._epilog_fn = epilog if callable(epilog) else None
        super().__init__(*args, epilog=None if callable(epilog) else epilog, **kwargs)
        self._dataset_arg: dict[str, Any] | None = None
        if log_options:
            top = top_level  # only the top level sets a default: a subcommand's -v adds
            default = 0 if top else argparse.SUPPRESS
            self.add_argument("-v", "--verbose", action="count", default=default,
                              help="more log output on stderr (-vv for debug)")
            self.add_argument("-q", "--quiet", action="store_true",
                              default=False if top else argparse.SUPPRESS,
                              help="errors only on stderr, no progress bars")

    def error(self, message: str):  # type: ignore[override]
        """A usage error: one line on stderr (no usage block; ``--help`` has it), exit 2."""
        one_line = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {one_line} (see `{self.prog} --help`)\n")

    def format_help(self) -> str:
        if self._epilog_fn is not None:
            self.epilog, self._epilog_fn = self._epilog_fn(), None
        return super().format_help()

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None):
        ns, rest = super().parse_known_args(args, namespace)
        if self._dataset_arg is not None:
            _resolve_dataset(self, ns, **self._dataset_arg)
        return ns, rest


class _DataPositional(argparse.Action):
    """``DATA``: sets ``data`` and remembers it was given positionally."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        namespace.data = values
        namespace._data_positional = values


class _DataFlag(argparse.Action):
    """``--data DATA``, deprecated: warns, sets ``data`` and remembers the flag."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        log.warning("%s: --data is deprecated and goes in %s; pass the dataset as the "
                    "first argument: %s %s ...", parser.prog, DATA_FLAG_REMOVED_IN,
                    parser.prog, values)
        namespace.data = values
        namespace._data_flag = values


def add_dataset_argument(parser: argparse.ArgumentParser, *, required: bool = True,
                         help: str = "dataset folder or fsspec URL",
                         shift_to: str | None = None) -> None:
    """The dataset, ``DATA``: the first positional argument of every command.

    ``--data DATA`` is its deprecated alias (warns; removed in
    :data:`DATA_FLAG_REMOVED_IN`). Both set ``args.data``. On a :class:`PzParser`
    (every parser of the ``pz`` tree) the two are also checked after parsing: given
    both, they must agree; ``required`` makes one of them necessary; and
    ``shift_to`` names a positional argument that follows ``DATA``: when only one
    positional and ``--data`` are given (the old form ``pz bench score PREDICTIONS
    --data DATA``), that positional goes there.
    """
    parser.add_argument("data", metavar="DATA", nargs="?", default=argparse.SUPPRESS,
                        action=_DataPositional,
                        help=help + ("" if required else " (optional)"))
    parser.add_argument("--data", dest="data", metavar="DATA", default=None, action=_DataFlag,
                        help=f"deprecated: pass DATA as the first argument (--data goes "
                        f"in {DATA_FLAG_REMOVED_IN})")
    if isinstance(parser, PzParser):
        parser._dataset_arg = {"required": required, "shift_to": shift_to}


def _resolve_dataset(parser: argparse.ArgumentParser, ns: argparse.Namespace, *,
                     required: bool, shift_to: str | None) -> None:
    pos = vars(ns).pop("_data_positional", None)
    flag = vars(ns).pop("_data_flag", None)
    if flag is not None:
        if shift_to is not None and pos is not None and getattr(ns, shift_to) is None:
            setattr(ns, shift_to, pos)  # the old order: PREDICTIONS --data DATA
            pos = None
        if pos is not None and pos != flag:
            parser.error(f"the dataset is given twice ({pos!r} and --data {flag!r})")
        ns.data = flag
    if required and ns.data is None:
        parser.error("the dataset DATA is required (a dataset folder or fsspec URL)")
    if shift_to is not None and getattr(ns, shift_to) is None:
        parser.error(f"{shift_to.upper()} is required")


def int_in(low: int, high: int | None = None, *, why: str = "") -> Callable[[str], int]:
    """An argparse ``type``: an integer ``>= low`` (and ``<= high``), else a usage error
    (exit 2, before the command runs) that says the range and the value given.

    Args:
        low, high: the smallest and largest value allowed (``high`` None: no largest).
        why: words after the range in the error (``" (episode ids have ...)"``).
    """
    rule = f">= {low}" if high is None else f"in {low}..{high}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer {rule}, got {text!r}") \
                from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be an integer {rule}{why}, got {value}")
        return value

    parse.__name__ = f"integer {rule}"
    return parse


def positive_number(text: str) -> float:
    """An argparse ``type``: a finite number > 0 (a frame rate, a width), else a usage
    error."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


#: argparse ``type`` of a count (``--limit``, ``--num-points``, ``--workers``): >= 1
COUNT = int_in(1)
#: argparse ``type`` of a seed or a row count: >= 0
NON_NEGATIVE_INT = int_in(0)

def add_episode_options(parser: argparse.ArgumentParser, *, multiple: bool = False,
                        what: str = "the episode") -> None:
    """``--episode ID`` and ``--index I`` (mutually exclusive): which episode a command
    works on. ``multiple``: both repeatable, selecting several."""
    group = parser.add_mutually_exclusive_group()
    action = "append" if multiple else "store"
    more = " (repeatable)" if multiple else ""
    group.add_argument("--episode", metavar="ID", action=action,
                       help=f"{what}, by episode id{more}")
    group.add_argument("--index", metavar="I", type=int, action=action,
                       help=f"{what}, by position in the manifest (0-based){more}")


def episode_keys(args: argparse.Namespace) -> list[str | int] | None:
    """The ``--episode`` / ``--index`` values as a list, or None when neither is given."""
    for name in ("episode", "index"):
        value = getattr(args, name, None)
        if value is not None:
            return list(value) if isinstance(value, list) else [value]
    return None


def add_out_option(parser: argparse.ArgumentParser, *, kind: str, what: str,
                   required: bool = True, suffixes: Sequence[str] = (),
                   flag: str = "--out") -> None:
    """``--out``, documented as a file or a folder (``kind``: ``"file"`` or
    ``"folder"``); :func:`check_out` checks it when the command runs."""
    if kind not in ("file", "folder"):
        raise ValueError(f"add_out_option: kind must be 'file' or 'folder', got {kind!r}")
    ends = f" ({' / '.join(suffixes)})" if suffixes else ""
    parser.add_argument(flag, required=required, metavar="FILE" if kind == "file" else "DIR",
                        help=f"{kind}: {what}{ends}")


class OutPathError(UsageError, ValueError):
    """An output path of the wrong kind (a file for a folder, a folder for a file) or
    suffix; the ``pz`` command exits with code 2 on it, as on any usage error."""


def check_out(path: str | os.PathLike[str] | None, *, kind: str, flag: str = "--out",
              suffixes: Sequence[str] = ()) -> None:
    """Raise :class:`OutPathError` (a ValueError) when ``path`` is a folder where a file
    is wanted or a file where a folder is wanted (``kind``), or lacks one of
    ``suffixes``. URLs are checked for their suffix only."""
    if path is None:
        return
    p = os.fspath(path)
    ends = f" ending in {' or '.join(suffixes)}" if suffixes else ""
    local = "://" not in p
    if kind == "file" and local and (os.path.isdir(p) or p.endswith(os.sep)):
        raise OutPathError(f"{flag} {p}: is a folder; this command writes a file there "
                         f"(give a file name{ends})")
    if kind == "folder" and local and os.path.isfile(p):
        raise OutPathError(f"{flag} {p}: is a file; this command writes a folder there")
    if suffixes and not p.rstrip("/").lower().endswith(tuple(s.lower() for s in suffixes)):
        raise OutPathError(f"{flag} {p}: expected a {kind}{ends}")


_RESULTS: TextIO | None = None


def results_stream() -> TextIO:
    """Where results go: the process's standard output, also while the ``pz`` command
    sends everything else printed to stderr."""
    return _RESULTS if _RESULTS is not None else sys.stdout


def print_result(*values: object) -> None:
    """Print a result (a JSON line, a table, a path) to standard output."""
    out = results_stream()
    print(*values, file=out)
    out.flush()


class results_to_stdout_only:  # noqa: N801 (a context manager used like a function)
    """While active, ``print`` without a file (libraries' chatter) goes to stderr and
    only :func:`print_result` writes to standard output."""

    def __enter__(self) -> None:
        global _RESULTS
        self._saved = (_RESULTS, sys.stdout)
        _RESULTS = sys.stdout
        sys.stdout = sys.stderr

    def __exit__(self, *exc: object) -> None:
        global _RESULTS
        _RESULTS, sys.stdout = self._saved


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is when a record comes."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


_HANDLER: logging.Handler | None = None


def configure_logging(verbose: int = 0, quiet: bool = False) -> int:
    """Log to stderr at WARNING (``verbose`` 1: INFO, 2: DEBUG; ``quiet``: ERROR), the
    progress lines of :mod:`pz_dataset.progress` at INFO unless ``quiet``; returns the
    level. (Progress bars: :func:`progress_allowed`.)"""
    global _HANDLER
    level = logging.ERROR if quiet else [logging.WARNING, logging.INFO,
                                         logging.DEBUG][min(max(verbose, 0), 2)]
    root = logging.getLogger()
    if _HANDLER is None and not root.handlers:  # (a test's log capture stays in place)
        _HANDLER = _StderrHandler()
        _HANDLER.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.addHandler(_HANDLER)
    root.setLevel(level)
    # the progress lines of long commands without a terminal (pz_dataset.progress): shown
    # at the default level too, silenced by --quiet
    logging.getLogger(PROGRESS_LOGGER).setLevel(level if quiet else min(level, logging.INFO))
    logging.captureWarnings(True)
    return level


def progress_allowed() -> bool:
    """Whether progress bars may be drawn: stderr is a terminal and ``TQDM_DISABLE``
    is not set. (The ``pz`` command turns its commands' ``--no-progress`` on when
    not, and with ``--quiet``.)"""
    if os.environ.get("TQDM_DISABLE", "") not in ("", "0", "false", "False"):
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False
