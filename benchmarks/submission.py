"""Leaderboard submissions: the predictions file, its validation and its scoring.

A predictions file is a zarr v3 group (a folder, or a URL fsspec reaches)::

    predictions.zarr/
      zarr.json                 attributes: pz_predictions_version, card, samples,
                                num_points, points_rule, split, episode_ids
      tracks/<episode_id>       float32 (S, T, N, 3) [m]: S samples of the tracks
                                of the scene's N benchmark points, frames 0..T-1

The points of an episode are its benchmark points in the harness's order
(:func:`benchmarks.splits.benchmark_points`, what
:func:`benchmarks.harness.benchmark_scenes` hands out); frame 0 must be the
observed points themselves, which is how a wrong point order is caught. The
model card names the entry (``name``), its parameter count (``parameters``),
its training data (``training_data``) and where its code is (``code``).

A predictions file is untrusted: :func:`score_predictions` reads it through
:mod:`benchmarks.untrusted` (no link followed, an allow-list of codecs, every
size bounded by the split), never through zarr, and nothing in it executes (JSON
and raw float32 bytes only). It checks the whole file before any scoring result
exists and raises :class:`SubmissionError` with every problem it found; a
results file is written only for a valid submission.
"""

from __future__ import annotations

import logging
import os
import re
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import zarr

from benchmarks.harness import (
    ScenePool,
    assemble_results,
    benchmark_scenes,
    model_samples,
    prediction_problems,
    select_entries,
    split_header,
)
from benchmarks.names import entry_name_problem
from benchmarks.splits import (
    DEFAULT_SAMPLES,
    POINTS_RULE,
    check_num_points,
    resolve_num_points,
    scene_points,
)
from benchmarks.untrusted import StoreError, UntrustedStore, check_array_meta
from pz_dataset.errors import UntrustedInputError
from pz_dataset.io.layout import TMP_PREFIX, Location
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.zarr_store import store_for

log = logging.getLogger(__name__)

__all__ = ["BENCHMARK_SAMPLES", "CARD_FIELDS", "FRAME0_TOLERANCE_M", "MAX_CHUNKS",
           "PREDICTIONS_VERSION", "PredictionsWriter", "SubmissionError", "check_card",
           "frame0_problems", "predictions_sha256", "resolve_samples", "score_predictions",
           "write_model_predictions"]

PREDICTIONS_VERSION = "1"
#: model card fields and their types
CARD_FIELDS = {"name": str, "parameters": int, "training_data": str, "code": str}
#: frame 0 must match the observed points: median distance per sample at most this [m]
FRAME0_TOLERANCE_M = 0.01
#: S, samples per scene, unless a split file pins another count (the paper's S = 10)
BENCHMARK_SAMPLES = DEFAULT_SAMPLES
#: chunks per predictions array at most (the writer writes one)
MAX_CHUNKS = 64
_TRACKS = "tracks"
#: bytes of an array's zarr.json at most
_ARRAY_META_BYTES = 1 << 16


class SubmissionError(UntrustedInputError):
    """A malformed predictions file; ``problems`` lists every problem found."""

    def __init__(self, where: str, problems: list[str]):
        self.where, self.problems = where, problems
        shown = "\n  ".join(problems[:100])
        more = f"\n  ... and {len(problems) - 100} more" if len(problems) > 100 else ""
        super().__init__(f"{where}: submission rejected, {len(problems)} problem"
                         f"{'s' if len(problems) != 1 else ''}:\n  {shown}{more}")


