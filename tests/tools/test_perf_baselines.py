"""tools.perf.baselines without a board: timed steps, the trainer's checkpoint as the entry,
inference on a split made in-process, the JSON figures and the GPU section's writer."""

from __future__ import annotations

import json
import math

from tools.perf import baselines as perf
from tools.perf import report


def _run(loader_dir, out, *extra):
    return perf.main(["--train", str(loader_dir), "--heldout", str(loader_dir),
                      "--entries", "gbnd", "pointzero-reg", "--steps", "2", "--warmup", "1",
                      "--scenes", "2", "--batch-size", "2", "--num-points", "128",
                      "--describe", "the test loader dataset", "--json", str(out), *extra])


def test_board_free_mode_writes_positive_finite_figures(loader_dir, tmp_path, monkeypatch):
    out = tmp_path / "baselines.json"
    assert _run(loader_dir, out) == 0
    data = json.loads(out.read_text())
    assert data["env"]["device_type"] == "cpu" and data["data"] == "the test loader dataset"
    assert data["settings"]["steps"] == 2 and data["settings"]["scales"] == ["board"]
    rows = data["results"]
    assert [(r["entry"], r["scale"]) for r in rows] == [("gbnd", "board"),
                                                       ("pointzero-reg", "board")]
    for r in rows:
        assert "error" not in r, r
        assert (r["batch_size"], r["num_points"], r["precision"]) == (2, 128, "fp32")
        assert r["scenes"] == 2 and r["steps"] == 2 and r["parameters"] > 0
        for key in ("s_per_step", "samples_per_s", "scenes_per_s", "s_per_scene",
                    "warmup_s"):
            assert math.isfinite(r[key]) and r[key] > 0, (key, r[key])
        assert r["train_peak_gib"] is None and r["infer_peak_gib"] is None  # no GPU
        assert r["samples_per_s"] * r["s_per_step"] == \
            __import__("pytest").approx(r["batch_size"])
    assert rows[0]["config"] == "baselines/configs/gbnd.toml"
    assert rows[0]["parameters"] == 186_243  # the board's GBND (docs/baselines.md)
    # the entry's environment is restored after the timing
    assert "POINTZERO_ENTRY_CONFIG" not in __import__("os").environ or \
        __import__("os").environ["POINTZERO_ENTRY_CONFIG"] != str(tmp_path)

    # the GPU section's writer: a CPU check says so; the CPU section keeps its last line
    # (on a copy of the page whose CPU section still has no GPU figures, whatever the
    # committed page says)
    doc = tmp_path / "performance.md"
    doc.write_text(report.DOC.read_text().replace(
        perf.gpu_pointer(), f"{perf.NO_GPU_LINE}: no GPU machine could be started."))
    monkeypatch.setattr(report, "DOC", doc)
    assert perf.main(["--from-json", str(out)]) == 0
    text = doc.read_text()
    section = text.split(f"<!-- perf:{perf.GPU_SECTION}:begin -->")[1].split("<!-- perf:")[0]
    assert f"## {perf.GPU_TITLE}" in section and "(a CPU check, not a GPU)" in section
    assert "Data: the test loader dataset; not the leaderboard's data" in section
    assert "| `gbnd` | board | 186,243 | 2 x 128 | fp32 |" in section
    cpu = text.split("<!-- perf:baselines:begin -->")[1].split("<!-- perf:baselines:end")[0]
    assert cpu.rstrip().splitlines()[-1].startswith(perf.NO_GPU_LINE)

    # a GPU's figures: the section names the card and the date, the CPU section points to it
    data["env"].update(device="NVIDIA H100 80GB HBM3", device_type="cuda")
    data["date"] = "2027-01-02"
    gpu = tmp_path / "gpu.json"
    gpu.write_text(json.dumps(data))
    assert perf.main(["--from-json", str(gpu)]) == 0
    text = doc.read_text()
    section = text.split(f"<!-- perf:{perf.GPU_SECTION}:begin -->")[1].split("<!-- perf:")[0]
    assert "Measured 2027-01-02 on NVIDIA H100 80GB HBM3" in section
    cpu = text.split("<!-- perf:baselines:begin -->")[1].split("<!-- perf:baselines:end")[0]
    assert cpu.rstrip().splitlines()[-1] == perf.gpu_pointer()
    assert "| `pgnd` | 834,956 |" in cpu  # the CPU table stays


def test_write_doc_refuses_bad_figures(tmp_path, capsys):
    bad = {"env": {"device": "x", "device_type": "cuda", "torch": "2"}, "results": [
        {"entry": "gbnd", "scale": "board", "s_per_step": float("nan"), "samples_per_s": 1.0,
         "scenes_per_s": 1.0, "s_per_scene": 1.0}]}
    (tmp_path / "b.json").write_text(json.dumps(bad))
    assert perf.main(["--from-json", str(tmp_path / "b.json")]) == 1
    assert "s_per_step" in capsys.readouterr().err
    (tmp_path / "e.json").write_text(json.dumps({**bad, "results": []}))
    assert perf.main(["--from-json", str(tmp_path / "e.json")]) == 1


def test_run_overrides_of_both_scales(tmp_path):
    from tools.leaderboard_run import ENTRIES

    gbnd = {e.name: e for e in ENTRIES}["gbnd"]
    cfg, sets = perf.run_overrides(gbnd, tmp_path, tmp_path / "o", 23, device="cuda")
    assert cfg == "baselines/configs/gbnd.toml"
    assert "batch_size=16" in sets and "data.num_points=512" in sets and 'device="cuda"' in sets
    cfg, sets = perf.run_overrides(gbnd, tmp_path, tmp_path / "o", 23, scale="gpu")
    assert cfg == "baselines/configs/gbnd_gpu.toml" and "batch_size=16" not in sets
    assert "steps=23" in sets and "compile=false" in sets  # the config compiles; a CPU not
    _, sets = perf.run_overrides(gbnd, tmp_path, tmp_path / "o", 23, scale="gpu", device="cuda")
    assert "compile=false" not in sets
    fm = {e.name: e for e in ENTRIES}["pointzero-fm"]  # the GPU config with its objective
    cfg, sets = perf.run_overrides(fm, tmp_path, tmp_path / "o", 23, scale="gpu")
    assert cfg == "reference_model/configs/short_gpu.toml" and 'objective.kind="fm"' in sets
    __import__("pytest").raises(ValueError, perf.run_overrides, gbnd, tmp_path, tmp_path, 1,
                                scale="huge")
