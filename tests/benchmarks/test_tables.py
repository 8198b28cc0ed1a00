"""Markdown and LaTeX result tables: shared ranking, marks, escaping, LaTeX structure."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
import subprocess

import pytest

from benchmarks import metrics as registry
from benchmarks.tables import (
    RANK_COLUMN,
    latex_escape,
    latex_table,
    markdown_table,
    rank_marks,
    rank_order,
    rank_positions,
    table_data,
)
from pz_dataset.cli import main as pz
from pz_dataset.markdown import escape_markdown
from tests.factories import PAIRED_MDE
from tests.factories import scene_results as _scene_results

METRICS = ("mse", "mde", "chamfer", "emd")
#: a name with every character that LaTeX treats specially
NASTY = r"net_v2 & 50% $x# {a} ~b^c \d <e> |f"


def res(name, values, num_scenes=4):
    """A results dict with the harness's summary layout: {statistic: {metric: {group: v}}}."""
    stat = {m: dict(values) for m in METRICS}
    return {"model": name, "num_scenes": num_scenes, "summary": {"mean": stat, "oracle": stat}}


def test_rank_marks_ties_and_missing():
    marks = rank_marks([[1.0, None], [1.0, 2.0], [3.0, 2.5], [4.0, None]])
    assert [m[0] for m in marks] == ["best", "best", "second", ""]
    assert [m[1] for m in marks] == ["", "best", "second", ""]
    assert rank_marks([]) == []
    # higher is better in the second column: the largest value is the best
    marks = rank_marks([[1.0, None], [1.0, 2.0], [3.0, 2.5], [4.0, None]], [False, True])
    assert [m[1] for m in marks] == ["", "second", "best", ""]


def test_rank_positions_lower_higher_ties_and_missing():
    values = [3.0, None, 1.0, 3.0, 2.0]
    assert rank_positions(values) == [3, None, 1, 3, 2]
    assert rank_positions(values, higher_is_better=True) == [1, None, 4, 1, 3]
    assert rank_order(rank_positions(values)) == [2, 4, 0, 3, 1]  # ties keep order, None last
    assert rank_order(rank_positions(values, True)) == [0, 3, 4, 2, 1]
    assert rank_positions([]) == [] and rank_positions([None]) == [None]


def test_table_data_ranks_by_overall_mde_by_default():
    rows = [res("a", {"rigid": 0.01, "overall": 0.3}), res("b", {"rigid": 0.02}),
            res("c", {"rigid": 0.03, "overall": 0.1}), res("d", {"rigid": 0.04, "overall": 0.3})]
    t = table_data(rows, "mean")
    assert RANK_COLUMN == ("overall", "mde") and t.rank_by == RANK_COLUMN
    assert t.ranks == [2, None, 1, 2] and t.order == [2, 0, 3, 1]
    # the Markdown table prints the rows in that order, with their rank
    lines = markdown_table(rows).splitlines()
    assert lines[0].startswith("| rank | entry |")
    assert [line.split(" | ")[:2] for line in lines[2:6]] == [
        ["| 1", "c-mean"], ["| 2", "a-mean"], ["| 2", "d-mean"], ["| -", "b-mean"]]
    assert lines[-1].endswith("ranked by overall MDE (lower is better).")
    # another column, or none: the given order
    assert table_data(rows, "mean", rank_by=("rigid", "mse")).ranks == [1, 2, 3, 4]
    assert table_data(rows, "mean", rank_by=None).ranks == [None] * 4
    assert markdown_table(rows, rank_by=None).splitlines()[0].startswith("| entry |")
    assert table_data([res("x", {"rigid": 0.1})], "mean").rank_by is None  # no overall
    with pytest.raises(ValueError, match="rank_by"):
        table_data(rows, "mean", rank_by=("overall", "accuracy"))


