"""Fault injection for the dataset writer (tests/pz_dataset/test_faults.py runs it at every point).

Every rename the writer makes on a local file system goes through the ``os``
module: shards, ``manifest.jsonl`` and ``info.json`` through ``os.replace``,
and every file zarr's local store writes (chunks and ``zarr.json``) is written
as ``<key>.<hex>.partial`` and then renamed onto the key (``os.replace``, or
``os.link`` + ``os.unlink`` for exclusive writes). :func:`install` wraps
``os.replace``, ``os.rename`` and ``os.link`` and numbers the calls as they
come, so the points are whatever the writer does today: a rename added to it
becomes a new point without any change here.

- *rename points*: calls whose source is not a zarr ``.partial`` file (shard
  folders, the manifest and info files, and anything added later);
- *write points*: calls that put a file in place (every zarr ``.partial``
  file and every temporary text file): where a full disk shows.

Faults, as ``"<mode>:<K>"`` (``"none:0"`` records the points and injects nothing):

- ``kill:K``: the process ends (``os._exit``, as ``kill -9`` would) just
  before rename point K; ``kill-after:K`` just after it;
- ``kill-write:K``: the process ends just before write point K (zarr's
  ``.partial`` file written, not yet renamed);
- ``interrupt:K``: rename point K raises ``KeyboardInterrupt`` instead of
  renaming (an exception, Ctrl-C: the writer's clean-up paths run);
- ``enospc:K``: rename point K fails with ``ENOSPC``, and so does every
  later write point (the disk is full from then on; renames of folders need
  no space and still succeed);
- ``full:K``: write point K and every later one fail with ``ENOSPC``;
  ``full:K:M`` only the M write points from K on (space that comes back, as
  when the interrupted episode's files are removed).

:func:`run_forked` runs a function in a forked child with faults installed
and returns how the child ended and the points it passed. The counters are
per process, so a worker process started with :func:`install` counts its own.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

#: episodes per shard in :func:`scenario`: several shards, commits and an adoption
EPISODES_PER_SHARD = 2
#: exit status of a child ended by a ``kill`` fault
KILLED = 137

MODES = ("none", "kill", "kill-after", "kill-write", "interrupt", "enospc", "full")


@dataclass
class Trace:
    """The points a process passed, labelled ``"<source name> -> <target name>"``."""

    renames: list[str] = field(default_factory=list)
    writes: list[str] = field(default_factory=list)
    #: for each rename point, the write points passed when it came (itself included)
    writes_at_rename: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, list]:
        return {"renames": self.renames, "writes": self.writes,
                "writes_at_rename": self.writes_at_rename}


def parse(spec: str) -> tuple[str, int, int | None]:
    """``"mode:K[:M]"`` -> (mode, K, M or None)."""
    parts = spec.split(":")
    if parts[0] not in MODES or len(parts) not in (2, 3):
        raise ValueError(f"fault spec {spec!r}: expected <mode>:<K>[:<M>] with mode in {MODES}")
    count = int(parts[2]) if len(parts) == 3 else None
    return parts[0], int(parts[1]), count


def install(spec: str, under: str | None = None) -> Trace:
    """Wrap ``os.replace``, ``os.rename`` and ``os.link`` with the faults of ``spec``
    in this process; returns the :class:`Trace` that fills as points pass.

    With ``under``, only calls whose target lies below that folder are points
    (others, such as a kernel cache being filled, pass untouched)."""
    mode, k, count = parse(spec)
    prefix = os.path.join(os.path.realpath(under), "") if under else None
    trace = Trace()
    lock = threading.Lock()  # zarr writes chunks from its thread pool
    real = {"replace": os.replace, "rename": os.rename, "link": os.link}
    state = {"full": False}

    def enospc(dst: str) -> OSError:
        return OSError(errno.ENOSPC, "No space left on device (injected)", dst)

    def wrapped(kind: str) -> Callable[..., Any]:
        def op(src, dst, *args, **kwargs):
            s, d = os.fspath(src), os.fspath(dst)
            if prefix is not None and not os.path.realpath(d).startswith(prefix):
                return real[kind](src, dst, *args, **kwargs)
            label = f"{os.path.basename(s)} -> {os.path.basename(d)}"
            is_write = kind == "link" or s.endswith(".partial") or os.path.isfile(s)
            is_rename = kind != "link" and not s.endswith(".partial")
            with lock:
                if is_write:
                    trace.writes.append(label)
                    w = len(trace.writes)
                    if mode == "kill-write" and w == k:
                        os._exit(KILLED)
                    if mode == "full" and w >= k and (count is None or w < k + count):
                        raise enospc(d)
                    if state["full"]:
                        raise enospc(d)
                r = 0
                if is_rename:
                    trace.renames.append(label)
                    trace.writes_at_rename.append(len(trace.writes))
                    r = len(trace.renames)
                    if r == k and mode == "kill":
                        os._exit(KILLED)
                    if r == k and mode == "interrupt":
                        raise KeyboardInterrupt(f"injected before rename {k} ({label})")
                    if r == k and mode == "enospc":
                        state["full"] = True
                        raise enospc(d)
            real[kind](src, dst, *args, **kwargs)
            if is_rename and r == k and mode == "kill-after":
                os._exit(KILLED)

        return op

    os.replace = wrapped("replace")
    os.rename = wrapped("rename")
    os.link = wrapped("link")
    return trace


@dataclass
class Outcome:
    """How a faulted child ended."""

    status: int  # exit status: 0 done, KILLED, 1 an exception
    trace: dict[str, list]
    error: str  # the exception's last line ("" if none)


def run_forked(fn: Callable[[], Any], spec: str, *, timeout_s: float = 120.0) -> Outcome:
    """Run ``fn()`` in a forked child with the faults of ``spec``.

    Forking keeps what the parent loaded (modules, episodes in memory), so a run
    costs only the writing. The child never returns into the caller: it ends with
    ``os._exit`` whatever happens."""
    import select
    import signal
    import time

    sys.stdout.flush()
    sys.stderr.flush()
    rd, wr = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(rd)
        status, error = 0, ""
        trace = Trace()
        try:
            trace = install(spec)
            fn()
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            status = 1
            error = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        try:
            os.write(wr, json.dumps({"trace": trace.as_dict(), "error": error}).encode())
        finally:
            os._exit(status)
    os.close(wr)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            os.close(rd)
            raise TimeoutError(f"fault {spec}: the child ran past {timeout_s} s")
        ready, _, _ = select.select([rd], [], [], left)
        if ready:
            data = os.read(rd, 1 << 20)
            if not data:
                break
            chunks.append(data)
    os.close(rd)
    _, wstatus = os.waitpid(pid, 0)
    report = json.loads(b"".join(chunks) or b'{"trace": {}, "error": ""}')
    return Outcome(os.waitstatus_to_exitcode(wstatus), report["trace"], report["error"])


def scenario(episodes: list, out: str) -> None:
    """Write ``episodes`` into the dataset ``out``, resuming what is there: the first
    four through the dataset writer (two shards, each committed with a manifest and
    an info update), the rest through a parallel task's shard that the writer
    adopts, then the writer closes (a last manifest and info update).

    Raises:
        RuntimeError: resuming, ``info.json`` lacks the config of a listed episode.
    """
    from pz_dataset.io.metadata import config_key
    from pz_dataset.io.writer import DatasetWriter, ShardWriter

    metas = {ep.episode_id: ep.meta for ep in episodes}
    with DatasetWriter(out, episodes_per_shard=EPISODES_PER_SHARD) as w:
        # what `pz generate` checks before it resumes a run (generators.runner's
        # _check_same_run): the config of every listed episode is in info.json
        lost = [e["episode_id"] for e in w.entries if config_key(
            metas[e["episode_id"]]["generator"], metas[e["episode_id"]]["config"])
            not in w.info.generator_configs]
        if lost:
            raise RuntimeError(f"{out}: info.json lacks the generator config of listed "
                               f"episodes {lost[:3]}: resuming would fail with 'made with "
                               "a different config'")
        for ep in episodes[:4]:
            if not w.has(ep.episode_id):
                w.write(ep)
        todo = [ep for ep in episodes[4:] if not w.has(ep.episode_id)]
        if todo:
            task = ShardWriter(out, f"t{os.getpid()}")
            for ep in todo:
                task.write(ep)
            name = task.commit()
            if name:
                w.adopt_shard(name)