class _Problems:
    """The problems found in a predictions file, one line per root cause.

    A problem of one scene is filed under a key (its text with the episode id left
    out and the numbers blanked, or a key the caller gives, e.g. the axes a shape
    differs in): the same problem on many scenes is one line, naming the first
    scene and the count, not one line per scene. Other problems are kept as they
    come. ``len`` counts every problem filed (so "any problem yet" is ``if problems``).
    """

    def __init__(self) -> None:
        self._lines: list[str | tuple[Any, ...]] = []
        self._groups: dict[tuple[Any, ...], list[tuple[str, str]]] = {}
        self._causes: dict[tuple[Any, ...], str] = {}
        self._count = 0

    def __len__(self) -> int:
        return self._count

    def append(self, text: str) -> None:
        self._lines.append(text)
        self._count += 1

    def extend(self, texts: list[str]) -> None:
        for text in texts:
            self.append(text)

    def cause(self, text: str, key: tuple[Any, ...]) -> None:
        """A problem of the whole file that explains the scene problems filed under
        ``key`` (a declared ``samples`` of another S explains arrays whose samples axis
        differs): those are told on its line, not on one of their own."""
        self._causes[("scene", *key)] = text
        self._lines.append(("cause", *key))
        self._groups.setdefault(("scene", *key), [])
        self._count += 1

    def scene(self, eid: str, text: str, key: tuple[Any, ...] | None = None) -> None:
        """File ``text`` (without the ``episode ID:`` prefix) as a problem of ``eid``."""
        key = ("scene", *(key if key is not None else (re.sub(r"\d+(\.\d+)?", "#", text),)))
        if key not in self._groups:
            self._groups[key] = []
        if key not in self._causes and key not in self._lines:
            self._lines.append(key)
        self._groups[key].append((eid, text))
        self._count += 1

    def lines(self, num_scenes: int) -> list[str]:
        out = []
        for line in self._lines:
            if isinstance(line, str):
                out.append(line)
                continue
            if line[0] == "cause":
                key = ("scene", *line[1:])
                text, found = self._causes[key], self._groups[key]
                if found:
                    text += (f"; so the arrays of {len(found)} of {num_scenes} scenes have "
                             f"the wrong shape too (first: episode {found[0][0]}: "
                             f"{found[0][1]})")
                out.append(text)
                continue
            found = self._groups[line]
            eid, text = found[0]
            more = ""
            if len(found) > 1:
                others = ", ".join(e for e, _ in found[1:4]) + (", ..." if len(found) > 4 else "")
                more = (f" (the same problem in {len(found) - 1} more scene"
                        f"{'s' if len(found) > 2 else ''}, {len(found)} of {num_scenes}: "
                        f"{others})")
            out.append(f"episode {eid}: {text}{more}")
        return out


def check_card(card: Any) -> list[str]:
    """Problems with a model card; [] when it has every field with the right type and
    its ``name`` is an acceptable entry name (:mod:`benchmarks.names`: at most
    :data:`benchmarks.names.MAX_NAME_LENGTH` characters, no control characters)."""
    if card is None:
        return ["card: missing"]
    if not isinstance(card, dict):
        shown = repr(card) if len(repr(card)) <= 40 else repr(card)[:37] + "..."
        return [f"card: must be a JSON object with the fields {', '.join(CARD_FIELDS)}; "
                f"got {type(card).__name__} {shown}"]
    out = []
    for key, typ in CARD_FIELDS.items():
        value = card.get(key)
        if value is None:
            out.append(f"card: missing field {key!r}")
        elif not isinstance(value, typ) or isinstance(value, bool):
            out.append(f"card: {key!r} must be {typ.__name__}, got {type(value).__name__}")
        elif typ is str and not value.strip():
            out.append(f"card: {key!r} is empty")
        elif typ is int and value < 0:
            out.append(f"card: {key!r} is negative")
        elif key == "name" and (problem := entry_name_problem(value)):
            out.append(f"card: 'name' {problem}")
    return out


