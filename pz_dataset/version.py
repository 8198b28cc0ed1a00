"""The toolkit's version, read in this one place.

The version is written once, in ``pyproject.toml``; an installed toolkit reads it
from its distribution's metadata (:mod:`importlib.metadata`). A source tree that
was never installed (the GPU kit runs one) reads the ``pyproject.toml`` beside the
package instead. This module imports nothing of the toolkit, so that every module
may import it.
"""

from __future__ import annotations

import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["DISTRIBUTION", "__version__", "toolkit_version"]

#: the name of the toolkit's distribution (``[project] name`` of pyproject.toml)
DISTRIBUTION = "pointzero-toolkit"


def toolkit_version() -> str:
    """The installed distribution's version, else the source tree's pyproject.toml's,
    else ``"unknown"``."""
    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        pass
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return "unknown"
    return str(project["version"]) if project.get("name") == DISTRIBUTION else "unknown"


__version__ = toolkit_version()
