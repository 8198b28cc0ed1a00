"""tools.perf.baselines_profile: its arguments, refusals and docs table (its real runs on
this CPU are the GPU kit's dry baselines part, tests/tools/test_gpu_kit.py)."""

from __future__ import annotations

import json

import pytest

from tools.perf import baselines_profile as bp
from tools.perf import report


def test_parse_variant():
    assert bp.parse_variant('ptv3:old:model.sparse_conv="offsets";model.sdpa="auto"') == (
        "ptv3", "old", ['model.sparse_conv="offsets"', 'model.sdpa="auto"'])
    for bad in ("ptv3", "ptv3:old", "ptv3:old:noequals", ":old:a=1", "ptv3::a=1"):
        with pytest.raises(ValueError, match="ENTRY:NAME:key=value"):
            bp.parse_variant(bad)


@pytest.mark.parametrize("argv, message", [
    (["--train", "x"], "--train needs --json"),
    (["--train", "x", "--json", "o.json", "--entries", "nope"], "unknown entries nope"),
    (["--train", "x", "--json", "o.json", "--entries", "gbnd", "--variant", "ptv3:a:b=1"],
     "must be one of --entries"),
    (["--train", "x", "--json", "o.json", "--variant", "ptv3:a"], "ENTRY:NAME:key=value"),
    (["--train", "x", "--json", "o.json", "--steps", "0"], "must be >= 1"),
])
def test_cli_refusals(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        bp.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def _row(entry: str, variant: str, **kw):
    base = {"entry": entry, "variant": variant, "sets": [], "scale": "gpu", "s_per_step": 0.5,
            "samples_per_s": 32.0, "device_events_per_step": 1000.0, "launches_per_step": 900.0,
            "device_busy_ms_per_step": 100.0, "device_busy_share": 0.2,
            "host_reads_per_step": 7.0, "aten_ops_per_step": 5000.0, "allocs_per_step": 0.0,
            "host_self_ms_per_step": 400.0,
            "top": [{"op": "aten::mm", "ms_per_step": 40.0, "calls_per_step": 100.0}],
            "top_host": [{"op": "cudaLaunchKernel", "ms_per_step": 90.0,
                          "calls_per_step": 900.0}]}
    return {**base, **kw}


def test_table_and_doc_section(tmp_path, monkeypatch):
    rows = [_row("ptv3", "as configured"), {"entry": "pgnd", "variant": "as configured",
                                            "sets": [], "scale": "gpu", "error": "OOM: x"}]
    md = bp.table(rows)
    # 32 samples/s against 10.7 before: 2.99x, below PTv3's target of 10x
    assert ("| `ptv3` | as configured | 500 | 32.0 | 2.99 (below 10) | 1000 | 900 | 100 | 20% "
            "| 7 | 5000 |") in md
    pgnd = bp.table([_row("pgnd", "compiled", samples_per_s=300.0)])
    assert "| 5.89 (meets 5) |" in pgnd
    assert "| 0.81 |" in bp.table([_row("gbnd", "x", samples_per_s=300.0)])  # no target
    assert "| - |" in bp.table([_row("pointzero-reg", "x")]).splitlines()[2]
    assert "| `pgnd` | as configured | failed: OOM: x |" in md
    assert md.splitlines()[3].count("|") == md.splitlines()[0].count("|")  # full rows
    assert "`aten::mm` 40.0 ms (100x)" in md and "`cudaLaunchKernel` 90.0 ms (900x)" in md
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"env": {"device_name": "NVIDIA H100 80GB HBM3"},
                                "date": "2026-12-25", "data": "kit data",
                                "settings": {"steps": 5, "warmup": 3, "profile_steps": 2,
                                             "scale": "gpu"}, "results": rows}))
    doc = tmp_path / "performance.md"
    monkeypatch.setattr(report, "DOC", doc)
    assert bp.main(["--from-json", str(path)]) == 0
    text = doc.read_text()
    assert "<!-- perf:baselines_profile:begin -->" in text
    assert "**NVIDIA H100 80GB HBM3**, 2026-12-25 (`run.json`; 5 timed steps" in text


def test_a_cpu_profile_with_shapes(loader_dir, tmp_path):
    """A real profile of GBND's board config on this CPU: figures per step, the top
    operators by input shape, no GPU-only columns."""
    out = tmp_path / "p.json"
    assert bp.main(["--train", str(loader_dir), "--entries", "gbnd", "--scale", "board",
                    "--batch-size", "2", "--num-points", "512", "--steps", "1", "--warmup",
                    "0", "--profile-steps", "1", "--shapes", "--json", str(out)]) == 0
    r = json.loads(out.read_text())["results"][0]
    assert r["entry"] == "gbnd" and r["s_per_step"] > 0 and r["aten_ops_per_step"] > 100
    assert r["launches_per_step"] is None and r["device_busy_ms_per_step"] is None
    assert r["top_by_shape"] and all(t["ms_per_step"] > 0 for t in r["top_by_shape"])
    assert any(t["shapes"] != "[]" for t in r["top_by_shape"])