class PredictionsWriter:
    """Writes a predictions file; it becomes visible only when :meth:`close` succeeds.

    Everything goes to a temporary sibling folder that is renamed onto ``out`` at
    the end (an existing ``out`` is replaced only then); an exception inside a
    ``with`` block leaves no file behind.

    Args:
        out: the predictions folder to write (a path or fsspec URL).
        card: model card (see :data:`CARD_FIELDS`).
        samples: S, the number of samples per scene.
        num_points: the benchmark's points per scene (the split's): an integer, or
            ``"all"`` (every tracked point; N then differs between scenes).
        split: the split name, recorded for the reader.
    """

    def __init__(self, out: str | os.PathLike[str], card: dict[str, Any], *, samples: int,
                 num_points: int | str, split: str = "test"):
        problems = check_card(card)
        if problems:
            raise ValueError("; ".join(problems))
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        num_points = check_num_points(num_points)
        text = os.fspath(out).rstrip("/")
        parent, _, self._name = text.rpartition("/")
        self._loc = Location(parent or ".")
        self._tmp = f"{TMP_PREFIX}{uuid.uuid4().hex[:8]}-{self._name}"
        self._loc.fs.makedirs(self._loc.root, exist_ok=True)
        self._root = zarr.open_group(store_for(self._loc, self._tmp, read_only=False),
                                     mode="w", zarr_format=3)
        self._tracks = self._root.create_group(_TRACKS)
        self.samples, self.num_points, self.split = samples, num_points, split
        self.card = dict(card)
        self.episode_ids: list[str] = []
        self.out = text

    def add(self, episode_id: str, tracks: Any) -> None:
        """Store S samples (S, T, N, 3) [m] of one scene (cast to float32)."""
        if episode_id in self.episode_ids:
            raise ValueError(f"episode {episode_id} added twice")
        arr = np.asarray(tracks)
        if arr.ndim != 4 or arr.shape[0] != self.samples or arr.shape[-1] != 3:
            raise ValueError(f"episode {episode_id}: tracks of shape {arr.shape}, expected "
                             f"({self.samples}, T, N, 3)")
        arr = arr.astype(np.float32)
        a = self._tracks.create_array(episode_id, shape=arr.shape, dtype="float32",
                                      chunks=arr.shape,
                                      compressors=[zarr.codecs.BloscCodec(
                                          cname="zstd", clevel=3, shuffle="shuffle",
                                          typesize=4)])
        a[...] = arr
        self.episode_ids.append(episode_id)

    def close(self) -> str:
        """Write the attributes and move the file into place; returns its path."""
        self._root.attrs.update({
            "pz_predictions_version": PREDICTIONS_VERSION, "card": self.card,
            "samples": self.samples, "num_points": self.num_points,
            "points_rule": POINTS_RULE, "split": self.split,
            "episode_ids": list(self.episode_ids)})
        final = self._loc.join(self._name)
        if self._loc.fs.exists(final):
            old = self._loc.join(f"{TMP_PREFIX}{uuid.uuid4().hex[:8]}-old-{self._name}")
            self._loc.rename_dir(final, old)
            self._loc.rename_dir(self._loc.join(self._tmp), final)
            self._loc.fs.rm(old, recursive=True)
        else:
            self._loc.rename_dir(self._loc.join(self._tmp), final)
        return self.out

    def abort(self) -> None:
        """Remove the temporary folder."""
        tmp = self._loc.join(self._tmp)
        if self._loc.fs.exists(tmp):
            self._loc.fs.rm(tmp, recursive=True)

    def __enter__(self) -> PredictionsWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def predictions_sha256(path: str | os.PathLike[str]) -> str:
    """sha256 over the predictions file's files: each relative path, size and bytes.

    Symbolic links are never followed: a store that holds one has no hash.

    Raises:
        SubmissionError: the store holds a link or a file that is not regular.
    """
    store = UntrustedStore(path, max_files=1 << 24)
    if store.problems or not store.found:
        raise SubmissionError(os.fspath(path), store.problems)
    return store.sha256(max_file_bytes=1 << 40)


def resolve_samples(samples: int | None, split_file: dict[str, Any] | None) -> int:
    """S of a benchmark run: the split file's ``samples`` when it pins one, else
    ``samples``, else :data:`BENCHMARK_SAMPLES`.

    Raises:
        ValueError: ``samples`` differs from the count the split file pins.
    """
    pinned = split_file.get("samples") if split_file else None
    if pinned is not None and samples is not None and int(samples) != int(pinned):
        raise ValueError(f"samples={samples}, but split file {split_file['name']!r} pins "
                         f"{pinned} samples per scene")
    value = int(pinned if pinned is not None else
                (samples if samples is not None else BENCHMARK_SAMPLES))
    if value < 1:
        raise ValueError(f"samples must be >= 1, got {value}")
    return value


def _expected_shape(entry: ManifestEntry, samples: int,
                    num_points: int | str) -> tuple[int, ...]:
    return (samples, entry.T, scene_points(entry.N, num_points), 3)


@dataclass
class _Structure:
    """What the metadata check found: the store (None when it cannot be read
    further), the card, and the episodes already found bad."""

    store: UntrustedStore | None = None
    card: dict[str, Any] = field(default_factory=dict)
    bad: set[str] = field(default_factory=set)


def size_limit(entries: list[ManifestEntry], samples: int, num_points: int | str) -> int:
    """Bytes a valid predictions file of ``entries`` may occupy: 10 % over the raw
    float32 size of S samples per scene, plus metadata room."""
    raw = sum(4 * int(np.prod(_expected_shape(e, samples, num_points))) for e in entries)
    return int(1.1 * raw) + 16384 * len(entries) + (1 << 20)


