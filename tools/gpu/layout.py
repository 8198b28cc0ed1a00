"""Where the GPU kit keeps its files (see the package docstring for the tree)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

#: the repository root (this file is tools/gpu/layout.py)
REPO = Path(__file__).resolve().parents[2]
#: the kit's folder, ignored by git (.gitignore)
DEFAULT_ROOT = REPO / ".gpukit"


@dataclass(frozen=True)
class KitLayout:
    """Paths of a kit rooted at ``root``; only ``carry`` travels to the GPU machine."""

    root: Path = DEFAULT_ROOT

    @property
    def carry(self) -> Path:
        return self.root / "carry"

    @property
    def wheels(self) -> Path:
        return self.carry / "wheels"

    @property
    def data(self) -> Path:
        return self.carry / "data.tgz"

    @property
    def manifest(self) -> Path:
        return self.carry / "manifest.json"

    @property
    def note(self) -> Path:
        return self.carry / "data_note.txt"

    @property
    def sums(self) -> Path:
        return self.carry / "SHA256SUMS"

    @property
    def raw_data(self) -> Path:
        return self.root / "work" / "data"

    @property
    def results(self) -> Path:
        return self.root / "results"


def sha256(path: Path) -> str:
    """The hex sha256 of the file at ``path``, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
