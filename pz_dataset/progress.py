"""Progress of long commands: a tqdm bar on a terminal, a log line at a steady interval
everywhere else.

:func:`progress_bar` is what every long loop of the toolkit (``pz generate``, ``pz
convert``, ``pz validate``, ``pz stats``, ``pz bench run / score / export-inputs``) wraps
its work in. With ``enabled`` (the ``pz`` command passes it when stderr is a terminal
and neither ``--no-progress`` nor ``--quiet`` is given) it is a tqdm bar; without, a
:class:`ProgressLog`, which logs one line to the ``pz.progress`` logger every
:func:`interval_s` seconds (30 by default; ``PZ_PROGRESS_INTERVAL_S`` changes it)
while the work runs, from a background thread, so a stuck step still shows that time
passes::

    INFO pz.progress: generate test_scene: 12/40 ep (30%), 0.4 ep/s, elapsed 30 s, ETA 1m10s

The ``pz`` command shows ``pz.progress`` at INFO even at its default level (WARNING);
``--quiet`` silences it (:func:`pz_dataset.cli_common.configure_logging`). A library
caller sees the lines only if its logging shows INFO records of ``pz.progress``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Generic, TypeVar

__all__ = ["DEFAULT_INTERVAL_S", "INTERVAL_ENV", "PROGRESS_LOGGER", "ProgressLog",
           "format_duration", "interval_s", "progress_bar"]

#: the logger of the progress lines
PROGRESS_LOGGER = "pz.progress"
#: seconds between two progress lines, unless INTERVAL_ENV says otherwise
DEFAULT_INTERVAL_S = 30.0
#: the environment variable that sets the interval (seconds, a positive number)
INTERVAL_ENV = "PZ_PROGRESS_INTERVAL_S"

log = logging.getLogger(PROGRESS_LOGGER)
T = TypeVar("T")


def interval_s() -> float:
    """The interval between progress lines: ``PZ_PROGRESS_INTERVAL_S`` if it is a
    positive number (a warning and the default if it is set to anything else)."""
    raw = os.environ.get(INTERVAL_ENV, "").strip()
    if not raw:
        return DEFAULT_INTERVAL_S
    try:
        value = float(raw)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        log.warning("%s=%r is not a positive number of seconds; logging progress every "
                    "%g s", INTERVAL_ENV, raw, DEFAULT_INTERVAL_S)
        return DEFAULT_INTERVAL_S
    return value


def format_duration(seconds: float) -> str:
    """``4.2 s``, ``3m05s``, ``2h07m``."""
    if seconds < 60:
        return f"{seconds:.1f} s" if seconds < 10 else f"{seconds:.0f} s"
    minutes, sec = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes}m{sec:02d}s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m"


class ProgressLog(Generic[T]):
    """The part of tqdm's interface the toolkit uses (iteration, :meth:`update`,
    :meth:`set_postfix`, :meth:`close`, a context manager), reported as a log line every
    ``interval`` seconds while it is open (none for work shorter than one interval).

    Args:
        iterable: what to iterate over (None: counted with :meth:`update`).
        total: how many items there are (default ``len(iterable)`` where it has one).
        desc: what is being done (the line's start).
        unit: the unit of an item (``ep``, ``scene``).
        interval: seconds between lines (default :func:`interval_s`).
        clock: the time source (monotonic seconds).
    """

    def __init__(self, iterable: Iterable[T] | None = None, *, total: int | None = None,
                 desc: str = "", unit: str = "it", interval: float | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.iterable = iterable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = 0
        self.interval = interval_s() if interval is None else float(interval)
        self._clock = clock
        self._start = clock()
        self._postfix = ""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- tqdm's interface -----------------------------------------------------------

    def __iter__(self) -> Iterator[T]:
        if self.iterable is None:
            raise TypeError("ProgressLog without an iterable: count with update()")
        self._ensure_thread()
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def update(self, n: int = 1) -> None:
        self._ensure_thread()
        with self._lock:
            self.n += n

    def set_postfix(self, ordered_dict: dict[str, Any] | None = None, refresh: bool = True,
                    **kwargs: Any) -> None:
        items = {**(ordered_dict or {}), **kwargs}
        text = "; ".join(_postfix_item(k, v) for k, v in items.items() if v or v == 0)
        with self._lock:
            self._postfix = text

    def close(self) -> None:
        self._stop.set()

    def __enter__(self) -> ProgressLog[T]:
        self._ensure_thread()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the line -------------------------------------------------------------------

    def line(self, now: float | None = None) -> str:
        """The progress line at time ``now`` (default: the clock's now): what is done of
        what, the rate, the time elapsed and the time left at that rate."""
        now = self._clock() if now is None else now
        with self._lock:
            n, total, postfix = self.n, self.total, self._postfix
        elapsed = max(now - self._start, 0.0)
        done = f"{n}/{total} {self.unit}" if total is not None else f"{n} {self.unit}"
        if total:
            done += f" ({100 * n / total:.0f}%)"
        parts = [done]
        rate = n / elapsed if elapsed > 0 else 0.0
        if rate > 0:
            parts.append(f"{rate:.3g} {self.unit}/s" if rate >= 1
                         else f"{1 / rate:.3g} s/{self.unit}")
        parts.append(f"elapsed {format_duration(elapsed)}")
        if total is not None:
            left = total - n
            parts.append("ETA " + (format_duration(left / rate) if rate > 0 and left >= 0
                                   else "unknown"))
        if postfix:
            parts.append(postfix)
        return f"{self.desc}: " + ", ".join(parts) if self.desc else ", ".join(parts)

    def _ensure_thread(self) -> None:
        if self._thread is None and not self._stop.is_set():
            self._thread = threading.Thread(target=self._run, name="pz-progress", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            log.info("%s", self.line())


def _postfix_item(key: str, value: Any) -> str:
    """``rejected: too_few_points 3, nan 1`` for a dict, ``loss 0.5`` for a value."""
    if isinstance(value, dict):
        return f"{key}: " + ", ".join(f"{k} {v}" for k, v in value.items())
    return f"{key} {value}"


def progress_bar(iterable: Iterable[T] | None = None, *, total: int | None = None,
                 desc: str = "", unit: str = "it", enabled: bool = True
                 ) -> Any:
    """A tqdm bar over ``iterable`` (or counted with ``update``) when ``enabled``, else
    a :class:`ProgressLog` that logs a line every :func:`interval_s` seconds."""
    if enabled:
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit)
    return ProgressLog(iterable, total=total, desc=desc, unit=unit)