def _shape_key(meta: Any, want: tuple[int, ...], text: str) -> tuple[Any, ...] | None:
    """The root cause of a wrong shape: the axes it differs in (one line for every
    scene whose points axis is wrong, whatever each scene's N)."""
    found = meta.get("shape") if isinstance(meta, dict) else None
    if not text.startswith("shape") or not isinstance(found, list) or len(found) != len(want):
        return None
    return ("shape", tuple(i for i, (a, b) in enumerate(zip(found, want, strict=True)) if a != b))


def _structure(where: str, entries: list[ManifestEntry], num_points: int | str, samples: int,
               max_bytes: int | None, problems: _Problems) -> _Structure:
    """Check everything the metadata tells, with every bound derived from the split."""
    out = _Structure()
    store = UntrustedStore(where, max_files=64 + len(entries) * (8 + 4 * MAX_CHUNKS))
    problems.extend(store.problems)
    if not store.found:
        return out
    limit = max_bytes if max_bytes is not None else size_limit(entries, samples, num_points)
    if store.total_bytes > limit:
        problems.append(f"oversized: {store.total_bytes:,} bytes on disk, at most {limit:,} "
                        f"expected for {len(entries)} scenes")
        return out
    try:
        root = store.read_json("zarr.json", (1 << 20) + 256 * len(entries))
        if root.get("zarr_format") != 3 or root.get("node_type") != "group":
            raise StoreError("zarr.json: not a zarr v3 group")
        attrs = root.get("attributes") or {}
        if not isinstance(attrs, dict):
            raise StoreError("zarr.json: attributes are not an object")
    except StoreError as exc:
        problems.append(f"not a zarr v3 group ({exc})")
        return out
    version = attrs.get("pz_predictions_version")
    if version != PREDICTIONS_VERSION:
        problems.append(f"pz_predictions_version is {version!r}, expected "
                        f"{PREDICTIONS_VERSION!r}")
    problems.extend(check_card(attrs.get("card")))
    out.card = dict(attrs["card"]) if isinstance(attrs.get("card"), dict) else {}
    declared = attrs.get("samples")
    if declared != samples or isinstance(declared, bool):
        problems.cause(f"samples is {declared!r}; the benchmark pins {samples} samples "
                       f"per scene", ("shape", (0,)))
    declared = attrs.get("num_points")
    if declared != num_points or isinstance(declared, bool):
        rule = "every tracked point" if num_points == "all" else \
            "N = min(num_points, tracked points)"
        problems.cause(f"num_points is {declared!r}; the benchmark uses {num_points!r} "
                       f"({rule} per scene: write the points of the split's scenes, in "
                       "their order)", ("shape", (2,)))
    if attrs.get("points_rule") != POINTS_RULE:
        problems.append(f"points_rule is {attrs.get('points_rule')!r}, expected "
                        f"{POINTS_RULE!r}")
    try:
        group = store.read_json(f"{_TRACKS}/zarr.json", _ARRAY_META_BYTES)
        if group.get("node_type") != "group":
            raise StoreError("not a group")
    except StoreError as exc:
        problems.append(f"no {_TRACKS!r} group ({exc})")
        return out
    present = set(store.array_folders(_TRACKS))
    wanted = [e.episode_id for e in entries]
    for eid in wanted:
        if eid not in present:
            problems.scene(eid, "missing")
            out.bad.add(eid)
    for eid in sorted(present - set(wanted)):
        problems.scene(eid, "not in the split (extra)")
    listed = attrs.get("episode_ids")
    if not isinstance(listed, list) or sorted(map(str, listed)) != sorted(present):
        problems.append("episode_ids in the attributes do not list the stored tracks")
    for e in entries:
        eid = e.episode_id
        if eid not in present:
            continue
        meta, want = None, _expected_shape(e, samples, num_points)
        try:
            meta = store.read_json(f"{_TRACKS}/{eid}/zarr.json", _ARRAY_META_BYTES)
            check_array_meta(meta, want, MAX_CHUNKS)
        except StoreError as exc:
            problems.scene(eid, str(exc), _shape_key(meta, want, str(exc)))
            out.bad.add(eid)
    out.store = store
    return out


