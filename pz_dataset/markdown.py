"""Strings from files made Markdown-safe: one escaping rule for every Markdown output.

Names and values read from a dataset or a results file (subtypes, categories, config
keys and values, generator names, licenses, entry names) are data. Before one reaches
a Markdown table (``pz bench table``) or a dataset card (``README.md``) it goes through
:func:`escape_markdown`, so that it shows as the text it is and cannot add a row, a
column, a heading, a link, an image or HTML:

- a control character (newlines, carriage returns, tabs, NUL, ESC, ...) or a Unicode
  line or paragraph separator becomes a space, so a value stays on its line;
- ``\\``, ``|``, backticks, ``*``, ``~``, ``[`` and ``]`` get a backslash (no cell
  split, code span, emphasis, strike-through, link or image);
- ``<``, ``>`` and ``&`` become ``&lt;``, ``&gt;`` and ``&amp;`` (no HTML, no
  autolink, no entity);
- a leading ``#``, ``-``, ``+`` or ``=`` gets a backslash, and so does the dot or
  parenthesis of a leading list number (``1\\. x``; ``2.0.0`` is no list and stays),
  so a value that starts a line is no heading, list item or rule.

:func:`code_span` shows a value as code instead (a config key, a license id);
:func:`escape_html_text` is the rule for text inside an HTML element of a card
(``<summary>``), where Markdown escapes do not apply; :func:`yaml_scalar` for a value
in the card's YAML front matter; :func:`code_fence` for a fenced block that a value
must not close.
"""

from __future__ import annotations

import html
import json
import re
import unicodedata

__all__ = ["code_fence", "code_span", "escape_html_text", "escape_markdown", "one_line",
           "yaml_scalar"]

_SPECIAL = str.maketrans({
    "\\": "\\\\", "|": "\\|", "`": "\\`", "*": "\\*", "~": "\\~", "[": "\\[", "]": "\\]",
    "<": "&lt;", ">": "&gt;", "&": "&amp;",
})
_LEADING = re.compile(r"^(\s*)([#+=-]|\d{1,9}(?=[.)](\s|$)))")
_PLAIN_YAML = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*( [A-Za-z0-9._+-]+)*")


def one_line(text: object) -> str:
    """``str(text)`` with every control character (category Cc: newline, tab, NUL,
    ESC, ...) and every line or paragraph separator replaced by a space."""
    return "".join(" " if unicodedata.category(c) in ("Cc", "Zl", "Zp") else c
                   for c in str(text))


def escape_markdown(text: object) -> str:
    """``text`` as Markdown that renders as exactly that text, on one line, also
    inside a table cell (see the module docstring for the rules)."""
    out = one_line(text).translate(_SPECIAL)
    m = _LEADING.match(out)
    if m is None:
        return out
    if m.group(2)[0].isdigit():  # "1." -> "1\.": a digit cannot be escaped, the dot can
        return out[:m.end()] + "\\" + out[m.end():]
    return out[:m.start(2)] + "\\" + out[m.start(2):]


def code_span(text: object, *, in_table: bool = False) -> str:
    """``text`` on one line as a Markdown code span: fenced with more backticks than
    its longest run of backticks (padded with a space where it starts or ends with
    one), so nothing in it is Markdown or HTML; ``in_table``: ``|`` escaped too,
    which GitHub's tables undo inside code spans."""
    s = one_line(text)
    if in_table:
        s = s.replace("|", "\\|")
    longest = max((len(r) for r in re.findall(r"`+", s)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if s.startswith("`") or s.endswith("`") or not s.strip() else ""
    return f"{fence}{pad}{s}{pad}{fence}"


def escape_html_text(text: object) -> str:
    """``text`` on one line, HTML-escaped (quotes too), for an HTML element's content."""
    return html.escape(one_line(text), quote=True)


def yaml_scalar(text: object) -> str:
    """``text`` as one YAML scalar on one line: as it is when it is plain words
    (letters, digits, ``. _ + -``, single spaces between, not starting with
    punctuation), else a double-quoted string (JSON's escaping, which YAML reads), so
    it cannot add a key."""
    s = str(text)
    return s if _PLAIN_YAML.fullmatch(s) else json.dumps(s)


def code_fence(text: str, info: str = "") -> list[str]:
    """The lines of a fenced code block holding ``text``, fenced with more backticks
    than the longest run of backticks in it, so nothing in ``text`` can close it."""
    longest = max((len(r) for r in re.findall(r"`+", text)), default=0)
    fence = "`" * max(3, longest + 1)
    return [fence + info, text, fence]
