"""Reused shared-memory batch buffers (pz_dataset.batchpool): a buffer goes back to its
worker only when the main process has dropped every tensor of the batch in it."""

from __future__ import annotations

import gc
import pickle
from multiprocessing.reduction import ForkingPickler

import pytest
import torch
from torch.utils.data import DataLoader, default_collate

from pz_dataset import batchpool
from pz_dataset.batchpool import HEADER_BYTES, BufferPool, PooledBatch, worker_pool
from pz_dataset.loader import AugmentConfig
from pz_dataset.torch import PointTrackDataset

pytestmark = pytest.mark.skipif(not batchpool.pool_available(), reason="needs memfd_create")


def _batch(pool: BufferPool, fill: int) -> PooledBatch:
    buf, fd = pool.take(256)
    buf.fill_(fill)
    a, b = buf[:64].view(torch.float32).view(4, 4), buf[128:192]
    return PooledBatch({"a": a, "b": b}, buf, fd)


def _send(batch):  # what a DataLoader worker's queue does (here to this same process)
    return pickle.loads(ForkingPickler.dumps(batch))


def test_a_sent_batch_arrives_as_views_of_one_mapping_and_frees_its_buffer_when_dropped():
    pool = BufferPool(max_slots=1)
    sent = _batch(pool, 3)
    got = _send(sent)
    assert type(got) is dict and list(got) == ["a", "b"]
    assert got["a"].dtype == torch.float32 and got["a"].shape == (4, 4)
    assert torch.equal(got["a"], sent["a"]) and torch.equal(got["b"], sent["b"])
    assert got["a"].untyped_storage().data_ptr() == got["b"].untyped_storage().data_ptr()
    assert got["a"].data_ptr() % 4096 == HEADER_BYTES  # the data after the header
    del sent
    assert pool.take(256) is None  # the one buffer is out: the receiver holds it
    view = got["b"][10:20]  # a view keeps the batch's storage, so the buffer stays out
    del got
    gc.collect()
    assert pool.take(256) is None
    assert bool((view == 3).all())
    del view
    gc.collect()
    again = _batch(pool, 5)  # given back: the same buffer, written anew
    assert pool.reused == 1 and pool.created == 1
    assert bool((_send(again)["b"] == 5).all())


def test_a_received_batch_sent_on_moves_to_torch_shared_memory_and_frees_its_buffer():
    pool = BufferPool(max_slots=1)
    got = _send(_batch(pool, 7))
    assert pool.take(256) is None
    onward = ForkingPickler.dumps(got)  # e.g. the user's own multiprocessing queue
    gc.collect()
    assert got["a"].is_shared() and bool((got["b"] == 7).all())  # copied, then freed
    assert pool.take(256) is not None
    assert bool((pickle.loads(onward)["b"] == 7).all())


def test_keys_outside_the_buffer_travel_as_values_and_copies_stay_pooled():
    import copy

    pool = BufferPool(max_slots=2)
    batch = _batch(pool, 1)
    batch["extra"] = torch.arange(3)  # e.g. added by a custom collate_fn
    batch["name"] = "x"
    dup = copy.copy(batch)
    assert isinstance(dup, PooledBatch)
    got = _send(dup)
    assert got["name"] == "x" and torch.equal(got["extra"], torch.arange(3))
    assert got["extra"].untyped_storage().data_ptr() != got["a"].untyped_storage().data_ptr()


def test_a_full_pool_of_the_wrong_size_replaces_a_free_buffer():
    pool = BufferPool(max_slots=1)
    small = _send(_batch(pool, 1))
    del small
    gc.collect()
    buf, _ = pool.take(10_000)  # the free 256-byte buffer is too small: replaced
    assert buf.numel() == 10_000 and pool.created == 2 and pool.reused == 0


def test_the_environment_sets_or_turns_off_the_pool(monkeypatch):
    assert worker_pool() is None  # not in a DataLoader worker
    monkeypatch.setattr(torch.utils.data, "get_worker_info", lambda: object())
    monkeypatch.setattr(batchpool, "_pool_pid", None)
    monkeypatch.setenv(batchpool.ENV, "3")
    assert worker_pool().max_slots == 3
    monkeypatch.setattr(batchpool, "_pool_pid", None)
    monkeypatch.setenv(batchpool.ENV, "0")
    assert worker_pool() is None
    monkeypatch.setattr(batchpool, "_pool_pid", None)
    monkeypatch.setenv(batchpool.ENV, "many")
    with pytest.raises(ValueError, match="PZ_WORKER_BUFFERS='many'"):
        worker_pool()


def _with_reuse_count(samples):
    batch = default_collate(samples)
    batch["reused"] = torch.tensor(worker_pool().reused)
    return batch


def test_workers_reuse_buffers_and_never_overwrite_a_batch_still_held(loader_dir):
    """Batches dropped at once come back to their worker; batches kept (all of them,
    more than a worker's buffers) keep their values."""
    ds = PointTrackDataset(str(loader_dir), num_points=64, image_size=32,
                           augment=AugmentConfig())
    keys = [(i % len(ds), 0, i) for i in range(60)]
    ref = [ds[k] for k in keys]

    def loader():
        return DataLoader(ds, batch_size=2, sampler=keys, num_workers=2,
                          collate_fn=_with_reuse_count, prefetch_factor=2)

    reused = [int(b["reused"]) for b in loader()]  # each batch dropped before the next
    # 15 batches a worker, at most MAX_SLOTS buffers made: the rest reused
    assert max(reused) >= len(reused) // 2 - batchpool.MAX_SLOTS > 0
    kept = list(loader())
    assert len(kept) == 30 and max(int(b["reused"]) for b in kept) == 0
    for j, b in enumerate(kept):
        for i in range(2):
            for k, v in ref[2 * j + i].items():
                assert torch.equal(b[k][i], v), (j, i, k)