def score_predictions(path: str | os.PathLike[str], dataset, *, split: str = "test",
                      split_file: dict[str, Any] | None = None,
                      num_points: int | str | None = None,
                      samples: int | None = None, emd_curves: bool = False,
                      max_bytes: int | None = None, progress: bool = True,
                      workers: int = 1, tapvid3d: bool = False) -> dict[str, Any]:
    """Validate a predictions file against a split and score it (``tapvid3d``: with
    TAPVid-3D's metrics too, every point counted as predicted visible).

    The file is untrusted (:mod:`benchmarks.untrusted`): it is read without zarr,
    no link is followed, and every bound comes from the split, never from the
    file. Checks, before returning any result: no symbolic link or special file;
    its size on disk (``max_bytes``, default 10% over the raw float32 size of S
    samples of every scene); the file's version, model card, sample count (S:
    ``samples``, or the split file's, default :data:`BENCHMARK_SAMPLES`), point
    count and rule; every episode of the split present and no other; each array's
    dtype (float32), shape (S, T, N, 3), chunk grid (at most :data:`MAX_CHUNKS`
    chunks, every one present) and codecs (an allow-list); each chunk's decoded
    size, known before decoding; finite values; frame 0 equal to the observed
    points (point order). ``num_points`` is an integer or ``"all"`` (default: the
    split file's, else 2048). With ``split_file`` the episodes, ``num_points`` and S
    are the pinned split's (another ``num_points`` given: ValueError). Raises
    :class:`SubmissionError` listing every problem, else returns a results dict (the layout of
    :func:`benchmarks.harness.run_model`) with the predictions' sha256.
    ``workers`` > 1 scores the checked scenes in that many processes
    (:class:`benchmarks.harness.ScenePool`) while this one reads and checks the
    next; the file is read and checked here only."""
    where = os.fspath(path)
    num_points = resolve_num_points(num_points, split_file)
    if split_file is not None:
        split = split_file["split"]
    samples = resolve_samples(samples, split_file)
    view, entries = select_entries(dataset, split, split_file=split_file)
    problems = _Problems()
    checked = _structure(where, entries, num_points, samples, max_bytes, problems)
    store = checked.store
    if store is None:
        raise SubmissionError(where, problems.lines(len(entries)))
    t0 = time.perf_counter()
    todo = [e for e in entries if e.episode_id not in checked.bad]
    scenes_out = []
    with ScenePool(workers, emd_curves=emd_curves) as pool:
        _score_checked(store, view, todo, num_points, samples, pool, scenes_out, problems,
                       progress, tapvid3d)
    if problems:
        raise SubmissionError(where, problems.lines(len(entries)))
    try:
        digest = store.sha256(max_file_bytes=store.total_bytes)
    except StoreError as exc:  # changed while it was scored
        raise SubmissionError(where, [f"changed while it was scored ({exc})"]) from None
    card = checked.card
    return assemble_results(
        scenes_out, model=card["name"], card=card, data=dataset.url,
        **split_header(split, entries, split_file), samples=samples, seed=None,
        num_points=num_points, predictions=where, predictions_sha256=digest,
        seconds=time.perf_counter() - t0)


def _score_checked(store, view, todo, num_points: int | str, samples: int, pool: ScenePool,
                   scenes_out: list[dict[str, Any]], problems: _Problems,
                   progress: bool, tapvid3d: bool = False) -> None:
    """Read, check and queue every scene of ``todo``; after the first problem the
    rest are still read and checked (every problem is listed) but not scored."""
    for scene, gt, *camera in benchmark_scenes(view, todo, num_points, desc="score",
                                               progress=progress, with_camera=tapvid3d):
        eid = scene.episode_id
        try:
            pred = store.read_array(f"{_TRACKS}/{eid}", (samples, *gt.shape),
                                    max_chunks=MAX_CHUNKS)
        except StoreError as exc:
            problems.scene(eid, f"unreadable ({exc})")
            continue
        prefix = f"episode {eid}: "
        found = [p.removeprefix(prefix) for p in
                 prediction_problems(pred, (samples, *gt.shape), prefix[:-2])]
        if not found:
            found = frame0_problems(pred, scene)
        for text in found:
            problems.scene(eid, text)
        if problems:  # keep checking, stop scoring
            continue
        info = {"episode_id": eid, "category": scene.meta["category"],
                "subtype": scene.meta["subtype"], "num_points": int(gt.shape[1])}
        scenes_out += pool.submit(info, pred, gt, bool((pred == pred[:1]).all()), *camera)
    scenes_out += pool.finish()


