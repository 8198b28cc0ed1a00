"""The command-line options every generating command shares (``pz generate <name>``,
``pz generate mix``), and their checks."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pz_dataset.cli_common import COUNT
from pz_dataset.device import DEVICE_HELP, device_option, resolve_device
from pz_dataset.errors import UsageError

__all__ = ["RunOptions", "add_generator_options", "check_run_options", "num_episodes"]


def num_episodes(text: str) -> int:
    """``--num-episodes``: an integer in 1..:data:`generators.runner.MAX_EPISODES_PER_RUN`
    (an argparse ``type``: anything else is a usage error, before anything is created)."""
    from generators.runner import MAX_EPISODES_PER_RUN
    from pz_dataset.cli_common import int_in

    return int_in(1, MAX_EPISODES_PER_RUN, why=" (episode ids have a 6-digit index; use "
                  "several seeds for more)")(text)

#: (flags, argparse keywords) of the shared options, in --help order
_OPTIONS: tuple[tuple[tuple[str, ...], dict[str, Any]], ...] = (
    (("--out",), {"required": False, "metavar": "DIR",
                  "help": "folder: the dataset folder to create or extend (path or fsspec "
                  "URL)"}),
    (("--num-episodes",), {"type": num_episodes, "default": 8,
                           "help": "episodes to generate (1 to 1,000,000)"}),
    (("--seed",), {"type": int, "default": 0,
                   "help": "run seed; episode seeds derive from it"}),
    (("--config",), {"metavar": "FILE", "help": "JSON or TOML file of config values"}),
    (("--set",), {"metavar": "KEY=VALUE", "action": "append", "default": [],
                  "help": "override one config value (JSON value; repeatable)"}),
    (("--episodes-per-shard",), {"type": COUNT, "default": 64,
                                 "help": "episodes per zarr shard"}),
    (("--show-config",), {"action": "store_true",
                          "help": "print the resolved config as JSON and exit"}),
    (("--workers",), {"type": COUNT, "default": None,
                      "help": "worker processes (default: every core this process may use; "
                      "1 = in this process)"}),
    (("--ray",), {"nargs": "?", "const": True, "default": None, "metavar": "ADDRESS",
                  "help": "run the episodes as Ray tasks: a local Ray without ADDRESS, else "
                  "a cluster ('auto', 'ray://host:10001'); --out must be visible to every "
                  "node"}),
    (("--device",), {"type": device_option, "default": "cpu", "help": DEVICE_HELP}),
    (("--no-progress",), {"action": "store_true", "help": "no progress bar"}),
)


def add_generator_options(p: argparse.ArgumentParser, *,
                          changes: Mapping[str, Mapping[str, Any]] | None = None) -> None:
    """Add the shared options to ``p``. ``changes`` replaces argparse keywords of some
    options, by destination (``{"seed": {"help": ...}}``; ``"help":
    argparse.SUPPRESS`` hides one)."""
    changes = dict(changes or {})
    for flags, kwargs in _OPTIONS:
        dest = flags[0].lstrip("-").replace("-", "_")
        p.add_argument(*flags, **{**kwargs, **changes.pop(dest, {})})
    if changes:
        raise ValueError(f"no shared option {', '.join(sorted(changes))}")


@dataclass(frozen=True)
class RunOptions:
    """What :func:`check_run_options` makes of the shared options."""

    #: worker processes
    workers: int
    #: the Warp device: "cpu" or "cuda:N" (``--device``, resolved)
    device: str


def check_run_options(args: argparse.Namespace, *, out_hint: str = "") -> RunOptions:
    """The options every generating command shares (``--out``, ``--episodes-per-shard``,
    ``--workers``, ``--device``): the worker count and the device.

    Raises:
        UsageError: naming the option that is wrong.
    """
    from generators.parallel import workers_option
    from pz_dataset.cli_common import check_out

    if not args.out:
        raise UsageError(f"--out is required{out_hint}")
    try:
        check_out(args.out, kind="folder")
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    if args.episodes_per_shard < 1:
        raise UsageError("--episodes-per-shard must be >= 1")
    workers = workers_option(args.workers)
    if workers is None:
        raise UsageError("--workers must be >= 1")
    return RunOptions(workers=workers, device=resolve_device(args.device))
