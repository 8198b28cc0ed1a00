"""MCAP episodes: one lossless, Foxglove-viewable MCAP file per episode.

``pz convert DATASET --to mcap --out DIR`` writes ``DIR/<episode_id>.mcap``;
``pz_dataset.open(DIR)`` reads such a folder as it reads a zarr dataset (a
:class:`McapDataset`), and
``pz convert DIR --to zarr --out DATASET`` goes back, array for array. The
channel layout is documented in docs/format.md ("MCAP episodes"):

- ``/pz/arrays/<name>``: every array of the episode, bit for bit, encoded as
  NumPy ``.npy`` bytes (message encoding ``npy``, no schema). Arrays with a
  leading time axis (``rgb``, ``depth``, ``instance``, ``cam_to_world``,
  ``tracks``, ``visible``, ``cond_tracks``, ``actuators``) are one message per
  frame; the others one message at time 0. Reading uses
  ``numpy.load(allow_pickle=False)``: nothing in a file is executed.
- metadata record ``pz.episode``: the format version, the episode id, the meta
  (canonical JSON), the dimension sizes and the episode's content checksum.
- Foxglove topics (protobuf, schemas from the ``foxglove-sdk`` package):
  ``/camera/rgb``, ``/camera/depth`` (32FC1, meters), ``/camera/instance``
  (16UC1), ``/camera/calibration``, ``/tf`` (world -> camera), ``/tracks``
  (point cloud of the tracked points, colored by instance, with displacement,
  instance and visibility fields), ``/conditioning`` (scene update: the
  conditioning tracks as lines, the actuators as boxes) and ``/episode/meta``
  (JSON).

Message log times are the frame times, ``t * 1e9 / fps`` nanoseconds.
"""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import os
import tempfile
import uuid
from collections.abc import Iterable
from typing import Any, Literal

import numpy as np

from pz_dataset.episode import Episode, canonical_json
from pz_dataset.errors import ShardError
from pz_dataset.files import atomic_path
from pz_dataset.geometry import matrix_to_quat_xyzw
from pz_dataset.io.layout import INFO_FILE, TMP_PREFIX, Location
from pz_dataset.io.manifest import DIMENSIONS, ManifestEntry
from pz_dataset.io.metadata import DatasetInfo, check_format_version
from pz_dataset.io.view import DatasetView
from pz_dataset.palette import instance_color, instance_colors
from pz_dataset.schema import EPISODE_FIELDS, FIELD_NAMES, FIELDS, FORMAT_VERSION
from pz_dataset.untrusted import InvalidName, check_shard_name, load_json

log = logging.getLogger(__name__)

__all__ = ["ARRAY_TOPIC", "MCAP_SUFFIX", "McapDataset", "McapEpisodeError", "is_mcap_folder",
           "load_all", "mcap_info", "mcap_records", "read_entry", "read_episode_mcap",
           "read_record", "verify_file", "write_episode_mcap"]

MCAP_SUFFIX = ".mcap"
ARRAY_TOPIC = "/pz/arrays/"
METADATA_NAME = "pz.episode"
#: the array channels' schema: a text description (custom schema encoding)
ARRAY_SCHEMA = "pz.NDArray"
ARRAY_SCHEMA_ENCODING = "pz.text"
ARRAY_SCHEMA_TEXT = ("A NumPy .npy file (numpy.lib.format): one array, C order, its dtype "
                     "and shape in the .npy header; read with numpy.load(allow_pickle=False). "
                     "Per-frame arrays: message t holds frame t.")
PROFILE = "pointzero"
#: Foxglove topics with one message per frame
VIEW_TOPICS = ("/camera/rgb", "/camera/depth", "/camera/instance", "/camera/calibration", "/tf",
               "/tracks", "/conditioning")
#: arrays stored one message per frame (their first axis is T)
PER_FRAME = tuple(f.name for f in EPISODE_FIELDS if f.shape and f.shape[0] == "T")


class McapEpisodeError(ShardError):
    """An MCAP file that is not a readable PointZero episode (a :class:`ShardError`
    whose shard is the file)."""

    def __init__(self, path: str, reason: str):
        self.path = path
        super().__init__(path, None, reason)


# -- writing ------------------------------------------------------------------------


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _frame_ns(t: int, fps: float) -> int:
    return int(round(t * 1e9 / fps))


