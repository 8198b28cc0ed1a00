"""Pinned benchmark splits: a versioned file of episode ids and content checksums.

A leaderboard is only comparable if every entry was scored on the same scenes.
A split file pins them: the episode ids of the benchmark's test set, each with
the content checksum the dataset's manifest records for it (a hash of the
episode's arrays, written by the shard writer), the number of benchmark points
per scene and the rule that picks them. ``pz bench split`` writes one from a
dataset; ``pz bench run`` and ``pz bench score`` take ``--split-file`` and
refuse a dataset that does not hold every pinned episode with the same content,
listing each episode that is missing or differs. ``samples`` pins S, the
samples per scene every entry is scored with (a file without it pins the
benchmark's default, 10).

File layout (JSON)::

    {"split_version": "1", "name": "pointzero-test", "split": "test",
     "num_points": 2048, "samples": 10, "points_rule": "crc32-episode-id-v1",
     "hash": "<sha256 over the sorted id:checksum lines>",
     "episodes": [{"episode_id": "...", "checksum": "...", "category": "..."}, ...]}

``num_points`` is a positive integer (each scene scores ``min(num_points, tracked
points)`` of its points) or the string ``"all"`` (:data:`ALL_POINTS`: every tracked
point, so N differs from scene to scene: thousands to tens of thousands at 224^2).
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from collections.abc import Iterable
from typing import Any

import numpy as np

from benchmarks.jsonfile import load_json_naming_key, read_json_file
from pz_dataset.errors import FormatError, UntrustedInputError, UsageError
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.view import DatasetView
from pz_dataset.summary import empty_selection_message
from pz_dataset.untrusted import MAX_ID_LENGTH, check_id

__all__ = ["ALL_POINTS", "DEFAULT_NUM_POINTS", "DEFAULT_SAMPLES", "MAX_SPLIT_FILE_BYTES",
           "POINTS_RULE", "SPLIT_FILE_VERSION", "SplitFileError", "SplitMismatchError",
           "benchmark_points", "check_num_points", "entries_hash", "load_split_file",
           "make_split_file", "match_dataset", "resolve_num_points", "scene_points",
           "split_hash", "write_split_file"]

SPLIT_FILE_VERSION = "1"
#: name of the rule of :func:`benchmark_points` (recorded in split and predictions files)
POINTS_RULE = "crc32-episode-id-v1"
#: S pinned by a split file that names none (the paper's 10 samples per scene)
DEFAULT_SAMPLES = 10
#: benchmark points per scene, unless a split file pins another count
DEFAULT_NUM_POINTS = 2048
#: ``num_points`` that scores every tracked point of each scene (``--num-points all``)
ALL_POINTS = "all"
#: largest split file read [bytes] (about 150 bytes per pinned episode)
MAX_SPLIT_FILE_BYTES = 64 << 20


class SplitFileError(FormatError, ValueError):
    """A split file that cannot be used (unreadable, wrong version, inconsistent)."""


class SplitMismatchError(UsageError, ValueError):
    """A dataset that does not hold the pinned split; ``problems`` lists every difference."""

    def __init__(self, where: str, problems: list[str]):
        self.problems = problems
        shown = "\n  ".join(problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        super().__init__(f"{where} does not match the pinned split "
                         f"({len(problems)} problems):\n  {shown}{more}")


def check_num_points(value: Any, where: str = "num_points") -> int | str:
    """``value`` if it is a benchmark point count: an integer >= 1 or :data:`ALL_POINTS`.

    Raises:
        ValueError: anything else (a bool, 0, a float, another string), naming ``where``.
    """
    if value == ALL_POINTS and isinstance(value, str):
        return ALL_POINTS
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{where} must be a positive integer, not {value!r:.40} (or "
                         f"{ALL_POINTS!r}: every tracked point)")
    return value


def resolve_num_points(num_points: int | str | None,
                       split_file: dict[str, Any] | None) -> int | str:
    """The benchmark points per scene of a run: the split file's when it pins a split,
    else ``num_points``, else :data:`DEFAULT_NUM_POINTS`.

    Raises:
        ValueError: ``num_points`` is not a point count (:func:`check_num_points`), or
            differs from the count the split file pins (scoring 2,048 points of a split
            pinned with ``all``, or the reverse, would compare other scenes).
    """
    if num_points is not None:
        num_points = check_num_points(num_points)
    if split_file is None:
        return DEFAULT_NUM_POINTS if num_points is None else num_points
    pinned = check_num_points(split_file["num_points"])
    if num_points is not None and num_points != pinned:
        raise ValueError(f"num_points={num_points}, but split file {split_file['name']!r} "
                         f"pins num_points={pinned}; leave --num-points out to use the "
                         "file's, or pin another split (pz bench split --num-points)")
    return pinned


def scene_points(n_available: int, num_points: int | str) -> int:
    """N, the benchmark points of a scene that tracks ``n_available`` points:
    ``min(num_points, n_available)``, or all of them for :data:`ALL_POINTS`."""
    return n_available if num_points == ALL_POINTS else min(n_available, int(num_points))


def benchmark_points(episode_id: str, n_available: int, num_points: int | str) -> np.ndarray:
    """The scene's benchmark point indices (rule :data:`POINTS_RULE`): a subset seeded
    by the episode id, the same for every model; every point, in stored order, when
    ``num_points`` is :data:`ALL_POINTS` or at least ``n_available``."""
    rng = np.random.default_rng(zlib.crc32(episode_id.encode()))
    if scene_points(n_available, num_points) == n_available:
        return np.arange(n_available)
    return np.sort(rng.choice(n_available, num_points, replace=False))


def split_hash(pairs: Iterable[tuple[str, str]]) -> str:
    """sha256 over the sorted (episode id, content checksum) pairs of a split."""
    h = hashlib.sha256()
    for episode_id, checksum in sorted(pairs):
        h.update(f"{episode_id}:{checksum}\n".encode())
    return h.hexdigest()


def entries_hash(entries: Iterable[ManifestEntry]) -> str:
    """:func:`split_hash` of manifest entries."""
    return split_hash((e.episode_id, e.checksum) for e in entries)


def make_split_file(dataset: DatasetView, *, split: str = "test", name: str | None = None,
                    num_points: int | str = DEFAULT_NUM_POINTS,
                    samples: int = DEFAULT_SAMPLES) -> dict[str, Any]:
    """A split file pinning the episodes of ``split`` ("all" for every episode),
    the benchmark points per scene (an integer, or :data:`ALL_POINTS`) and S, the
    samples per scene."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    num_points = check_num_points(num_points)  # 0 once pinned a split that scores no point
    view = dataset if split == "all" else dataset.filter(split=split)
    entries = sorted(view.entries, key=lambda e: e.episode_id)
    if not entries:
        raise ValueError(empty_selection_message(
            dataset.url, f"split {split!r}", dataset.entries,
            fix="pass --split with a split that has episodes, or --split all"))
    missing = [e.episode_id for e in entries if not e.checksum]
    if missing:
        raise ValueError(f"{dataset.url}: {len(missing)} episodes have no content checksum "
                         f"in the manifest (first: {missing[0]}); cannot pin them")
    return {"split_version": SPLIT_FILE_VERSION, "name": name or f"pointzero-{split}",
            "split": split, "num_points": num_points, "samples": int(samples),
            "points_rule": POINTS_RULE,
            "hash": entries_hash(entries),
            "episodes": [{"episode_id": e.episode_id, "checksum": e.checksum,
                          "category": e.category} for e in entries]}


