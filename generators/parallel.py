"""Parallel generation: local worker processes (the default) or a Ray cluster.

The process that runs ``pz generate`` holds the dataset's :class:`DatasetWriter`
(its lock, manifest and info). The episodes still to make are cut into tasks;
each task runs in a worker (a local process, or a Ray task anywhere in a
cluster), makes its episodes with exactly the seeds of the one-process path and
writes them into a shard of its own (:class:`ShardWriter`), so workers never
contend for a file. A finished task's shard is renamed into ``shards/`` and the
parent lists it (:meth:`DatasetWriter.adopt_shard`), one manifest update per
shard.

What an interruption leaves: committed and listed shards stay; a shard a task
committed but the parent did not list yet is adopted by the next run (local
file systems) or deleted and made again (object stores); unfinished ``.tmp-``
shards are deleted. A re-run makes only the episodes not listed, so the dataset
ends with the same episodes, array for array, whatever the number of workers
and however often it was interrupted. Shard boundaries differ between runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
import uuid
from collections import Counter
from typing import Any

from generators.loops import GenerationReport, make_indices
from generators.registry import get_generator
from pz_dataset.config import from_dict
from pz_dataset.errors import RunError, UsageError
from pz_dataset.io.writer import ShardWriter
from pz_dataset.progress import progress_bar

log = logging.getLogger(__name__)

__all__ = ["TaskFailed", "default_workers", "plan_tasks", "run_local", "run_ray", "run_task",
           "workers_option"]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def workers_option(value: int | None) -> int | None:
    """``--workers``: None means every usable core; returns None for a bad value."""
    workers = default_workers() if value is None else int(value)
    return workers if workers >= 1 else None


def plan_tasks(pending: list[int], workers: int, episodes_per_shard: int) -> list[list[int]]:
    """Cut the pending episode indices into tasks (one shard each): at most
    ``episodes_per_shard`` per task, and at least two tasks per worker when
    there are enough episodes, so that the last tasks balance the load."""
    if not pending:
        return []
    size = max(1, min(episodes_per_shard, math.ceil(len(pending) / (2 * workers))))
    return [pending[i:i + size] for i in range(0, len(pending), size)]


class ParentGone(RunError, RuntimeError):
    """The process that would list this task's shard has died."""


def _parent_gone(parent_pid: int | None) -> bool:
    return parent_pid is not None and os.getppid() != parent_pid


class _TaskSink:
    """What the loops write to inside a task (a :class:`~generators.loops.EpisodeSink`
    and :class:`~generators.loops.RejectionListener`): a shard, plus progress events."""

    def __init__(self, shard, events, task_id: int, parent_pid: int | None):
        self._shard = shard
        self._events = events
        self._task = task_id
        self._parent = parent_pid

    def has(self, episode_id: str) -> bool:
        return False

    def write(self, episode, *, rejections: dict[str, int] | None = None) -> None:
        if _parent_gone(self._parent):  # orphaned: a new run may be making these episodes
            raise ParentGone(f"parent {self._parent} is gone")
        self._shard.write(episode, rejections=rejections)
        self._emit("written", None)

    def on_rejection(self, reason: str) -> None:
        self._emit("rejected", reason)

    def on_failed(self) -> None:
        self._emit("failed", None)

    def _emit(self, kind: str, value: Any) -> None:
        if self._events is not None:
            self._events.put((self._task, kind, value))


