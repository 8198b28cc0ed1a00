"""Reading results files, the JSON ``pz bench run`` and ``pz bench score`` write.

A results file is untrusted input: it may come from another machine, another
team or an editor. :func:`load_results` is the one reader of a results file, used
by ``pz bench table`` and ``pz bench leaderboard``; it parses the file with
:func:`pz_dataset.untrusted.load_json` (bounded nesting, 64-bit integers, no
``NaN`` or ``Infinity``) and checks every field the tables and the leaderboard
read before any of it is used (:func:`check_results`):

- ``model``: an entry name (:func:`benchmarks.names.entry_name_problem`: 1 to 64
  visible characters, no control characters); ``num_scenes``: an integer >= 1;
- ``summary``: statistic -> metric -> group -> number, holding at least one of
  :data:`benchmarks.stats.STATISTICS`; every number finite, within
  :data:`MAX_VALUE` in magnitude, not negative for a metric of the registry and
  at most 1 for a fraction (unit ``"1"``, TAPVid-3D's scores);
- ``results_version`` (when present) one this toolkit reads; ``card`` an object
  whose ``code`` and ``training_data`` are strings and ``parameters`` a count or
  a string; ``samples`` an integer >= 1; ``num_points`` an integer >= 1 or
  ``"all"``; ``split``, ``data`` and
  ``predictions`` strings; ``split_hash`` and ``predictions_sha256`` sha256 hex
  digests; ``split_file`` an object with a string ``name`` and ``split_version``
  and a digest ``hash``; ``seed`` an integer; ``seconds`` a number >= 0;
  ``scenes`` a list of objects; ``units`` and ``statistic_kinds`` objects;
  ``display_units`` (absent in files written before it: every metric in its
  default unit) an object of metric -> the unit tables show it in, each metric one
  with a choice (:data:`benchmarks.metrics.DISPLAY_UNITS`, so far ``mse``) and each
  unit one of :func:`benchmarks.metrics.display_units` (``"1e-2 m^2"``, ``"cm^2"``).
  ``emd`` (absent in files written before it) an object: ``solver`` a string,
  ``exact`` a bool, ``rel_tol`` a number in (0, 1), ``largest_points`` an integer
  >= 1, ``paths`` a list of :data:`benchmarks.emd.EMD_PATHS`.
  Each may be absent or null; other keys are ignored.
- in a scene (each optional, as the tables read them for intervals):
  ``episode_id``, ``category`` and ``subtype`` strings, ``errors`` metric -> a non-empty list
  of numbers, ``medoid`` metric -> a number (numbers checked as in ``summary``);
- ``intervals`` (absent in files written before them; then the tables bootstrap
  the scenes themselves): an object with ``resamples`` an integer >= 1, ``seed``
  an integer, ``level`` a number in (0, 1), ``method`` a string, and ``ci95``:
  statistic (of :data:`benchmarks.intervals.INTERVAL_STATISTICS`) -> metric ->
  group -> ``[lo, hi]``, two numbers (checked as in ``summary``) with lo <= hi.

A problem is a :class:`ResultsFileError` (a ``ValueError``) of one line that names
the file and the key: ``results/a.json: summary['mean']['mde']['overall'] is not
a finite number (a list)``. The file itself is read without following a link
(a link, a FIFO or a device is refused, never opened) and only up to
:data:`MAX_RESULTS_BYTES`.
"""

from __future__ import annotations

import math
import os
from typing import Any

from benchmarks.intervals import INTERVAL_STATISTICS
from benchmarks.jsonfile import key_path, read_json_file, shown
from benchmarks.metrics import DISPLAY_UNITS, METRICS, display_units
from benchmarks.names import entry_name_problem
from benchmarks.stats import STATISTICS
from pz_dataset.errors import UntrustedInputError

__all__ = ["MAX_RESULTS_BYTES", "MAX_VALUE", "READABLE_VERSIONS", "ResultsFileError",
           "check_results", "load_results"]

