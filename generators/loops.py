"""The loops that make a run's episodes into a writer, one process's share.

Used by :func:`generators.runner.generate_dataset` in its own process and by
:mod:`generators.parallel` inside each task. Episode ids and seeds are functions of
the run seed and the episode index alone (:func:`derive_seed`,
:func:`episode_id_for`), so the episodes do not depend on how a run is cut.
"""

from __future__ import annotations

import logging
import zlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from tqdm import tqdm

from generators.contract import BatchGenerator, Generator
from generators.episodes import make_episode, make_episodes
from pz_dataset.episode import Episode
from pz_dataset.errors import Rejected

log = logging.getLogger(__name__)

__all__ = ["EpisodeSink", "GenerationReport", "RejectionListener", "derive_seed",
           "episode_id_for", "make_indices", "run_prefix"]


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


class EpisodeSink(Protocol):
    """Where the loops put episodes: a :class:`~pz_dataset.io.writer.DatasetWriter`,
    or a parallel task's shard. ``rejections`` are those of the attempts before the
    episode's accepted one (reason -> count): a function of the run seed and the
    episode index, so the dataset's counts do not depend on how the run was cut."""

    def has(self, episode_id: str) -> bool: ...

    def write(self, episode: Episode, *, rejections: dict[str, int] | None = None) -> Any: ...


@runtime_checkable
class RejectionListener(Protocol):
    """A sink that reports rejections and failed episodes as they happen (a parallel
    task's, to the parent's progress bar)."""

    def on_rejection(self, reason: str) -> None: ...

    def on_failed(self) -> None: ...


def make_indices(generator: Generator, config: Any, sink: EpisodeSink,
                 report: GenerationReport, *, indices: list[int], seed: int,
                 max_attempts: int, progress: bool, device: str = "cpu") -> None:
    """Make the episodes ``indices`` of the run ``seed`` into ``sink`` (skipping those
    it has): ``config.worlds`` at a time when the generator is a
    :class:`~generators.contract.BatchGenerator`, else one by one, on Warp's
    ``device``. A rejected scene is retried with its next attempt's seed, up to
    ``max_attempts``."""
    worlds = int(getattr(config, "worlds", 1))
    if worlds > 1 and isinstance(generator, BatchGenerator):
        _make_batched(generator, config, sink, report, indices=indices, seed=seed,
                      worlds=worlds, max_attempts=max_attempts, progress=progress,
                      device=device)
    else:
        _make_one_by_one(generator, config, sink, report, indices=indices, seed=seed,
                         max_attempts=max_attempts, progress=progress, device=device)


def _count_rejection(sink: EpisodeSink, report: GenerationReport, rej: Rejected,
                     counts: Counter[str]) -> None:
    """Count one rejection in the run's report and in the episode's own ``counts``
    (written with the episode)."""
    report.rejections[rej.reason] += 1
    counts[rej.reason] += 1
    if isinstance(sink, RejectionListener):
        sink.on_rejection(rej.reason)


def _count_failed(sink: EpisodeSink, report: GenerationReport) -> None:
    report.failed += 1
    if isinstance(sink, RejectionListener):
        sink.on_failed()


def _make_one_by_one(generator: Generator, config: Any, sink: EpisodeSink,
                     report: GenerationReport, *, indices: list[int], seed: int,
                     max_attempts: int, progress: bool, device: str) -> None:
    bar = tqdm(indices, desc=f"generate {generator.name}", unit="ep", disable=not progress)
    for index in bar:
        eid = episode_id_for(generator.name, seed, index)
        if sink.has(eid):
            report.skipped += 1
            continue
        rejected: Counter[str] = Counter()
        for attempt in range(max_attempts):
            try:
                made = make_episode(
                    generator, config, episode_id=eid, device=device,
                    seed=derive_seed(seed, index, attempt, generator=generator.name))
            except Rejected as rej:
                _count_rejection(sink, report, rej, rejected)
                log.debug("%s attempt %d rejected: %s", eid, attempt, rej)
                continue
            sink.write(made.episode, rejections=dict(rejected))
            report.written += 1
            break
        else:
            _count_failed(sink, report)
            log.error("%s: every one of %d attempts was rejected", eid, max_attempts)
        if report.rejections:
            bar.set_postfix(rejected=dict(report.rejections), refresh=False)


def _make_batched(generator: Generator, config: Any, sink: EpisodeSink,
                  report: GenerationReport, *, indices: list[int], seed: int, worlds: int,
                  max_attempts: int, progress: bool, device: str) -> None:
    """Episodes simulated ``worlds`` at a time; a rejected episode goes back into the
    queue with its next attempt's seed. Episode ids and seeds are those of the
    one-by-one path, so results do not depend on ``worlds`` beyond the solver's
    floating-point tolerance (docs/generators.md)."""
    pending = []
    for index in indices:
        if sink.has(episode_id_for(generator.name, seed, index)):
            report.skipped += 1
        else:
            pending.append((index, 0))
    bar = tqdm(total=len(pending), desc=f"generate {generator.name} x{worlds}", unit="ep",
               disable=not progress)
    rejected: dict[int, Counter[str]] = {}  # episode index -> its attempts' rejections
    while pending:
        batch, pending = pending[:worlds], pending[worlds:]
        ids = [episode_id_for(generator.name, seed, i) for i, _ in batch]
        seeds = [derive_seed(seed, i, a, generator=generator.name) for i, a in batch]
        results = make_episodes(generator, config, seeds, ids, device=device)
        retry = []
        for (index, attempt), eid, res in zip(batch, ids, results, strict=True):
            if isinstance(res, Rejected):
                _count_rejection(sink, report, res, rejected.setdefault(index, Counter()))
                if attempt + 1 < max_attempts:
                    retry.append((index, attempt + 1))
                else:
                    _count_failed(sink, report)
                    bar.update(1)
                    log.error("%s: every one of %d attempts was rejected", eid, max_attempts)
                continue
            sink.write(res.episode, rejections=dict(rejected.pop(index, {})))
            report.written += 1
            bar.update(1)
        pending = retry + pending
        if report.rejections:
            bar.set_postfix(rejected=dict(report.rejections), refresh=False)
    bar.close()