def frame0_problems(pred: np.ndarray, scene) -> list[str]:
    """Why frame 0 of S samples (S, T, N, 3) is not the scene's observed points
    (median distance per sample over :data:`FRAME0_TOLERANCE_M`); [] when it is.

    The benchmark scores world-frame positions [m]. A prediction whose frame 0 is
    the observed points once mapped by the scene's ``cam_to_world`` is camera-frame
    output, and is told so with the fix; any other mismatch is a wrong point order
    (or a frame 0 that is not the observed points)."""
    def worst(pts: np.ndarray) -> float:
        return float(np.median(np.linalg.norm(pts - scene.points[None], axis=-1),
                               axis=-1).max())

    first = np.asarray(pred[:, 0], np.float64)
    off = worst(first)
    if off <= FRAME0_TOLERANCE_M:
        return []
    pose = np.asarray(scene.cam_to_world, np.float64)
    if worst(first @ pose[:3, :3].T + pose[:3, 3]) <= FRAME0_TOLERANCE_M:
        return [f"the prediction is in the camera frame, not the world frame: frame 0 is "
                f"{off * 100:.1f} cm (median) from the observed points, and matches them "
                f"once mapped by the scene's cam_to_world. The benchmark scores world "
                f"coordinates [m], the frame of Scene.points: map every frame by "
                f"cam_to_world before writing (x_world = R @ x_cam + t, R = "
                f"cam_to_world[:3, :3], t = cam_to_world[:3, 3]; "
                f"pz_dataset.loader.InputMap.of_scene(..., 'camera').denormalize does "
                f"it for a model that works in the camera frame)"]
    return [f"frame 0 is {off * 100:.1f} cm (median) from the observed points: points "
            f"out of order, or frame 0 is not the observed points"]


def write_model_predictions(model, dataset, out: str | os.PathLike[str], *, split: str = "test",
                            samples: int | None = None, seed: int = 0,
                            num_points: int | str | None = None,
                            split_file: dict[str, Any] | None = None,
                            card: dict[str, Any] | None = None, limit: int | None = None,
                            progress: bool = True) -> str:
    """Run a registered model over a split and write its predictions file.

    ``dataset`` is the full dataset (a :class:`pz_dataset.io.view.DatasetView`) or
    an inputs folder (:class:`benchmarks.inputs.InputsFolder`, what ``pz bench
    export-inputs`` writes): the scenes, and so the file, are the same. With an
    inputs folder the split, ``num_points`` and S are the folder's (a
    ``split_file`` given must be the one it was exported from; ``split`` is not
    used, a ``num_points`` or ``samples`` other than the folder's is refused). The
    samples are drawn exactly as :func:`benchmarks.harness.run_model` draws them
    (same seeds), so scoring the file reproduces ``pz bench run``."""
    from benchmarks.inputs import InputsFolder

    if isinstance(dataset, InputsFolder):
        if split_file is not None:
            dataset.check_split_file(split_file)
        pinned = {"samples": dataset.samples, "num_points": dataset.num_points,
                  "name": dataset.split_file["name"]}
        samples = resolve_samples(samples, pinned)
        num_points, split = resolve_num_points(num_points, pinned), dataset.split
        if limit is not None and limit < 1:
            raise ValueError(f"limit must be an integer >= 1 (or None: every scene), "
                             f"got {limit!r}")
        scenes = dataset.scenes(limit=limit, progress=progress, desc=f"predict {model.name}")
    else:
        num_points = resolve_num_points(num_points, split_file)
        if split_file is not None:
            split = split_file["split"]
        samples = resolve_samples(samples, split_file)
        view, entries = select_entries(dataset, split, limit=limit, split_file=split_file)
        scenes = (scene for scene, _gt in benchmark_scenes(
            view, entries, num_points, desc=f"predict {model.name}", progress=progress))
    card = card if card is not None else (getattr(model, "card", None) or {})
    if not isinstance(card, dict):
        raise ValueError("; ".join(check_card(card)))
    card = dict(card)
    card.setdefault("name", model.name)
    with PredictionsWriter(out, card, samples=samples, num_points=num_points,
                           split=split) as writer:
        for scene in scenes:
            shape = (scene.num_frames, len(scene.points), 3)
            writer.add(scene.episode_id, model_samples(model, scene, shape, samples, seed))
    return os.fspath(out)
