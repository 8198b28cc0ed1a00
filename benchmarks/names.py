"""Entry names: the rule for a model card's ``name`` and a results file's ``model``.

An entry name is shown in every table and on the leaderboard, so it comes from an
untrusted file (a predictions file's card, a results file) and is checked wherever
one is read: a string of 1 to :data:`MAX_NAME_LENGTH` characters, not only
whitespace, without control or format characters (newlines, tabs, NUL, ESC,
bidirectional overrides, zero-width characters) or line and paragraph separators.
Outputs escape it as well (Markdown: :func:`pz_dataset.markdown.escape_markdown`;
LaTeX and HTML: their own escaping), so a name that passes still shows as its text.
"""

from __future__ import annotations

import unicodedata

__all__ = ["MAX_NAME_LENGTH", "check_entry_name", "entry_name_problem"]

#: longest entry name accepted [characters]; the leaderboard's entry column shows ~20
MAX_NAME_LENGTH = 64


def _shown(name: str) -> str:
    text = repr(name)
    return text if len(text) <= 40 else text[:37] + "..."


def entry_name_problem(name: object) -> str | None:
    """Why ``name`` is not an acceptable entry name, or None when it is."""
    if not isinstance(name, str):
        return f"must be a string, got {type(name).__name__}"
    if not name.strip():
        return "is empty"
    if len(name) > MAX_NAME_LENGTH:
        return f"has {len(name)} characters, at most {MAX_NAME_LENGTH} are accepted"
    for i, c in enumerate(name):
        cat = unicodedata.category(c)
        if cat[0] == "C" or cat in ("Zl", "Zp"):
            return (f"{_shown(name)} holds a control or format character (U+{ord(c):04X} "
                    f"at {i}); names are one line of visible text")
    return None


def check_entry_name(name: object, where: str) -> str:
    """Return ``name`` if it is an acceptable entry name, else raise ``ValueError``
    (``where`` names the file and key)."""
    problem = entry_name_problem(name)
    if problem:
        raise ValueError(f"{where}: entry name {problem}")
    return name  # type: ignore[return-value]