def point_cloud_layout() -> np.dtype:
    """The packed element layout of ``/tracks`` messages (24 bytes per point)."""
    return np.dtype({"names": ["x", "y", "z", "displacement", "instance", "visible", "red",
                               "green", "blue", "alpha"],
                     "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "u1", "u1", "u1", "u1",
                                 "u1"],
                     "offsets": [0, 4, 8, 12, 16, 18, 19, 20, 21, 22], "itemsize": 24})


def _viewing_topics(ctx: Any, ep: Episode) -> None:
    """Log the Foxglove topics of ``ep`` through channels of context ``ctx``."""
    from foxglove import Channel
    from foxglove import channels as fc
    from foxglove import messages as fm

    fps = float(ep.meta["fps"])
    T, H, W = ep.rgb.shape[:3]
    rgb, depth, inst = fc.RawImageChannel("/camera/rgb", context=ctx), \
        fc.RawImageChannel("/camera/depth", context=ctx), \
        fc.RawImageChannel("/camera/instance", context=ctx)
    calib = fc.CameraCalibrationChannel("/camera/calibration", context=ctx)
    tf = fc.FrameTransformsChannel("/tf", context=ctx)
    cloud = fc.PointCloudChannel("/tracks", context=ctx)
    scene = fc.SceneUpdateChannel("/conditioning", context=ctx)
    meta = Channel("/episode/meta", context=ctx)

    K = np.asarray(ep.K, np.float64)
    P = np.concatenate([K, np.zeros((3, 1))], axis=1)
    layout = point_cloud_layout()
    fields = [fm.PackedElementField(name=n, offset=layout.fields[n][1],
                                    type=getattr(fm.PackedElementFieldNumericType, kind))
              for n, kind in (("x", "Float32"), ("y", "Float32"), ("z", "Float32"),
                              ("displacement", "Float32"), ("instance", "Uint16"),
                              ("visible", "Uint8"), ("red", "Uint8"), ("green", "Uint8"),
                              ("blue", "Uint8"), ("alpha", "Uint8"))]
    tracks = np.asarray(ep.tracks)
    visible = np.asarray(ep.visible)
    colors = instance_colors(ep.point_instance)
    cond = np.asarray(ep.cond_tracks)
    acts = np.asarray(ep.actuators)
    identity = fm.Pose(position=fm.Vector3(x=0, y=0, z=0),
                       orientation=fm.Quaternion(x=0, y=0, z=0, w=1))
    meta.log(dict(ep.meta), log_time=0)
    for t in range(T):
        ns = _frame_ns(t, fps)
        stamp = fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
        rgb.log(fm.RawImage(timestamp=stamp, frame_id="camera", width=W, height=H,
                            encoding="rgb8", step=3 * W,
                            data=np.ascontiguousarray(ep.rgb[t]).tobytes()), log_time=ns)
        depth.log(fm.RawImage(timestamp=stamp, frame_id="camera", width=W, height=H,
                              encoding="32FC1", step=4 * W,
                              data=np.ascontiguousarray(ep.depth[t], "<f4").tobytes()),
                  log_time=ns)
        inst.log(fm.RawImage(timestamp=stamp, frame_id="camera", width=W, height=H,
                             encoding="16UC1", step=2 * W,
                             data=np.ascontiguousarray(ep.instance[t], "<u2").tobytes()),
                 log_time=ns)
        calib.log(fm.CameraCalibration(timestamp=stamp, frame_id="camera", width=W, height=H,
                                       distortion_model="plumb_bob", D=[0.0] * 5,
                                       K=K.ravel().tolist(), R=np.eye(3).ravel().tolist(),
                                       P=P.ravel().tolist()), log_time=ns)
        pose = np.asarray(ep.cam_to_world[t], np.float64)
        q = matrix_to_quat_xyzw(pose[:3, :3])
        tf.log(fm.FrameTransforms(transforms=[fm.FrameTransform(
            timestamp=stamp, parent_frame_id="world", child_frame_id="camera",
            translation=fm.Vector3(x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
            rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))]), log_time=ns)
        pts = np.zeros(tracks.shape[1], layout)
        pts["x"], pts["y"], pts["z"] = tracks[t, :, 0], tracks[t, :, 1], tracks[t, :, 2]
        pts["displacement"] = np.linalg.norm(tracks[t] - tracks[0], axis=-1)
        pts["instance"] = ep.point_instance
        pts["visible"] = visible[t]
        pts["red"], pts["green"], pts["blue"] = colors[:, 0], colors[:, 1], colors[:, 2]
        pts["alpha"] = 255
        cloud.log(fm.PointCloud(timestamp=stamp, frame_id="world", pose=identity,
                                point_stride=layout.itemsize, fields=fields,
                                data=pts.tobytes()), log_time=ns)
        entities = []
        for j in range(cond.shape[1]):
            c = [v / 255.0 for v in instance_color(j + 1)]
            color = fm.Color(r=c[0], g=c[1], b=c[2], a=1.0)
            line = [fm.Point3(x=p[0], y=p[1], z=p[2]) for p in cond[: t + 1, j].tolist()]
            now = cond[t, j].tolist()
            entities.append(fm.SceneEntity(
                timestamp=stamp, frame_id="world", id=f"cond-{j}",
                lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip,
                                        pose=identity, thickness=4.0, scale_invariant=True,
                                        points=line if len(line) > 1 else line * 2,
                                        color=color)],
                spheres=[fm.SpherePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=now[0], y=now[1], z=now[2]),
                                 orientation=fm.Quaternion(x=0, y=0, z=0, w=1)),
                    size=fm.Vector3(x=0.015, y=0.015, z=0.015), color=color)]))
        for g in range(acts.shape[1]):
            a = acts[t, g].tolist()
            closure = float(np.clip(a[7], 0.0, 1.0))
            entities.append(fm.SceneEntity(
                timestamp=stamp, frame_id="world", id=f"actuator-{g}",
                metadata=[fm.KeyValuePair(key="closure", value=f"{closure:.3f}")],
                cubes=[fm.CubePrimitive(
                    pose=fm.Pose(position=fm.Vector3(x=a[0], y=a[1], z=a[2]),
                                 orientation=fm.Quaternion(x=a[4], y=a[5], z=a[6], w=a[3])),
                    size=fm.Vector3(x=0.03, y=0.03, z=0.03),
                    color=fm.Color(r=closure, g=0.2, b=1.0 - closure, a=0.8))]))
        scene.log(fm.SceneUpdate(entities=entities), log_time=ns)