def test_higher_is_better_metric_from_the_registry(monkeypatch):
    acc = dataclasses.replace(registry.METRICS["mde"], name="acc", label="Acc",
                              higher_is_better=True)
    monkeypatch.setitem(registry.METRICS, "acc", acc)
    rows = []
    for name, v in (("low", 0.1), ("high", 0.9), ("none", None), ("mid", 0.5)):
        r = res(name, {"overall": 0.02})
        if v is not None:
            r["summary"]["mean"]["acc"] = {"overall": v}
        rows.append(r)
    t = table_data(rows, "mean", rank_by=("overall", "acc"))
    assert t.ranks == [3, 1, None, 2] and t.order == [1, 3, 0, 2]
    c = t.columns.index(("overall", "acc"))
    assert [m[c] for m in t.marks] == ["", "best", "", "second"]
    text = markdown_table(rows, rank_by=("overall", "acc"))
    assert "ranked by overall Acc (higher is better)" in text
    assert "lower is better, except Acc: higher" in latex_table(rows)


def test_table_data_ranks_as_printed_in_paper_units():
    rows = [res("a", {"rigid": 0.010001, "overall": 0.3}),
            res("b", {"rigid": 0.010004, "overall": 0.2}),
            res("c", {"rigid": 0.5, "overall": 0.1}), res("d", {"rigid": 0.6, "overall": 0.1})]
    t = table_data(rows, "mean")
    assert t.columns == [(g, m) for g in ("rigid", "overall") for m in METRICS]
    assert [v[0] for v in t.values] == [1.0, 1.0, 50.0, 60.0]  # cm, rounded to 0.01
    assert [m[0] for m in t.marks] == ["best", "best", "second", ""]
    assert [m[4] for m in t.marks] == ["", "second", "best", "best"]
    with pytest.raises(ValueError, match="unknown statistic"):
        table_data(rows, "best")


def _latex_rows(text):
    """Cells of each tabular row (between \\toprule and \\bottomrule), rules left out."""
    body = text.split(r"\toprule", 1)[1].split(r"\bottomrule", 1)[0]
    rows = []
    for line in body.strip().splitlines():
        line = line.strip()
        if line.startswith((r"\midrule", r"\cmidrule")):
            continue
        assert line.endswith(r"\\"), line
        rows.append([c.strip() for c in re.split(r"(?<!\\)&", line[:-2])])
    return rows


def _width(cells):
    """Columns a row spans: a \\multicolumn{n} cell counts n."""
    return sum(int(m.group(1)) if (m := re.match(r"\\multicolumn\{(\d+)\}", c)) else 1
               for c in cells)


def _balanced(text):
    depth, i = 0, 0
    while i < len(text):
        if text[i] == "\\":
            i += 2  # an escaped character (\{, \}, \\, \&) or the start of a command
            continue
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth < 0:
            return False
        i += 1
    return depth == 0


def _three_groups():
    return [res(NASTY, {"rigid": 0.01, "articulated": 0.02, "overall": 0.015}),
            res("b", {"rigid": 0.02, "deformable": 0.05, "overall": 0.03}),
            res("c", {"rigid": 0.01, "articulated": 0.04, "deformable": 0.01,
                      "overall": 0.02})]


