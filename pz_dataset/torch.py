"""PyTorch loading: :class:`PointTrackDataset` and :class:`CategoryMixSampler`.

    >>> from torch.utils.data import DataLoader
    >>> from pz_dataset.loader import AugmentConfig
    >>> from pz_dataset.torch import PointTrackDataset, CategoryMixSampler
    >>> ds = PointTrackDataset("data/", num_points=2048, augment=AugmentConfig())
    >>> sampler = CategoryMixSampler(ds, num_samples=10_000, seed=0)
    >>> loader = DataLoader(ds, batch_size=64, sampler=sampler, num_workers=2)
    >>> for epoch in range(10):
    ...     sampler.set_epoch(epoch)
    ...     for batch in loader: ...

Each sample is a dict of tensors (shapes without the batch dimension; ``n`` =
``num_points``, ``F`` = ``num_frames``), its positions in the sample's ``frame``
(``"camera"``, the frame-0 camera's, by default; or ``"world"``):

==============  ===============  =====================================================
key             shape, dtype     meaning
==============  ===============  =====================================================
points          (n, 3) float32   observed frame-0 points, normalized (+ noise)
point_idx       (n,) int64       index of each point into the episode's N points
tracks          (F, n, 3) f32    target tracks of those points, normalized; frame 0 first
visible         (F, n) bool      visibility of each target point
cond_tracks     (F, 3, 3) f32    conditioning tracks, normalized (+ noise), zero-padded
cond_mask       (3,) bool        which conditioning slots are real
image           (3, h, w) uint8  frame-0 RGB, resized (+ augmentations); /255 for [0, 1]
center          (3,) float32     normalization centroid [m], in the sample's frame
scale           () float32       normalization radius [m]
rotation        (3, 3) float32   augmentation rotation
to_world        (4, 4) float32   the sample's frame -> world [m] (cam_to_world[0] or I)
category        () int64         0 deformable, 1 articulated, 2 rigid
index           () int64         episode index in the dataset
==============  ===============  =====================================================

Samples are deterministic per ``(seed, epoch, draw, index)``, in the main
process and in any DataLoader worker, where ``draw`` is the position of the draw
in its epoch. :class:`CategoryMixSampler` yields ``(index, epoch, draw)`` keys,
which carries the epoch into persistent workers and makes repeated draws of one
episode different samples. A key ``(index, epoch)`` or a plain integer index
(whose epoch is :meth:`PointTrackDataset.set_epoch`'s) takes ``draw = index``:
right for passes that draw each episode at most once per epoch.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, Sampler, default_collate
from torch.utils.data._utils.collate import default_collate_fn_map

from pz_dataset.batchpool import PooledBatch, worker_pool
from pz_dataset.frames import DEFAULT_FRAME, Frame, check_frame
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.loader import (
    PAPER_MIX_WEIGHTS,
    AugmentConfig,
    SampleReader,
    mix_probabilities,
)

if TYPE_CHECKING:
    from pz_dataset.observe.sensor import SensorConfig
from pz_dataset.loader import denormalize as _denormalize

__all__ = ["PAPER_MIX_WEIGHTS", "AugmentConfig", "BatchSample", "CategoryMixSampler",
           "PointTrackDataset", "batch_tensors", "collate", "denormalize", "make_loader"]

_TORCH_DTYPES = {np.dtype(k).str: v for k, v in [
    ("float32", torch.float32), ("bool", torch.bool), ("uint8", torch.uint8),
    ("int64", torch.int64), ("int32", torch.int32)]}


Key = int | tuple[int, int] | tuple[int, int, int]


class PointTrackDataset(Dataset):
    """Training samples of a dataset folder.

    Arguments as :class:`pz_dataset.loader.SampleReader` (``frame="camera"`` or
    ``"world"``, ``augment``, ``sensor`` and the filters among them: an unknown
    split, category or subtype raises ``ValueError``; ``split="all"``, as ``--split all``,
    keeps every split); ``ds[i]`` is one sample,
    ``ds[(i, epoch)]`` one sample at an explicit epoch, ``ds[(i, epoch, draw)]``
    the sample of draw ``draw`` of that epoch, ``ds[[k1, k2, ...]]`` a batch. A
    batching ``DataLoader`` gets each batch built in one piece through
    :meth:`__getitems__` (same values as per-sample reads).
    """

    def __init__(self, path: str, num_points: int = 2048, *, num_frames: int = 10,
                 frame_stride: int = 1, image_size: int | tuple[int, int] | None = 224,
                 normalize: bool = True, augment: AugmentConfig | None = None,
                 points_from: Literal["tracks", "depth"] = "tracks",
                 frame: Frame = DEFAULT_FRAME, sensor: SensorConfig | None = None,
                 seed: int = 0, category: str | list[str] | None = None,
                 subtype: str | list[str] | None = None,
                 split: str | list[str] | None = None):
        self.reader = SampleReader(
            path, num_points=num_points, num_frames=num_frames, frame_stride=frame_stride,
            image_size=image_size, normalize=normalize, augment=augment,
            points_from=points_from, frame=frame, sensor=sensor, seed=seed,
            category=category, subtype=subtype, split=split)
        self.epoch = 0

    def __repr__(self) -> str:
        r = self.reader
        return (f"PointTrackDataset({r.path!r}, {len(self)} episodes, num_points="
                f"{r.num_points}, num_frames={len(r.frames)}, frame={r.frame!r}, "
                f"image_size={r.image_size}, augment={'on' if r.augment else 'off'}, "
                f"sensor={'on' if r.sensor else 'off'})")

    def __len__(self) -> int:
        return len(self.reader)

    @property
    def entries(self) -> list[ManifestEntry]:
        return self.reader.entries

    @property
    def frame(self) -> Frame:
        """The frame of the samples' positions (``"camera"`` or ``"world"``)."""
        return self.reader.frame

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def _key(self, key: Key) -> tuple[int, int, int | None]:
        """``(index, epoch, draw)`` of a key; draw None means draw = index."""
        if not isinstance(key, tuple):
            return int(key), self.epoch, None
        if len(key) == 2:
            return int(key[0]), int(key[1]), None
        if len(key) == 3:
            return int(key[0]), int(key[1]), int(key[2])
        raise TypeError(f"a sample key is index, (index, epoch) or (index, epoch, draw); "
                        f"got a tuple of {len(key)}")

    def __getitem__(self, key: Key | list[Key]) -> dict[str, torch.Tensor]:
        if isinstance(key, list):
            return self._batch(key)
        index, epoch, draw = self._key(key)
        arrays = self.reader.sample(index, epoch, draw)
        return {k: torch.from_numpy(v) for k, v in arrays.items()}

    def __getitems__(self, keys: list[Key]) -> list[BatchSample]:
        """The samples of ``keys`` for a batching ``DataLoader``, built as one batch.

        PyTorch's map-style fetcher calls this (instead of ``ds[k]`` per key) whenever
        it batches. The batch is written in one piece (as ``ds[keys]``: one buffer, in
        shared memory inside a worker) and each returned sample is a
        :class:`BatchSample`, a dict of views of its row; ``default_collate`` then
        hands the batch back as it is, with no stacking copy, so a plain
        ``DataLoader(ds, batch_size=32, shuffle=True, num_workers=2)`` moves one buffer
        per batch from its workers. The values are those of ``ds[k]`` for each key.
        """
        batch = self._batch(list(keys))
        return [BatchSample({k: v[b] for k, v in batch.items()}, batch, b)
                for b in range(len(keys))]

    def _batch(self, keys: list) -> dict[str, torch.Tensor]:
        """A whole batch written into one set of tensors (no per-sample collation).

        Every key's tensor is a view of one byte buffer (:func:`batch_tensors`); in a
        DataLoader worker that buffer is shared memory from the start (one of the
        worker's reused buffers when one is free, :mod:`pz_dataset.batchpool`), so
        handing the batch to the main process copies nothing and passes one file
        descriptor, not one per key.
        """
        in_worker = torch.utils.data.get_worker_info() is not None
        out = batch_tensors(self.reader.sample_shapes(), len(keys), shared=in_worker)
        views = {k: t.numpy() for k, t in out.items()}
        for b, key in enumerate(keys):
            index, epoch, draw = self._key(key)
            self.reader.sample(index, epoch, draw, out={k: v[b, ...] for k, v in views.items()})
        return out