def _write_local(ep: Episode, path: str, viewing: bool, checksum: str) -> None:
    from foxglove import Channel, Context, Schema, open_mcap
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    ctx = Context()
    schema = Schema(name=ARRAY_SCHEMA, encoding=ARRAY_SCHEMA_ENCODING,
                    data=ARRAY_SCHEMA_TEXT.encode())
    opts = MCAPWriteOptions(compression=MCAPCompression.Zstd, profile=PROFILE,
                            compression_threads=0)
    writer = open_mcap(path, allow_overwrite=True, context=ctx, writer_options=opts)
    try:
        fps = float(ep.meta["fps"])
        for spec in EPISODE_FIELDS:
            a = np.asarray(getattr(ep, spec.name))
            ch = Channel(ARRAY_TOPIC + spec.name, message_encoding="npy", schema=schema,
                         context=ctx,
                         metadata={"dtype": spec.dtype, "per_frame": str(
                             spec.name in PER_FRAME).lower()})
            if spec.name in PER_FRAME:
                for t in range(a.shape[0]):
                    ch.log(_npy(a[t]), log_time=_frame_ns(t, fps))
            else:
                ch.log(_npy(a), log_time=0)
        if viewing:
            _viewing_topics(ctx, ep)
        writer.write_metadata(METADATA_NAME, {
            "format_version": FORMAT_VERSION, "episode_id": ep.episode_id,
            "meta": canonical_json(ep.meta), "dims": json.dumps(ep.dims, sort_keys=True),
            "checksum": checksum})
    finally:
        writer.close()


