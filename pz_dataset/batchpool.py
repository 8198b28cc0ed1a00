"""Shared-memory buffers that DataLoader workers reuse for the batches they send.

A batch built in a worker must reach the main process through shared memory. PyTorch's
own path (``Tensor.share_memory_``, what ``default_collate`` does inside a worker)
allocates fresh shared pages for every batch, and on Linux a fresh page costs its
zeroing and its fault: about 32 ms of CPU for a 29 MB batch (64 samples of 224x224) on
the reference machine, half of what reading and augmenting its samples costs
(docs/loading.md, the loader table of docs/performance.md).

Here each worker keeps a few buffers of its own (``memfd_create``, mapped once) and
writes each batch into one that the main process has given back. A buffer starts with a
64-byte header whose first byte says who owns it: the worker sets it to "sent" before
writing; the main process, which maps the buffer when it unpickles the batch, sets it
back to "free" when the last tensor of that batch is gone (a ``weakref.finalize`` on the
numpy array that holds its mapping: the tensors' storage keeps that array alive). A
worker never writes a buffer that is not free, so a batch's values never change under
its user, whatever the user keeps and for how long; when every buffer of a worker is
out, the batch takes fresh shared memory as before.

The file descriptor crosses as PyTorch's own do: ``multiprocessing.reduction.DupFd``
(the worker's resource sharer), once per batch. Where ``os.memfd_create`` does not exist
(not Linux) the pool is off and batches take PyTorch's shared memory.
"""

from __future__ import annotations

import logging
import mmap
import os
import weakref
from typing import Any

import numpy as np
import torch

log = logging.getLogger(__name__)

__all__ = ["ENV", "HEADER_BYTES", "MAX_SLOTS", "BufferPool", "PooledBatch", "pool_available",
           "worker_pool"]

#: bytes before a buffer's data; byte 0 is the owner flag
HEADER_BYTES = 64
#: buffers a worker keeps at most (batches in flight + batches its user still holds)
MAX_SLOTS = 8
_FREE, _SENT = 0, 1


#: environment variable: buffers per worker (default :data:`MAX_SLOTS`; 0 turns the pool off)
ENV = "PZ_WORKER_BUFFERS"


def pool_available() -> bool:
    """Whether this platform has ``os.memfd_create`` (Linux), which the pool needs."""
    return hasattr(os, "memfd_create")


_pool: BufferPool | None = None
_pool_pid: int | None = None


def worker_pool() -> BufferPool | None:
    """This DataLoader worker's pool (made on first use), or None: not in a worker, no
    ``memfd_create``, or ``PZ_WORKER_BUFFERS=0``."""
    global _pool, _pool_pid
    if torch.utils.data.get_worker_info() is None or not pool_available():
        return None
    if _pool_pid != os.getpid():
        raw = os.environ.get(ENV, "")
        try:
            slots = MAX_SLOTS if raw == "" else int(raw)
        except ValueError:
            raise ValueError(f"{ENV}={raw!r}: a number of buffers (0 = off) expected") \
                from None
        _pool, _pool_pid = (BufferPool(slots) if slots > 0 else None), os.getpid()
    return _pool


class _Slot:
    """One reusable buffer of a worker: its file, its mapping and a uint8 tensor of it."""

    __slots__ = ("arr", "fd", "mm", "size", "tensor")

    def __init__(self, size: int):
        self.size = size
        self.fd = os.memfd_create("pz-batch", os.MFD_CLOEXEC)
        try:
            os.ftruncate(self.fd, HEADER_BYTES + size)
            self.mm = mmap.mmap(self.fd, HEADER_BYTES + size)
        except BaseException:
            os.close(self.fd)
            raise
        self.arr = np.frombuffer(self.mm, dtype=np.uint8)
        self.tensor = torch.from_numpy(self.arr)

    def free(self) -> bool:
        return int(self.arr[0]) == _FREE


class BufferPool:
    """A worker's reusable batch buffers (at most ``max_slots``)."""

    def __init__(self, max_slots: int = MAX_SLOTS):
        self.max_slots = max_slots
        self._slots: list[_Slot] = []
        self.reused = 0  # batches written into a buffer given back (for tests and tools)
        self.created = 0

    def take(self, nbytes: int) -> tuple[torch.Tensor, int] | None:
        """A uint8 tensor of ``nbytes`` in a free buffer, marked sent, and that buffer's
        file descriptor; None when every buffer is out and the pool is full."""
        fitting = [s for s in self._slots if s.size >= nbytes and s.free()]
        if fitting:
            slot = min(fitting, key=lambda s: s.size)
            self.reused += 1
        elif len(self._slots) < self.max_slots:
            slot = _Slot(nbytes)
            self._slots.append(slot)
            self.created += 1
        else:
            stale = [s for s in self._slots if s.free()]  # free, but too small
            if not stale:
                return None
            self._slots.remove(stale[0])
            os.close(stale[0].fd)
            slot = _Slot(nbytes)
            self._slots.append(slot)
            self.created += 1
        slot.arr[0] = _SENT
        return slot.tensor[HEADER_BYTES:HEADER_BYTES + nbytes], slot.fd


class PooledBatch(dict):
    """A batch (key -> tensor) whose tensors are views of a pool buffer (file ``fd``,
    data from byte :data:`HEADER_BYTES`). Pickled, it carries the file descriptor and
    where each key lies; unpickled (in the main process) it is a plain dict of tensors,
    views of one mapping of that buffer. A copy (``copy.copy``) stays a PooledBatch."""

    __slots__ = ("_base", "_fd")

    def __init__(self, tensors: dict[str, torch.Tensor], base: torch.Tensor, fd: int):
        super().__init__(tensors)
        self._base, self._fd = base, fd

    def __copy__(self) -> PooledBatch:
        return PooledBatch(self, self._base, self._fd)

    def __reduce__(self):
        from multiprocessing.reduction import DupFd

        start, end = self._base.data_ptr(), self._base.data_ptr() + self._base.numel()
        layout: dict[str, Any] = {}
        for k, v in self.items():
            p = v.data_ptr() if isinstance(v, torch.Tensor) else -1
            if isinstance(v, torch.Tensor) and v.is_contiguous() and v.device.type == "cpu" \
                    and start <= p and p + v.numel() * v.element_size() <= end:
                layout[k] = ("view", p - start, str(v.dtype).removeprefix("torch."),
                             tuple(v.shape))
            else:  # not in the buffer (a key a custom collate_fn added): pickled as is
                layout[k] = ("value", v)
        return _rebuild, (DupFd(self._fd), self._base.numel(), layout)


def _release(mm: mmap.mmap) -> None:
    """The main process is done with a batch: its buffer goes back to the worker."""
    mm[0] = _FREE  # the finalizer holds mm open until then


def _rebuild(df: Any, nbytes: int, layout: dict[str, Any]) -> dict[str, Any]:
    """In the receiving process: map the buffer and make the batch's tensors of it."""
    fd = df.detach()
    try:
        mm = mmap.mmap(fd, HEADER_BYTES + nbytes)
    finally:
        os.close(fd)
    arr = np.frombuffer(mm, dtype=np.uint8)
    weakref.finalize(arr, _release, mm)  # the tensors' storage holds arr until the last dies
    data = torch.from_numpy(arr)[HEADER_BYTES:]
    out: dict[str, Any] = {}
    for k, entry in layout.items():
        if entry[0] == "view":
            _, off, dtype, shape = entry
            dt = getattr(torch, dtype)
            n = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
            out[k] = data[off:off + n].view(dt).view(shape)
        else:
            out[k] = entry[1]
    return out
