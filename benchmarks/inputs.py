"""Private test inputs: what a model may see of each scene of a pinned split.

``pz bench export-inputs DATA --split-file F --out DIR`` (:func:`export_inputs`)
writes, for every episode the split file pins, the inputs the protocol gives a
model and nothing else: the frame-0 RGB-D image, the camera, the benchmark points
at frame 0 with their pixels, the conditioning tracks and the category, subtype
and fps. No later frame of any point, no visibility, no physics, no config. A
submitter runs a model on the folder (:func:`read_inputs`,
:meth:`InputsFolder.scenes`: the same :class:`benchmarks.protocol.Scene` objects,
array for array, that :func:`benchmarks.harness.benchmark_scenes` makes from the
full dataset) and writes a predictions file without ever holding the ground
truth; the scorer keeps the full dataset.

Layout (format version :data:`INPUTS_VERSION`)::

    DIR/
      inputs.json               manifest: pz_inputs_version, split_file {name,
                                split_version, hash}, split, samples, num_points,
                                points_rule, scenes [{episode_id, category,
                                subtype, fps, num_frames, num_points, height,
                                width, num_cond}, ...] in the split file's order
      scenes/<episode_id>.npz   one per scene: plain arrays (np.savez_compressed,
                                no object arrays, read without pickle)
        points        float32 (N, 3)     observed points at frame 0 [m], world frame
        point_uv      float32 (N, 2)     their pixels (u, v) in frame 0
        rgb           uint8   (H, W, 3)  frame-0 colour
        depth         float32 (H, W)     frame-0 z-depth [m], 0 where no surface
        K             float32 (3, 3)     intrinsics [px]
        cam_to_world  float32 (4, 4)     frame-0 camera pose (camera -> world)
        cond_tracks   float32 (T, k, 3)  conditioning tracks [m], world frame, 1 <= k <= 3

N is the scene's number of benchmark points (``min(num_points, tracked points)``,
every tracked point when the split pins ``num_points: "all"``; the split's rule
:data:`benchmarks.splits.POINTS_RULE`), T the frames to predict.

The folder is written under a temporary name beside ``DIR`` and renamed into
place whole. It is read as a stranger's folder: no link followed, every array's
shape and dtype checked against the manifest before it is decompressed, the
manifest's sizes bounded (:data:`MAX_FRAMES`, :data:`MAX_IMAGE_SIDE`), and every
problem an :class:`InputsError` naming the file and the field.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.harness import benchmark_scenes, select_entries
from benchmarks.jsonfile import read_json_file
from benchmarks.protocol import Scene
from benchmarks.splits import ALL_POINTS, POINTS_RULE, SPLIT_FILE_VERSION, check_num_points
from pz_dataset.errors import UntrustedInputError, UsageError
from pz_dataset.files import TMP_PREFIX, write_text_atomic
from pz_dataset.loader import MAX_COND_TRACKS
from pz_dataset.progress import progress_bar
from pz_dataset.untrusted import check_id, read_no_follow
from pz_dataset.untrusted_npz import NpyHeader, read_npz_bounded

__all__ = ["INPUTS_FILE", "INPUTS_VERSION", "MAX_FRAMES", "MAX_IMAGE_SIDE", "SCENE_ARRAYS",
           "InputScene", "InputsError", "InputsFolder", "export_inputs", "is_inputs_folder",
           "read_inputs"]

#: format version of an inputs folder (``pz_inputs_version`` in its manifest)
INPUTS_VERSION = "1"
#: the manifest's file name; a folder holding it is an inputs folder
INPUTS_FILE = "inputs.json"
_SCENES_DIR = "scenes"
#: frames per scene at most (a bound on what a manifest may declare)
MAX_FRAMES = 100_000
#: image height or width at most [px]
MAX_IMAGE_SIDE = 16_384
#: manifest bytes at most (about 250 bytes per scene)
_MANIFEST_BYTES = 64 << 20
#: bytes an .npz may take beyond its arrays' raw size (zip and .npy headers, deflate)
_NPZ_SLACK = 1 << 16

#: array -> (dtype, shape as names of the scene's dimensions), in the file's order
SCENE_ARRAYS: dict[str, tuple[str, tuple[str | int, ...]]] = {
    "points": ("float32", ("N", 3)),
    "point_uv": ("float32", ("N", 2)),
    "rgb": ("uint8", ("H", "W", 3)),
    "depth": ("float32", ("H", "W")),
    "K": ("float32", (3, 3)),
    "cam_to_world": ("float32", (4, 4)),
    "cond_tracks": ("float32", ("T", "k", 3)),
}
_DIM_NAMES = {"N": "points", "H": "height", "W": "width", "T": "frames", "k": "tracks"}


class InputsError(UntrustedInputError):
    """An inputs folder that cannot be used: not one, another version, a manifest
    field or a scene's array missing or of the wrong type or shape. The message
    names the file and the field."""


@dataclass(frozen=True)
class InputScene:
    """One scene's row of the manifest: what it says before the arrays are read.

    Attributes:
        episode_id: the episode. category, subtype, fps: its metadata (the Scene's
            ``meta``). num_frames: T. num_points: N, its benchmark points.
        height, width: the frame-0 image [px]. num_cond: k, its conditioning tracks.
    """

    episode_id: str
    category: str
    subtype: str | None
    fps: float | int | None
    num_frames: int
    num_points: int
    height: int
    width: int
    num_cond: int

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """The shape every array of the scene's file must have."""
        dims = {"N": self.num_points, "H": self.height, "W": self.width,
                "T": self.num_frames, "k": self.num_cond}
        return {key: tuple(dims[d] if isinstance(d, str) else d for d in shape)
                for key, (_, shape) in SCENE_ARRAYS.items()}

    def raw_bytes(self) -> int:
        """The arrays' size together [bytes]."""
        return sum(int(np.prod(s)) * np.dtype(SCENE_ARRAYS[k][0]).itemsize
                   for k, s in self.shapes().items())