def write_episode_mcap(episode: Episode, out: str | os.PathLike[str], *,
                       viewing: bool = True, checksum: str | None = None,
                       verify: bool = False) -> str:
    """Write one episode as an MCAP file (a path or fsspec URL); returns where.

    The file appears complete or not at all: it is written under a temporary
    name in the same folder and renamed (uploaded, then moved, on object
    stores). ``viewing=False`` leaves out the Foxglove topics; ``checksum`` is the
    episode's :meth:`~pz_dataset.episode.Episode.checksum` when the caller has it.
    ``verify`` reads the written file back and compares its arrays' checksum
    before the rename (:class:`McapEpisodeError` if it differs; nothing appears)."""
    episode.check_structure()
    checksum = checksum or episode.checksum()
    text = os.fspath(out)
    parent, _, name = text.rpartition("/")
    loc = Location(parent or ".")
    loc.fs.makedirs(loc.root, exist_ok=True)
    if loc.is_local:
        with atomic_path(loc.join(name)) as tmp:
            _write_local(episode, str(tmp), viewing, checksum)
            if verify:
                _verify_written(loc, tmp.name, name, checksum)
        return text
    tmp_name = f"{TMP_PREFIX}{uuid.uuid4().hex[:8]}-{name}"
    with tempfile.TemporaryDirectory() as d:
        local = os.path.join(d, name)
        _write_local(episode, local, viewing, checksum)
        if verify:
            _verify_written(Location(d), name, name, checksum)
        loc.fs.put_file(local, loc.join(tmp_name))
        loc.fs.mv(loc.join(tmp_name), loc.join(name))
    return text


def _verify_written(loc: Location, name: str, final: str, checksum: str) -> None:
    """Raise unless the MCAP file ``name`` (to be renamed ``final``) reads back with
    content checksum ``checksum``."""
    entry, meta = _read_record(loc, name, final)
    # the file is still under its temporary name, which no entry read from a folder has
    back = load_all(loc, dataclasses.replace(entry, shard=name), meta).checksum()
    if back != checksum or entry.checksum != checksum:
        raise McapEpisodeError(loc.join(name), f"read back with checksum {back[:19]}..., "
                               f"written as {checksum[:19]}...; not renamed into place")


# -- reading ------------------------------------------------------------------------


def _reader(f):
    from mcap.reader import make_reader

    f.seek(0)
    return make_reader(f, validate_crcs=True)


def _episode_record(path: str, f) -> dict[str, str]:
    try:
        reader = _reader(f)
        for record in reader.iter_metadata():
            if record.name == METADATA_NAME:
                return dict(record.metadata)
    except Exception as exc:  # mcap raises many types for a broken file
        raise McapEpisodeError(path, f"not a readable MCAP file ({type(exc).__name__}: "
                               f"{exc})") from exc
    raise McapEpisodeError(path, f"no {METADATA_NAME!r} metadata record: not a PointZero "
                           f"episode")


def read_record(loc: Location, name: str) -> tuple[ManifestEntry, dict[str, Any]]:
    """The manifest entry and the meta of one MCAP episode file (reads only its
    metadata record); the entry's ``shard`` is the file name.

    The file is untrusted: its name and the meta's ``episode_id`` must follow the id
    rule (:func:`pz_dataset.untrusted.check_id`; exporters name files after the id),
    the record's ``episode_id`` must be the meta's, and the record's JSON is read
    bounded (:func:`pz_dataset.untrusted.load_json`).

    Raises:
        McapEpisodeError: not a readable PointZero episode, a malformed record, or an
            id or file name that could be a path (one line naming the file).
        FormatVersionError: another format major version.
    """
    try:  # the file name becomes a path and the entry's shard: the id rule applies
        check_shard_name(name, loc.url, (MCAP_SUFFIX,))
    except InvalidName as exc:
        raise McapEpisodeError(loc.join(name), str(exc)) from None
    return _read_record(loc, name, name)