#: the ``results_version`` values this toolkit reads (``benchmarks.harness`` writes "1")
READABLE_VERSIONS = ("1",)
#: largest results file read [bytes]: a scene takes about 1.4 kB plus 70 bytes per frame
#: (S = 10; 8.4 kB at T = 100), so some 100,000 scenes of 100 frames
MAX_RESULTS_BYTES = 1 << 30
#: largest magnitude of a statistic accepted [SI units: m, m^2]
MAX_VALUE = 1e9

_HEX = frozenset("0123456789abcdef")


class ResultsFileError(UntrustedInputError):
    """A results file that cannot be read or holds a field of the wrong type or range."""


def load_results(path: str | os.PathLike[str], *,
                 max_bytes: int = MAX_RESULTS_BYTES) -> dict[str, Any]:
    """Read and check a results file (see the module's docstring for the rules).

    Args:
        path: a local results JSON.
        max_bytes: larger files are refused unread.

    Returns:
        the results dict, as ``benchmarks.harness.run_model`` returned it.

    Raises:
        ResultsFileError: unreadable, not JSON, or a field of the wrong type or
            range; one line naming the file and the key.
    """
    where = os.fspath(path)
    try:
        obj = read_json_file(where, max_bytes, "results file")
    except UntrustedInputError as exc:
        raise ResultsFileError(str(exc)) from None
    return check_results(obj, where)


