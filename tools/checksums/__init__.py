"""Recorders of the checksum tests' data (``tests/data/*_checksums.json``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def emit(table: dict[str, Any], data_file: Path, *, record: bool) -> None:
    """Print a recorder's table as the JSON its data file holds; with ``record``, also
    replace ``data_file`` with it (atomically: never half a file)."""
    text = json.dumps(table, indent=1, sort_keys=True) + "\n"
    if record:
        from pz_dataset.files import write_text_atomic

        write_text_atomic(data_file, text)
    print(text)