def _read_record(loc: Location, name: str, shard: str) -> tuple[ManifestEntry, dict[str, Any]]:
    """:func:`read_record` of the file ``name``, whose entry gets the shard name ``shard``
    (checked as every entry is)."""
    path = loc.join(name)
    with loc.fs.open(path, "rb") as f:
        rec = _episode_record(path, f)
    check_format_version(rec.get("format_version", "?"), path)
    try:  # bounded JSON: no NaN, no integer beyond 64 bits, no deep nesting
        meta = load_json(rec["meta"], f"record {METADATA_NAME!r} meta")
        dims = load_json(rec["dims"], f"record {METADATA_NAME!r} dims")
        row = {"episode_id": meta["episode_id"], "shard": shard, "category": meta["category"],
               "subtype": meta["subtype"], "split": meta["split"], "seed": int(meta["seed"]),
               **{k: int(dims[k]) for k in DIMENSIONS},
               "nbytes": int(loc.fs.size(path)), "checksum": rec.get("checksum", "")}
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # MalformedJSON too
        raise McapEpisodeError(path, f"metadata record is malformed ({exc})") from exc
    if "episode_id" in rec and rec["episode_id"] != row["episode_id"]:
        raise McapEpisodeError(path, f"metadata record {METADATA_NAME!r} says episode_id "
                               f"{rec['episode_id'][:80]!r}, its meta "
                               f"{str(row['episode_id'])[:80]!r}")
    try:
        return ManifestEntry.from_dict(row, f"{path}: record {METADATA_NAME!r}"), meta
    except RuntimeError as exc:  # DatasetFormatError naming the field
        raise McapEpisodeError(path, str(exc)) from exc


def read_entry(loc: Location, name: str) -> ManifestEntry:
    """The manifest entry of one MCAP episode file (see :func:`read_record`)."""
    return read_record(loc, name)[0]


def _load_array(path: str, f, name: str, dims: dict[str, int]) -> np.ndarray:
    try:
        parts = [np.load(io.BytesIO(message.data), allow_pickle=False)
                 for _, _, message in _reader(f).iter_messages(topics=[ARRAY_TOPIC + name])]
    except Exception as exc:
        raise McapEpisodeError(path, f"array {name!r} unreadable ({type(exc).__name__}: "
                               f"{exc})") from exc
    return _assemble(path, name, parts, dims)


def _assemble(path: str, name: str, parts: list[np.ndarray], dims: dict[str, int]
              ) -> np.ndarray:
    """One array from its messages' arrays (one per frame, or one), checked."""
    spec = FIELDS[name]
    shape = spec.resolve_shape(dims)
    if name in PER_FRAME:
        if len(parts) != shape[0]:
            raise McapEpisodeError(path, f"array {name!r}: {len(parts)} frames, expected "
                                   f"{shape[0]}")
        data = np.stack(parts) if parts else np.zeros(shape, spec.np_dtype)
    else:
        if len(parts) != 1:
            raise McapEpisodeError(path, f"array {name!r}: {len(parts)} messages, expected 1")
        data = parts[0]
    if data.dtype != spec.np_dtype or data.shape != shape:
        raise McapEpisodeError(path, f"array {name!r} has {data.dtype} {data.shape}, "
                               f"expected {spec.dtype} {shape}")
    return data


def read_episode_mcap(loc: Location, entry: ManifestEntry,
                      meta: dict[str, Any] | None = None) -> Episode:
    """The episode of an entry from :func:`read_record` (``meta``: the record's, read
    again from the file when not given); arrays load on first use."""
    path = loc.join(entry.shard)
    dims = entry.dims

    def load(name: str) -> np.ndarray:
        with loc.fs.open(path, "rb") as f:
            return _load_array(path, f, name, dims)

    if meta is None:
        meta = read_record(loc, entry.shard)[1]
    return Episode(dict(meta), load=load, dims=dims)


def load_all(loc: Location, entry: ManifestEntry, meta: dict[str, Any]) -> Episode:
    """The episode with every array read in one pass over the file."""
    path = loc.join(entry.shard)
    dims = entry.dims
    parts: dict[str, list[np.ndarray]] = {n: [] for n in FIELD_NAMES}
    with loc.fs.open(path, "rb") as f:
        try:
            topics = [ARRAY_TOPIC + n for n in FIELD_NAMES]
            for _, channel, message in _reader(f).iter_messages(topics=topics):
                parts[channel.topic[len(ARRAY_TOPIC):]].append(
                    np.load(io.BytesIO(message.data), allow_pickle=False))
        except Exception:
            # rare: read array by array, so that the error names the array it hit
            for n in FIELD_NAMES:
                _load_array(path, f, n, dims)
            raise
    arrays = {n: _assemble(path, n, parts[n], dims) for n in FIELD_NAMES}
    return Episode(dict(meta), arrays)