def run_task(generator_name: str, config: dict[str, Any], out: str, seed: int,
             indices: list[int], max_attempts: int, task_id: int = 0, events=None,
             parent_pid: int | None = None, device: str = "cpu") -> dict[str, Any]:
    """Make the episodes ``indices`` of a run into one new shard of ``out``.

    Runs in a worker process or a Ray task. Returns the committed shard's name
    (None if no episode was made), the written and failed counts and the
    rejections by reason. With ``parent_pid``, a worker whose parent died
    discards its shard instead of committing it (nobody would list it)."""
    generator = get_generator(generator_name)
    cfg = from_dict(generator.config_cls, config)
    shard = ShardWriter(out, f"t{uuid.uuid4().hex[:12]}")
    sink = _TaskSink(shard, events, task_id, parent_pid)
    report = GenerationReport()
    try:
        make_indices(generator, cfg, sink, report, indices=indices, seed=seed,
                     max_attempts=max_attempts, progress=False, device=device)
    except Exception as exc:
        # broken (a full disk, a simulator error): keep the episodes made, and say so
        name = _commit(shard, parent_pid)
        raise TaskFailed(f"{type(exc).__name__}: {exc}",
                         {"task": task_id, "shard": name, **report.as_dict()}) from exc
    except BaseException:
        # interrupted (Ctrl-C reaches every worker): keep the episodes made
        _commit(shard, parent_pid)
        raise
    name = _commit(shard, parent_pid)
    return {"task": task_id, "shard": name, **report.as_dict()}


class TaskFailed(RunError, RuntimeError):
    """A task stopped by an error after committing the episodes it made.

    ``args``: the message and the task's result (:func:`run_task`'s dict, its
    ``shard`` holding the episodes made, ``written`` counting them)."""

    def __init__(self, message: str, result: dict[str, Any]):
        super().__init__(message, result)
        self.result = result

    def __str__(self) -> str:
        return str(self.args[0])


def _commit(shard, parent_pid: int | None) -> str | None:
    if _parent_gone(parent_pid):
        log.warning("parent process gone: discarding shard %s", shard.name)
        shard.abort()
        return None
    return shard.commit()


def _init_worker(events, level: int, parent_pid: int) -> None:
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    global _EVENTS, _PARENT
    _EVENTS, _PARENT = events, parent_pid
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                     name="pz-parent-watch").start()


def _watch_parent(parent_pid: int, period_s: float = 0.5) -> None:
    """End this worker soon after its parent dies (a pool worker would otherwise
    wait for work forever); its unfinished shard is deleted by the next run."""
    while not _parent_gone(parent_pid):
        time.sleep(period_s)
    os._exit(3)


_EVENTS = None
_PARENT: int | None = None


def _run_in_pool(*args, **kwargs) -> dict[str, Any]:
    # the parent's pid as the parent saw it: a worker that outlives its parent
    # (kill of the parent alone) must not commit, even for a task it starts late
    return run_task(*args, events=_EVENTS, parent_pid=_PARENT, **kwargs)


def _absorb(writer, report, name: str, result: dict[str, Any]) -> None:
    """List a finished task's shard (its episodes' rejections come with it) and add
    the task's rejections to the run's report (written and failed are counted from
    the manifest when the run ends: :func:`generators.runner.generate_dataset`)."""
    if result["shard"]:
        writer.adopt_shard(result["shard"])
    for reason, n in result["rejections"].items():
        report.rejections[reason] += n


def run_local(generator, config: dict[str, Any], writer, report, *, pending: list[int],
              seed: int, episodes_per_shard: int, max_attempts: int, workers: int,
              progress: bool, device: str = "cpu") -> None:
    """Make the ``pending`` episodes in ``workers`` local processes (spawned, so that
    simulators and Warp start clean in each), each on Warp's ``device`` (one GPU may
    serve several workers)."""
    tasks = plan_tasks(pending, workers, episodes_per_shard)
    ctx = mp.get_context("spawn")
    events = ctx.Queue()
    out = writer.loc.url
    bar = progress_bar(total=len(pending), desc=f"generate {generator.name} ({workers} workers)",
                       unit="ep", enabled=progress)
    live: Counter[str] = Counter()
    pool = cf.ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx,
                                  initializer=_init_worker,
                                  initargs=(events, logging.getLogger().level,
                                            os.getpid()))
    try:
        futures = {pool.submit(_run_in_pool, generator.name, config, out, seed, t,
                               max_attempts, task_id=i, device=device): (i, t)
                   for i, t in enumerate(tasks)}
        remaining = set(futures)
        while remaining:
            done, remaining = cf.wait(remaining, timeout=0.25,
                                      return_when=cf.FIRST_COMPLETED)
            _drain(events, bar, live)
            for fut in done:
                i, indices = futures[fut]
                try:
                    try:
                        result = fut.result()
                    except TaskFailed as exc:  # list what it made; the rest is made next run
                        log.error("task %d (%d episodes) failed after %d: %s", i,
                                  len(indices), exc.result["written"], exc)
                        result = exc.result
                    _absorb(writer, report, generator.name, result)
                except Exception as exc:  # a broken task: its episodes are made next run
                    log.error("task %d (%d episodes) failed: %s: %s", i, len(indices),
                              type(exc).__name__, exc)
            if live:
                bar.set_postfix(rejected=dict(live), refresh=False)
        _drain(events, bar, live)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()


