"""docs/performance.md sections: written in place, atomically, with the right header."""

from __future__ import annotations

import pytest

from tools.perf import report


@pytest.fixture
def doc(tmp_path, monkeypatch):
    path = tmp_path / "performance.md"
    monkeypatch.setattr(report, "DOC", path)
    return path


def test_sections_are_appended_then_replaced_in_place(doc, monkeypatch):
    monkeypatch.setattr(report, "calibration_ms", lambda: 33.0)
    report.write_section("alpha", "Alpha", "first body")
    report.write_section("beta", "Beta", "beta body")
    report.write_section("alpha", "Alpha", "second body")
    text = doc.read_text()
    assert text.startswith("# Performance")
    assert "first body" not in text and text.count("<!-- perf:alpha:begin -->") == 1
    assert text.index("second body") < text.index("beta body")  # kept its place
    assert "by `python -m tools.perf.alpha`; calibration workload 33 ms" in text
    assert not list(doc.parent.glob(".tmp-*"))


def test_figures_from_another_machine_name_it_and_skip_the_calibration(doc, monkeypatch):
    def no_calibration():
        raise AssertionError("the calibration describes this machine, not the GPU's")

    monkeypatch.setattr(report, "calibration_ms", no_calibration)
    report.write_section("gpu", "On the GPU", "| a |", command="python -m pkg.tool",
                         measured_on="NVIDIA H100 80GB HBM3 (host x)", date="2026-12-15")
    text = doc.read_text()
    assert ("Measured 2026-12-15 on NVIDIA H100 80GB HBM3 (host x) by `python -m pkg.tool`; "
            "this section was written from those figures on") in text
    assert report.machine() not in text
