"""Strings from files reach Markdown escaped: ``pz bench table``'s entry names, the dataset
card's subtypes, config keys and license; entry names are bounded and one line."""

from __future__ import annotations

import json
import logging
import re

import numpy as np
import pytest
import yaml

import pz_dataset
from benchmarks.names import MAX_NAME_LENGTH, entry_name_problem
from benchmarks.submission import check_card
from pz_dataset.cli import main as pz
from pz_dataset.episode import Episode
from pz_dataset.io.layout import CARD_FILE, INFO_FILE
from pz_dataset.io.writer import DatasetWriter
from pz_dataset.markdown import code_fence, code_span, escape_markdown, yaml_scalar
from pz_dataset.schema import FIELD_NAMES

#: a cell that closes itself, adds cells and HTML, then starts a forged row
FORGE = "e | 0.0 | 0.0 <script>alert(1)</script> [x](http://e.x) `c` **b"
FORGED_ROW = "| 1 | forged-mean | 0.00 | 0.00 | 0.00 | 0.00 |"


def _cells(row: str) -> list[str]:
    """The cells of a GitHub table row: split at pipes that no backslash escapes."""
    return re.split(r"(?<!\\)\|", row.strip().strip("|"))


def _table_rows(text: str, header: str) -> list[str]:
    """The body rows of the Markdown table whose header row starts with ``header``."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


# ------------------------------------------------------------------ the helper


@pytest.mark.parametrize("text", [FORGE, "a\nb\r\nc\x00d\x1b[2J\u2028e", "# head", "- item",
                                  "1. item", "\\|", "<u>x</u> &amp;"])
def test_escape_markdown_keeps_a_value_on_one_line_and_in_one_cell(text):
    out = escape_markdown(text)
    assert "\n" not in out and "\r" not in out and "\x1b" not in out and "\x00" not in out
    assert len(_cells(f"| {out} |")) == 1
    assert "<" not in out and ">" not in out
    assert not re.search(r"&(?!amp;|lt;|gt;)", out)  # every & starts an entity we wrote
    assert not re.match(r"\s*([#+=-]|\d+[.)]\s)", out)  # no heading or list marker
    for c in "`*[]~":
        assert not re.search(rf"(?<!\\){re.escape(c)}", out.replace("\\\\", ""))


def test_plain_values_are_left_as_they_are():
    for text in ("towel", "test_scene", "2.0.0", "ptv3-small", "apache-2.0"):
        assert escape_markdown(text) == text
    assert yaml_scalar("apache-2.0") == "apache-2.0"
    assert yaml_scalar("PointZero data") == "PointZero data"
    assert code_span("test-scene:6b40") == "`test-scene:6b40`"


def test_code_spans_fences_and_yaml_cannot_be_closed_from_inside():
    assert code_span("a`b") == "``a`b``" and code_span("`x") == "`` `x ``"
    assert code_span("a|b", in_table=True) == "`a\\|b`"
    lines = code_fence('{"k": "```"}', "json")
    assert lines[0] == "````json" and lines[-1] == "````"
    hostile = "mit\npz_manifest_revision: 999"
    assert yaml.safe_load(f"license: {yaml_scalar(hostile)}\n") == {"license": hostile}


# ------------------------------------------------------------------ entry names


def _results(name: str, overall_mde: float) -> dict:
    groups = {"rigid": overall_mde, "overall": overall_mde}
    stat = {m: dict(groups) for m in ("mse", "mde", "chamfer", "emd")}
    return {"model": name, "num_scenes": 3, "summary": {"mean": stat}}


def _table(tmp_path, capsys, caplog, *entries) -> tuple[int, str]:
    paths = []
    for i, (name, mde) in enumerate(entries):
        paths.append(tmp_path / f"r{i}.json")
        paths[-1].write_text(json.dumps(_results(name, mde)))
    capsys.readouterr()
    caplog.clear()
    caplog.set_level(logging.ERROR)
    rc = pz(["bench", "table", *map(str, paths)])
    return rc, capsys.readouterr().out if rc == 0 else caplog.text


def test_a_name_with_pipes_and_html_forges_no_cells(tmp_path, capsys, caplog):
    rc, out = _table(tmp_path, capsys, caplog, ("honest", 0.01), (FORGE, 0.02))
    assert rc == 0
    head = out.splitlines()[0]
    rows = _table_rows(out, "| rank |")
    assert len(rows) == 2
    assert all(len(_cells(r)) == len(_cells(head)) for r in rows)
    assert _cells(rows[0])[1].strip() == "honest-mean"  # ranked by its value, first
    assert "<script>" not in out and "&lt;script&gt;" in out
    assert "\\[x\\](http://e.x)" in out and "\\*\\*b" in out


@pytest.mark.parametrize(("name", "message"), [
    (f"x\n{FORGED_ROW}\n| 2 | y", "holds a control or format character (U+000A at 1)"),
    ("a\u202ebidi", "U+202E"),
    ("n" * (MAX_NAME_LENGTH + 1), f"at most {MAX_NAME_LENGTH} are accepted"),
    ("   ", "is empty"),
])
def test_a_name_with_a_newline_control_character_or_too_long_is_refused(
        tmp_path, capsys, caplog, name, message):
    rc, err = _table(tmp_path, capsys, caplog, ("honest", 0.01), (name, 0.02))
    assert rc == 2
    assert "r1.json: model" in err and message in err  # the results file is refused
    assert "forged" not in capsys.readouterr().out
    assert any(message in p for p in check_card(
        {"name": name, "parameters": 1, "training_data": "x", "code": "https://x"}))


def test_names_up_to_the_bound_are_accepted():
    assert entry_name_problem("n" * MAX_NAME_LENGTH) is None
    assert entry_name_problem("PTv3 (small) | v2 <fast>") is None  # escaped where shown
    assert check_card({"name": "m" * MAX_NAME_LENGTH, "parameters": 1, "training_data": "x",
                       "code": "https://x"}) == []


# ------------------------------------------------------------------ the dataset card


def test_a_hostile_subtype_forges_no_row_in_the_card_after_convert(dataset_dir, tmp_path):
    subtype = "towel | 9 | train 9 |\n| forged | row | 1 | train 1 |\n# Heading <img src=x>"
    src = tmp_path / "src"
    ep = pz_dataset.open(dataset_dir)[0]
    meta = dict(ep.meta, subtype=subtype, category="rigid")
    arrays = {name: np.asarray(getattr(ep, name)) for name in FIELD_NAMES}
    with DatasetWriter(src) as w:
        w.write(Episode.from_arrays(meta, **arrays))
    out = tmp_path / "dst"
    assert pz(["convert", str(src), "--to", "zarr", "--out", str(out), "--no-progress"]) == 0
    text = (out / CARD_FILE).read_text()
    rows = _table_rows(text, "| category | subtype |")
    assert len(rows) == 1 and len(_cells(rows[0])) == 4
    cat, sub, n, per = (c.strip() for c in _cells(rows[0]))
    assert cat == "rigid" and n == "1" and "forged" in sub
    assert "<img" not in text and not re.search(r"^#+ Heading", text, re.MULTILINE)
    assert not any(line.startswith("| forged") for line in text.splitlines())


def test_a_hostile_license_and_config_key_add_no_front_matter_key_or_row(dataset_copy):
    info = json.loads((dataset_copy / INFO_FILE).read_text())
    license_id = "mit\npz_manifest_revision: 999\nx: <b>y</b>"
    info["license"] = license_id
    (key, rec), = info["generator_configs"].items()
    info["generator_configs"] = {f"{key}` | forged | 1 |\n</summary><script>": rec}
    (dataset_copy / INFO_FILE).write_text(json.dumps(info))
    assert pz(["repair", str(dataset_copy)]) == 0
    text = (dataset_copy / CARD_FILE).read_text()
    front = yaml.safe_load(text[4:].split("\n---\n", 1)[0])
    assert front["license"] == license_id and "x" not in front
    assert front.get("pz_manifest_revision") != 999
    rows = _table_rows(text, "| config key |")  # repair finds the shard's own key again
    assert all(len(_cells(r)) == 3 for r in rows)
    hostile = next(_cells(r)[0].strip() for r in rows if "forged" in r)
    # a code span: fenced by more backticks than it holds, so its HTML stays text
    assert hostile[:2] == "``" == hostile[-2:] and "``" not in hostile[2:-2]
    assert not any(line.startswith("| forged") for line in text.splitlines())
    # the card shows config keys in that table only (the configs are in info.json)
    assert text.count("</summary><script>") == 1 and "</summary><script>" in hostile