def ray_task_options(device: str, resources: dict[str, float]) -> tuple[dict[str, Any], int,
                                                                         str]:
    """The ``ray.remote`` options of a generation task on ``device``, how many tasks
    the cluster runs at once, and what counts them ("CPUs" or "GPUs").

    Raises:
        UsageError: a CUDA device on a cluster that declares no GPU.
    """
    if device == "cpu":
        return {}, max(1, int(resources.get("CPU", 1))), "CPUs"
    gpus = int(resources.get("GPU", 0))
    if gpus < 1:
        raise UsageError("--device cuda with --ray: the Ray cluster declares no GPU "
                         "(start its nodes with GPUs, or ray start --num-gpus N)")
    return {"num_gpus": 1}, gpus, "GPUs"


def _drain(events, bar, live: Counter[str]) -> None:
    while True:
        try:
            _, kind, value = events.get_nowait()
        except queue.Empty:
            return
        if kind in ("written", "failed"):
            bar.update(1)
        elif kind == "rejected":
            live[value] += 1


def run_ray(generator, config: dict[str, Any], writer, report, *, pending: list[int],
            seed: int, episodes_per_shard: int, max_attempts: int, address: str | None,
            progress: bool, max_retries: int = 3, device: str = "cpu") -> None:
    """Make the ``pending`` episodes as Ray tasks (``address`` None: a local Ray
    started by ``ray.init()``; "auto" or "ray://host:port": a running cluster).

    Every node must see ``writer``'s folder: a shared file system path or an
    fsspec URL (``s3://``, ``gs://``, ...). A failed task is retried up to
    ``max_retries`` times; each attempt writes a shard of its own name.

    With a CUDA ``device`` each task asks Ray for one GPU (``num_gpus=1``) and runs on
    the GPU Ray gives it: Ray sets the task's ``CUDA_VISIBLE_DEVICES`` to that one,
    so inside the task it is ``cuda:0``; as many tasks run at once as the cluster has
    GPUs."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--ray needs Ray: pip install 'pointzero-toolkit[ray]'") from exc
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False,
                 include_dashboard=False)
    options, workers, unit = ray_task_options(device, ray.cluster_resources())
    remote = ray.remote(max_retries=max_retries, retry_exceptions=True, **options)(run_task)
    tasks = plan_tasks(pending, workers, episodes_per_shard)
    bar = progress_bar(total=len(pending),
                       desc=f"generate {generator.name} (ray, {workers} {unit})", unit="ep",
                       enabled=progress)
    try:
        task_device = "cpu" if device == "cpu" else "cuda:0"  # (the GPU Ray assigned)
        refs = {remote.remote(generator.name, config, writer.loc.url, seed, t, max_attempts,
                              task_id=i, device=task_device): (i, t)
                for i, t in enumerate(tasks)}
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1, timeout=1.0)
            for ref in done:
                i, indices = refs[ref]
                try:
                    _absorb(writer, report, generator.name, ray.get(ref))
                except Exception as exc:  # its attempts' shards are adopted or removed next run
                    log.error("ray task %d (%d episodes) failed after retries: %s", i,
                              len(indices), exc)
                bar.update(len(indices))
            if report.rejections:
                bar.set_postfix(rejected=dict(report.rejections), refresh=False)
    finally:
        bar.close()
        if started:
            ray.shutdown()