class BatchSample(dict):
    """One sample of a batch that :meth:`PointTrackDataset.__getitems__` built in one
    piece: a plain dict of tensors (views of row ``position`` of ``batch``'s).

    ``default_collate`` (and :func:`collate`) give back ``batch`` itself when handed
    every row of one batch in order; any other list of samples is stacked as usual.
    """

    __slots__ = ("batch", "position", "_views")

    def __init__(self, sample: dict[str, torch.Tensor], batch: dict[str, torch.Tensor],
                 position: int):
        super().__init__(sample)
        self.batch = batch
        self.position = position
        self._views = tuple(sample.values())

    def unchanged(self) -> bool:
        """Whether it still holds exactly the row views it was made with."""
        return len(self) == len(self._views) and all(
            a is b for a, b in zip(self.values(), self._views, strict=True))

    def __reduce__(self):  # pickled (a custom collate_fn returning it): a plain dict
        return dict, (dict(self),)


def _whole_batch(samples: list) -> dict[str, torch.Tensor] | None:
    """The batch ``samples`` are, when they are every row of one batch built by
    :meth:`PointTrackDataset.__getitems__`, in order and unchanged; else None."""
    first = samples[0]
    if not isinstance(first, BatchSample):
        return None
    batch = first.batch
    if len(next(iter(batch.values()))) != len(samples):
        return None
    for b, s in enumerate(samples):
        if not isinstance(s, BatchSample) or s.batch is not batch or s.position != b \
                or not s.unchanged():
            return None
    return batch if isinstance(batch, PooledBatch) else dict(batch)


