"""Run a generator for many episodes into a dataset folder, resumably."""

from __future__ import annotations

import logging
import zlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from generators.registry import Generator, Rejected
from pz_dataset.config import to_dict
from pz_dataset.io.metadata import config_key
from pz_dataset.io.writer import DatasetWriter

log = logging.getLogger(__name__)


def derive_seed(seed: int, index: int, attempt: int = 0, *, generator: str = "") -> int:
    """Episode seed from the run seed, the episode index, the retry attempt and the
    generator's name (so that two generators run with one seed draw unrelated scenes)."""
    words = [int(seed), int(index), int(attempt), zlib.crc32(generator.encode())]
    state = np.random.SeedSequence(words).generate_state(2, dtype=np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 62) - 1)


def run_prefix(generator_name: str, seed: int) -> str:
    """Common prefix of the episode ids of one run."""
    return f"{generator_name}-s{int(seed)}-"


def episode_id_for(generator_name: str, seed: int, index: int) -> str:
    """Id of the ``index``-th episode of a run with ``seed``: stable across resumes."""
    return f"{run_prefix(generator_name, seed)}{index:06d}"


@dataclass
class GenerationReport:
    written: int = 0
    skipped: int = 0
    failed: int = 0
    rejections: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, Any]:
        return {"written": self.written, "skipped": self.skipped, "failed": self.failed,
                "rejections": dict(self.rejections)}


def generate_dataset(generator: Generator, config: Any, out: str, *, num_episodes: int,
                     seed: int, episodes_per_shard: int = 64, max_attempts: int = 20,
                     progress: bool = True) -> GenerationReport:
    """Generate episodes ``0 .. num_episodes-1`` of a run into ``out``.

    Episodes already in ``out`` (same ids) are skipped, so re-running after an
    interruption resumes. A sampled scene that fails a quality gate is retried
    with the next attempt's seed, up to ``max_attempts`` times; rejections are
    counted by reason.
    """
    report = GenerationReport()
    with DatasetWriter(out, episodes_per_shard=episodes_per_shard) as writer:
        _check_same_run(writer, generator, config, seed)
        bar = tqdm(range(num_episodes), desc=f"generate {generator.name}", unit="ep",
                   disable=not progress)
        for index in bar:
            eid = episode_id_for(generator.name, seed, index)
            if writer.has(eid):
                report.skipped += 1
                continue
            for attempt in range(max_attempts):
                try:
                    ep = generator.generate(
                        config, seed=derive_seed(seed, index, attempt, generator=generator.name),
                        episode_id=eid)
                except Rejected as rej:
                    report.rejections[rej.reason] += 1
                    counts = writer.info.rejections.setdefault(generator.name, {})
                    counts[rej.reason] = counts.get(rej.reason, 0) + 1  # saved at each commit
                    log.debug("%s attempt %d rejected: %s", eid, attempt, rej)
                    continue
                writer.write(ep)
                report.written += 1
                break
            else:
                report.failed += 1
                log.error("%s: every one of %d attempts was rejected", eid, max_attempts)
            if report.rejections:
                bar.set_postfix(rejected=dict(report.rejections), refresh=False)
    log.info("%s: %d written, %d skipped, %d failed, rejected %s", generator.name,
             report.written, report.skipped, report.failed, dict(report.rejections) or "none")
    return report


class ConfigMismatchError(ValueError):
    """A resumed run would mix episodes of different configs under one run's ids."""


def _check_same_run(writer: DatasetWriter, generator: Generator, config: Any, seed: int) -> None:
    """Refuse to resume a run whose ids exist but were made by another config or version."""
    prefix = run_prefix(generator.name, seed)
    if not any(e["episode_id"].startswith(prefix) for e in writer.entries):
        return
    key = config_key(generator.name, to_dict(config))
    known = writer.info.generator_configs.get(key)
    if known is None:
        raise ConfigMismatchError(
            f"{writer.loc.url} already holds episodes of {generator.name} with seed {seed} "
            "made with a different config; resuming would mix the two under one run's ids. "
            "Use the same config, another --seed, or another --out.")
    if known["generator_version"] != generator.version:
        raise ConfigMismatchError(
            f"{writer.loc.url} holds {generator.name} {known['generator_version']} episodes of "
            f"seed {seed}; this is version {generator.version}. Use another --seed or --out.")
