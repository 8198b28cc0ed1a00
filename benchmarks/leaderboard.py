"""A static HTML leaderboard of results files: ``pz bench leaderboard``.

:func:`build_leaderboard` reads every results JSON of a folder (as
``benchmarks.harness.run_model`` writes them; each checked by
:func:`benchmarks.results.load_results`, a bad one skipped with a warning) and
writes, both or neither (see :func:`build_leaderboard`)::

    out_dir/
        index.html    # one self-contained page: inline CSS and JS, the data inline
        results.json  # the merged table data that the page shows

The page has one row per results file: its rank, the model name, the four
metrics overall and then per category in paper units (the metric registry,
``benchmarks.metrics.METRICS``), then the code link, parameters and training data
from the model card, the statistic shown, the number of scenes, the split hash
and the predictions hash (``predictions_sha256``, where the results have one).
Rows are ranked by overall MDE (``benchmarks.tables.RANK_COLUMN``) and shown best
first; the rank, entry and overall columns are pinned (CSS ``position: sticky``
at fixed widths) while the others scroll sideways, so that a 1,280 px window
always shows them. A selector switches the statistic; only one statistic is shown
and ranked at a time, so statistics of different kinds (``benchmarks.stats.KIND``)
are never ranked together. Clicking a column header sorts by it, best first
(ascending for lower-is-better metrics and text, descending for higher-is-better
ones), reversed on the next click; missing values stay last. The best value of a
column is bold and the second underlined, ranked as printed (two decimals) by
``benchmarks.tables.table_data``, the same code as the Markdown and LaTeX tables.

When every results file holds its per-scene values, each value is shown with its
95 % interval ``[lo, hi]`` from a paired bootstrap over the scenes
(:mod:`benchmarks.intervals`: 10,000 resamples, seed 0), the ranks are shared
ranks (an entry takes the position of the best-placed entry whose difference
interval with it holds 0), and below the table every pair of entries' difference
in the ranking column is shown with its interval. Entries scored on different
scenes cannot be paired: the board is then built without intervals, with a
warning naming the missing episode ids.

The page fetches nothing: the data sits in a ``<script type="application/json">``
tag with ``<``, ``>`` and ``&`` written as JSON escapes, and every text from a
results file reaches the HTML escaped (Python) or through ``textContent`` (JS).
"""

from __future__ import annotations

import html
import json
import logging
import os
import secrets
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from benchmarks.intervals import interval_header
from benchmarks.metrics import METRICS, shown_in
from benchmarks.results import ResultsFileError, load_results
from benchmarks.stats import KIND, STATISTICS
from benchmarks.tables import (
    RANK_COLUMN,
    TableData,
    better_sentence,
    entry_key,
    rank_sentence,
    table_columns,
    table_data,
    table_units,
    units_sentence,
)
from pz_dataset.files import TMP_PREFIX, atomic_path

log = logging.getLogger(__name__)

__all__ = ["LEADERBOARD_VERSION", "build_leaderboard", "leaderboard_data", "load_results_dir",
           "render_page"]

LEADERBOARD_VERSION = "1"
DEFAULT_STATISTIC = "mean"
#: hex digits of a hash shown in the table (the full hash is in the cell's title)
HASH_CHARS = 12

#: the entry columns after the metrics: (key, header, sortable)
_META = (("code", "Code", False), ("parameters", "Parameters", True),
         ("training_data", "Training data", True), ("statistic", "Statistic", False),
         ("num_scenes", "Scenes", True), ("split_hash", "Split", True),
         ("predictions_sha256", "Predictions", True))
#: widths [em] of the pinned columns: rank, entry, and each overall metric
RANK_EM, ENTRY_EM, METRIC_EM = 3.5, 13.0, 7.0


