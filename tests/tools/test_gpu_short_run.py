"""tools.gpu.short_run on the CPU: a tiny real training run, scored against the analytic
entries, and its docs/performance.md section."""

from __future__ import annotations

import json

import numpy as np

from tools.gpu.short_run import main as short_run
from tools.perf import report


def test_short_run_trains_and_scores_against_the_analytic_entries(loader_dir, tmp_path,
                                                                  monkeypatch):
    out = tmp_path / "short"
    rc = short_run(["--train", str(loader_dir), "--eval", str(loader_dir), "--out", str(out),
                    "--set", "steps=3", "--set", 'model.size="tiny"', "--set",
                    "data.num_workers=0", "--set", "batch_size=2", "--set",
                    "model.image_size=32", "--samples", "2", "--num-points", "64"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["step"] == 3 and summary["config"]["steps"] == 3
    assert set(summary["emd_overall_cm"]) == {"pointzero-reg", "static", "nearest-track",
                                              "rigid-fit"}
    assert all(np.isfinite(v) for v in summary["emd_overall_cm"].values())
    table = (out / "table.md").read_text()
    assert "pointzero-reg-mean" in table and "static-mean" in table
    # the docs section: named after the device, with the run's figures and table
    doc = tmp_path / "performance.md"
    monkeypatch.setattr(report, "DOC", doc)
    assert short_run(["--write-doc", str(out)]) == 0
    text = doc.read_text()
    assert "## Reference model: a short CPU training run" in text
    assert "<!-- perf:reference_short_run_cpu:begin -->" in text
    assert "3 steps in" in text and "with `--set steps=3" in text and table.strip() in text
