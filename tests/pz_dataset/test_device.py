"""The ``--device`` rule (issue 30, item 1): spelling, resolution, the meta key."""

from __future__ import annotations

import logging

import pytest

from pz_dataset.device import device_type, parse_device, resolve_device
from pz_dataset.episode import check_meta
from pz_dataset.errors import UsageError
from pz_dataset.schema import SchemaError


@pytest.mark.parametrize("text, spec", [("cpu", "cpu"), ("CUDA", "cuda"), ("cuda:0", "cuda:0"),
                                        ("cuda:7", "cuda:7"), (" auto ", "auto")])
def test_device_specs_are_read(text, spec):
    assert parse_device(text) == spec


@pytest.mark.parametrize("text", ["gpu", "cuda:", "cuda:-1", "cuda:01", "cuda:1000", "cpu:0",
                                  "", "cuda:0 cuda:1"])
def test_other_spellings_are_refused(text):
    with pytest.raises(ValueError, match="not a device"):
        parse_device(text)


def test_resolution_without_a_gpu(caplog):
    caplog.set_level(logging.WARNING)
    assert resolve_device("cpu", count=0) == "cpu"
    assert resolve_device("auto", count=0) == "cpu"
    assert "no CUDA device visible, using the CPU" in caplog.text
    with pytest.raises(UsageError, match=r"--device cuda: 0 CUDA devices visible"):
        resolve_device("cuda", count=0)
    with pytest.raises(UsageError, match="--device: not a device: 'tpu'"):
        resolve_device("tpu", count=0)


def test_resolution_with_two_gpus(caplog):
    caplog.set_level(logging.WARNING)
    assert resolve_device("auto", count=2) == "cuda:0"
    assert "2 CUDA device(s) visible, using cuda:0" in caplog.text
    assert resolve_device("cuda", count=2) == "cuda:0"
    assert resolve_device("cuda:1", count=2) == "cuda:1"
    with pytest.raises(UsageError, match="--device cuda:2: 2 CUDA devices visible"):
        resolve_device("cuda:2", count=2)
    assert [device_type(d) for d in ("cpu", "cuda:0", "cuda:1")] == ["cpu", "cuda", "cuda"]


def test_this_machine_counts_its_gpus():
    """Warp answers (0 on a machine without a driver), and auto follows it."""
    from pz_dataset.device import cuda_device_count

    n = cuda_device_count()
    assert n >= 0
    assert resolve_device("auto") == ("cuda:0" if n else "cpu")


def test_meta_device_key_is_cuda_or_absent(dataset_dir):
    import pz_dataset

    ep = pz_dataset.open(str(dataset_dir))[0]
    meta = dict(ep.meta)
    assert "device" not in meta  # made on the CPU
    check_meta({**meta, "device": "cuda"})
    with pytest.raises(SchemaError, match="device 'tpu' must be 'cuda' or absent"):
        check_meta({**meta, "device": "tpu"})