@dataclass(frozen=True)
class InputsFolder:
    """An inputs folder whose manifest was read and checked (:func:`read_inputs`).

    Attributes:
        path: the folder. split_file: the pinned split file's ``name``,
            ``split_version`` and ``hash`` (its fingerprint over the episode ids and
            content checksums). split: the split's name in the dataset. samples: S,
            the samples per scene the split pins. num_points: benchmark points per
            scene (an integer, or ``"all"``). scenes_meta: the scenes, in the split
            file's order.
    """

    path: str
    split_file: dict[str, str]
    split: str
    samples: int
    num_points: int | str
    scenes_meta: tuple[InputScene, ...]

    def __len__(self) -> int:
        return len(self.scenes_meta)

    @property
    def episode_ids(self) -> list[str]:
        return [s.episode_id for s in self.scenes_meta]

    def scene(self, row: InputScene) -> Scene:
        """The :class:`Scene` of one manifest row, its file read and checked."""
        where = f"{self.path}/{_SCENES_DIR}/{row.episode_id}.npz"
        want = row.shapes()
        try:
            raw = read_no_follow(self.path, f"{_SCENES_DIR}/{row.episode_id}.npz",
                                 row.raw_bytes() + _NPZ_SLACK)
        except FileNotFoundError:
            raise InputsError(f"{where}: missing (the manifest lists scene "
                              f"{row.episode_id})") from None
        except UntrustedInputError as exc:
            raise InputsError(f"{where}: {str(exc).split(': ', 1)[-1]}") from None

        def check(headers: Mapping[str, NpyHeader]) -> None:
            for key, (dtype, names) in SCENE_ARRAYS.items():
                h = headers[key]
                if h.dtype != np.dtype(dtype):
                    raise InputsError(f"{where}: array {key!r} has dtype {h.dtype}, "
                                      f"expected {dtype}")
                if h.shape != want[key]:
                    dims = ", ".join(_DIM_NAMES.get(n, str(n)) if isinstance(n, str)
                                     else str(n) for n in names)
                    raise InputsError(f"{where}: array {key!r} has shape {h.shape}, expected "
                                      f"{want[key]} ({dims}) from {INPUTS_FILE}")

        try:
            arrays = read_npz_bounded(raw, where, SCENE_ARRAYS, max_bytes=row.raw_bytes(),
                                      required=SCENE_ARRAYS, check=check)
        except InputsError:
            raise
        except UntrustedInputError as exc:  # not a zip, a member missing or damaged
            raise InputsError(str(exc)) from None
        for key in ("points", "point_uv", "K", "cam_to_world", "cond_tracks"):
            if not np.isfinite(arrays[key]).all():
                raise InputsError(f"{where}: array {key!r} holds NaN or infinite values")
        meta = {"category": row.category, "subtype": row.subtype, "fps": row.fps}
        return Scene(row.episode_id, arrays["points"], row.num_frames, arrays["rgb"],
                     arrays["depth"], arrays["K"], arrays["cam_to_world"], arrays["point_uv"],
                     arrays["cond_tracks"], meta)

    def scenes(self, *, limit: int | None = None, progress: bool = False,
               desc: str = "inputs") -> Iterator[Scene]:
        """Every scene (the first ``limit``), in the split file's order."""
        rows = self.scenes_meta[:limit] if limit else self.scenes_meta
        for row in progress_bar(rows, desc=desc, unit="scene", enabled=progress):
            yield self.scene(row)

    def check_split_file(self, split_file: dict[str, Any]) -> None:
        """Refuse (:class:`InputsError`) a split file other than the one exported."""
        pinned = [e["episode_id"] for e in split_file["episodes"]]
        if split_file["hash"] != self.split_file["hash"] or pinned != self.episode_ids:
            raise InputsError(f"{self.path}: exported from split file "
                              f"{self.split_file['name']!r} (hash "
                              f"{self.split_file['hash'][:12]}), not from "
                              f"{split_file['name']!r} (hash {split_file['hash'][:12]}); "
                              "export the inputs of that split again")
        for key in ("num_points", "samples"):
            if split_file[key] != getattr(self, key):
                raise InputsError(f"{self.path}: {key} is {getattr(self, key)}, the split "
                                  f"file pins {split_file[key]}")