def write_split_file(split_file: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """Write a split file atomically; returns where."""
    from pz_dataset.io.layout import Location

    text = os.fspath(out)
    parent, _, fname = text.rpartition("/")
    Location(parent or ".").write_text_atomic(json.dumps(split_file, indent=1) + "\n", fname)
    return text


def _read_split_json(where: str) -> Any:
    """The parsed JSON of a split file, a local path (no link followed, no special
    file) or an fsspec URL, read up to :data:`MAX_SPLIT_FILE_BYTES`."""
    try:
        if "://" not in where or where.startswith("file://"):
            return read_json_file(where.removeprefix("file://"), MAX_SPLIT_FILE_BYTES,
                                  "split file")
        import fsspec

        with fsspec.open(where, "rb") as f:
            raw = f.read(MAX_SPLIT_FILE_BYTES + 1)
    except UntrustedInputError as exc:
        raise SplitFileError(str(exc)) from None
    except OSError as exc:
        raise SplitFileError(f"{where}: cannot read split file ({exc})") from None
    if len(raw) > MAX_SPLIT_FILE_BYTES:
        raise SplitFileError(f"{where}: more than {MAX_SPLIT_FILE_BYTES:,} bytes; not a "
                             "split file")
    try:
        return load_json_naming_key(raw, where)
    except UntrustedInputError as exc:
        raise SplitFileError(str(exc)) from None


def _count(data: dict[str, Any], key: str, where: str) -> int:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SplitFileError(f"{where}: {key} must be a positive integer, not {value!r:.40}")
    return value


def load_split_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a split file: version, every field's type, the episode ids (the
    id rule of :func:`pz_dataset.untrusted.check_id`), duplicates and its own hash.

    The file is untrusted: JSON through :func:`pz_dataset.untrusted.load_json`
    (bounded nesting, 64-bit integers, no NaN), at most
    :data:`MAX_SPLIT_FILE_BYTES`, a local file read without following a link.

    Raises:
        SplitFileError: unreadable, or a field missing or of the wrong type or
            range; the message names the file and the field.
    """
    where = os.fspath(path)
    data = _read_split_json(where)
    if not isinstance(data, dict):
        raise SplitFileError(f"{where}: not a split file (a JSON object is expected)")
    version = data.get("split_version")
    if version != SPLIT_FILE_VERSION:
        raise SplitFileError(f"{where}: split_version {version!r:.40} is not supported "
                             f"(this toolkit reads {SPLIT_FILE_VERSION!r})")
    for key in ("name", "split", "num_points", "points_rule", "hash", "episodes"):
        if key not in data:
            raise SplitFileError(f"{where}: missing field {key!r}")
    for key in ("name", "split", "hash"):
        value = data[key]
        if not isinstance(value, str) or not value or len(value) > MAX_ID_LENGTH \
                or not value.isprintable():
            raise SplitFileError(f"{where}: {key} must be a string of 1 to {MAX_ID_LENGTH} "
                                 f"printable characters, not {value!r:.40}")
    if data["points_rule"] != POINTS_RULE:
        raise SplitFileError(f"{where}: points_rule {data['points_rule']!r:.40} is not "
                             f"{POINTS_RULE!r}; scenes would not match")
    try:
        check_num_points(data["num_points"], f"{where}: num_points")
    except ValueError as exc:
        raise SplitFileError(str(exc)) from None
    data.setdefault("samples", DEFAULT_SAMPLES)
    _count(data, "samples", where)
    eps = data["episodes"]
    if not isinstance(eps, list) or not eps:
        raise SplitFileError(f"{where}: episodes must be a non-empty list of "
                             f"{{episode_id, checksum}} objects")
    for i, e in enumerate(eps):
        if not (isinstance(e, dict) and isinstance(e.get("checksum"), str)
                and isinstance(e.get("category", ""), str)):
            raise SplitFileError(f"{where}: episodes[{i}] must be an object with a string "
                                 "episode_id and checksum (and category)")
        try:
            check_id(e.get("episode_id"), f"{where}: episodes[{i}]")
        except UntrustedInputError as exc:
            raise SplitFileError(str(exc)) from None
    ids = [e["episode_id"] for e in eps]
    if len(set(ids)) != len(ids):
        raise SplitFileError(f"{where}: duplicate episode ids")
    if split_hash((e["episode_id"], e["checksum"]) for e in eps) != data["hash"]:
        raise SplitFileError(f"{where}: hash does not match its episodes (edited file?)")
    return data


def match_dataset(split_file: dict[str, Any], dataset: DatasetView) -> list[ManifestEntry]:
    """The dataset's manifest entries of the pinned episodes, in the file's order.

    Raises :class:`SplitMismatchError` listing every pinned episode that is
    missing from the dataset or whose content checksum differs."""
    by_id = {e.episode_id: e for e in dataset.entries}
    problems, entries = [], []
    for pinned in split_file["episodes"]:
        eid = pinned["episode_id"]
        entry = by_id.get(eid)
        if entry is None:
            problems.append(f"episode {eid}: not in the dataset")
        elif entry.checksum != pinned["checksum"]:
            problems.append(f"episode {eid}: content differs (checksum "
                            f"{entry.checksum[:12]}, pinned "
                            f"{pinned['checksum'][:12]})")
        else:
            entries.append(entry)
    if problems:
        raise SplitMismatchError(f"{dataset.url} (split file {split_file['name']!r})", problems)
    return entries
