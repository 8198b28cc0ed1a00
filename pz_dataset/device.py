"""Where generation runs: the ``--device`` rule of ``pz generate``, and finding a GPU.

A device is ``cpu``, ``cuda`` (the first GPU), ``cuda:N`` or ``auto`` (the first GPU
when Warp sees one, else the CPU). :func:`parse_device` checks the spelling (an
argparse ``type``), :func:`resolve_device` turns a spec into the Warp device string a
run uses (``"cpu"`` or ``"cuda:N"``), refusing a GPU that is not there. The observer
renders on it, and a generator whose simulator runs on a GPU (cloth: Newton on Warp)
simulates on it; MuJoCo's generators simulate on the CPU whatever the device.

An episode's bytes depend on the device type: a GPU sums in another order than a
CPU, so the same seed gives the same episode on the same device type, and nearly the
same one (floating-point order) on the other (docs/generators.md).
"""

from __future__ import annotations

import argparse
import logging
import re

from pz_dataset.errors import UsageError

log = logging.getLogger(__name__)

__all__ = ["DEVICE_HELP", "cuda_device_count", "device_option", "device_type",
           "parse_device", "resolve_device"]

_SPEC = re.compile(r"cpu|auto|cuda(:(0|[1-9][0-9]{0,2}))?")

#: the help of every ``--device`` option
DEVICE_HELP = ("where to simulate and render: cpu (default), cuda (the first GPU), cuda:N, "
               "or auto (a GPU when one is visible, else the CPU; says which on stderr)")


def parse_device(text: str) -> str:
    """``text`` if it spells a device spec (``cpu``, ``cuda``, ``cuda:N``, ``auto``).

    Raises:
        ValueError: any other spelling (argparse reports it as a usage error).
    """
    spec = text.strip().lower()
    if not _SPEC.fullmatch(spec):
        raise ValueError(f"not a device: {text!r} (cpu, cuda, cuda:N or auto)")
    return spec


def device_option(text: str) -> str:
    """:func:`parse_device` as an argparse ``type`` (its message in the usage error)."""
    try:
        return parse_device(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cuda_device_count() -> int:
    """How many CUDA devices Warp sees (0 without a driver or a GPU)."""
    from pz_dataset.observe.warp_init import quiet_warp

    wp = quiet_warp()
    return int(wp.get_cuda_device_count())


def resolve_device(spec: str, *, count: int | None = None) -> str:
    """The Warp device of ``spec``: ``"cpu"`` or ``"cuda:N"``. ``auto`` says on stderr
    (the log) which it took. ``count`` (tests) stands for :func:`cuda_device_count`.

    Raises:
        UsageError: a malformed spec, or a GPU asked for that is not visible.
    """
    try:
        spec = parse_device(spec)
    except ValueError as exc:
        raise UsageError(f"--device: {exc}") from exc
    if spec == "cpu":
        return "cpu"
    n = cuda_device_count() if count is None else count
    if spec == "auto":
        if n:
            log.warning("--device auto: %d CUDA device(s) visible, using cuda:0", n)
            return "cuda:0"
        log.warning("--device auto: no CUDA device visible, using the CPU")
        return "cpu"
    index = int(spec.partition(":")[2] or 0)
    if index >= n:
        seen = f"{n} CUDA device{'s' if n != 1 else ''} visible"
        raise UsageError(f"--device {spec}: {seen} (use --device cpu, or auto to take a "
                         "GPU only when there is one)")
    return f"cuda:{index}"


def device_type(device: str) -> str:
    """``"cpu"`` or ``"cuda"``: what an episode's bytes depend on."""
    return "cpu" if device == "cpu" else "cuda"