def load_results_dir(results_dir: str | os.PathLike[str]) -> list[tuple[str, dict[str, Any]]]:
    """(file name, results dict) of every results JSON in a folder, by file name.

    Each ``*.json`` is read by :func:`benchmarks.results.load_results`: a file that
    is not JSON, not a results file, or holds a field of the wrong type or range
    (a list where a number belongs, ``NaN``, nesting too deep, an integer beyond
    64 bits), a link or a special file is skipped with a logged warning that names
    it and the key. Temporary files of a writer (``.tmp-*``) are not read.

    Raises:
        FileNotFoundError: if ``results_dir`` is not a folder.
        ValueError: if it holds no results JSON.
    """
    folder = Path(results_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    found = []
    for path in sorted(folder.glob("*.json")):
        if path.name.startswith(TMP_PREFIX):  # a results file being written
            continue
        try:
            found.append((path.name, load_results(path)))
        except ResultsFileError as exc:
            log.warning("skipping %s", exc)
    if not found:
        raise ValueError(f"{folder}: no results JSON files (*.json with 'model', 'summary' and "
                         "'num_scenes', as pz bench run writes them)")
    return found


def leaderboard_data(named: list[tuple[str, dict[str, Any]]], *,
                     built: datetime | None = None) -> dict[str, Any]:
    """The merged table data of results dicts: what the page shows, JSON-ready.

    Keys: ``leaderboard_version``; ``built`` (ISO 8601, UTC); ``statistics``
    (statistic -> kind, those any entry has); ``default_statistic``;
    ``display_units`` (metric -> the unit shown, for the metrics with a choice:
    :func:`benchmarks.tables.table_units`, the defaults when the files disagree); ``rank_by``
    ([group, metric] of the ranking column, or None); ``columns`` (group, metric,
    label, unit, higher_is_better per metric column; the overall group first);
    ``split_hashes`` (the distinct ones); ``entries`` (per results file: file,
    model, code, parameters,
    training_data, num_scenes, samples, split, split_hash, predictions_sha256,
    split_file (the pinned split's name, version and hash, where scored on one)
    and ``summary``, the results' statistics in meters and m^2); ``tables``
    (statistic -> ``kind``, ``values`` per entry and column in paper units as
    printed, ``marks`` per entry and column: "best", "second" or "", ``ranks`` per
    entry: 1 = best by ``rank_by``, equal printed values share a rank, None where
    the entry has no value there; ``intervals`` per entry and column [lo, hi] in
    paper units as printed or None, empty without intervals; ``shared``, whether the
    ranks are shared ranks from intervals; ``order``, the rows best first;
    ``differences`` per entry pair [i][j] the difference i - j in the ranking column
    and its interval, [d, lo, hi] in paper units, None on the diagonal, empty without
    intervals); ``intervals`` (:func:`benchmarks.intervals.interval_header`, or None
    when no table has intervals).
    """
    built = built or datetime.now(UTC)
    results = [r for _, r in named]
    stats = [s for s in STATISTICS if any(s in r["summary"] for r in results)]
    # the overall group first, so that it sits next to the entry names
    columns = sorted(table_columns(results, stats), key=lambda c: c[0] != "overall")
    entries = []
    for name, r in named:
        card = r.get("card") if isinstance(r.get("card"), dict) else {}
        entries.append({
            "file": name, "model": r["model"], "code": card.get("code"),
            "parameters": card.get("parameters"), "training_data": card.get("training_data"),
            "num_scenes": r["num_scenes"], "samples": r.get("samples"), "split": r.get("split"),
            "split_hash": r.get("split_hash"), "predictions_sha256": r.get("predictions_sha256"),
            "split_file": r.get("split_file"),
            "summary": {s: r["summary"][s] for s in stats if s in r["summary"]},
        })
    tables = {}
    paired = True
    try:  # the unit the files record; files that disagree: the defaults, with a warning
        units = table_units(results)
    except ValueError as exc:
        log.warning("%s; the board shows the defaults", exc)
        units = table_units(results, strict=False)
    for s in stats:
        try:
            t = table_data(results, s, columns, rank_by=RANK_COLUMN, intervals=paired,
                           units=units)
        except ValueError as exc:  # scenes that cannot be paired (SceneMismatchError) or
            # lack a value: the board is still built, without intervals
            if not paired:
                raise
            log.warning("%s; the board is built without intervals", exc)
            paired = False
            t = table_data(results, s, columns, rank_by=RANK_COLUMN, intervals=False,
                           units=units)
        tables[s] = {"kind": KIND[s], "values": t.values, "marks": t.marks, "ranks": t.ranks,
                     "intervals": [[None if c is None else list(c) for c in row]
                                   for row in t.intervals],
                     "shared": t.shared, "order": t.order,
                     "differences": _differences(results, t)}
    if not paired:  # found at a later statistic: no statistic keeps intervals
        for s in stats:
            tables[s].update(intervals=[], shared=False, differences=[],
                             order=sorted(range(len(results)), key=lambda i, r=tables[s][
                                 "ranks"]: (r[i] is None, r[i] or 0, i)))
    any_ci = any(t["intervals"] for t in tables.values())
    rank_by = list(RANK_COLUMN) if tuple(RANK_COLUMN) in columns else None
    return {
        "leaderboard_version": LEADERBOARD_VERSION,
        "built": built.astimezone(UTC).isoformat(timespec="seconds"),
        "statistics": {s: KIND[s] for s in stats},
        "default_statistic": DEFAULT_STATISTIC if DEFAULT_STATISTIC in stats else stats[0],
        "rank_by": rank_by,
        "display_units": units,
        "columns": [{"group": g, "metric": m, "label": METRICS[m].label,
                     "unit": shown_in(m, units.get(m)).html_unit,
                     "higher_is_better": METRICS[m].higher_is_better}
                    for g, m in columns],
        "split_hashes": sorted({str(e["split_hash"]) for e in entries if e["split_hash"]}),
        "entries": entries, "tables": tables,
        "intervals": interval_header() if any_ci else None,
    }


def _differences(results: list[dict[str, Any]], t: TableData) -> list[list[Any]]:
    """Per entry pair [i][j]: [d, lo, hi] of entry i minus entry j in the ranking
    column, paper units rounded as printed; None on the diagonal; [] without
    shared ranks."""
    if not t.shared or t.rank_by is None:
        return []
    pb, scale = t.bootstrap[t.rank_by], t.metric(t.rank_by[1]).scale
    keys = [entry_key(results, i) for i in range(len(results))]
    return [[None if a == b else [round(pb.diff[(a, b)] * scale, 2),
                                  *(round(x * scale, 2) for x in pb.diff_ci95[(a, b)])]
             for b in keys] for a in keys]


def build_leaderboard(results_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str], *,
                      built: datetime | None = None) -> Path:
    """Write ``out_dir/index.html`` and ``out_dir/results.json``; returns the page's path.

    Both files are rendered before either is written, so a build that fails
    (no results, a value JSON cannot hold) writes nothing and leaves an earlier
    site as it was. A new ``out_dir`` is written whole under a temporary name
    beside it and renamed into place, so it appears with both files or not at
    all; in an existing one each file goes to a temporary name and the two are
    renamed last, the page first, so a ``results.json`` never stands without the
    page of its build.

    Args:
        results_dir: a folder of results JSON files (``pz bench run --out``).
        out_dir: where to write the site (created if missing).
        built: the build time shown on the page (default: now).
    Raises:
        FileNotFoundError, ValueError: see :func:`load_results_dir`.
    """
    data = leaderboard_data(load_results_dir(results_dir), built=built)
    if len(data["split_hashes"]) > 1:
        log.warning("%s: entries were scored on %d different splits", results_dir,
                    len(data["split_hashes"]))
    out = Path(out_dir)
    files = {"index.html": render_page(data),
             "results.json": json.dumps(data, indent=1, allow_nan=False)}
    _write_site(out, files)
    log.info("leaderboard of %d entries written to %s", len(data["entries"]), out / "index.html")
    return out / "index.html"


