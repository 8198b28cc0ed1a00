"""The loops that make a run's episodes into a writer, one process's share.

Used by :func:`generators.runner.generate_dataset` in its own process and by
:mod:`generators.parallel` inside each task. Episode ids and seeds are functions of
the run seed and the episode index alone (:func:`derive_seed`,
:func:`episode_id_for`), so the episodes do not depend on how a run is cut.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from generators.contract import BatchGenerator, Generator, PreparedBatches
from generators.episodes import (
    Made,
    finish_simulated,
    make_episode,
    make_episodes,
    prepare_episodes,
    simulate_episodes,
    simulate_prepared,
)
from pz_dataset.device import device_type
from pz_dataset.episode import Episode
from pz_dataset.errors import Rejected
from pz_dataset.progress import progress_bar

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
    """What a run did. ``seconds`` sums the wall-clock seconds of the written episodes'
    steps (:class:`~generators.episodes.Made` timings: a batch's shared by its worlds,
    then ``render_s``, ``track_s``, ...) and ``write_s`` (the sink's); it is made in
    this process only (a parallel run's tasks keep their own) and is not part of
    :meth:`as_dict`, which is the same for the same run on any machine."""

    written: int = 0
    skipped: int = 0
    failed: int = 0
    rejections: Counter[str] = field(default_factory=Counter)
    seconds: Counter[str] = field(default_factory=Counter)
    #: wall seconds of each episode written in this process, in order: from the last
    #: one's write (or the report's start) to the end of its own, so its rejected
    #: attempts are in it (a batch's seconds fall on its first episode); the per-episode
    #: spread that ``python -m tools.perf.scaling`` records
    episode_s: list[float] = field(default_factory=list)
    _mark: float = field(default_factory=time.perf_counter, repr=False, compare=False)

    def add_written(self, made: Made, sink: EpisodeSink,
                    rejections: Counter[str] | dict[str, int]) -> None:
        """Write ``made`` into ``sink`` and count it, with its timings."""
        t = time.perf_counter()
        sink.write(made.episode, rejections=dict(rejections))
        now = time.perf_counter()
        self.seconds["write_s"] += now - t
        self.episode_s.append(now - self._mark)
        self._mark = now
        for k, v in made.timings.items():
            self.seconds[k] += float(v)
        self.written += 1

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
                 max_attempts: int, progress: bool, device: str = "cpu",
                 overlap: bool | None = None, fill_ahead: bool = False) -> None:
    """Make the episodes ``indices`` of the run ``seed`` into ``sink`` (skipping those
    it has): ``config.worlds`` at a time when the generator is a
    :class:`~generators.contract.BatchGenerator`, else one by one, on Warp's
    ``device``. A rejected scene is retried with its next attempt's seed, up to
    ``max_attempts``. ``overlap`` (default: on a GPU) simulates the next batch while
    the last is observed and written (:func:`_make_batched`); the CPU keeps the plain
    schedule, so its batched runs make the episodes they always made, and so does a
    config with ``sim.graph_capture`` (a capture would record the observer's launches
    on the same stream too; asking for both is a ValueError). ``fill_ahead`` (off by
    default; the overlapped schedule only) fills short batches with later attempts
    (:class:`_Queue`)."""
    worlds = int(getattr(config, "worlds", 1))
    if worlds > 1 and isinstance(generator, BatchGenerator):
        graphs = bool(getattr(getattr(config, "sim", None), "graph_capture", False))
        if overlap is None:
            overlap = device_type(device) != "cpu" and not graphs
        elif overlap and graphs:
            # a graph capture records every launch on the device's stream, the other
            # thread's (the observer's) too
            raise ValueError("overlap cannot run with sim.graph_capture: the observer's "
                             "kernels would be captured into the simulation's graphs")
        _make_batched(generator, config, sink, report, indices=indices, seed=seed,
                      worlds=worlds, max_attempts=max_attempts, progress=progress,
                      device=device, overlap=overlap, fill_ahead=fill_ahead and overlap)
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
    bar = progress_bar(indices, desc=f"generate {generator.name}", unit="ep",
                       enabled=progress)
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
            report.add_written(made, sink, rejected)
            break
        else:
            _count_failed(sink, report)
            log.error("%s: every one of %d attempts was rejected", eid, max_attempts)
        if report.rejections:
            bar.set_postfix(rejected=dict(report.rejections), refresh=False)


def _make_batched(generator: Generator, config: Any, sink: EpisodeSink,
                  report: GenerationReport, *, indices: list[int], seed: int, worlds: int,
                  max_attempts: int, progress: bool, device: str,
                  overlap: bool = False, fill_ahead: bool = False) -> None:
    """Episodes simulated ``worlds`` at a time; a rejected episode goes back into the
    queue with its next attempt's seed. Episode ids and seeds are those of the
    one-by-one path, so results do not depend on ``worlds`` beyond the solver's
    floating-point tolerance (docs/generators.md).

    With ``overlap``, the next batch is simulated in a thread while this one's episodes
    are observed, gated and written (the GPU does not wait for the writer). Which
    attempts make up each batch is then fixed by this schedule alone: batch k + 1 is
    drawn once batch k is simulated and batch k - 1 written, so it holds the retries of
    batch k's simulation rejections and of batch k - 1's observation rejections, and a
    run is as reproducible as without ``overlap`` (only the batches differ). With
    ``fill_ahead``, a batch the queue leaves short (a run's last ones, mostly retries)
    is filled with the next attempts of the episodes still open (:class:`_Queue`,
    ``speculate``); the episodes and counts stay those of the plain schedule, each
    episode its lowest accepted attempt. Off by default: an attempt filled in costs a
    world's share of a batch, which pays only where a batch costs about the same
    whatever its size (few worlds, the host's launches bounding it). A generator
    that prepares batches (cloth) is pipelined one step further: batch k + 1 is drawn,
    sampled and built when batch k starts (:func:`_run_overlapped`)."""
    queue = _Queue(generator, sink, report, seed, max_attempts, speculate=fill_ahead)
    for index in indices:
        if sink.has(episode_id_for(generator.name, seed, index)):
            report.skipped += 1
        else:
            queue.pending.append((index, 0))
    queue.bar = progress_bar(total=len(queue.pending),
                             desc=f"generate {generator.name} x{worlds}", unit="ep",
                             enabled=progress)
    try:
        if overlap:
            _run_overlapped(generator, config, queue, worlds, device)
            if queue.speculated:
                log.info("%s: %d attempts simulated ahead of need to fill short batches, "
                         "%d of them dropped (a lower attempt was accepted)",
                         generator.name, queue.speculated, queue.wasted)
        else:
            while queue.pending:
                batch = queue.take(worlds)
                results = make_episodes(generator, config, queue.seeds(batch),
                                        queue.ids(batch), device=device)
                retry = [r for item, res in zip(batch, results, strict=True)
                         if (r := queue.settle(item, res)) is not None]
                queue.pending = retry + queue.pending
                queue.show()
    finally:
        queue.bar.close()


def _run_overlapped(generator: Generator, config: Any, queue: _Queue, worlds: int,
                    device: str) -> None:
    """:func:`_make_batched`'s schedule with ``overlap``: one simulation thread, and for a
    generator with :class:`~generators.contract.PreparedBatches` (cloth) a preparation
    thread that samples and builds batch k + 1 while batch k simulates (on a GPU the
    host's model building then runs while the device works). Batch k + 1 is then drawn
    when batch k starts, so a retry of batch k's simulation goes into batch k + 2; the
    batches are still fixed by the schedule alone."""
    from concurrent.futures import Future, ThreadPoolExecutor

    pipelined = isinstance(generator, PreparedBatches)

    def simulate(batch, prepared: Future | None):
        if prepared is not None:
            return simulate_prepared(generator, prepared.result())
        return simulate_episodes(generator, config, queue.seeds(batch), device=device)

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="pz-simulate") as pool, \
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="pz-prepare") as prep_pool:

        def prepare(batch) -> Future | None:
            if not pipelined or not batch:
                return None
            return prep_pool.submit(prepare_episodes, generator, config,
                                    queue.seeds(batch), device=device)

        def ahead() -> tuple[list, Future | None]:
            """The batch after the one just started, drawn and prepared now."""
            if not pipelined:
                return [], None
            nxt = queue.take(worlds)
            return nxt, prepare(nxt)

        batch = queue.take(worlds)
        future = pool.submit(simulate, batch, prepare(batch)) if batch else None
        nxt, nxt_prep = ahead() if batch else ([], None)
        while future is not None:
            sims = future.result()
            ready, retry = [], []
            for item, sim in zip(batch, sims, strict=True):
                if isinstance(sim, Rejected):
                    if (r := queue.settle(item, sim)) is not None:
                        retry.append(r)
                else:
                    ready.append((item, sim))
            queue.pending = retry + queue.pending
            if not nxt:  # nothing drawn ahead (or no pipeline): draw the next batch now
                nxt = queue.take(worlds)
                nxt_prep = prepare(nxt)
            # simulated while `ready` is observed and written
            batch = nxt
            future = pool.submit(simulate, batch, nxt_prep) if batch else None
            nxt, nxt_prep = ahead() if batch else ([], None)
            retry = []
            for item, sim in ready:
                res = finish_simulated(generator, config, sim, seed=queue.seeds([item])[0],
                                       episode_id=queue.ids([item])[0], device=device)
                if (r := queue.settle(item, res)) is not None:
                    retry.append(r)
            queue.pending = retry + queue.pending
            queue.show()
            if future is None and queue.pending:
                batch = queue.take(worlds)
                future = pool.submit(simulate, batch, prepare(batch))
                nxt, nxt_prep = ahead()


class _Queue:
    """The batched loops' attempts still to make, and what becomes of each result.

    With ``speculate`` (the overlapped schedule), a batch that the pending attempts
    would leave short (a run's last batches, mostly retries) is filled with the next
    attempts of the episodes still open, simulated before the earlier attempts are
    known to fail. Results are then resolved per episode in attempt order, as the plain
    schedule makes them: an episode is its lowest accepted attempt, only the attempts
    below it count as its rejections, and the attempts above it are dropped unseen; so
    which seed makes which episode, and every count, stay those of the plain schedule.
    """

    def __init__(self, generator: Generator, sink: EpisodeSink, report: GenerationReport,
                 seed: int, max_attempts: int, *, speculate: bool = False):
        self.generator, self.sink, self.report = generator, sink, report
        self.seed, self.max_attempts = seed, max_attempts
        self.speculate = speculate
        self.pending: list[tuple[int, int]] = []  # (episode index, attempt)
        self.rejected: dict[int, Counter[str]] = {}  # episode index -> its rejections
        self.launched: dict[int, int] = {}  # episode index -> its highest attempt taken
        self.next: dict[int, int] = {}  # episode index -> its lowest attempt not resolved
        self.early: dict[int, dict[int, Made | Rejected]] = {}  # results ahead of `next`
        self.closed: set[int] = set()  # written, or out of attempts
        self.speculated = 0  # attempts taken ahead of need
        self.wasted = 0  # of them, dropped because a lower attempt was accepted
        self.bar: Any = None

    def take(self, n: int) -> list[tuple[int, int]]:
        batch, self.pending = self.pending[:n], self.pending[n:]
        if self.speculate and 0 < len(batch) < n:  # a batch that runs anyway, short
            batch += self._ahead(n - len(batch), batch)
        for index, attempt in batch:
            self.launched[index] = max(self.launched.get(index, -1), attempt)
        return batch

    def _ahead(self, n: int, batch: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """Up to ``n`` next attempts of the open episodes, round robin over them (those of
        ``batch`` first, then those in flight), each below ``max_attempts`` and at most
        one beyond the episode's lowest attempt not yet resolved (a pipelined schedule
        draws batches before the last ones' results: without the bound it would stack
        attempt after attempt of every open episode)."""
        top = dict(self.launched)
        for index, attempt in batch:
            top[index] = max(top.get(index, -1), attempt)
        open_ = [i for i in dict.fromkeys([i for i, _ in batch] + list(top))
                 if i not in self.closed]
        out: list[tuple[int, int]] = []
        while len(out) < n:
            grew = False
            for index in open_:
                if len(out) == n:
                    break
                nxt = top[index] + 1
                if nxt < self.max_attempts and nxt <= self._lowest(index) + 1:
                    top[index] = nxt
                    out.append((index, top[index]))
                    grew = True
            if not grew:
                break
        self.speculated += len(out)
        return out

    def _lowest(self, index: int) -> int:
        """Episode ``index``'s lowest attempt whose result is not resolved yet."""
        return self.next.get(index, 0)

    def ids(self, batch: list[tuple[int, int]]) -> list[str]:
        return [episode_id_for(self.generator.name, self.seed, i) for i, _ in batch]

    def seeds(self, batch: list[tuple[int, int]]) -> list[int]:
        return [derive_seed(self.seed, i, a, generator=self.generator.name) for i, a in batch]

    def settle(self, item: tuple[int, int], res: Made | Rejected) -> tuple[int, int] | None:
        """Take an attempt's result: write the episode, or count its rejection, in
        attempt order. Returns the attempt to make next (None when the episode is
        written, out of attempts, or its next attempt is already on its way)."""
        index, attempt = item
        if index in self.closed:  # a speculative attempt above the accepted one
            self.wasted += 1
            return None
        self.early.setdefault(index, {})[attempt] = res
        a = self.next.get(index, 0)
        while a in self.early[index]:
            r = self.early[index].pop(a)
            if not isinstance(r, Rejected):
                self.report.add_written(r, self.sink, self.rejected.pop(index, {}))
                self.bar.update(1)
                self._close(index)
                return None
            _count_rejection(self.sink, self.report, r,
                             self.rejected.setdefault(index, Counter()))
            a += 1
        self.next[index] = a
        if a >= self.max_attempts:
            _count_failed(self.sink, self.report)
            self.bar.update(1)
            log.error("%s: every one of %d attempts was rejected", self.ids([item])[0],
                      self.max_attempts)
            self._close(index)
            return None
        if a <= self.launched.get(index, -1):
            return None  # taken ahead already: its result will come
        return index, a

    def _close(self, index: int) -> None:
        self.closed.add(index)
        self.wasted += len(self.early.pop(index, {}))
        self.next.pop(index, None)

    def show(self) -> None:
        if self.report.rejections:
            self.bar.set_postfix(rejected=dict(self.report.rejections), refresh=False)