def is_inputs_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a local folder holding an inputs manifest."""
    text = os.fspath(path)
    return "://" not in text and os.path.isfile(os.path.join(text, INPUTS_FILE))


# -- reading the manifest ------------------------------------------------------------------

def _field(data: dict[str, Any], key: str, typ: type | tuple[type, ...], where: str) -> Any:
    if key not in data:
        raise InputsError(f"{where}: missing field {key!r}")
    value = data[key]
    if not isinstance(value, typ) or isinstance(value, bool):
        names = " or ".join(t.__name__ for t in (typ if isinstance(typ, tuple) else (typ,)))
        raise InputsError(f"{where}: {key} must be {names}, not {value!r:.40}")
    return value


def _int_field(data: dict[str, Any], key: str, lo: int, hi: int, where: str) -> int:
    value = _field(data, key, int, where)
    if not lo <= value <= hi:
        raise InputsError(f"{where}: {key} is {value}, expected {lo} to {hi}")
    return value


def _text(data: dict[str, Any], key: str, where: str) -> str:
    value = _field(data, key, str, where)
    if not value or len(value) > 200 or not value.isprintable():
        raise InputsError(f"{where}: {key} must be 1 to 200 printable characters, "
                          f"not {value!r:.40}")
    return value


def _row(item: Any, num_points: int | str, where: str) -> InputScene:
    if not isinstance(item, dict):
        raise InputsError(f"{where}: not an object")
    try:
        eid = check_id(item.get("episode_id"), where)
    except UntrustedInputError as exc:
        raise InputsError(str(exc)) from None
    where = f"{where} ({eid})"
    subtype = item.get("subtype")
    if subtype is not None:
        subtype = _text(item, "subtype", where)
    fps = item.get("fps")
    if fps is not None and (isinstance(fps, bool) or not isinstance(fps, int | float)
                            or not 0 < fps < 1e6):
        raise InputsError(f"{where}: fps must be a positive number, not {fps!r:.40}")
    num_frames = _int_field(item, "num_frames", 1, MAX_FRAMES, where)
    height = _int_field(item, "height", 1, MAX_IMAGE_SIDE, where)
    width = _int_field(item, "width", 1, MAX_IMAGE_SIDE, where)
    # N: at most the split's count; with ``all``, at most H * W (every point is a
    # foreground pixel of frame 0)
    most = height * width if num_points == ALL_POINTS else num_points
    return InputScene(
        eid, _text(item, "category", where), subtype, fps, num_frames,
        _int_field(item, "num_points", 1, most, where), height, width,
        _int_field(item, "num_cond", 1, MAX_COND_TRACKS, where))


def read_inputs(path: str | os.PathLike[str]) -> InputsFolder:
    """Read and check an inputs folder's manifest, and that every scene has its file.

    The arrays are read (and checked) scene by scene, by :meth:`InputsFolder.scenes`.

    Raises:
        InputsError: no manifest (not an inputs folder), another
            ``pz_inputs_version``, a field missing or of the wrong type or range, a
            duplicate scene, or scene files missing (the first named, and the count);
            the message names the file and the field.
    """
    folder = os.fspath(path)
    where = f"{folder}/{INPUTS_FILE}"
    if "://" in folder:
        raise InputsError(f"{folder}: an inputs folder must be a local folder")
    if os.path.islink(folder.rstrip("/") or "/"):
        raise InputsError(f"{folder}: a symbolic link (links are not followed); pass the "
                          "folder itself")
    if not os.path.exists(where) and not os.path.islink(where):
        raise InputsError(f"{folder}: no {INPUTS_FILE}; not an inputs folder (pz bench "
                          "export-inputs DATA --split-file F --out DIR writes one)")
    try:
        data = read_json_file(where, _MANIFEST_BYTES, "inputs manifest")
    except UntrustedInputError as exc:
        raise InputsError(str(exc)) from None
    if not isinstance(data, dict):
        raise InputsError(f"{where}: not an inputs manifest (a JSON object is expected)")
    version = data.get("pz_inputs_version")
    if version != INPUTS_VERSION:
        raise InputsError(f"{where}: pz_inputs_version {version!r:.40} is not supported "
                          f"(this toolkit reads {INPUTS_VERSION!r}); export the inputs again "
                          "with this toolkit's pz bench export-inputs")
    rule = _field(data, "points_rule", str, where)
    if rule != POINTS_RULE:
        raise InputsError(f"{where}: points_rule {rule!r:.40} is not {POINTS_RULE!r}")
    pinned = _field(data, "split_file", dict, where)
    split_file = {k: _text(pinned, k, f"{where}: split_file")
                  for k in ("name", "split_version", "hash")}
    if split_file["split_version"] != SPLIT_FILE_VERSION:
        raise InputsError(f"{where}: split_file.split_version "
                          f"{split_file['split_version']!r} is not {SPLIT_FILE_VERSION!r}")
    split = _text(data, "split", where)
    samples = _int_field(data, "samples", 1, 1 << 20, where)
    num_points = data.get("num_points")
    if num_points != ALL_POINTS:
        num_points = _int_field(data, "num_points", 1, 1 << 24, where)
    items = _field(data, "scenes", list, where)
    if not items:
        raise InputsError(f"{where}: scenes is empty")
    rows = tuple(_row(item, num_points, f"{where}: scenes[{i}]")
                 for i, item in enumerate(items))
    ids = [r.episode_id for r in rows]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise InputsError(f"{where}: scene {dup} is listed twice")
    present = set(_scene_files(folder))
    missing = [i for i in ids if i not in present]
    if missing:
        raise InputsError(f"{folder}/{_SCENES_DIR}/{missing[0]}.npz: missing, and "
                          f"{len(missing)} of the {len(ids)} scenes in {INPUTS_FILE} have "
                          "no file; export the inputs again")
    return InputsFolder(folder, split_file, split, samples, num_points, rows)


def _scene_files(folder: str) -> list[str]:
    """Episode ids of the ``scenes/*.npz`` regular files (links left out)."""
    base = Path(folder) / _SCENES_DIR
    if base.is_symlink() or not base.is_dir():
        return []
    return [p.name[:-4] for p in base.iterdir()
            if p.name.endswith(".npz") and not p.is_symlink() and p.is_file()]


# -- writing -------------------------------------------------------------------------------

def _scene_arrays(scene: Scene) -> dict[str, np.ndarray]:
    arrays = {"points": scene.points, "point_uv": scene.point_uv, "rgb": scene.rgb,
              "depth": scene.depth, "K": scene.K, "cam_to_world": scene.cam_to_world,
              "cond_tracks": scene.cond_tracks}
    out = {}
    for key, (dtype, _) in SCENE_ARRAYS.items():
        arr = np.ascontiguousarray(arrays[key])
        if arr.dtype != np.dtype(dtype):  # the schema's dtypes; never cast silently
            raise InputsError(f"episode {scene.episode_id}: {key} has dtype {arr.dtype}, "
                              f"the schema's is {dtype}")
        out[key] = arr
    return out


def export_inputs(dataset, split_file: dict[str, Any], out: str | os.PathLike[str], *,
                  progress: bool = True) -> str:
    """Write the inputs folder of a pinned split (the layout of the module docstring).

    Every scene is the :class:`Scene` that :func:`benchmarks.harness.benchmark_scenes`
    makes from the dataset; its ground truth is never written. The folder is built
    under a temporary name beside ``out`` and renamed into place when complete; an
    existing inputs folder at ``out`` is replaced then.

    Args:
        dataset: the full dataset (a :class:`pz_dataset.io.view.DatasetView`).
        split_file: a loaded split file (:func:`benchmarks.splits.load_split_file`);
            the dataset must hold its episodes with the pinned checksums.
        out: the local folder to write.

    Raises:
        UsageError: ``out`` is a URL, or an existing folder that is not an inputs folder.
        benchmarks.splits.SplitMismatchError: the dataset does not match the split.
    """
    final = Path(os.fspath(out))
    if "://" in os.fspath(out):
        raise UsageError(f"{out}: the inputs folder must be a local folder")
    if final.is_symlink() or (final.exists() and not (final.is_dir() and (
            not any(final.iterdir()) or is_inputs_folder(final)))):
        raise UsageError(f"{final}: exists and is not an inputs folder; refusing to "
                         "replace it")
    num_points = check_num_points(split_file["num_points"])
    view, entries = select_entries(dataset, split_file["split"], split_file=split_file)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f"{TMP_PREFIX}{secrets.token_hex(4)}-{final.name}")
    try:
        (tmp / _SCENES_DIR).mkdir(parents=True)
        rows = []
        for scene, _gt in benchmark_scenes(view, entries, num_points, desc="export inputs",
                                           progress=progress):
            arrays = _scene_arrays(scene)
            np.savez_compressed(tmp / _SCENES_DIR / f"{scene.episode_id}.npz", **arrays)
            h, w = scene.depth.shape
            rows.append({"episode_id": scene.episode_id, "category": scene.meta["category"],
                         "subtype": scene.meta["subtype"], "fps": scene.meta["fps"],
                         "num_frames": int(scene.num_frames),
                         "num_points": int(len(scene.points)), "height": int(h),
                         "width": int(w), "num_cond": int(scene.cond_tracks.shape[1])})
        manifest = {"pz_inputs_version": INPUTS_VERSION,
                    "split_file": {k: split_file[k] for k in ("name", "split_version", "hash")},
                    "split": split_file["split"], "samples": int(split_file["samples"]),
                    "num_points": num_points, "points_rule": POINTS_RULE, "scenes": rows}
        write_text_atomic(tmp / INPUTS_FILE, json.dumps(manifest, indent=1,
                                                        allow_nan=False) + "\n", fsync=True)
        if final.exists():
            old = final.with_name(f"{TMP_PREFIX}{secrets.token_hex(4)}-old-{final.name}")
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old)
        else:
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return os.fspath(out)