def _what(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return repr(value)
    return {dict: "an object", list: "a list", str: "a string"}.get(type(value), "a value")


class _Checker:
    """Raises :class:`ResultsFileError` naming ``where`` and the key at the first problem."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, path: tuple[str | int, ...], problem: str) -> None:
        raise ResultsFileError(f"{self.where}: {key_path(path)} {problem}")

    def typed(self, value: Any, path: tuple[str | int, ...], kinds: tuple[type, ...],
              expected: str) -> None:
        if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
            self.fail(path, f"is not {expected} ({_what(value)})")

    def count(self, value: Any, path: tuple[str | int, ...], low: int) -> None:
        self.typed(value, path, (int,), "an integer")
        if value < low:
            self.fail(path, f"is {value}, not an integer >= {low}")

    def digest(self, value: Any, path: tuple[str | int, ...]) -> None:
        self.typed(value, path, (str,), "a sha256 hex digest")
        if len(value) != 64 or not _HEX.issuperset(value):
            self.fail(path, "is not a sha256 hex digest (64 lowercase hex digits)")

    def number(self, value: Any, path: tuple[str | int, ...], metric: str) -> None:
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or not math.isfinite(value)):
            self.fail(path, f"is not a finite number ({_what(value)})")
        if abs(value) > MAX_VALUE:
            self.fail(path, f"is {value!r}, out of range (at most {MAX_VALUE:g} in magnitude)")
        known = METRICS.get(metric)
        if known is not None and value < 0:
            self.fail(path, f"is {value!r}; {metric} is never negative")
        if known is not None and known.unit == "1" and value > 1:
            self.fail(path, f"is {value!r}; {metric} is a fraction, at most 1")


#: optional top-level fields: key -> (check, its argument)
_OPTIONAL = {
    "samples": ("count", 1), "num_points": ("num_points", 1), "seed": ("count", -(1 << 63)),
    "split": ("str", None), "data": ("str", None), "predictions": ("str", None),
    "split_hash": ("digest", None), "predictions_sha256": ("digest", None),
    "units": ("object", None), "statistic_kinds": ("object", None),
}


def check_results(obj: Any, where: str) -> dict[str, Any]:
    """``obj`` if it is a results dict whose every field the tables and the
    leaderboard read has the right type and range, else :class:`ResultsFileError`.

    Args:
        obj: parsed JSON.
        where: the file it came from, named in the message.
    """
    c = _Checker(where)
    if not isinstance(obj, dict):
        raise ResultsFileError(f"{where}: top level is {_what(obj)}, not an object")
    for key in ("model", "summary", "num_scenes"):
        if key not in obj:
            raise ResultsFileError(f"{where}: no {key!r} key (not a results file of "
                                   "pz bench run or pz bench score)")
    version = obj.get("results_version")
    if version is not None and version not in READABLE_VERSIONS:
        c.fail(("results_version",), f"{shown(version)} is not one this toolkit reads "
               f"({', '.join(map(repr, READABLE_VERSIONS))})")
    c.typed(obj["model"], ("model",), (str,), "a string")
    problem = entry_name_problem(obj["model"])
    if problem:  # it becomes a table row, a page row and a rank: one line of visible text
        c.fail(("model",), problem)
    c.count(obj["num_scenes"], ("num_scenes",), 1)
    for key, (kind, arg) in _OPTIONAL.items():
        value = obj.get(key)
        if value is None:
            continue
        if kind == "num_points":
            if value != "all":
                c.count(value, (key,), arg)
        elif kind == "count":
            c.count(value, (key,), arg)
        elif kind == "digest":
            c.digest(value, (key,))
        elif kind == "str":
            c.typed(value, (key,), (str,), "a string")
        else:
            c.typed(value, (key,), (dict,), "an object")
    if obj.get("seconds") is not None:
        c.number(obj["seconds"], ("seconds",), "")
        if obj["seconds"] < 0:
            c.fail(("seconds",), f"is {obj['seconds']!r}, not a time >= 0")
    if obj.get("scenes") is not None:
        c.typed(obj["scenes"], ("scenes",), (list,), "a list")
        for i, scene in enumerate(obj["scenes"]):
            _check_scene(c, scene, ("scenes", i))
    _check_card(c, obj.get("card"))
    _check_intervals(c, obj.get("intervals"))
    _check_split_file(c, obj.get("split_file"))
    _check_display_units(c, obj.get("display_units"))
    _check_emd(c, obj.get("emd"))
    _check_summary(c, obj["summary"])
    return obj


def _check_card(c: _Checker, card: Any) -> None:
    if card is None:
        return
    c.typed(card, ("card",), (dict,), "an object")
    for key in ("name", "code", "training_data"):
        if card.get(key) is not None:
            c.typed(card[key], ("card", key), (str,), "a string")
    params = card.get("parameters")
    if isinstance(params, int) and not isinstance(params, bool):
        c.count(params, ("card", "parameters"), 0)
    elif params is not None:
        c.typed(params, ("card", "parameters"), (str,), "a count or a string")


def _check_emd(c: _Checker, emd: Any) -> None:
    from benchmarks.emd import EMD_PATHS

    if emd is None:
        return
    c.typed(emd, ("emd",), (dict,), "an object")
    c.typed(emd.get("solver"), ("emd", "solver"), (str,), "a string")
    if not isinstance(emd.get("exact"), bool):
        c.fail(("emd", "exact"), f"is {_what(emd.get('exact'))}, not true or false")
    tol = emd.get("rel_tol")
    c.number(tol, ("emd", "rel_tol"), "")
    if not 0 < tol < 1:
        c.fail(("emd", "rel_tol"), f"is {tol!r}, not a number in (0, 1)")
    c.count(emd.get("largest_points"), ("emd", "largest_points"), 1)
    paths = emd.get("paths")
    c.typed(paths, ("emd", "paths"), (list,), "a list")
    for i, p in enumerate(paths):
        if p not in EMD_PATHS:
            c.fail(("emd", "paths", i), f"is {shown(p)}, not one of "
                   f"{', '.join(map(repr, EMD_PATHS))}")


def _check_display_units(c: _Checker, units: Any) -> None:
    if units is None:
        return
    c.typed(units, ("display_units",), (dict,), "an object")
    for metric, unit in units.items():
        where = ("display_units", metric)
        if metric not in DISPLAY_UNITS:
            c.fail(where, "is not a metric with a choice of display unit ("
                   f"{', '.join(DISPLAY_UNITS)})")
        c.typed(unit, where, (str,), "a string")
        if unit not in display_units(metric):
            c.fail(where, f"is {shown(unit)}, not a unit {metric} is shown in ("
                   f"{', '.join(map(repr, display_units(metric)))})")


def _check_split_file(c: _Checker, pinned: Any) -> None:
    if pinned is None:
        return
    c.typed(pinned, ("split_file",), (dict,), "an object")
    for key in ("name", "split_version"):
        c.typed(pinned.get(key), ("split_file", key), (str,), "a string")
    c.digest(pinned.get("hash"), ("split_file", "hash"))


def _check_summary(c: _Checker, summary: Any) -> None:
    c.typed(summary, ("summary",), (dict,), "an object")
    if not any(s in summary for s in STATISTICS):
        c.fail(("summary",), "holds none of the statistics " + ", ".join(STATISTICS))
    for stat, metrics in summary.items():
        c.typed(metrics, ("summary", stat), (dict,), "an object")
        for metric, groups in metrics.items():
            c.typed(groups, ("summary", stat, metric), (dict,), "an object")
            for group, value in groups.items():
                c.number(value, ("summary", stat, metric, group), metric)


def _check_scene(c: _Checker, scene: Any, path: tuple[str | int, ...]) -> None:
    c.typed(scene, path, (dict,), "an object")
    for key in ("episode_id", "category", "subtype"):
        if scene.get(key) is not None:
            c.typed(scene[key], (*path, key), (str,), "a string")
    errors = scene.get("errors")
    if errors is not None:
        c.typed(errors, (*path, "errors"), (dict,), "an object")
        for metric, values in errors.items():
            c.typed(values, (*path, "errors", metric), (list,), "a list")
            if not values:
                c.fail((*path, "errors", metric), "is an empty list (no sample's error)")
            for k, v in enumerate(values):
                c.number(v, (*path, "errors", metric, k), metric)
    medoid = scene.get("medoid")
    if medoid is not None:
        c.typed(medoid, (*path, "medoid"), (dict,), "an object")
        for metric, v in medoid.items():
            c.number(v, (*path, "medoid", metric), metric)


def _check_intervals(c: _Checker, intervals: Any) -> None:
    if intervals is None:
        return
    path: tuple[str | int, ...] = ("intervals",)
    c.typed(intervals, path, (dict,), "an object")
    c.count(intervals.get("resamples"), (*path, "resamples"), 1)
    c.count(intervals.get("seed"), (*path, "seed"), -(1 << 63))
    level = intervals.get("level")
    c.number(level, (*path, "level"), "")
    if not 0 < level < 1:
        c.fail((*path, "level"), f"is {level!r}, not a coverage in (0, 1)")
    if intervals.get("method") is not None:
        c.typed(intervals["method"], (*path, "method"), (str,), "a string")
    ci = intervals.get("ci95")
    c.typed(ci, (*path, "ci95"), (dict,), "an object")
    for stat, metrics in ci.items():
        if stat not in INTERVAL_STATISTICS:
            c.fail((*path, "ci95", stat), "is not a statistic with intervals ("
                   f"{', '.join(INTERVAL_STATISTICS)})")
        c.typed(metrics, (*path, "ci95", stat), (dict,), "an object")
        for metric, groups in metrics.items():
            c.typed(groups, (*path, "ci95", stat, metric), (dict,), "an object")
            for group, pair in groups.items():
                where = (*path, "ci95", stat, metric, group)
                c.typed(pair, where, (list,), "a list [lo, hi]")
                if len(pair) != 2:
                    c.fail(where, f"holds {len(pair)} values, not 2 ([lo, hi])")
                for k, v in enumerate(pair):
                    c.number(v, (*where, k), metric)
                if pair[0] > pair[1]:
                    c.fail(where, f"is [{pair[0]!r}, {pair[1]!r}]: lo above hi")
