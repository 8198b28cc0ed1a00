"""How much a device call carries: the working tree that travels plus the carried paths.

The device tool sends the checkout's tracked files, its untracked files that git
does not ignore, a ``shared/`` folder inside it, and the paths named in
``carry``, up to 64 MiB, and it counts directory entries, not only bytes: a
zarr folder of 380 small episodes (about 30,000 entries, about 70 MB of files)
counted as about 180 MiB. :data:`ENTRY_BYTES` is that cost per entry (file,
folder or link), (180 MiB - 70 MB) / 30,000 rounded up to 4 KiB; the check
charges every entry that and its size.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

#: what the device tool takes (README of the device tool: the working tree that travels)
LIMIT_BYTES = 64 * 2**20
#: the charge for one directory entry (see the module docstring)
ENTRY_BYTES = 4096
#: carry: at most this many paths of at most this many characters
MAX_CARRY_PATHS = 8
MAX_CARRY_CHARS = 200


@dataclass
class Tally:
    """Entries and bytes of one part of what travels."""

    files: int = 0
    dirs: int = 0
    links: int = 0
    bytes: int = 0
    largest: list[tuple[int, str]] = field(default_factory=list)

    @property
    def entries(self) -> int:
        return self.files + self.dirs + self.links

    @property
    def charged(self) -> int:
        """Bytes as the limit sees them: sizes plus :data:`ENTRY_BYTES` per entry."""
        return self.bytes + ENTRY_BYTES * self.entries

    def add(self, other: Tally) -> Tally:
        return Tally(self.files + other.files, self.dirs + other.dirs,
                     self.links + other.links, self.bytes + other.bytes,
                     sorted(self.largest + other.largest, reverse=True)[:5])


@dataclass
class TravelReport:
    tree: Tally
    carry: Tally
    carry_paths: list[str]
    problems: list[str]

    @property
    def total(self) -> Tally:
        return self.tree.add(self.carry)

    @property
    def ok(self) -> bool:
        return not self.problems and self.total.charged <= LIMIT_BYTES

    def text(self) -> str:
        def line(name: str, t: Tally) -> str:
            return (f"{name:<6} {t.files:>7} files {t.dirs:>6} folders {t.links:>4} links "
                    f"{t.bytes / 2**20:>8.2f} MiB in files, {t.charged / 2**20:>8.2f} MiB "
                    "charged")

        tot = self.total
        out = [line("tree", self.tree), line("carry", self.carry), line("total", tot),
               f"limit {LIMIT_BYTES / 2**20:.0f} MiB: "
               + ("fits" if self.ok else "REFUSED")
               + f" ({tot.charged} of {LIMIT_BYTES} bytes, {tot.entries} entries; "
               f"carry: {' '.join(self.carry_paths) or '(none)'})"]
        out += [f"  largest: {size / 2**20:.2f} MiB {path}" for size, path in tot.largest]
        out += [f"  problem: {p}" for p in self.problems]
        return "\n".join(out)


def _git_files(root: Path) -> list[str]:
    """Tracked and untracked-not-ignored paths of the checkout at ``root``."""
    out = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--cached", "--others",
                          "--exclude-standard"], check=True, capture_output=True).stdout
    return sorted({p for p in out.decode().split("\0") if p})


def _count(root: Path, rels: Iterable[str], tally: Tally, seen_dirs: set[str]) -> None:
    """Count the entries ``rels`` (relative to root) and their parent folders."""
    for rel in rels:
        path = root / rel
        try:
            st = path.lstat()
        except FileNotFoundError:  # tracked but deleted here: does not travel
            continue
        for parent in PurePosixPath(rel).parents:
            key = parent.as_posix()
            if key != "." and key not in seen_dirs:
                seen_dirs.add(key)
                tally.dirs += 1
        if path.is_symlink():
            tally.links += 1
        elif path.is_dir():  # a submodule's folder, or a walked one
            if rel not in seen_dirs:
                seen_dirs.add(rel)
                tally.dirs += 1
        else:
            tally.files += 1
            tally.bytes += st.st_size
            tally.largest = sorted(tally.largest + [(st.st_size, rel)], reverse=True)[:5]


def _walk(root: Path, rel: str) -> list[str]:
    """``rel`` and everything under it, links not followed."""
    top = root / rel
    if top.is_symlink() or not top.is_dir():
        return [rel]
    found = [rel]
    for base, dirs, files in os.walk(top):
        brel = Path(base).relative_to(root).as_posix()
        found += [f"{brel}/{d}" for d in dirs] + [f"{brel}/{f}" for f in files]
    return found


def measure(root: Path, carry: list[str]) -> TravelReport:
    """Count what a device call from the checkout at ``root`` with ``carry`` sends."""
    root = Path(root).resolve()
    problems = []
    if len(carry) > MAX_CARRY_PATHS:
        problems.append(f"{len(carry)} carry paths; the tool takes at most {MAX_CARRY_PATHS}")
    tree, seen = Tally(), set()
    files = _git_files(root)
    if (root / "shared").is_dir():
        files = sorted(set(files) | set(_walk(root, "shared")))
    _count(root, files, tree, seen)
    carried = Tally()
    for c in carry:
        rel = PurePosixPath(c).as_posix().strip("/")
        if len(c) > MAX_CARRY_CHARS:
            problems.append(f"carry path {c!r} is longer than {MAX_CARRY_CHARS} characters")
        if not (root / rel).exists():
            problems.append(f"carry path {c!r} does not exist under {root}")
            continue
        _count(root, [p for p in _walk(root, rel) if p not in seen], carried, seen)
    return TravelReport(tree, carried, list(carry), problems)