def test_latex_structure_marks_and_escaping():
    rows = _three_groups()
    text = latex_table(rows, "mean", label="tab:bench")
    assert _balanced(text)
    spec = re.search(r"\\begin\{tabular\}\{([^}]*)\}", text).group(1)
    ncols = len(re.findall(r"[lcr]", spec))
    assert ncols == 1 + 4 * 4  # entry + 4 metrics x (deformable, articulated, rigid, overall)
    table = _latex_rows(text)
    assert all(_width(cells) == ncols for cells in table)
    assert re.findall(r"\\multicolumn\{4\}\{c\}\{(\w+)\}", text) == [
        "Deformable", "Articulated", "Rigid", "Overall"]
    assert r"\cmidrule(lr){2-5} \cmidrule(lr){6-9} \cmidrule(lr){10-13} \cmidrule(lr){14-17}" \
        in text
    assert r"\label{tab:bench}" in text and r"\usepackage{booktabs}" in text
    body = {cells[0]: cells[1:] for cells in table[3:]}
    name = latex_escape(NASTY) + "-mean"
    assert set(body) == {name, "b-mean", "c-mean"}
    # rigid MSE: a and c tie for best (1.00), b second
    assert body[name][8] == r"\textbf{1.00}" and body["c-mean"][8] == r"\textbf{1.00}"
    assert body["b-mean"][8] == r"\underline{2.00}"
    assert body[name][0] == "--"  # no deformable scenes
    # the marks are the ones of the Markdown table, cell by cell
    # markdown rows come ranked: match them to the LaTeX rows (input order) by name
    md = {line.split(" | ")[1]: line.split(" | ")[2:]
          for line in markdown_table(rows).splitlines()[2:5]}
    for tex_row, r in zip(table[3:], rows, strict=True):
        for tex, mdc in zip(tex_row[1:], md[escape_markdown(f"{r['model']}-mean")],
                            strict=True):
            assert tex.startswith(r"\textbf") == mdc.strip(" |").startswith("**")
            assert tex.startswith(r"\underline") == mdc.strip(" |").startswith("<u>")
    scenes = ", ".join(str(n) for n in sorted({r["num_scenes"] for r in rows}))
    assert markdown_table(rows).rstrip().endswith(
        f"over {scenes} scenes, ranked by overall MDE (lower is better).")
    assert "[" not in markdown_table(rows).splitlines()[-1]


def test_latex_escape_leaves_no_special_character():
    out = latex_escape(NASTY)
    assert out == (r"net\_v2 \& 50\% \$x\# \{a\} \textasciitilde{}b\textasciicircum{}c "
                   r"\textbackslash{}d \textless{}e\textgreater{} \textbar{}f")
    stripped = re.sub(r"\\(text\w+\{\}|[&%$#_{}])", "", out)
    assert not set(stripped) & set("\\&%$#_{}~^<>|")
    assert latex_escape("a\nb") == "a b"


def test_latex_only_one_statistic_per_table():
    text = latex_table(_three_groups(), "oracle")
    assert "-oracle" in text and "-mean" not in text and "(oracle)" in text
    with pytest.raises(ValueError, match="unknown statistic"):
        latex_table(_three_groups(), "medoid-ish")


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex is not installed")
def test_latex_compiles(tmp_path):
    doc = ("\\documentclass{article}\n\\usepackage{booktabs}\n\\usepackage[margin=1cm,"
           "landscape]{geometry}\n\\begin{document}\n" + latex_table(_three_groups())
           + "\\end{document}\n")
    (tmp_path / "t.tex").write_text(doc)
    run = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-2000:]
    assert (tmp_path / "t.pdf").stat().st_size > 0


def test_cli_table_format_latex(tmp_path, capsys):
    paths = []
    for i, r in enumerate(_three_groups()):
        paths.append(tmp_path / f"r{i}.json")
        paths[-1].write_text(json.dumps(r))
    assert pz(["bench", "table", *map(str, paths), "--format", "latex",
               "--statistic", "oracle"]) == 0
    out = capsys.readouterr().out
    assert r"\begin{tabular}" in out and "b-oracle" in out
    assert pz(["bench", "table", *map(str, paths)]) == 0
    assert "| b-mean |" in capsys.readouterr().out


A, B, C = PAIRED_MDE["ay"], PAIRED_MDE["bee"], PAIRED_MDE["cee"]