def verify_file(loc: Location, entry: ManifestEntry) -> list[str]:
    """Problems found reading every record of an episode's file (chunk CRCs
    checked), beyond its arrays: unreadable records, and viewing topics whose
    message count is not T."""
    path = loc.join(entry.shard)
    counts: dict[str, int] = {}
    try:
        with loc.fs.open(path, "rb") as f:
            for _, channel, _ in _reader(f).iter_messages(log_time_order=False):
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    except Exception as exc:
        return [f"unreadable record ({type(exc).__name__}: {exc})"]
    out = []
    for topic in VIEW_TOPICS:
        n = counts.get(topic, 0)
        if n and n != entry.T:
            out.append(f"topic {topic}: {n} messages, expected T = {entry.T}")
    return out


def is_mcap_folder(loc: Location) -> bool:
    """No zarr info file, and MCAP files: a folder of MCAP episodes."""
    if loc.exists(INFO_FILE):
        return False
    return any(n.endswith(MCAP_SUFFIX) and not n.startswith(TMP_PREFIX) for n in loc.listdir())


def mcap_records(loc: Location, names: Iterable[str] | None = None
                 ) -> list[tuple[ManifestEntry, dict[str, Any]]]:
    """(entry, meta) of every MCAP episode of a folder, sorted by episode id.

    Raises:
        McapEpisodeError: a file is unreadable, or two files hold one episode id.
    """
    if names is None:
        names = [n for n in loc.listdir() if n.endswith(MCAP_SUFFIX)
                 and not n.startswith(TMP_PREFIX)]
    records = [read_record(loc, n) for n in names]
    seen: dict[str, str] = {}
    for e, _ in records:
        if e.episode_id in seen:
            raise McapEpisodeError(loc.join(e.shard), f"episode {e.episode_id} is also "
                                   f"in {seen[e.episode_id]}")
        seen[e.episode_id] = e.shard
    return sorted(records, key=lambda r: r[0].episode_id)


def mcap_info(entries: list[ManifestEntry]) -> DatasetInfo:
    """A :class:`DatasetInfo` summarizing a folder of MCAP episodes."""
    counts: dict[str, dict[str, int]] = {}
    for e in entries:
        sub = counts.setdefault(e.category, {})
        sub[e.subtype] = sub.get(e.subtype, 0) + 1
    return DatasetInfo(num_episodes=len(entries), num_frames=sum(e.T for e in entries),
                       counts=counts, extra={"container": "mcap"})


class McapDataset(DatasetView):
    """A folder of MCAP episodes (``pz convert --to mcap``), read like a zarr dataset.

    Entries come from each file's ``pz.episode`` metadata record; ``shard`` is
    the file name. Arrays load on first use from the file's ``/pz/arrays/*``
    channels. It has no zarr shards: the training loader's direct chunk reads
    need a zarr dataset (``pz convert DIR --to zarr``).

    Args:
        metas: episode id -> meta, from the files' records.
    """

    container = "mcap"

    def __init__(self, loc: Location, info: DatasetInfo, entries: list[ManifestEntry], *,
                 metas: dict[str, dict[str, Any]], verify: Literal["chunks", "full"] = "chunks"):
        super().__init__(loc, info, entries, verify=verify)
        self._metas = metas

    @classmethod
    def open(cls, loc: Location, *, verify: Literal["chunks", "full"] = "chunks"
             ) -> McapDataset:
        """The folder's episodes (see :func:`mcap_records`)."""
        records = mcap_records(loc)
        entries = [e for e, _ in records]
        return cls(loc, mcap_info(entries), entries,
                   metas={e.episode_id: meta for e, meta in records}, verify=verify)

    def _subset(self, entries: list[ManifestEntry]) -> McapDataset:
        return type(self)(self.loc, self.info, entries, metas=self._metas, verify=self.verify)

    def read_whole(self, key: int | str) -> Episode:
        """An episode with every array read in one pass over its file."""
        entry = self.entries[self.index(key)]
        return load_all(self.loc, entry, self._metas[entry.episode_id])

    def _episode(self, entry: ManifestEntry) -> Episode:
        meta = self._metas[entry.episode_id]
        if self.verify != "full":
            return read_episode_mcap(self.loc, entry, meta)
        ep = load_all(self.loc, entry, meta)
        if entry.checksum and ep.checksum() != entry.checksum:
            raise ShardError(entry.shard, entry.episode_id, "content checksum differs "
                             "from the file's record")
        return ep
