"""Run a generator for many episodes into a dataset folder, resumably."""

from __future__ import annotations

import logging
import numbers
from typing import Any

from generators import parallel
from generators.contract import Generator
from generators.episodes import on_device
from generators.loops import (
    GenerationReport,
    derive_seed,
    episode_id_for,
    make_indices,
    run_prefix,
)
from pz_dataset.config import config_diff, to_dict
from pz_dataset.errors import DatasetFormatError, UsageError
from pz_dataset.io.metadata import config_key
from pz_dataset.io.recovery import episode_meta
from pz_dataset.io.writer import DatasetWriter

log = logging.getLogger(__name__)

__all__ = ["MAX_EPISODES_PER_RUN", "ConfigMismatchError", "GenerationReport", "check_run_size",
           "check_same_run", "derive_seed", "episode_id_for", "generate_dataset", "run_prefix"]


#: episodes of one run at most: the ids' index has six digits, so ids sort by index
MAX_EPISODES_PER_RUN = 1_000_000


def check_run_size(num_episodes: int, seed: int) -> None:
    """Refuse a run's episode count or seed before anything is written.

    Raises:
        ValueError: naming the bad value and the range.
    """
    if isinstance(num_episodes, bool) or not isinstance(num_episodes, numbers.Integral) \
            or not 0 <= num_episodes <= MAX_EPISODES_PER_RUN:
        raise ValueError(f"num_episodes must be an integer in 0..{MAX_EPISODES_PER_RUN} (episode "
                         f"ids have a 6-digit index; use several seeds for more), got "
                         f"{num_episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")


def generate_dataset(generator: Generator, config: Any, out: str, *, num_episodes: int,
                     seed: int, episodes_per_shard: int = 64, max_attempts: int = 20,
                     progress: bool = True, workers: int = 1,
                     ray: str | bool | None = None, device: str = "cpu",
                     fill_ahead: bool = False) -> GenerationReport:
    """Generate episodes ``0 .. num_episodes-1`` of a run into ``out``.

    Episodes already in ``out`` (same ids) are skipped, so re-running after an
    interruption resumes. A sampled scene that fails a quality gate is retried
    with the next attempt's seed, up to ``max_attempts`` times; rejections are
    counted by reason.

    ``workers`` > 1 makes the episodes in that many local processes; ``ray``
    (True for a local Ray, or a cluster address) makes them as Ray tasks
    (:mod:`generators.parallel`). The episodes are the same either way.

    ``device`` is a Warp device (``"cpu"``, ``"cuda:0"``, ...; resolved by
    :func:`pz_dataset.device.resolve_device`): the observer renders there, and a
    generator with a GPU simulator simulates there (its config says so:
    :func:`generators.episodes.on_device`). The same seed gives the same episode on
    the same device type. ``fill_ahead`` (one process, overlapped batches:
    :func:`generators.loops.make_indices`) fills a run's short last batches with later
    attempts; the episodes stay the same.

    Raises:
        ValueError: a bad count, seed or config value (the config's ``validate()``:
            :class:`pz_dataset.config.ConfigError` names the key), before ``out`` is
            created; :class:`ConfigMismatchError` for a resume with another config.
    """
    check_run_size(num_episodes, seed)
    config = on_device(generator, config, device)
    config.validate()  # (a config built in Python: its values, before the folder is made)
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if fill_ahead and (workers > 1 or ray):
        raise ValueError("fill_ahead runs in one process: use workers=1 and no ray")
    if (workers > 1 or ray) and str(out).startswith("memory://"):
        raise ValueError(f"{out}: a memory:// folder lives in one process, so worker "
                         "processes cannot write to it; use --workers 1 or a path or URL "
                         "every worker can reach")
    report = GenerationReport()
    with DatasetWriter(out, episodes_per_shard=episodes_per_shard) as writer:
        check_same_run(writer, generator, config, seed)
        pending = [i for i in range(num_episodes)
                   if not writer.has(episode_id_for(generator.name, seed, i))]
        if (workers > 1 or ray) and pending:
            report.skipped = num_episodes - len(pending)
            common = {"pending": pending, "seed": seed, "episodes_per_shard": episodes_per_shard,
                      "max_attempts": max_attempts, "progress": progress, "device": device}
            try:
                if ray:
                    parallel.run_ray(generator, to_dict(config), writer, report,
                                     address=None if ray is True else str(ray), **common)
                else:
                    parallel.run_local(generator, to_dict(config), writer, report,
                                       workers=workers, **common)
            finally:
                # counted from what is listed, whatever failed where: tasks that broke
                # after committing some episodes, manifest updates that hit a full disk
                report.written = sum(writer.has(episode_id_for(generator.name, seed, i))
                                     for i in pending)
                report.failed = len(pending) - report.written
        else:
            make_indices(generator, config, writer, report, indices=list(range(num_episodes)),
                         seed=seed, max_attempts=max_attempts, progress=progress,
                         device=device, fill_ahead=fill_ahead)
    log.info("%s: %d written, %d skipped, %d failed, rejected %s", generator.name,
             report.written, report.skipped, report.failed, dict(report.rejections) or "none")
    return report


class ConfigMismatchError(UsageError, ValueError):
    """A resumed run would mix episodes of different configs under one run's ids."""


#: differing config keys a refused resume names at most
DIFF_KEYS_SHOWN = 3


def check_same_run(writer: DatasetWriter, generator: Generator, config: Any, seed: int) -> None:
    """Refuse to resume a run whose ids exist but were made by another config or version.

    Raises:
        ConfigMismatchError: naming the config keys that differ (``fps: 10.0 -> 5.0``,
            a few at most), or the two versions.
    """
    prefix = run_prefix(generator.name, seed)
    listed = [e for e in writer.entries if e.episode_id.startswith(prefix)]
    if not listed:
        return
    new = to_dict(config)
    key = config_key(generator.name, new)
    known = writer.info.generator_configs.get(key)
    if known is None:
        old = _stored_config(writer, generator.name, listed[0])
        diff = [] if old is None else config_diff(old, new, limit=DIFF_KEYS_SHOWN + 1)
        said = "; ".join(diff[:DIFF_KEYS_SHOWN]) + ("; ..." if len(diff) > DIFF_KEYS_SHOWN
                                                     else "")
        raise ConfigMismatchError(
            f"{writer.loc.url} already holds episodes of {generator.name} with seed {seed} "
            f"made with a different config{f' ({said})' if said else ''}; resuming would "
            "mix the two under one run's ids. Use the same config, another --seed, or "
            "another --out.")
    if known["generator_version"] != generator.version:
        raise ConfigMismatchError(
            f"{writer.loc.url} holds {generator.name} {known['generator_version']} episodes of "
            f"seed {seed}; this is version {generator.version}. Use another --seed or --out.")


def _stored_config(writer: DatasetWriter, generator_name: str,
                   entry: Any) -> dict[str, Any] | None:
    """The config a listed episode of a run was made with: its meta's, else the one config
    of the generator that ``info.json`` records (None when neither is known)."""
    try:
        stored = episode_meta(writer.loc, entry.shard, entry.episode_id).get("config")
    except (DatasetFormatError, OSError, ValueError):
        stored = None
    if isinstance(stored, dict):
        return stored
    records = [r.get("config") for r in writer.info.generator_configs.values()
               if isinstance(r, dict) and r.get("generator") == generator_name]
    return records[0] if len(records) == 1 and isinstance(records[0], dict) else None
