"""TAPVid-3D's own folder layout: source subfolders and split lists.

tapnet's evaluation script (``tapnet/tapvid3d/evaluation/evaluate_model.py`` in
google-deepmind/tapnet) is given a root folder with one subfolder per data source
(its own are ``adt``, ``pstudio`` and ``drivetrack``) holding one ``.npz`` clip per
video, and a predictions folder with the same subfolders and file names. For each
source it scores the clips that one of its two split lists names (``minival``, or
``full_eval`` with ``--use_minival=False``): per source, two disjoint lists of file
names, kept in tapnet as the Python constants ``MINIVAL_FILES`` and
``FULL_EVAL_FILES`` of ``tapnet/tapvid3d/splits/tapvid3d_splits.py``. It averages the
metrics over the clips of a source, then over the sources.

``pz convert --to tapvid3d --layout tapnet`` writes that tree, with the split lists
as a JSON file beside the sources (tapnet's lists are code; ours are data)::

    OUT/
      splits.json                     {"version": 1,
                                       "minival":   {source: [file name, ...], ...},
                                       "full_eval": {source: [file name, ...], ...}}
      deformable/<episode_id>.npz     one clip per episode (pz_dataset.tapvid3d),
      articulated/<episode_id>.npz    in the folder of the episode's category:
      rigid/<episode_id>.npz          the category is the source

Each source's ``minival`` list holds its first ``minival_size`` clips (default
:data:`MINIVAL_SIZE`, tapnet's 50 per source) in the dataset's episode order and
``full_eval`` the rest, so the lists are disjoint, as tapnet's are. The lists name
the clips the conversion wrote; clips an earlier run left in the folders stay on disk
and are in no list. Every clip is written atomically, and ``splits.json`` last
(atomically too): a file a list names is complete.

:func:`read_splits` reads such a file back as an untrusted file (no link followed,
size bounded, every source and file name checked before it becomes a path), and
:func:`split_files` gives the clips of one split.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from pz_dataset.errors import FormatError
from pz_dataset.files import write_text_atomic
from pz_dataset.untrusted import (
    InvalidName,
    UntrustedInputError,
    check_id,
    load_json,
    path_inside,
    read_no_follow,
)

__all__ = ["LAYOUTS", "MINIVAL_SIZE", "SPLITS_FILE", "TAPNET_SPLITS", "SplitLists",
           "TapnetLayoutError", "assign_splits", "clip_paths", "read_splits", "split_files",
           "write_splits"]

#: ``--layout`` values: one folder of clips, or tapnet's source folders and split lists
LAYOUTS = ("flat", "tapnet")
#: the split lists' file in the root of a tapnet layout
SPLITS_FILE = "splits.json"
#: tapnet's split names, in the order its evaluation offers them
TAPNET_SPLITS = ("minival", "full_eval")
#: clips per source in ``minival``: tapnet's minival holds 50 of each of its sources
MINIVAL_SIZE = 50
#: the version of ``splits.json`` this module writes
SPLITS_VERSION = 1
#: the largest ``splits.json`` read (tapnet's 4,569 names take about 250 kB)
MAX_SPLITS_BYTES = 64 << 20
_SUFFIX = ".npz"


class TapnetLayoutError(FormatError, ValueError):
    """A folder is not in tapnet's layout, or its ``splits.json`` is malformed;
    ``problems`` lists each problem (one, or every one :func:`split_files` found)."""

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = problems if problems is not None else [message]


@dataclass(frozen=True)
class SplitLists:
    """The split lists of a tapnet layout: split -> source -> file names.

    Attributes:
        lists: ``{"minival": {source: (file, ...)}, "full_eval": {...}}``; the two
            lists of a source are disjoint.
    """

    lists: Mapping[str, Mapping[str, tuple[str, ...]]]

    @property
    def sources(self) -> tuple[str, ...]:
        """Every source either list names, sorted."""
        return tuple(sorted({s for by in self.lists.values() for s in by}))

    def files(self, split: str, source: str) -> tuple[str, ...]:
        """The file names of ``source`` in ``split`` (empty where none)."""
        if split not in TAPNET_SPLITS:
            raise ValueError(f"unknown split {split!r}; choose one of "
                             f"{', '.join(TAPNET_SPLITS)}")
        return self.lists[split].get(source, ())

    def to_json(self) -> dict:
        return {"version": SPLITS_VERSION,
                **{split: {s: list(names) for s, names in sorted(self.lists[split].items())}
                   for split in TAPNET_SPLITS}}


def assign_splits(names_by_source: Mapping[str, Iterable[str]], *,
                  minival_size: int = MINIVAL_SIZE) -> SplitLists:
    """Split lists for clips grouped by source, in their order: the first
    ``minival_size`` of each source go to ``minival``, the rest to ``full_eval``."""
    if minival_size < 0:
        raise ValueError(f"minival_size must be >= 0, got {minival_size}")
    lists: dict[str, dict[str, tuple[str, ...]]] = {s: {} for s in TAPNET_SPLITS}
    for source, names in names_by_source.items():
        names = tuple(names)
        if len(set(names)) != len(names):
            raise ValueError(f"source {source!r} names a clip twice")
        lists["minival"][source] = names[:minival_size]
        lists["full_eval"][source] = names[minival_size:]
    return SplitLists(MappingProxyType({k: MappingProxyType(v) for k, v in lists.items()}))


def clip_paths(root: str | os.PathLike[str], source_of: Mapping[str, str],
               suffix: str = _SUFFIX) -> dict[str, Path]:
    """Where each episode's clip goes in a tapnet layout at ``root``: episode id ->
    ``root/<source>/<episode_id><suffix>``, every path checked before anything is
    written. Source names and ids come from an untrusted dataset: each must be a
    valid id, and neither a source folder nor a clip may be a symbolic link.

    Raises:
        InvalidName: a name that could be a path, or an existing link.
    """
    base = Path(root)
    out = {}
    for episode_id, source in source_of.items():
        check_id(source, f"--out {base}", "source (category)")
        folder = path_inside(base, source)
        name = check_id(episode_id, f"--out {base}") + suffix
        out[episode_id] = path_inside(folder, name)
    return out


def write_splits(root: str | os.PathLike[str], lists: SplitLists) -> Path:
    """Write ``root/splits.json`` atomically (never through a link); returns its path."""
    import json

    target = path_inside(Path(root), SPLITS_FILE)
    return write_text_atomic(target, json.dumps(lists.to_json(), indent=1) + "\n",
                             fsync=True)


def _names(value: object, where: str, what: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise TapnetLayoutError(f"{where}: {what} must be a list of file names, got "
                                f"{type(value).__name__}")
    for name in value:
        try:
            check_id(name, where, f"{what}: file name")
        except InvalidName as exc:
            raise TapnetLayoutError(str(exc)) from None
        if not name.endswith(_SUFFIX):
            raise TapnetLayoutError(f"{where}: {what}: file name {name!r} must end with "
                                    f"{_SUFFIX}")
    return tuple(value)


def read_splits(root: str | os.PathLike[str]) -> SplitLists:
    """The split lists of the tapnet layout at ``root``, an untrusted folder.

    The file is read without following a link and up to :data:`MAX_SPLITS_BYTES`;
    it must be a JSON object with a ``minival`` and a ``full_eval`` object, each
    mapping source names (valid ids) to lists of file names (valid ids ending in
    ``.npz``); a name twice in one source (in either list) is refused. Other keys
    are ignored; a ``version`` above :data:`SPLITS_VERSION` is refused.

    Raises:
        TapnetLayoutError: no ``splits.json``, a link, too large, malformed; the
            file and the field named.
    """
    where = os.path.join(os.fspath(root), SPLITS_FILE)
    try:
        data = read_no_follow(root, SPLITS_FILE, MAX_SPLITS_BYTES)
    except FileNotFoundError:
        raise TapnetLayoutError(f"{where}: missing (a folder in tapnet's layout has its "
                                f"split lists there; write one with pz convert --to "
                                f"tapvid3d --layout tapnet)") from None
    except UntrustedInputError as exc:
        raise TapnetLayoutError(f"{os.fspath(root)}/{exc}") from None
    try:
        doc = load_json(data, where)
    except UntrustedInputError as exc:
        raise TapnetLayoutError(str(exc)) from None
    if not isinstance(doc, dict):
        raise TapnetLayoutError(f"{where}: must be a JSON object, got {type(doc).__name__}")
    version = doc.get("version", SPLITS_VERSION)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise TapnetLayoutError(f"{where}: version must be a positive integer, got {version!r}")
    if version > SPLITS_VERSION:
        raise TapnetLayoutError(f"{where}: version {version} is newer than this toolkit "
                                f"reads ({SPLITS_VERSION}); update the toolkit")
    lists: dict[str, dict[str, tuple[str, ...]]] = {}
    for split in TAPNET_SPLITS:
        by_source = doc.get(split)
        if not isinstance(by_source, dict):
            raise TapnetLayoutError(f"{where}: {split!r} must be an object mapping sources "
                                    f"to file names, got {type(by_source).__name__}")
        lists[split] = {}
        for source, names in by_source.items():
            try:
                check_id(source, where, f"{split}: source")
            except InvalidName as exc:
                raise TapnetLayoutError(str(exc)) from None
            lists[split][source] = _names(names, where, f"{split}.{source}")
    for source in {s for by in lists.values() for s in by}:
        seen: dict[str, str] = {}
        for split in TAPNET_SPLITS:
            for name in lists[split].get(source, ()):
                if name in seen:
                    raise TapnetLayoutError(f"{where}: {source}/{name} is listed twice "
                                            f"({seen[name]} and {split})")
                seen[name] = split
    return SplitLists(MappingProxyType({k: MappingProxyType(v) for k, v in lists.items()}))


def split_files(root: str | os.PathLike[str], split: str,
                sources: Iterable[str] | None = None) -> dict[str, list[Path]]:
    """The clips of ``split`` in the tapnet layout at ``root``: source -> paths, in the
    lists' order, for ``sources`` (default: every source the lists name).

    Each source folder must be a folder, not a link; each listed clip must exist as a
    regular file (its contents are checked by :func:`pz_dataset.tapvid3d.read_npz`).

    Raises:
        TapnetLayoutError: a source not in the lists or without clips in ``split``, a
            missing or linked folder or clip; every one listed.
    """
    lists = read_splits(root)
    if split not in TAPNET_SPLITS:
        raise TapnetLayoutError(f"unknown split {split!r}; choose one of "
                                f"{', '.join(TAPNET_SPLITS)}")
    wanted = list(dict.fromkeys(lists.sources if sources is None else sources))  # once each
    if not wanted:
        raise TapnetLayoutError(f"{os.fspath(root)}: {SPLITS_FILE} names no source")
    base = Path(root)
    problems: list[str] = []
    out: dict[str, list[Path]] = {}
    for source in wanted:
        if source not in lists.sources:
            problems.append(f"source {source!r} is in no split list (they name "
                            f"{', '.join(lists.sources) or 'no source'})")
            continue
        names = lists.files(split, source)
        if not names:
            problems.append(f"source {source!r} has no clip in {split}")
            continue
        folder = base / source
        try:
            st = os.lstat(folder)
        except FileNotFoundError:
            problems.append(f"{folder}: missing")
            continue
        if not stat.S_ISDIR(st.st_mode):
            problems.append(f"{folder}: not a folder (links are not followed)")
            continue
        paths = []
        for name in names:
            try:
                st = os.lstat(folder / name)
            except FileNotFoundError:
                problems.append(f"{folder / name}: listed in {split} but missing")
                continue
            if not stat.S_ISREG(st.st_mode):
                problems.append(f"{folder / name}: not a regular file (links are not "
                                "followed)")
                continue
            paths.append(folder / name)
        out[source] = paths
    if problems:
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more"
                                           if len(problems) > 5 else "")
        raise TapnetLayoutError(f"{base}: {len(problems)} problem(s): {shown}", problems)
    return out
