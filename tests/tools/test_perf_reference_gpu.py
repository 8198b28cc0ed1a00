"""tools.perf.reference_gpu on the CPU: sample counts, variants, profiles, the docs table."""

from __future__ import annotations

import json

import pytest

from tools.perf import report
from tools.perf.reference_gpu import main, table

TINY = ["--device", "cpu", "--size", "tiny", "--batch-size", "2", "--num-points", "64",
        "--train-steps", "2", "--warmup", "1", "--scenes", "2"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two CPU runs: training + sampling at S = 1 and 3 with profiles, and training only
    with the for-loop AdamW and SDPA's math kernel."""
    d = tmp_path_factory.mktemp("perf")
    assert main([*TINY, "--samples", "1", "3", "--profile", "--profile-steps", "1",
                 "--out", str(d / "a.json")]) == 0
    assert main([*TINY, "--only", "train", "--adamw", "for-loop", "--attention", "math",
                 "--out", str(d / "b.json")]) == 0
    return d


def test_each_sample_count_is_timed_and_profiled(runs):
    data = json.loads((runs / "a.json").read_text())
    assert data["env"]["device_type"] == "cpu" and "--profile" in data["argv"]
    (res,) = data["results"]
    tr = res["train"]
    assert tr["adamw"] == "foreach" and res["compile"] is False  # auto: foreach off CUDA
    assert tr["model_flops_per_step"] > 0 and tr["ms_per_step"] > 0 and tr["first_step_s"] > 0
    assert "aten::" in tr["profile"]
    assert [s["samples"] for s in res["sampling"]] == [1, 3]
    for s in res["sampling"]:
        assert s["finite"] and s["euler_steps"] == 4
        assert s["ms_min"] <= s["ms_median"] and s["scenes_per_s"] > 0
        assert abs(s["samples_per_s"] - s["samples"] * s["scenes_per_s"]) < 1e-6
        assert "aten::" in s["profile"]
    prof = (runs / "a.profile.txt").read_text()
    assert "== tiny (eager, AdamW foreach): training steps" in prof
    assert "one scene, S = 3" in prof


def test_only_train_with_another_optimizer_and_kernel(runs):
    (res,) = json.loads((runs / "b.json").read_text())["results"]
    assert "sampling" not in res and res["train"]["adamw"] == "for-loop"
    assert res["attention"] == "math" and res["train"]["steps_per_s"] > 0
    assert not (runs / "b.profile.txt").exists()


def test_write_doc_merges_variants_and_refuses_mixed_devices(runs, tmp_path, monkeypatch):
    doc = tmp_path / "performance.md"
    monkeypatch.setattr(report, "DOC", doc)
    assert main(["--write-doc", str(runs / "a.json"), str(runs / "b.json")]) == 0
    text = doc.read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| tiny |")]
    assert len(rows) == 2
    assert "| eager, AdamW foreach |" in rows[0]
    assert "| eager, AdamW for-loop, SDPA math |" in rows[1]
    assert "4-step latency S = 1 [ms] | 4-step latency S = 3 [ms]" in text
    assert rows[1].count("| - |") >= 3  # no sampling in the second run
    other = json.loads((runs / "b.json").read_text())
    other["env"]["device"] = "another card"
    (tmp_path / "c.json").write_text(json.dumps(other))
    assert main(["--write-doc", str(runs / "a.json"), str(tmp_path / "c.json")]) == 1


def test_table_shows_errors():
    res = {"size": "base", "parameters": 2e8, "batch_size": 32, "num_points": 2048,
           "compile": True, "adamw": "fused", "attention": "auto", "flash_attention": True,
           "train": {"error": "out of memory at batch 32"},
           "sampling": [{"samples": 10, "euler_steps": 4, "error": "out of memory"}]}
    row = table([res]).splitlines()[-1]
    assert row.startswith("| base | 200.0M | compile | 32 x 2048 | out of memory at batch 32 |")
    assert "| out of memory |" in row


def test_a_tiny_run_trains_and_samples_on_cpu(tmp_path):
    out = tmp_path / "perf.json"
    assert main(["--device", "cpu", "--size", "tiny", "--batch-size", "2", "--num-points", "64",
                 "--train-steps", "2", "--warmup", "1", "--scenes", "1", "--samples", "2",
                 "--out", str(out)]) == 0
    res = json.loads(out.read_text())["results"][0]
    assert res["train"]["steps_per_s"] > 0 and res["sampling"][0]["finite"]
