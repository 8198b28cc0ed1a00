"""Training samples from episodes, in numpy: point sampling, normalization, augmentation.

:class:`SampleReader` is the framework-free core of
:class:`pz_dataset.torch.PointTrackDataset`. A sample is a pure function of
``(seed, epoch, draw, index)``, where ``draw`` is the position of the draw in
its epoch (:func:`sample_key`): repeated draws of one episode in an epoch are
different samples, and the same key gives the same arrays in any process.

Positions are expressed in the sample's frame (:mod:`pz_dataset.frames`): the
frame-0 camera's (the default, as in the paper) or the world's. Normalization
follows the paper: subtract the frame-0 centroid of the sampled points and
divide by their 99th-percentile distance from it; an augmentation rotation is
applied after that. :func:`denormalize` inverts both (back to metres in the
sample's frame), and the sample's ``to_world`` pose takes them on to world
metres, for scoring.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Literal

import numpy as np

from pz_dataset.config import Fraction, NonNegative, Probability, check_values
from pz_dataset.errors import ShardError
from pz_dataset.frames import (
    DEFAULT_FRAME,
    Frame,
    check_frame,
    frame_to_world,
    from_frame,
    to_frame,
)
from pz_dataset.geometry import axis_angle_to_matrix, random_rotation, unproject
from pz_dataset.io.fastread import ChunkCache
from pz_dataset.io.layout import EPISODES_GROUP, SHARDS_DIR
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.reader import Dataset, open_dataset
from pz_dataset.schema import Category

if TYPE_CHECKING:  # the sensor model is imported only when a reader uses it
    from pz_dataset.observe.sensor import SensorConfig

#: The paper's training mix weights: by subtype for deformables, else by category.
PAPER_MIX_WEIGHTS: dict[str, float] = {
    "shorts": 0.33, "tshirt": 0.33, "towel": 0.33, "articulated": 1.0, "rigid": 0.33,
}
CATEGORY_INDEX: dict[str, int] = {c.value: i for i, c in enumerate(Category)}
#: Conditioning tracks are padded to this many slots (the schema allows 1..3).
MAX_COND_TRACKS = 3
_NOISE_BANK = 1 << 20
#: last word of every sample's seed key: keeps sample streams apart from other
#: streams seeded with a prefix of the same words (numpy pads short keys with 0)
_SAMPLE_STREAM = 0x5A3D


def sample_key(seed: int, epoch: int, draw: int, index: int) -> list[int]:
    """The ``numpy.random.SeedSequence`` entropy of one training sample.

    Args:
        seed: the reader's base seed.
        epoch: the epoch of the draw.
        draw: the position of the draw in its epoch (0, 1, ...): two draws of the
            same episode in one epoch get different samples.
        index: the episode's index in the (filtered) dataset.

    Raises:
        ValueError: a negative value (numpy's seed words are unsigned).
    """
    words = [int(seed), int(epoch), int(draw), int(index)]
    if min(words) < 0:
        raise ValueError(f"seed, epoch, draw and index must be >= 0, got {words}")
    return [*words, _SAMPLE_STREAM]


@dataclass
class AugmentConfig:
    """The paper's augmentations; each is switched off by setting it to 0 / "none"."""

    #: random rotation of points, tracks and conditioning tracks about the centroid:
    #: "z" (world frame: about gravity, keeps the floor level; camera frame: about the
    #: line of sight to the centroid, a camera roll), "so3" (any rotation) or "none"
    rotation: Literal["none", "z", "so3"] = "z"
    #: std of Gaussian noise on the observed points [normalized units]
    point_noise_std: NonNegative = 0.01
    #: std of Gaussian noise on the conditioning tracks [normalized units]
    cond_noise_std: NonNegative = 0.01
    #: probability of applying each image augmentation below
    image_p: Probability = 0.5
    #: brightness offset drawn from U(-b, b), image in [0, 1]
    brightness: NonNegative = 0.2
    #: contrast factor drawn from U(1 - c, 1 + c) about the image mean
    contrast: Fraction = 0.2
    #: fraction of pixels set to 0 or 1 is drawn from U(0, s)
    salt_pepper: Fraction = 0.01
    #: std of additive Gaussian image noise
    image_noise_std: NonNegative = 0.03

    def validate(self) -> None:
        """Raise :class:`pz_dataset.config.ConfigError` (a ValueError) naming the first
        value that breaks its rule (a negative noise std, a probability outside [0, 1])."""
        check_values(self, where="augment")

    @classmethod
    def off(cls) -> AugmentConfig:
        return cls(rotation="none", point_noise_std=0.0, cond_noise_std=0.0, image_p=0.0,
                   brightness=0.0, contrast=0.0, salt_pepper=0.0, image_noise_std=0.0)


def normalization(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Frame-0 centroid [m] and 99th-percentile radius [m] of a point set (N, 3).

    The percentile is the order statistic nearest to 0.99 (N - 1).
    """
    pt = np.ascontiguousarray(points.T, dtype=np.float64)  # (3, N): fast row ops
    center = pt.mean(axis=1)
    d = pt - center[:, None]
    r2 = (d * d).sum(axis=0)
    k = int(round(0.99 * (len(r2) - 1)))
    radius = float(np.sqrt(np.partition(r2, k)[k]))
    return center, max(radius, 1e-6)


def _affine(x: np.ndarray, A: np.ndarray, b: np.ndarray, *, out: np.ndarray) -> np.ndarray:
    """``out = x @ A + b`` for x (..., 3) float32, avoiding numpy's slow size-3 broadcasts.

    ``out`` may be any writable view (a slice of a padded array, a row of a batch):
    every write goes through indexing of ``out`` itself, never through a reshape,
    which silently copies a non-contiguous array.
    """
    np.matmul(x, A, out=out)
    if out.ndim >= 2 and out.flags.c_contiguous:  # one pass over rows, b tiled along them
        rows = out.reshape(-1, out.shape[-2] * 3)  # a view: out is contiguous
        rows += np.tile(b, out.shape[-2])
    else:
        for j in range(3):
            out[..., j] += b[j]
    return out


def normalize(x: np.ndarray, center: np.ndarray, scale: float | np.ndarray,
              rotation: np.ndarray) -> np.ndarray:
    """Metres in the sample's frame -> normalized: ``((x - center) / scale) @ rotation.T``
    for x (..., 3)."""
    return ((x - center) / scale) @ rotation.T


def denormalize(x: np.ndarray, center: np.ndarray, scale: float | np.ndarray,
                rotation: np.ndarray) -> np.ndarray:
    """Normalized -> metres in the sample's frame, the inverse of :func:`normalize` (numpy
    or torch); :func:`pz_dataset.frames.from_frame` with the sample's ``to_world`` goes on
    to world metres."""
    return (x @ rotation) * scale + center


@dataclass(frozen=True)
class InputMap:
    """World positions [m] -> a model's normalized inputs in a frame, and back.

    The map a sample's positions went through, without augmentation: world ->
    ``frame`` (through ``to_world``'s inverse) -> minus ``center``, over ``scale``.
    Benchmark entries build one per scene with :meth:`of_scene` and invert it on
    their predictions, so that the harness scores in world metres.

    Attributes:
        frame: ``"camera"`` or ``"world"``.
        to_world: the 4x4 float64 map of ``frame`` coordinates to world [m].
        center: centroid [m] of the observed points, in ``frame``, shape (3,).
        scale: their 99th-percentile radius [m] (1 without normalization).
    """

    frame: Frame
    to_world: np.ndarray
    center: np.ndarray
    scale: float

    @classmethod
    def of_scene(cls, points: np.ndarray, cam_to_world: np.ndarray, frame: Frame, *,
                 normalize: bool = True, where: str = "scene") -> InputMap:
        """The map of a scene whose frame-0 points (N, 3) [m, world] and frame-0 camera
        pose (4, 4) are given, as :class:`SampleReader` builds it for ``frame``.

        Raises:
            ValueError: an unknown frame, a camera pose that is no rigid transform, or
                points not of shape (N, 3), N >= 1.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(f"{where}: points must have shape (N, 3), N >= 1, got {pts.shape}")
        pose = frame_to_world(frame, cam_to_world, where=where)
        local = to_frame(pts, pose)
        center, scale = normalization(local) if normalize else (np.zeros(3), 1.0)
        return cls(frame, pose, center, float(scale))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """World positions [m] (..., 3) -> normalized, in ``frame``, float64."""
        return (to_frame(x, self.to_world) - self.center) / self.scale

    def denormalize(self, x: np.ndarray) -> np.ndarray:
        """Normalized positions in ``frame`` (..., 3) -> world [m], float64."""
        return from_frame(np.asarray(x, dtype=np.float64) * self.scale + self.center,
                          self.to_world)


#: The steps of :meth:`SampleReader.sample`, in their order, by method name: each takes
#: and returns explicit values (the sensor step runs only with a sensor, the image step
#: only with an image). A profiler times a step by wrapping the method of that name on a
#: reader (``benchmarks/perf/loader.py`` does); the reader itself holds no timing code.
SAMPLE_STEPS: tuple[str, ...] = ("_choose_points", "_read", "_sense", "_frame_map", "_fill",
                                 "_image")


@dataclass(frozen=True)
class PointChoice:
    """The stored points a sample takes, from :meth:`SampleReader._choose_points`.

    Attributes:
        ranges: one or two ``(start, stop)`` runs of stored point indices, read in
            this order (two when a run wraps past the end).
        pick: None (the runs are the sample's points), or the indices (num_points,)
            int64 into the one run ``(0, N)`` when the episode has fewer points.
    """

    ranges: tuple[tuple[int, int], ...]
    pick: np.ndarray | None

    def point_idx(self) -> np.ndarray:
        """The stored index of each sampled point, (num_points,) int64."""
        if self.pick is not None:
            return self.pick
        return np.concatenate([np.arange(a, b) for a, b in self.ranges])


@dataclass(frozen=True)
class Observation:
    """What :meth:`SampleReader._read` (and the sensor step) gives of one episode, world
    metres, F sampled frames, n sampled points.

    Attributes:
        tracks: (F, n, 3) float32 target tracks.
        visible: (F, n) bool visibility.
        cond: (F, Na, 3) float32 conditioning tracks.
        points: (n, 3) float32 observed frame-0 points.
        to_world: (4, 4) float64 map of the sample's frame to world.
        rgb: the frame-0 image (H, W, 3) uint8, or None when the sample has no image
            and no sensor.
        sel: None, or the sensor step's order of the sampled points (n,) int64
            (indices into the chosen points).
    """

    tracks: np.ndarray
    visible: np.ndarray
    cond: np.ndarray
    points: np.ndarray
    to_world: np.ndarray
    rgb: np.ndarray | None
    sel: np.ndarray | None = None


@dataclass(frozen=True)
class FrameMap:
    """Stored world positions -> the sample's normalized, rotated frame, from
    :meth:`SampleReader._frame_map`: ``x -> x @ A + b``.

    Attributes:
        center: centroid [m] in the sample's frame (3,) float64 (zeros without
            normalization).
        scale: 99th-percentile radius [m] (1.0 without normalization).
        rotation: augmentation rotation (3, 3) float64 (identity without).
        A: (3, 3) float32, ``Rw R^T / scale``.
        b: (3,) float32, ``-(t Rw + center) R^T / scale``.
    """

    center: np.ndarray
    scale: float
    rotation: np.ndarray
    A: np.ndarray
    b: np.ndarray


class SampleReader:
    """Reads training samples from a dataset folder.

    Args:
        path: dataset folder or fsspec URL.
        num_points: points per sample; an episode with fewer points repeats
            randomly chosen ones.
        num_frames: frames per sample, frame 0 first.
        frame_stride: step between the stored frames taken.
        image_size: ``(height, width)`` the frame-0 image is resized to, an int
            for a square, or None for no image.
        normalize: apply the paper's normalization.
        augment: augmentations, or None for none.
        points_from: ``"tracks"`` (frame-0 tracks, equal to the unprojected
            depth within 1 mm by validation) or ``"depth"`` (unproject depth).
        frame: coordinates of every position of a sample: ``"camera"`` (the
            frame-0 camera's, as in the paper) or ``"world"`` (z up); see
            :mod:`pz_dataset.frames`.
        sensor: a commodity RGB-D camera's noise
            (:class:`pz_dataset.observe.sensor.SensorConfig`) applied to what the
            model sees, or None for the exact observation: the frame-0 image gets
            blur and RGB noise, the observed points are unprojected from the noisy
            depth at their pixels, and points whose depth the sensor loses are
            replaced by repeats of measured ones (with their tracks). Target
            tracks, visibility and conditioning tracks stay exact.
        seed: base seed of every random draw.
        category, subtype, split: filters, as for :func:`pz_dataset.open`.
    """

    def __init__(self, path: str, *, num_points: int = 2048, num_frames: int = 10,
                 frame_stride: int = 1, image_size: int | tuple[int, int] | None = 224,
                 normalize: bool = True, augment: AugmentConfig | None = None,
                 points_from: Literal["tracks", "depth"] = "tracks",
                 frame: Frame = DEFAULT_FRAME, sensor: SensorConfig | None = None, seed: int = 0,
                 category: str | list[str] | None = None, subtype: str | list[str] | None = None,
                 split: str | list[str] | None = None):
        if num_points < 1 or num_frames < 1 or frame_stride < 1:
            raise ValueError("num_points, num_frames and frame_stride must be >= 1")
        if points_from not in ("tracks", "depth"):
            raise ValueError(f"points_from must be 'tracks' or 'depth', got {points_from!r}")
        self.frame: Frame = check_frame(frame)
        ds = open_dataset(path, category=category, subtype=subtype, split=split)
        if not isinstance(ds, Dataset):
            raise ValueError(f"{path}: a {ds.container} dataset has no zarr shards, which the "
                             "training loader reads directly; convert it with pz convert "
                             f"{path} --to zarr --out DATASET")
        self.ds: Dataset = ds
        self.path = path
        self.num_points = num_points
        self.frames = np.arange(num_frames) * frame_stride
        self.image_size = (image_size, image_size) if isinstance(image_size, int) else image_size
        self.normalize = normalize
        if augment is not None:
            augment.validate()
        self.augment = augment
        self.points_from = points_from
        if sensor is not None:
            sensor.validate()
        self.sensor = sensor
        self.seed = int(seed)
        need = int(self.frames[-1]) + 1
        self._need, self._stride = need, frame_stride
        short = [e.episode_id for e in self.ds.entries if e.T < need]
        if short:
            raise ValueError(f"{len(short)} episodes have fewer than {need} frames "
                             f"(num_frames={num_frames}, frame_stride={frame_stride}), "
                             f"e.g. {short[0]}; filter them out or lower the stride")
        self._pid: int | None = None
        self._cache: ChunkCache | None = None
        self._noise: np.ndarray | None = None
        self._scratch: tuple[np.ndarray, np.ndarray] | None = None
        #: episode index -> its frame-0 ``to_world`` pose, read once per process
        self._poses: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.ds)

    def __getstate__(self) -> dict:
        """Pickled (a DataLoader worker started by spawn or forkserver, the default on
        Linux from Python 3.14) without this process's chunk readers, work buffers and
        caches, which the other process makes afresh on first use."""
        state = dict(self.__dict__)
        state.update(_pid=None, _cache=None, _noise=None, _scratch=None, _poses={})
        return state

    @property
    def entries(self) -> list[ManifestEntry]:
        return self.ds.entries

    def _chunks(self) -> ChunkCache:
        if self._pid != os.getpid():  # a DataLoader worker after fork: fresh handles
            self._cache = self.ds.chunk_cache()  # checks arrays against the manifest
            self._pid = os.getpid()
        assert self._cache is not None
        return self._cache

    def _image_scratch(self, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Float32 and uint8 work buffers of an image's shape, kept between samples."""
        if self._scratch is None or self._scratch[0].shape != shape:
            self._scratch = (np.empty(shape, np.float32), np.empty(shape, np.uint8))
        return self._scratch

    def _noise_bank(self) -> np.ndarray:
        """Seeded Gaussian image noise in 0..255 units; samples take random windows of it."""
        if self._noise is None:
            assert self.augment is not None
            g = np.random.default_rng([self.seed, 0x5EED])
            self._noise = g.standard_normal(_NOISE_BANK, dtype=np.float32)
            self._noise *= np.float32(255.0 * self.augment.image_noise_std)
        return self._noise

    def sample_shapes(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Shape and dtype of every key of a sample."""
        n, F = self.num_points, len(self.frames)
        f32 = np.dtype(np.float32)
        shapes = {
            "points": ((n, 3), f32),
            "point_idx": ((n,), np.dtype(np.int64)),
            "tracks": ((F, n, 3), f32),
            "visible": ((F, n), np.dtype(bool)),
            "cond_tracks": ((F, MAX_COND_TRACKS, 3), f32),
            "cond_mask": ((MAX_COND_TRACKS,), np.dtype(bool)),
            "center": ((3,), f32),
            "scale": ((), f32),
            "rotation": ((3, 3), f32),
            "to_world": ((4, 4), f32),
            "category": ((), np.dtype(np.int64)),
            "index": ((), np.dtype(np.int64)),
        }
        if self.image_size is not None:
            shapes["image"] = ((3, *self.image_size), np.dtype(np.uint8))
        return shapes

    def sample(self, index: int, epoch: int = 0, draw: int | None = None, *,
               out: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The sample of episode ``index`` drawn at position ``draw`` of ``epoch``.

        Every random choice (points, rotation, noise, image augmentations) comes
        from ``numpy.random.default_rng(sample_key(seed, epoch, draw, index))``, drawn
        by the steps of :data:`SAMPLE_STEPS` in their order.
        ``draw`` None stands for ``draw = index``, the right key when each episode
        is drawn at most once per epoch (a plain or shuffled pass over the dataset).

        With ``out`` (arrays shaped as :meth:`sample_shapes`, any writable views),
        the sample is written into it, which saves a copy when filling a batch.
        """
        if out is None:
            out = {k: np.empty(shape, dtype) for k, (shape, dtype) in self.sample_shapes().items()}
        e = self.ds.entries[index]
        rng = np.random.default_rng(
            sample_key(self.seed, epoch, index if draw is None else draw, index))
        choice = self._choose_points(e.N, rng)
        try:
            obs = self._read(index, choice)
            if self.sensor is not None:
                obs = self._sense(index, choice, obs, rng)
        except Exception as exc:  # name the shard and episode, whatever broke
            raise ShardError(e.shard, e.episode_id,
                             f"cannot read sample ({type(exc).__name__}: {exc})") from exc
        fmap = self._frame_map(obs, rng)
        self._fill(index, choice, obs, fmap, rng, out=out)
        if obs.rgb is not None and self.image_size is not None:
            self._image(obs.rgb, rng, out=out["image"])
        return out

    def _base(self, index: int) -> str:
        """The store path of episode ``index``'s arrays."""
        e = self.ds.entries[index]
        return f"{SHARDS_DIR}/{e.shard}/{EPISODES_GROUP}/{e.episode_id}"

    def _choose_points(self, N: int, rng: np.random.Generator) -> PointChoice:
        """Step 1: which of an episode's ``N`` stored points the sample takes.

        With ``N >= num_points``, a run of consecutive stored points from a uniform
        start, wrapping past the end (every point is in a sample with probability
        ``num_points / N``); else every point once in random order, then random
        repeats.
        """
        n = self.num_points
        if N >= n:
            off = int(rng.integers(0, N))
            ranges = [(off, min(off + n, N))] + ([(0, off + n - N)] if off + n > N else [])
            return PointChoice(tuple(ranges), None)
        pick = np.concatenate([rng.permutation(N), rng.integers(0, N, n - N)])
        return PointChoice(((0, N),), pick)

    def _window(self, cache: ChunkCache, key: str, choice: PointChoice,
                *lead: slice) -> np.ndarray:
        """Array ``key`` at the chosen points (its axis after the ``lead`` slices)."""
        ranges, pick = choice.ranges, choice.pick
        if len(ranges) == 1:
            block = cache.read(key, *lead, slice(*ranges[0]))
            return block if pick is None else np.take(block, pick, axis=len(lead))
        # a wrapped run: both pieces straight into one block, no concatenation
        n = self.num_points
        arr = cache.array(key)
        head = [len(range(*s.indices(d))) for s, d in zip(lead, arr.shape, strict=False)]
        block = np.empty((*head, n, *arr.shape[len(lead) + 1:]), arr.dtype)
        whole = (slice(None),) * len(lead)
        (a0, b0), (a1, b1) = ranges
        cache.read(key, *lead, slice(a0, b0), out=block[(*whole, slice(0, b0 - a0))])
        cache.read(key, *lead, slice(a1, b1), out=block[(*whole, slice(b0 - a0, n))])
        return block

    def _read(self, index: int, choice: PointChoice) -> Observation:
        """Step 2: the stored arrays of episode ``index`` at the chosen points and frames
        (wrapped-window reads), the observed points and the frame-0 image."""
        cache = self._chunks()
        base = self._base(index)
        frames, fs = slice(0, self._need), slice(0, self._need, self._stride)
        tracks = self._window(cache, f"{base}/tracks", choice, frames)[fs]
        visible = self._window(cache, f"{base}/visible", choice, frames)[fs]
        cond = cache.read(f"{base}/cond_tracks", frames)[fs]
        if self.points_from == "depth":
            uv = self._window(cache, f"{base}/track_uv", choice)
            d0 = cache.read(f"{base}/depth", slice(0, 1))[0]
            col = np.rint(uv[:, 0]).astype(np.int64)
            row = np.rint(uv[:, 1]).astype(np.int64)
            K = cache.read(f"{base}/K")
            cam0 = cache.read(f"{base}/cam_to_world", slice(0, 1))[0]
            points = unproject(uv, d0[row, col], K, cam0).astype(np.float32)
        else:
            points = tracks[0]
        to_world = self._pose(index, cache, base)
        rgb = cache.read(f"{base}/rgb", slice(0, 1))[0] \
            if self.image_size or self.sensor else None
        return Observation(tracks, visible, cond, points, to_world, rgb)

    def _sense(self, index: int, choice: PointChoice, obs: Observation,
               rng: np.random.Generator) -> Observation:
        """Step 3, with a sensor only: what a commodity RGB-D camera would have given of
        frame 0. The observed points [m, world] unprojected from the noisy depth, the
        noisy image, and the sample's point order ``sel`` (points with lost depth
        replaced by repeats of measured ones, with their tracks and visibility; all of
        them kept when the sensor lost every one)."""
        from pz_dataset.observe.sensor import apply_sensor_noise

        cache = self._chunks()
        base = self._base(index)
        uv = self._window(cache, f"{base}/track_uv", choice)
        d0 = cache.read(f"{base}/depth", slice(0, 1))[0]
        K = cache.read(f"{base}/K")
        cam0 = cache.read(f"{base}/cam_to_world", slice(0, 1))[0]
        noisy_rgb, noisy_d = apply_sensor_noise(obs.rgb, d0, K, rng, self.sensor)
        col = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, d0.shape[1] - 1)
        row = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, d0.shape[0] - 1)
        z = noisy_d[row, col]
        measured = np.flatnonzero(z > 0)
        sel = np.arange(len(uv))
        if 0 < len(measured) < len(uv):
            lost = np.flatnonzero(z <= 0)
            sel[lost] = rng.choice(measured, len(lost))
        elif len(measured) == 0:
            z = d0[row, col]
        points = unproject(uv[sel], z[sel], K, cam0).astype(np.float32)
        return replace(obs, tracks=obs.tracks[:, sel], visible=obs.visible[:, sel],
                       points=points, rgb=noisy_rgb, sel=sel)

    def _frame_map(self, obs: Observation, rng: np.random.Generator) -> FrameMap:
        """Step 4: the map of stored world positions to the sample's normalized,
        rotated frame: the normalization (centroid, radius) and the augmentation
        rotation, as one affine map."""
        # stored positions are world; the sample's frame is x_f = (x - t) @ Rw
        Rw, tw = obs.to_world[:3, :3], obs.to_world[:3, 3]
        world = self.frame == "world"
        if self.normalize:
            center, scale = normalization(obs.points)  # the radius is the same in any frame
            if not world:
                center = (center - tw) @ Rw
        else:
            center, scale = np.zeros(3), 1.0
        aug = self.augment
        rot = np.eye(3)
        if aug is not None and aug.rotation == "z":
            a = rng.uniform(0, 2 * np.pi)
            if world:  # about gravity
                c, s = np.cos(a), np.sin(a)
                rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            else:  # about the line of sight to the centroid: a roll of the camera
                sight = center if self.normalize else (
                    obs.points.mean(axis=0, dtype=np.float64) - tw) @ Rw
                rot = axis_angle_to_matrix(_unit(sight) * a)
        elif aug is not None and aug.rotation == "so3":
            rot = random_rotation(rng)
        # one affine map x -> x A + b from stored world positions: A = Rw R^T / s and
        # b = -(t Rw + c) R^T / s (world frame: Rw = I, t = 0)
        if world:
            A = (rot.T / scale).astype(np.float32)
            b = (-center @ rot.T / scale).astype(np.float32)
        else:
            A = (Rw @ rot.T / scale).astype(np.float32)
            b = (-(tw @ Rw + center) @ rot.T / scale).astype(np.float32)
        return FrameMap(center, scale, rot, A, b)

    def _fill(self, index: int, choice: PointChoice, obs: Observation, fmap: FrameMap,
              rng: np.random.Generator, *, out: dict[str, np.ndarray]) -> None:
        """Step 5: every key of ``out`` but the image: positions through the frame map,
        point and conditioning-track noise, visibility, point indices, small keys."""
        A, b = fmap.A, fmap.b
        _affine(obs.tracks, A, b, out=out["tracks"])
        if self.points_from == "tracks" and self.sensor is None:
            out["points"][...] = out["tracks"][0]
        else:
            _affine(obs.points, A, b, out=out["points"])
        na = obs.cond.shape[1]
        cond_out = out["cond_tracks"]
        cond_out[...] = 0.0
        _affine(obs.cond, A, b, out=cond_out[:, :na])
        aug = self.augment
        if aug is not None and aug.point_noise_std > 0:
            z = rng.standard_normal((self.num_points, 3), dtype=np.float32)
            z *= np.float32(aug.point_noise_std)
            out["points"] += z
        if aug is not None and aug.cond_noise_std > 0:
            z = rng.standard_normal(obs.cond.shape, dtype=np.float32)
            z *= np.float32(aug.cond_noise_std)
            cond_out[:, :na] += z
        out["visible"][...] = obs.visible
        pidx = choice.point_idx()
        out["point_idx"][...] = pidx if obs.sel is None else pidx[obs.sel]
        out["cond_mask"][...] = np.arange(MAX_COND_TRACKS) < na
        out["center"][...] = fmap.center
        out["scale"][...] = fmap.scale
        out["rotation"][...] = fmap.rotation
        out["to_world"][...] = obs.to_world
        out["category"][...] = CATEGORY_INDEX[self.ds.entries[index].category]
        out["index"][...] = index

    def _pose(self, index: int, cache: ChunkCache, base: str) -> np.ndarray:
        """The 4x4 float64 map of episode ``index``'s sample frame to world [m]."""
        pose = self._poses.get(index)
        if pose is None:
            cam0 = None
            if self.frame == "camera":
                cam0 = cache.read(f"{base}/cam_to_world", slice(0, 1))[0]
            pose = frame_to_world(self.frame, cam0,
                                  where=f"episode {self.entries[index].episode_id}")
            self._poses[index] = pose
        return pose

    def _image(self, rgb: np.ndarray, rng: np.random.Generator, *, out: np.ndarray) -> None:
        """Resize and augment the frame-0 image in 8 bits into ``out`` (3, h, w) uint8."""
        h, w = self.image_size  # type: ignore[misc]
        aug = self.augment
        if rgb.shape[:2] != (h, w):
            from PIL import Image

            rgb = np.asarray(Image.fromarray(rgb).resize((w, h), Image.BILINEAR))
        if aug is None or aug.image_p <= 0:
            out[...] = rgb.transpose(2, 0, 1)
            return
        u = rng.random(4)
        gain, offset = 1.0, 0.0
        if aug.brightness > 0 and u[0] < aug.image_p:
            offset = 255.0 * rng.uniform(-aug.brightness, aug.brightness)
        if aug.contrast > 0 and u[1] < aug.image_p:
            m = float(rgb[::4, ::4].mean())  # mean of a 1/16 subsample
            gain = rng.uniform(1 - aug.contrast, 1 + aug.contrast)
            offset += m * (1.0 - gain)
        noise = aug.image_noise_std > 0 and u[2] < aug.image_p
        if gain == 1.0 and offset == 0.0 and not noise:
            out[...] = rgb.transpose(2, 0, 1)
        else:  # brightness, contrast and noise in float, then back to 8 bits
            f, f8 = self._image_scratch(rgb.shape)  # reused: no fresh pages per sample
            np.multiply(rgb, np.float32(gain), out=f)  # (h, w, 3)
            if noise:
                bank = self._noise_bank()
                start = int(rng.integers(0, len(bank) - f.size))
                f += bank[start:start + f.size].reshape(f.shape)
            if offset != 0.0:
                f += np.float32(offset)
            np.clip(f, 0.0, 255.0, out=f)
            np.copyto(f8, f, casting="unsafe")
            out[...] = f8.transpose(2, 0, 1)
        if aug.salt_pepper > 0 and u[3] < aug.image_p:
            k = int(rng.uniform(0, aug.salt_pepper) * h * w)
            rows, cols = np.divmod(rng.integers(0, h * w, k), w)  # indexing: any view works
            out[:, rows, cols] = rng.integers(0, 2, k).astype(np.uint8) * 255


def _unit(v: np.ndarray) -> np.ndarray:
    """``v`` / |v|; the optical axis z for a (near) zero vector (camera frame)."""
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def mix_probabilities(entries: list[ManifestEntry], weights: dict[str, float]) -> np.ndarray:
    """Per-episode sampling probabilities for a category/subtype mix.

    An episode's group is its subtype when ``weights`` names it, else its
    category. Each group gets probability proportional to its weight, shared
    equally by its episodes.

    Raises:
        ValueError: an episode belongs to no weighted group, or no weight is > 0.
    """
    groups = []
    for e in entries:
        g = e.subtype if e.subtype in weights else e.category
        if g not in weights:
            raise ValueError(f"episode {e.episode_id} ({e.category}/{e.subtype}) has "
                             f"no mix weight; weights name {sorted(weights)}")
        groups.append(g)
    present = sorted(set(groups))
    total = sum(weights[g] for g in present)
    if total <= 0:
        raise ValueError(f"mix weights of the groups present ({present}) sum to 0")
    counts = {g: groups.count(g) for g in present}
    return np.array([weights[g] / total / counts[g] for g in groups])
