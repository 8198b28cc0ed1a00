"""The doc writers of tools/docs: each rewrites only its marked blocks, and the
repository's pages are what they write (``make docs`` leaves docs/ unchanged)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pz_dataset.schema import markdown_table
from tools.docs.format import write_docs
from tools.docs.generators import main as generators_main
from tools.docs.generators import update_doc
from tools.docs.reference_model import main as reference_model_main

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_the_config_tables_of_the_docs_are_fresh():
    """docs/generators.md documents every config key of every generator, with its default:
    its tables are what `python -m tools.docs.generators --write` makes from the config classes."""
    doc = DOCS / "generators.md"
    assert generators_main([str(doc), "--check"]) == 0, \
        "run: python -m tools.docs.generators docs/generators.md --write"
    with pytest.raises(ValueError, match="config:rigid"):
        update_doc("no markers here", {"rigid": "| key |"})
    text = "a\n<!-- config:x:begin -->\nold\n<!-- config:x:end -->\nb"
    want = "a\n<!-- config:x:begin -->\nnew\n<!-- config:x:end -->\nb"
    assert update_doc(text, {"x": "new"}) == want


def test_the_format_writer_replaces_only_the_schema_block(tmp_path):
    doc = tmp_path / "f.md"
    doc.write_text("head\n<!-- schema:begin -->\nold\n<!-- schema:end -->\ntail\n")
    write_docs(doc)
    assert doc.read_text() == ("head\n<!-- schema:begin -->\n" + markdown_table()
                               + "<!-- schema:end -->\ntail\n")
    page = shutil.copy(DOCS / "format.md", tmp_path / "format.md")
    write_docs(page)
    assert page.read_text() == (DOCS / "format.md").read_text(), "run `make docs`"
    doc.write_text("no markers\n")
    with pytest.raises(SystemExit, match="no <!-- schema:begin -->"):
        write_docs(doc)


def test_the_reference_model_writer_keeps_the_page_and_refuses_a_page_without_blocks(
        tmp_path, capsys):
    page = shutil.copy(DOCS / "reference_model.md", tmp_path / "reference_model.md")
    assert reference_model_main(["--write", str(page)]) == 0
    assert page.read_text() == (DOCS / "reference_model.md").read_text(), "run `make docs`"
    bare = tmp_path / "bare.md"
    bare.write_text("<!-- params:begin -->\nx\n<!-- params:end -->\n")
    assert reference_model_main(["--write", str(bare)]) == 1
    assert "no <!-- config:begin --> ... <!-- config:end --> block" in capsys.readouterr().err
    assert bare.read_text() == "<!-- params:begin -->\nx\n<!-- params:end -->\n"