def test_intervals_and_shared_ranks_from_per_scene_values():
    from benchmarks.intervals import paired_bootstrap

    rows = [_scene_results("cee", C), _scene_results("bee", B), _scene_results("ay", A)]
    data = table_data(rows)
    pb = data.bootstrap[("overall", "mde")]
    k = [f"results {i + 1} ({r['model']})" for i, r in enumerate(rows)]
    assert pb.indistinct(k[1], k[2]) and not pb.indistinct(k[0], k[2])
    assert data.shared and data.ranks == [3, 1, 1]
    # every cell's interval is the paired bootstrap of that column, in cm as printed
    ref = paired_bootstrap({"0": dict(enumerate(C)), "1": dict(enumerate(B)),
                            "2": dict(enumerate(A))})  # the same resamples: ids sort alike
    c = data.columns.index(("overall", "mde"))
    for i in range(3):
        want = tuple(round(100 * x, 2) for x in ref.ci95[str(i)])
        assert data.intervals[i][c] == want
        assert data.values[i][c] == round(100 * ref.mean[str(i)], 2)
    text = markdown_table(rows)
    lines = text.splitlines()
    lo, hi = data.intervals[2][c]
    assert lines[2].startswith("| 1 | ay-mean |") and f"[{lo:.2f}, {hi:.2f}]" in lines[2]
    assert lines[3].startswith("| 1 | bee-mean |") and lines[4].startswith("| 3 | cee-mean |")
    assert "paired bootstrap over scenes (10,000 resamples, seed 0)" in text
    assert "shares the rank of the best-placed entry" in text
    # every pair's difference, row minus column, best first
    d_lo, d_hi = (100 * x for x in pb.diff_ci95[(k[0], k[2])])
    assert "Differences in overall MDE [cm], row minus column" in text
    assert f"| cee-mean | {100 * pb.diff[(k[0], k[2])]:.2f} [{d_lo:.2f}, {d_hi:.2f}] |" in text
    latex = latex_table(rows)
    body = [ln for ln in latex.splitlines() if ln.endswith(r"\\") and "-mean" in ln]
    assert [ln.split(" & ")[:2] for ln in body] == [["1", "ay-mean"], ["1", "bee-mean"],
                                                    ["3", "cee-mean"]]
    assert rf"{{\scriptsize [{lo:.2f}, {hi:.2f}]}}" in body[0]
    assert r"\begin{tabular}{ll" + "c" * 8 + "}" in latex  # rigid and overall, 4 metrics each
    assert r"\cmidrule(lr){3-6} \cmidrule(lr){7-10}" in latex
    # no intervals for the pooled median (not a mean over scenes): ranks by value
    pooled = table_data(rows, "pooled_median")
    assert pooled.bootstrap == {} and pooled.ranks == [3, 2, 1]
    # the same files without scenes: ranks by value, no intervals
    bare = [{k: v for k, v in r.items() if k != "scenes"} for r in rows]
    assert table_data(bare).ranks == [3, 2, 1] and "bootstrap" not in markdown_table(bare)


def test_table_refuses_a_summary_its_scenes_contradict():
    rows = [_scene_results("ay", A), _scene_results("bee", B)]
    rows[1]["summary"]["mean"]["mde"]["overall"] = 0.01  # edited: not its scenes' mean
    with pytest.raises(ValueError, match=r"results 2 \(bee\): summary\['mean'\]\['mde'\]"
                                         r"\['overall'\] is 0.01, but its scenes average"):
        table_data(rows)
    assert table_data(rows, "oracle").shared  # the other statistics are consistent


def test_table_refuses_files_on_different_scenes(tmp_path, caplog):
    a = _scene_results("ay", A)
    b = _scene_results("bee", A[:4] + [0.2, 0.2], ids=["ep0", "ep1", "ep2", "ep3", "x1", "x2"])
    paths = []
    for r in (a, b):
        paths.append(tmp_path / f"{r['model']}.json")
        paths[-1].write_text(json.dumps(r))
    assert pz(["bench", "table", *map(str, paths)]) == 2
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "entries were scored on different scenes" in msg
    assert "results 1 (ay) lacks 2 of the 8 scenes (x1, x2)" in msg
    assert "results 2 (bee) lacks 2 of the 8 scenes (ep4, ep5)" in msg