def _write_site(out: Path, files: dict[str, str]) -> None:
    """Write ``files`` (name -> text) into ``out`` so that they appear together, from
    one build, or not at all; the last name is renamed into place last."""
    if not os.path.lexists(out):
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.parent / f"{TMP_PREFIX}{secrets.token_hex(4)}-{out.name}"
        tmp.mkdir()
        try:
            for name, text in files.items():
                (tmp / name).write_text(text, encoding="utf-8")
            os.rename(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return
    _replace_together(out, list(files.items()))


def _replace_together(out: Path, files: list[tuple[str, str]]) -> None:
    """Each file to a temporary name in ``out``, then every rename, in order (nested
    :func:`pz_dataset.files.atomic_path` blocks, the last file's outermost: a failure
    anywhere removes the temporary files not yet renamed)."""
    (name, text), rest = files[-1], files[:-1]
    with atomic_path(out / name, fsync=True) as tmp:
        tmp.write_text(text, encoding="utf-8")
        if rest:
            _replace_together(out, rest)


def _script_json(data: dict[str, Any]) -> str:
    """JSON that cannot end or confuse a <script> element (no <, > or & left)."""
    text = json.dumps(data, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _text(value: Any) -> str:
    return "–" if value is None or value == "" else html.escape(str(value))


def _meta_cell(key: str, entry: dict[str, Any], statistic: str) -> str:
    value = entry.get(key)
    if key == "statistic":
        return f'<td class="stat">{html.escape(statistic)}</td>'
    if key == "model":
        title = html.escape(f"{value} ({entry['file']})")
        return (f'<td class="model pin pin-1" title="{title}">'
                f'<span class="name">{_text(value)}</span></td>')
    if key == "code":
        if isinstance(value, str) and value.startswith(("https://", "http://")):
            return (f'<td><a href="{html.escape(value)}" rel="noopener noreferrer">'
                    "code</a></td>")
        return f"<td>{_text(value)}</td>"
    if key == "parameters":
        if isinstance(value, int) and not isinstance(value, bool):
            return f'<td class="num">{value:,}</td>'
        return f'<td class="num">{_text(value)}</td>'
    if key in ("split_hash", "predictions_sha256"):
        if not value:
            return "<td>–</td>"
        full = html.escape(str(value))
        pinned = entry.get("split_file")
        if key == "split_hash" and isinstance(pinned, dict) and pinned.get("name"):
            full += html.escape(f" (split file {pinned['name']} v{pinned.get('split_version')})")
        return f'<td><code title="{full}">{html.escape(str(value)[:HASH_CHARS])}</code></td>'
    cls = ' class="num"' if key == "num_scenes" else ""
    return f"<td{cls}>{_text(value)}</td>"


def _pins(cols: list[dict[str, Any]]) -> tuple[list[str], str]:
    """Per metric column its pin classes ("" for a scrolling one), and the CSS of the
    pinned columns: rank, entry and the overall group, each at a fixed width and
    offset so that ``position: sticky`` keeps them in place side by side."""
    classes, css = [], [f".pin-0 {{ left: 0; width: {RANK_EM}em; min-width: {RANK_EM}em; }}",
                        f".pin-1 {{ left: {RANK_EM}em; width: {ENTRY_EM}em; "
                        f"min-width: {ENTRY_EM}em; max-width: {ENTRY_EM}em; }}",
                        f"td.model .name {{ display: block; max-width: {ENTRY_EM - 1.2}em; "
                        "overflow: hidden; text-overflow: ellipsis; }"]
    left = RANK_EM + ENTRY_EM
    css.append(f"th.pin-g {{ left: {left}em; }}")
    n, last = 0, -1
    for i, c in enumerate(cols):
        if c["group"] != "overall":
            classes.append("")
            continue
        k = 2 + n
        classes.append(f"pin pin-{k}")
        last = i
        css.append(f".pin-{k} {{ left: {left + n * METRIC_EM}em; width: {METRIC_EM}em; "
                   f"min-width: {METRIC_EM}em; max-width: {METRIC_EM}em; }}")
        n += 1
    if last >= 0:
        classes[last] += " pin-last"
    return classes, "\n".join(css)


def render_page(data: dict[str, Any]) -> str:
    """The page for :func:`leaderboard_data`'s output, rows at the default statistic,
    best first."""
    stat = data["default_statistic"]
    table = data["tables"][stat]
    cols = data["columns"]
    pins, pin_css = _pins(cols)
    groups = list(dict.fromkeys(c["group"] for c in cols))
    shown = list(dict.fromkeys(c["metric"] for c in cols)) or None
    units = units_sentence("html_unit", shown, data.get("display_units"))
    head1 = ['<tr><th rowspan="2" scope="col" data-sort="rank" class="rank pin pin-0" '
             'aria-sort="ascending"><button type="button" title="rank">#</button></th>'
             '<th rowspan="2" scope="col" data-sort="model" class="pin pin-1">'
             '<button type="button">Entry</button></th>']
    for g in groups:
        n = sum(c["group"] == g for c in cols)
        pin = " pin pin-g pin-last" if g == "overall" else ""
        head1.append(f'<th colspan="{n}" scope="colgroup" class="group{pin}">'
                     f"{html.escape(g.capitalize())}</th>")
    for key, label, sortable in _META:
        attr = f' data-sort="{key}"' if sortable else ""
        inner = f'<button type="button">{label}</button>' if sortable else label
        head1.append(f'<th rowspan="2" scope="col"{attr}>{inner}</th>')
    head1.append("</tr>")
    head2 = ["<tr>"]
    for i, c in enumerate(cols):
        better = "higher" if c["higher_is_better"] else "lower"
        cls = f"metric {pins[i]}".strip()
        head2.append(f'<th scope="col" data-sort="c{i}" class="{cls}" '
                     f'title="{html.escape(c["group"])} {c["label"]} [{c["unit"]}], '
                     f'{better} is better">'
                     f'<button type="button">{c["label"]}<small>{c["unit"]}</small>'
                     "</button></th>")
    head2.append("</tr>")
    rows = []
    ranks = table["ranks"]
    order = table.get("order") or sorted(range(len(ranks)),
                                         key=lambda i: (ranks[i] is None, ranks[i] or 0, i))
    for i in order:
        entry = data["entries"][i]
        rank = "–" if ranks[i] is None else str(ranks[i])
        cells = [f'<td class="rank num pin pin-0">{rank}</td>',
                 _meta_cell("model", entry, stat)]
        for c, (v, mark) in enumerate(zip(table["values"][i], table["marks"][i],
                                           strict=True)):
            cls = " ".join(x for x in ("metric", mark, pins[c]) if x)
            ci = table.get("intervals") and table["intervals"][i][c]
            small = f'<small class="ci">[{ci[0]:.2f}, {ci[1]:.2f}]</small>' if ci else ""
            cells.append(f'<td class="{cls}">{"–" if v is None else f"{v:.2f}"}{small}</td>')
        cells += [_meta_cell(key, entry, stat) for key, _, _ in _META]
        rows.append(f'<tr data-entry="{i}">' + "".join(cells) + "</tr>")
    options = "".join(
        f'<option value="{s}"{" selected" if s == stat else ""}>{s} ({kind})</option>'
        for s, kind in data["statistics"].items())
    built = html.escape(data["built"].replace("T", " ").replace("+00:00", " UTC"))
    splits = len(data["split_hashes"])
    rank_by = data.get("rank_by")
    rank_by_text = (rank_sentence((rank_by[0], rank_by[1])) if rank_by
                    else "not ranked (no overall column)")
    ci_text = ""
    if data.get("intervals"):
        iv = data["intervals"]
        ci_text = (f"<p>Under each value: its 95 % interval [lo, hi], a paired bootstrap "
                   f"over the scenes ({iv['resamples']:,} resamples, seed {iv['seed']}; the "
                   "same resampled scenes for every entry). Where the ranks come from "
                   "intervals, an entry shares the rank of the best-placed entry whose "
                   "difference interval with it holds 0 (so a shared rank means no "
                   "entry above it is better with 95 % confidence).</p>")
    diffs = _differences_html(data)
    widen = " With intervals, ranks are shared (below)." if ci_text else ""
    notice = (f'<p class="notice">The entries were scored on {splits} different splits '
              "(column Split): their numbers are not comparable.</p>" if splits > 1 else "")
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>PointZero benchmark leaderboard</title>
<link rel="icon" href="data:,">
<style>{_CSS}{pin_css}
</style>
</head>
<body>
<h1>PointZero benchmark leaderboard</h1>
<p>3D point-track completion: errors at the final frame, per category and overall.
{html.escape(units)} (CD: Chamfer distance); {better_sentence(shown)}.
Entries are {html.escape(rank_by_text)}; equal values as printed share a rank and
entries without one come last.{widen} The best value of a column is <b>bold</b>, the second
<u>underlined</u> (ranked as printed). Click a column header to sort by it, best
first; click again to reverse.</p>
<form id="controls"><label for="statistic">Statistic</label>
<select id="statistic">{options}</select>
<span>kind: <span id="kind">{html.escape(table["kind"])}</span>; only one statistic is
shown and ranked at a time, statistics of different kinds are never ranked together.</span>
</form>
{notice}
<div class="scroll"><table id="leaderboard">
<thead>{"".join(head1)}{"".join(head2)}</thead>
<tbody>{"".join(rows)}</tbody>
</table></div>
{ci_text}{diffs}
<footer>Built {built} from {len(data["entries"])} results files.
Hashes are shortened to {HASH_CHARS} hex digits; hover for the full hash.
The numbers: <a href="results.json">results.json</a>.</footer>
<script type="application/json" id="leaderboard-data">{_script_json(data)}</script>
<script>{_JS}</script>
</body>
</html>
"""


def _differences_html(data: dict[str, Any]) -> str:
    """Per statistic with shared ranks, a table of every pair's difference in the
    ranking column (row minus column, with its interval); only the selected
    statistic's is visible (``data-stat``)."""
    rank_by = data.get("rank_by")
    if not rank_by:
        return ""
    metric = shown_in(rank_by[1], (data.get("display_units") or {}).get(rank_by[1]))
    out = []
    for stat, table in data["tables"].items():
        diffs = table.get("differences")
        if not diffs:
            continue
        order = table["order"]
        names = [html.escape(str(data["entries"][i]["model"])) for i in order]
        head = "".join(f'<th scope="col">{n}</th>' for n in names)
        rows = []
        for a, name in zip(order, names, strict=True):
            cells = []
            for b in order:
                d = diffs[a][b]
                cells.append('<td class="num">–</td>' if d is None else
                             f'<td class="num">{d[0]:.2f}<small class="ci">'
                             f"[{d[1]:.2f}, {d[2]:.2f}]</small></td>")
            rows.append(f'<tr><th scope="row">{name}</th>{"".join(cells)}</tr>')
        hidden = "" if stat == data["default_statistic"] else " hidden"
        out.append(f'<section class="differences" data-stat="{html.escape(stat)}"{hidden}>'
                   f"<h2>Differences in {html.escape(rank_by[0])} {metric.label} "
                   f"[{metric.html_unit}], {html.escape(stat)}: row minus column</h2>"
                   f'<table><thead><tr><th></th>{head}</tr></thead>'
                   f'<tbody>{"".join(rows)}</tbody></table></section>')
    return "".join(out)


_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em; color: #1b1b1b; }
h1 { font-size: 1.4em; margin: 0 0 .4em; }
#controls { margin: .8em 0; display: flex; gap: .6em; align-items: center; flex-wrap: wrap; }
.notice { background: #fff3cd; border: 1px solid #e0c36a; padding: .4em .7em; }
.scroll { overflow-x: auto; }
table { border-collapse: separate; border-spacing: 0; white-space: nowrap; }
th, td { padding: .25em .6em; border-bottom: 1px solid #ddd; }
thead th { background: #f3f4f6; vertical-align: bottom; }
th.group { text-align: center; border-bottom: 1px solid #999; }
td.num, td.metric { text-align: right; font-variant-numeric: tabular-nums; }
td.best { font-weight: 700; }
td.second { text-decoration: underline; }
small.ci { display: block; font-size: .75em; color: #555; font-weight: 400; }
td.second small.ci { text-decoration: none; }
.differences h2 { font-size: 1.05em; margin: 1em 0 .3em; }
th button { font: inherit; font-weight: 600; background: none; border: 0; padding: 0;
  cursor: pointer; color: inherit; }
th button small { display: block; font-weight: 400; color: #555; }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
td.model { font-weight: 600; }
.pin { position: sticky; z-index: 1; background: #fff; box-sizing: border-box; }
thead th.pin { background: #f3f4f6; z-index: 2; }
.pin-last { border-right: 2px solid #999; }
tbody tr:hover td { background: #f8fafc; }
code { font-size: .95em; }
footer { margin-top: 1em; color: #555; }
"""

_JS = """
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("leaderboard-data").textContent);
  var tbody = document.querySelector("#leaderboard tbody");
  var select = document.getElementById("statistic");
  var headers = document.querySelectorAll("#leaderboard th[data-sort]");
  var sortKey = "rank";   /* the rows come ranked, best first */
  var descending = false;

  function isColumn(key) { return /^c[0-9]+$/.test(key); }

  function value(i, key) {
    if (key === "rank") {  /* by the table's order: shared ranks come best first */
      var t = data.tables[select.value];
      return t.ranks[i] === null ? null : t.order.indexOf(i);
    }
    if (isColumn(key)) {
      return data.tables[select.value].values[i][Number(key.slice(1))];
    }
    var v = data.entries[i][key];
    return v === undefined || v === "" ? null : v;
  }

  function compare(a, b) {
    if (typeof a === "number" && typeof b === "number") { return a - b; }
    return String(a).localeCompare(String(b));
  }

  function sortRows() {
    var rows = Array.prototype.slice.call(tbody.rows);
    rows.sort(function (ra, rb) {
      var i = Number(ra.dataset.entry), j = Number(rb.dataset.entry);
      var a = value(i, sortKey), b = value(j, sortKey);
      if (a === null && b === null) { return i - j; }
      if (a === null) { return 1; }   /* missing values last, either way */
      if (b === null) { return -1; }
      var c = compare(a, b);
      return (descending ? -c : c) || i - j;
    });
    rows.forEach(function (r) { tbody.appendChild(r); });
    headers.forEach(function (th) {
      if (th.dataset.sort === sortKey) {
        th.setAttribute("aria-sort", descending ? "descending" : "ascending");
      } else {
        th.removeAttribute("aria-sort");
      }
    });
  }

  function show(stat) {
    var table = data.tables[stat];
    Array.prototype.forEach.call(tbody.rows, function (tr) {
      var i = Number(tr.dataset.entry);
      var rank = table.ranks[i];
      tr.querySelector("td.stat").textContent = stat;
      tr.querySelector("td.rank").textContent = rank === null ? "\\u2013" : String(rank);
      tr.querySelectorAll("td.metric").forEach(function (td, c) {
        var v = table.values[i][c];
        var mark = table.marks[i][c];
        var ci = table.intervals.length ? table.intervals[i][c] : null;
        td.textContent = v === null ? "\\u2013" : v.toFixed(2);
        if (ci) {
          var small = document.createElement("small");
          small.className = "ci";
          small.textContent = "[" + ci[0].toFixed(2) + ", " + ci[1].toFixed(2) + "]";
          td.appendChild(small);
        }
        td.classList.remove("best", "second");
        if (mark) { td.classList.add(mark); }
      });
    });
    document.getElementById("kind").textContent = table.kind;
    document.querySelectorAll("section.differences").forEach(function (sec) {
      sec.hidden = sec.dataset.stat !== stat;
    });
    sortRows();
  }

  headers.forEach(function (th) {
    th.addEventListener("click", function () {
      var key = th.dataset.sort;
      /* best first: descending for a higher-is-better metric, ascending otherwise */
      var highFirst = isColumn(key) && data.columns[Number(key.slice(1))].higher_is_better;
      descending = key === sortKey ? !descending : highFirst;
      sortKey = key;
      sortRows();
    });
  });
  select.addEventListener("change", function () {
    show(select.value);
    try {
      history.replaceState(null, "", "#" + select.value);
    } catch (e) { /* some file:// contexts refuse; the selection still works */ }
  });
  var wanted = decodeURIComponent(location.hash.slice(1));
  if (Object.prototype.hasOwnProperty.call(data.tables, wanted)) { select.value = wanted; }
  show(select.value);
}());
"""
