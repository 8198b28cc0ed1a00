"""Result tables in the paper's layout: per category and overall, paper units.

MDE, CD and EMD in cm and MSE in 1e-2 m^2 (synthetic data) or, on request, in
cm^2 (the paper's real-world tables), best value of a column in bold and the
second underlined. Labels, units, display scales and whether lower or higher is
better are the metric registry's (:data:`benchmarks.metrics.METRICS`, and
:data:`benchmarks.metrics.DISPLAY_UNITS` for the other units); which unit a table
shows is :func:`table_units`' choice: the one asked for, else the one the results
files record (``display_units``), which must then agree. Only rows of one statistic kind are
ranked together (``benchmarks.stats.KIND``); every table holds one statistic.
Entries are ranked by :data:`RANK_COLUMN` (overall MDE): equal values as printed
share a rank, entries without the value get none and come last.

When every results file holds its per-scene values (``scenes``) and the statistic
is a mean over scenes (:data:`benchmarks.intervals.INTERVAL_STATISTICS`), every
value gets its 95 % interval from a paired bootstrap over the scenes, across the
files given (:mod:`benchmarks.intervals`: 10,000 resamples, seed 0), printed as
``mean [lo, hi]``; the ranks are then shared ranks
(:func:`benchmarks.intervals.shared_ranks`: an entry takes the position of the
best-placed entry whose difference interval with it holds 0), and the Markdown
table is followed by the difference interval of every pair of entries in the
ranking column. Files scored on different scenes are refused
(:class:`benchmarks.intervals.SceneMismatchError`, naming the missing episode ids).
Files without scenes are tabled as before: no intervals, ranks by value.

:func:`table_data` computes the values and marks once; :func:`markdown_table`,
:func:`latex_table` and the HTML leaderboard (``benchmarks.leaderboard``) only
format them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from benchmarks.intervals import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    INTERVAL_STATISTICS,
    PairedBootstrap,
    group_bootstrap,
    scene_table,
    shared_ranks,
)
from benchmarks.metrics import (
    DISPLAY_UNITS,
    METRICS,
    PAPER_METRICS,
    RANK_METRIC,
    Metric,
    display_units,
    shown_in,
)
from benchmarks.names import check_entry_name
from benchmarks.stats import KIND, LABELS
from pz_dataset.markdown import escape_markdown

__all__ = ["GROUPS", "RANK_COLUMN", "TableData", "better_sentence", "column_bootstrap", "entry_key",
           "interval_sentence", "latex_escape", "latex_table", "markdown_table",
           "pairwise_markdown", "rank_marks", "rank_order", "rank_positions", "rank_sentence",
           "table_columns", "table_data", "table_units", "units_sentence"]

GROUPS = ("deformable", "articulated", "rigid", "overall")
#: the (group, metric) column that ranks the entries by default
RANK_COLUMN = ("overall", RANK_METRIC)

_LATEX_SPECIAL = str.maketrans({
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}", "\n": " ", "\r": " ",
})


@dataclass(frozen=True)
class TableData:
    """The numbers of one table, before formatting.

    Attributes:
        statistic: the statistic every row shows (``benchmarks.stats.STATISTICS``).
        columns: (group, metric) per column, groups in :data:`GROUPS` order.
        values: per row (results file) and column, the value in paper units rounded
            to two decimals as printed, or None where the results lack it.
        marks: per row and column, "best", "second" or "".
        rank_by: the (group, metric) column the rows are ranked by, or None when
            the table has no such column (then every rank is None).
        ranks: per row, its rank by ``rank_by`` (1 = best; equal values share a
            rank, the next rank skips: 1, 2, 2, 4), None where the value is missing;
            with intervals, shared ranks (see the module's docstring).
        intervals: per row and column, the (lo, hi) 95 % interval in paper units
            rounded as printed, or None (no per-scene values); empty lists
            when the table has no intervals.
        bootstrap: per column with intervals, the paired bootstrap of the rows
            (entries named by :func:`entry_key`, values in SI units).
        metrics: per metric with a choice of display unit (:func:`table_units`), the
            metric as shown (:func:`benchmarks.metrics.shown_in`); see :meth:`metric`.
    """

    statistic: str
    columns: list[tuple[str, str]]
    values: list[list[float | None]]
    marks: list[list[str]]
    rank_by: tuple[str, str] | None = None
    ranks: list[int | None] = dataclasses.field(default_factory=list)
    intervals: list[list[tuple[float, float] | None]] = dataclasses.field(default_factory=list)
    bootstrap: dict[tuple[str, str], PairedBootstrap] = dataclasses.field(default_factory=dict)
    metrics: dict[str, Metric] = dataclasses.field(default_factory=dict)

    def metric(self, name: str) -> Metric:
        """The metric ``name`` as this table shows it (its scale and units)."""
        return self.metrics.get(name, METRICS[name])

    @property
    def shared(self) -> bool:
        """Whether the ranks are shared ranks from the rank column's intervals."""
        return self.rank_by is not None and self.rank_by in self.bootstrap

    @property
    def order(self) -> list[int]:
        """Row indices best first (see :func:`rank_order`); rows sharing a rank
        from intervals come by their value in the ranking column, best first."""
        if not self.shared or self.rank_by is None:
            return rank_order(self.ranks)
        c = self.columns.index(self.rank_by)
        sign = -1.0 if METRICS[self.rank_by[1]].higher_is_better else 1.0
        return sorted(range(len(self.ranks)), key=lambda i: (
            self.ranks[i] is None, self.ranks[i] or 0,
            0.0 if self.values[i][c] is None else sign * self.values[i][c], i))


def units_sentence(unit: str = "display_unit", metrics: list[str] | None = None,
                   units: Mapping[str, str] | None = None) -> str:
    """The metrics' display units as a phrase, metrics of one unit together:
    ``"MSE in 1e-2 m^2, MDE, CD and EMD in cm"``.

    Args:
        unit: which unit of :class:`benchmarks.metrics.Metric` to name:
            ``"display_unit"``, ``"html_unit"`` or ``"latex_unit"``.
        metrics: the metrics to name; default: the paper's (``PAPER_METRICS``).
        units: metric -> display unit, for metrics not shown in their default
            (:func:`benchmarks.metrics.shown_in`).
    """
    by_unit: dict[str, list[str]] = {}
    units = units or {}
    for metric in (shown_in(m, units.get(m))
                   for m in (PAPER_METRICS if metrics is None else metrics)):
        by_unit.setdefault(getattr(metric, unit), []).append(metric.label)
    parts = []
    for text, labels in by_unit.items():
        names = labels[0] if len(labels) == 1 else f"{', '.join(labels[:-1])} and {labels[-1]}"
        parts.append(f"{names} in {text}")
    return ", ".join(parts)


def table_units(results: list[dict[str, Any]], units: Mapping[str, str] | None = None, *,
                strict: bool = True) -> dict[str, str]:
    """Metric -> the display unit a table of ``results`` shows it in, for every metric
    with a choice (:data:`benchmarks.metrics.DISPLAY_UNITS`): ``units[metric]`` where
    given (``pz bench table --mse-unit``), else the unit every results file records
    (its ``display_units``; a file without one: the metric's default).

    Args:
        strict: when the files record different units for a metric not in ``units``,
            raise (True) or show the default (False: the leaderboard).
    Raises:
        ValueError: a unit or metric unknown in ``units``; with ``strict``, files
            that disagree (naming each file's unit).
    """
    units = dict(units or {})
    for m, u in units.items():
        if m not in DISPLAY_UNITS:
            raise ValueError(f"{m!r} has no choice of display unit (those that do: "
                             f"{', '.join(DISPLAY_UNITS)})")
        shown_in(m, u)
    out = {}
    for m in DISPLAY_UNITS:
        if m in units:
            out[m] = units[m]
            continue
        default = METRICS[m].display_unit
        said: dict[str, list[str]] = {}
        for i, r in enumerate(results):
            u = (r.get("display_units") or {}).get(m, default)
            said.setdefault(u, []).append(entry_key(results, i))
        if len(said) > 1 and strict:
            raise ValueError(f"the results files show {METRICS[m].label} in different units ("
                             + "; ".join(f"{u}: {', '.join(e)}" for u, e in said.items())
                             + f"); choose one of {' or '.join(display_units(m))} "
                             "(pz bench table --mse-unit)")
        out[m] = next(iter(said)) if len(said) == 1 else default
    return out


def _summary(result: dict[str, Any], statistic: str) -> dict[str, dict[str, float]]:
    return result.get("summary", {}).get(statistic) or {}


def table_columns(results: list[dict[str, Any]], statistics: list[str]) -> list[tuple[str, str]]:
    """(group, metric) columns: the groups that any result has at any of ``statistics``,
    with the paper's metrics and the other metrics (TAPVid-3D's) any result has."""
    present = {g for r in results for s in statistics for m in METRICS
               for g in _summary(r, s).get(m, {})}
    metrics = [m for m in METRICS if not METRICS[m].needs_camera or any(
        m in _summary(r, s) for r in results for s in statistics)]
    return [(g, m) for g in GROUPS if g in present for m in metrics]


def rank_marks(values: list[list[float | None]],
               higher_is_better: list[bool] | None = None) -> list[list[str]]:
    """Per column, "best" for the best value and "second" for the next one.

    Args:
        values: per row and column, a value or None.
        higher_is_better: per column, whether the largest value is the best
            (default: the lowest is, in every column).

    Equal values share their mark (values are compared as given, so round them as
    printed first); None is never marked.
    """
    marks = [[""] * len(row) for row in values]
    for c in range(len(values[0]) if values else 0):
        high = bool(higher_is_better[c]) if higher_is_better else False
        ranked = sorted({row[c] for row in values if row[c] is not None}, reverse=high)
        for r, row in enumerate(values):
            if row[c] is None:
                continue
            if row[c] == ranked[0]:
                marks[r][c] = "best"
            elif len(ranked) > 1 and row[c] == ranked[1]:
                marks[r][c] = "second"
    return marks


def rank_positions(values: list[float | None], higher_is_better: bool = False
                   ) -> list[int | None]:
    """Competition ranks of values (1 = best): equal values share a rank and the
    next rank skips (1, 2, 2, 4); None stays unranked.

    Args:
        values: one value per row, or None where the row lacks it.
        higher_is_better: whether the largest value ranks first.
    """
    present = [v for v in values if v is not None]
    ranks: list[int | None] = []
    for v in values:
        if v is None:
            ranks.append(None)
        else:
            ranks.append(1 + sum((w > v) if higher_is_better else (w < v) for w in present))
    return ranks


def rank_order(ranks: list[int | None]) -> list[int]:
    """Row indices by rank, best first; rows of equal rank keep their order and
    unranked rows (None) come last, in their order."""
    return sorted(range(len(ranks)),
                  key=lambda i: (ranks[i] is None, ranks[i] or 0, i))


def entry_key(results: list[dict[str, Any]], i: int) -> str:
    """The name of row ``i`` in a table's paired bootstraps (and in their errors):
    ``"results 2 (static)"``."""
    return f"results {i + 1} ({results[i]['model']})"


def column_bootstrap(results: list[dict[str, Any]], statistic: str,
                     columns: list[tuple[str, str]]) -> dict[tuple[str, str], PairedBootstrap]:
    """Per (group, metric) column, the paired bootstrap of the results' per-scene
    values; empty unless the statistic is a mean over scenes and every result holds
    scenes. A column whose metric some result's summary lacks gets none. Entries are
    named by :func:`entry_key`.

    Raises:
        benchmarks.intervals.SceneMismatchError: results on different scenes.
        ValueError: a result's scene without a value of a summarized metric, or a
            summary value that is not the mean of the file's scenes (an edited file).
    """
    if statistic not in INTERVAL_STATISTICS or not results \
            or any(not r.get("scenes") for r in results):
        return {}
    out: dict[tuple[str, str], PairedBootstrap] = {}
    for metric in dict.fromkeys(m for _, m in columns):
        if any(metric not in _summary(r, statistic) for r in results):
            continue
        per_entry = {entry_key(results, i): scene_table(r["scenes"], statistic, metric,
                                                        where=entry_key(results, i))
                     for i, r in enumerate(results)}
        groups = group_bootstrap(per_entry, where=f"{statistic} {metric}")
        for g, pb in groups.items():
            for i, r in enumerate(results):
                said = _summary(r, statistic)[metric].get(g)
                mean = pb.mean[entry_key(results, i)]
                if said is not None and not math.isclose(said, mean, rel_tol=1e-9,
                                                         abs_tol=1e-12):
                    raise ValueError(
                        f"{entry_key(results, i)}: summary[{statistic!r}][{metric!r}][{g!r}] "
                        f"is {said!r}, but its scenes average {mean!r}: the file's summary "
                        "and scenes disagree")
        out.update({(g, m): groups[g] for g, m in columns if m == metric and g in groups})
    return out


def table_data(results: list[dict[str, Any]], statistic: str = "mean",
               columns: list[tuple[str, str]] | None = None, *,
               rank_by: tuple[str, str] | None = RANK_COLUMN,
               intervals: bool = True, units: Mapping[str, str] | None = None) -> TableData:
    """Values in paper units, their marks and the rows' ranks, one row per results dict.

    Args:
        results: results dicts as ``benchmarks.harness.run_model`` returns them.
        statistic: one of ``benchmarks.stats.KIND``; all rows show it, so only
            values of one statistic kind are ranked together.
        columns: (group, metric) columns; default: the groups present at ``statistic``.
        rank_by: the (group, metric) column that ranks the rows (default: overall
            MDE, :data:`RANK_COLUMN`); None, or a column the table does not have,
            leaves the rows unranked.
        intervals: compute intervals and shared ranks where the results allow
            (:func:`column_bootstrap`); False: values and ranks by value only.
        units: metric -> display unit (:func:`table_units`; default: the files').
    Raises:
        ValueError: on an unknown statistic, display units as :func:`table_units`
            raises them, a ``rank_by`` naming an unknown group
            or metric, or a results dict whose ``model`` is not an acceptable entry
            name (:mod:`benchmarks.names`).
    """
    if statistic not in KIND:
        raise ValueError(f"unknown statistic {statistic!r}; known: {', '.join(KIND)}")
    if rank_by is not None and (rank_by[0] not in GROUPS or rank_by[1] not in METRICS):
        raise ValueError(f"rank_by {rank_by!r}: the group must be one of {', '.join(GROUPS)} "
                         f"and the metric one of {', '.join(METRICS)}")
    for i, r in enumerate(results):
        check_entry_name(r.get("model"), f"results {i + 1} of {len(results)} ('model')")
    cols = table_columns(results, [statistic]) if columns is None else list(columns)
    shown = {m: shown_in(m, u) for m, u in table_units(results, units).items()}
    values = []
    for r in results:
        summary = _summary(r, statistic)
        row = []
        for g, m in cols:
            v = summary.get(m, {}).get(g)
            # ranked as printed (two decimals), so that equal printed values tie
            row.append(None if v is None else round(float(v) * shown.get(m, METRICS[m]).scale,
                                                    2))
        values.append(row)
    high = [METRICS[m].higher_is_better for _, m in cols]
    boot = column_bootstrap(results, statistic, cols) if intervals else {}
    ci: list[list[tuple[float, float] | None]] = []
    if boot:
        for i, row in enumerate(values):
            ci.append([None if v is None or col not in boot else tuple(
                round(x * shown.get(col[1], METRICS[col[1]]).scale, 2)
                for x in boot[col].ci95[entry_key(results, i)])
                for v, col in zip(row, cols, strict=True)])
    if rank_by is not None and tuple(rank_by) in cols:
        c = cols.index(tuple(rank_by))
        rank_col: tuple[str, str] | None = (rank_by[0], rank_by[1])
        column = [row[c] for row in values]
        if rank_col in boot:
            pb = boot[rank_col]
            ranks = shared_ranks(column, lambda a, b: pb.indistinct(
                entry_key(results, a), entry_key(results, b)), high[c])
        else:
            ranks = rank_positions(column, high[c])
    else:
        ranks, rank_col = [None] * len(values), None
    return TableData(statistic, cols, values, rank_marks(values, high), rank_col, ranks,
                     ci, boot, shown)


def rank_sentence(rank_by: tuple[str, str] | None) -> str:
    """How rows are ranked, for a table's footer: ``"ranked by overall MDE (lower is
    better)"``; empty when unranked."""
    if rank_by is None:
        return ""
    metric = METRICS[rank_by[1]]
    return (f"ranked by {rank_by[0]} {metric.label} "
            f"({'higher' if metric.higher_is_better else 'lower'} is better)")


def better_sentence(metrics: list[str] | None = None) -> str:
    """Which way is better, for the metrics shown: ``"lower is better"``, or with
    scores among them ``"lower is better, except APD, OA and 3D-AJ: higher"``."""
    metrics = list(PAPER_METRICS) if metrics is None else metrics
    high = list(dict.fromkeys(METRICS[m].label for m in metrics if METRICS[m].higher_is_better))
    if not high:
        return "lower is better"
    names = high[0] if len(high) == 1 else f"{', '.join(high[:-1])} and {high[-1]}"
    return f"lower is better, except {names}: higher"


def _what(statistic: str) -> str:
    """What a statistic that is not a plain scene mean is, for a footer: empty for
    the scene-mean kind, else ``" oracle_mde: best-of-S by MDE: ..."``."""
    if KIND[statistic] == "scene-mean":
        return ""
    return f" {statistic}: {LABELS[statistic]}."


def _footer(results: list[dict[str, Any]], statistic: str,
            metrics: list[str] | None = None, units: Mapping[str, str] | None = None) -> str:
    n = ", ".join(str(k) for k in sorted({res["num_scenes"] for res in results}))
    extra = ""
    if metrics and (any(METRICS[m].higher_is_better for m in metrics) or any(
            shown_in(m, (units or {}).get(m)) is not METRICS[m] for m in metrics)):
        extra = f" {units_sentence(metrics=metrics, units=units)}; {better_sentence(metrics)}."
    return f"{statistic} ({KIND[statistic]}) over {n} scenes.{_what(statistic)}{extra}"


def _cells(values: list[float | None], marks: list[str], missing: str,
           styles: dict[str, str], intervals: list[tuple[float, float] | None] | None = None,
           interval_style: str = "{}") -> list[str]:
    """A row's values as printed (two decimals, ``missing`` for None), each wrapped
    in its mark's format string (``styles["best"]``, ``styles["second"]``), then its
    interval ``[lo, hi]`` (in ``interval_style``) where ``intervals`` has one."""
    out = []
    for k, (v, mark) in enumerate(zip(values, marks, strict=True)):
        text = missing if v is None else f"{v:.2f}"
        text = styles[mark].format(text) if mark in styles else text
        if intervals and intervals[k] is not None:
            lo, hi = intervals[k]
            text += " " + interval_style.format(f"[{lo:.2f}, {hi:.2f}]")
        out.append(text)
    return out


def interval_sentence(data: TableData) -> str:
    """How the table's intervals and ranks were made, for its footer; empty without
    intervals."""
    if not data.bootstrap:
        return ""
    text = (f"[lo, hi]: 95 % interval of the mean, paired bootstrap over scenes "
            f"({BOOTSTRAP_RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED})")
    if data.shared:
        text += ("; an entry shares the rank of the best-placed entry whose difference "
                 "interval with it holds 0")
    return text


def pairwise_markdown(results: list[dict[str, Any]], data: TableData) -> str:
    """The difference of every pair of entries in the ranking column, row minus
    column, with its 95 % paired bootstrap interval, as a Markdown table (rows and
    columns best first); empty when the ranking column has no intervals."""
    if not data.shared or data.rank_by is None:
        return ""
    pb, metric = data.bootstrap[data.rank_by], data.metric(data.rank_by[1])
    order = data.order
    names = [escape_markdown(f"{results[i]['model']}-{data.statistic}") for i in order]
    lines = [f"Differences in {data.rank_by[0]} {metric.label} [{metric.display_unit}], "
             "row minus column, with 95 % paired bootstrap intervals:", "",
             "| entry | " + " | ".join(names) + " |",
             "|" + "|".join(" --- " for _ in range(len(names) + 1)) + "|"]
    for a, name in zip(order, names, strict=True):
        cells = []
        for b in order:
            if a == b:
                cells.append("-")
                continue
            pair = (entry_key(results, a), entry_key(results, b))
            d = pb.diff[pair] * metric.scale
            lo, hi = (x * metric.scale for x in pb.diff_ci95[pair])
            cells.append(f"{d:.2f} [{lo:.2f}, {hi:.2f}]")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_table(results: list[dict[str, Any]], statistic: str = "mean", *,
                   rank_by: tuple[str, str] | None = RANK_COLUMN,
                   units: Mapping[str, str] | None = None) -> str:
    """One row per results file: its rank, then each group's four metrics at
    ``statistic``; rows best first by ``rank_by`` (see :func:`table_data`; None
    keeps the order of ``results`` and prints no rank column), in the display
    ``units`` of :func:`table_units`. Entry names are Markdown-escaped
    (:func:`pz_dataset.markdown.escape_markdown`)."""
    data = table_data(results, statistic, rank_by=rank_by, units=units)
    ranked = data.rank_by is not None
    head = (["rank"] if ranked else []) + ["entry"] + [
        f"{g} {data.metric(m).column}" for g, m in data.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
    for i in data.order if ranked else range(len(results)):
        rank = data.ranks[i]
        cells = ([("-" if rank is None else str(rank))] if ranked else []) + [
            escape_markdown(f"{results[i]['model']}-{statistic}"),
            *_cells(data.values[i], data.marks[i], "-",
                    {"best": "**{}**", "second": "<u>{}</u>"},
                    data.intervals[i] if data.intervals else None)]
        lines.append("| " + " | ".join(cells) + " |")
    shown = list(dict.fromkeys(m for _, m in data.columns))
    footer = _footer(results, statistic, shown,
                     {m: d.display_unit for m, d in data.metrics.items()})
    if ranked:
        footer = footer[:-1] + f", {rank_sentence(data.rank_by)}."
    if data.bootstrap:
        footer += f" {interval_sentence(data)}."
    pairs = pairwise_markdown(results, data)
    return "\n".join(lines) + "\n\n" + footer + (f"\n\n{pairs}" if pairs else "")


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped, for text mode."""
    return str(text).translate(_LATEX_SPECIAL)


def latex_table(results: list[dict[str, Any]], statistic: str = "mean", *,
                caption: str | None = None, label: str | None = None,
                units: Mapping[str, str] | None = None) -> str:
    """The table of :func:`markdown_table` as a booktabs ``table`` float.

    One column group per category (and overall) under a ``\\multicolumn`` header,
    the best value of a column in ``\\textbf``, the second in ``\\underline``.
    Needs ``\\usepackage{booktabs}`` in the preamble. With intervals (see the
    module's docstring) every value is followed by its ``[lo, hi]`` in
    ``\\scriptsize``, and a first column holds the shared rank, rows best first;
    without, the rows keep the order of ``results`` and have no rank.

    Args:
        results: results dicts as ``benchmarks.harness.run_model`` returns them.
        statistic: one of ``benchmarks.stats.KIND``.
        caption: the caption (LaTeX source, not escaped); default: the statistic,
            its kind, the units and the numbers of scenes.
        label: a ``\\label`` for the table, if given.
        units: metric -> display unit (:func:`table_units`; default: the files').
    """
    data = table_data(results, statistic, units=units)
    if not data.shared:  # no intervals: unranked, in the order given
        data = dataclasses.replace(data, rank_by=None, ranks=[None] * len(results))
    lead = 2 if data.shared else 1  # label columns before the values
    groups = list(dict.fromkeys(g for g, _ in data.columns))
    shown = list(dict.fromkeys(m for _, m in data.columns))
    shown_units = {m: d.display_unit for m, d in data.metrics.items()}
    per_group = max(1, len(shown))
    spec = "l" * lead + "c" * len(data.columns)
    if caption is None:
        scenes = ", ".join(str(n) for n in sorted({res["num_scenes"] for res in results}))
        caption = latex_escape(f"{statistic} ({KIND[statistic]}) over {scenes} scenes."
                               f"{_what(statistic)}") + (
            f" {units_sentence('latex_unit', shown or None, shown_units)}; "
            f"{better_sentence(shown)}; "
            r"best in \textbf{bold}, second \underline{underlined}.")
        if data.bootstrap:
            caption += " " + latex_escape(interval_sentence(data)) + (
                f"; {latex_escape(rank_sentence(data.rank_by))}." if data.shared else ".")
    lines = [r"% requires \usepackage{booktabs}", r"\begin{table}[t]", r"\centering",
             rf"\caption{{{caption}}}"]
    if label:
        lines.append(rf"\label{{{label}}}")
    lines += [rf"\begin{{tabular}}{{{spec}}}", r"\toprule"]
    blank = [""] * lead
    head = blank + [rf"\multicolumn{{{per_group}}}{{c}}{{{latex_escape(g.capitalize())}}}"
                    for g in groups]
    lines.append(" & ".join(head) + r" \\")
    lines.append(" ".join(rf"\cmidrule(lr){{{lead + 1 + i * per_group}-"
                          rf"{lead + (i + 1) * per_group}}}" for i in range(len(groups))))
    lines.append(" & ".join([*(["Rank"] if data.shared else []), "Entry",
                             *(METRICS[m].label for _, m in data.columns)]) + r" \\")
    lines.append(" & ".join([*blank, *(rf"{{\scriptsize ({data.metric(m).latex_unit})}}"
                                       for _, m in data.columns)]) + r" \\")
    lines.append(r"\midrule")
    for i in data.order if data.shared else range(len(results)):
        rank = data.ranks[i]
        cells = [*([("--" if rank is None else str(rank))] if data.shared else []),
                 latex_escape(f"{results[i]['model']}-{statistic}"),
                 *_cells(data.values[i], data.marks[i], "--",
                         {"best": r"\textbf{{{}}}", "second": r"\underline{{{}}}"},
                         data.intervals[i] if data.intervals else None,
                         r"{{\scriptsize {}}}")]
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"