def _collate_batch_samples(samples: list, *, collate_fn_map=None) -> Any:
    """``default_collate``'s rule for :class:`BatchSample`: the built batch, or the
    samples stacked as plain dicts."""
    whole = _whole_batch(samples)
    if whole is not None:
        return whole
    return default_collate([dict(s) for s in samples])


# the documented extension point of torch.utils.data.default_collate (its docstring
# extends ``default_collate_fn_map`` in place); looked up by exact type first
default_collate_fn_map[BatchSample] = _collate_batch_samples


#: byte alignment of each key's tensor inside a batch's buffer (a cache line)
_ALIGN = 64


def batch_tensors(shapes: dict[str, tuple[tuple[int, ...], np.dtype]], batch: int, *,
                  shared: bool = False) -> dict[str, torch.Tensor]:
    """Uninitialized tensors (batch, *shape) of each key, views of one byte buffer.

    Each key starts at a multiple of 64 bytes. ``shared``: the buffer is in shared
    memory, which a DataLoader worker hands to the main process as one file
    descriptor (the tensors arrive as views of one storage there too). Inside a
    worker that buffer is one of the worker's reused ones when one is free
    (:mod:`pz_dataset.batchpool`; the result is then a
    :class:`~pz_dataset.batchpool.PooledBatch`), else fresh shared memory.
    """
    offsets, size = {}, 0
    for k, (shape, dtype) in shapes.items():
        offsets[k] = size
        size += -(-batch * int(np.prod(shape, dtype=np.int64)) * dtype.itemsize // _ALIGN) \
            * _ALIGN
    size = max(size, 1)
    pool = worker_pool() if shared else None
    taken = pool.take(size) if pool is not None else None
    if taken is not None:
        buf, fd = taken
    else:
        buf = torch.UntypedStorage._new_shared(size) if shared else None
        # _new_shared: shared pages from the start, as default_collate does in a worker
        # (share_memory_ would allocate private pages first and copy them over)
        buf = torch.empty(size, dtype=torch.uint8) if buf is None else \
            torch.empty(0, dtype=torch.uint8).set_(buf)
    out = {}
    for k, (shape, dtype) in shapes.items():
        n = batch * int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        out[k] = buf[offsets[k]:offsets[k] + n].view(_TORCH_DTYPES[dtype.str]).view(
            batch, *shape)
    return PooledBatch(out, buf, fd) if taken is not None else out


def collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """A ``collate_fn`` for a plain ``DataLoader``: the samples stacked as
    ``default_collate`` stacks them (same keys, dtypes, shapes and values), every key a
    view of one buffer (:func:`batch_tensors`), in shared memory inside a worker, so
    that a batch crosses to the main process as one file descriptor, not one per key.

        >>> DataLoader(ds, batch_size=32, shuffle=True, num_workers=2, collate_fn=collate)

    Raises:
        ValueError: no samples, or samples whose keys, shapes or dtypes differ.
    """
    if not samples:
        raise ValueError("collate: no samples")
    whole = _whole_batch(samples)
    if whole is not None:  # a batch __getitems__ built: already one buffer
        return whole
    first = samples[0]
    shapes = {k: (tuple(v.shape), np.dtype(v.numpy().dtype)) for k, v in first.items()}
    for i, s in enumerate(samples[1:], start=1):
        got = {k: (tuple(v.shape), np.dtype(v.numpy().dtype)) for k, v in s.items()}
        if got != shapes:
            bad = sorted(k for k in set(got) | set(shapes) if got.get(k) != shapes.get(k))
            raise ValueError(f"collate: sample {i} differs from sample 0 in {bad}")
    in_worker = torch.utils.data.get_worker_info() is not None
    out = batch_tensors(shapes, len(samples), shared=in_worker)
    for k, t in out.items():
        torch.stack([s[k] for s in samples], out=t)
    return out


def denormalize(x: torch.Tensor, sample: dict[str, torch.Tensor], *,
                world: bool = True) -> torch.Tensor:
    """Normalized points (..., 3) back to meters, with a sample's (or batch's) keys.

    ``world`` True: world meters, through the sample's ``to_world`` pose (whatever
    the sample's frame); False: meters in the sample's own frame. For a batch,
    ``x`` has shape (B, ..., 3) and the keys carry the batch dim.
    """
    center, scale, rot = sample["center"], sample["scale"], sample["rotation"]
    pose = sample.get("to_world") if world else None
    if center.dim() == 1:
        out = _denormalize(x, center, scale, rot)
        return out if pose is None else out @ pose[:3, :3].T + pose[:3, 3]
    extra = x.dim() - 2
    c = center.reshape(center.shape[0], *([1] * extra), 3)
    s = scale.reshape(scale.shape[0], *([1] * (extra + 1)))
    flat = x.reshape(x.shape[0], -1, 3) @ rot  # (B, M, 3)
    out = flat.reshape(x.shape) * s + c
    if pose is None:
        return out
    R = pose[:, :3, :3].transpose(1, 2)  # (B, 3, 3)
    t = pose[:, :3, 3].reshape(pose.shape[0], *([1] * extra), 3)
    return (out.reshape(x.shape[0], -1, 3) @ R).reshape(x.shape) + t


class CategoryMixSampler(Sampler):
    """Draws episodes by category/subtype weights (default: the paper's mix).

    Args:
        dataset: a :class:`PointTrackDataset`.
        weights: group -> weight; a group is a subtype named in ``weights``, else
            the category. Default :data:`PAPER_MIX_WEIGHTS` (shorts, tshirt, towel
            0.33 each, articulated 1.0, rigid 0.33).
        num_samples: draws per epoch (default: the dataset's length).
        seed: base seed; draws are a function of ``(seed, epoch)``.
        replacement: draw with replacement (required when ``num_samples`` exceeds
            the number of episodes with non-zero probability).

    Yields ``(index, epoch, draw)`` keys, ``draw`` = 0, 1, ... the position in the
    epoch, so that an episode drawn twice gives two different samples.
    """

    def __init__(self, dataset: PointTrackDataset, weights: dict[str, float] | None = None,
                 num_samples: int | None = None, seed: int = 0, replacement: bool = True):
        self.probs = mix_probabilities(dataset.entries, weights or PAPER_MIX_WEIGHTS)
        self.num_samples = len(dataset) if num_samples is None else int(num_samples)
        if not replacement and self.num_samples > int((self.probs > 0).sum()):
            raise ValueError("num_samples exceeds the episodes available without replacement")
        self.seed = int(seed)
        self.replacement = replacement
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[tuple[int, int, int]]:
        rng = np.random.default_rng([self.seed, self.epoch])
        picks = rng.choice(len(self.probs), size=self.num_samples, replace=self.replacement,
                           p=self.probs)
        for draw, i in enumerate(picks.tolist()):
            yield i, self.epoch, draw


def make_loader(dataset: PointTrackDataset, batch_size: int, *,
                sampler: Sampler | None = None, num_workers: int = 2, drop_last: bool = False,
                frame: Frame | None = None, **kwargs: Any) -> DataLoader:
    """A DataLoader that builds each batch in one piece inside the worker.

    Same samples as ``DataLoader(dataset, batch_size, sampler=...)``, which also
    builds each batch in one piece (:meth:`PointTrackDataset.__getitems__`): no
    per-sample tensors, no collation copy, batches born in shared memory (a worker's
    reused buffers, :mod:`pz_dataset.batchpool`), every key a view of one buffer
    (:func:`batch_tensors`: one file descriptor per batch); a 4-batch prefetch. The
    default sampler is a :class:`CategoryMixSampler` with the paper's weights.
    ``frame`` ("camera" or "world"), when given, is the frame the caller expects:
    a dataset built in the other frame is refused (the frame is the dataset's
    option, fixed when it is built). Extra keyword arguments go to ``DataLoader``
    (``pin_memory``, ...).

    Raises:
        ValueError: ``frame`` is no frame, or not the dataset's.
    """
    if frame is not None and check_frame(frame, "make_loader frame") != dataset.frame:
        raise ValueError(f"make_loader(frame={frame!r}) got a dataset whose samples are in "
                         f"the {dataset.frame!r} frame; build it with frame={frame!r}")
    sampler = sampler if sampler is not None else CategoryMixSampler(dataset)
    batches = BatchSampler(sampler, batch_size, drop_last)
    if num_workers:
        kwargs.setdefault("prefetch_factor", 4)
    return DataLoader(dataset, batch_size=None, sampler=batches, num_workers=num_workers,
                      **kwargs)
