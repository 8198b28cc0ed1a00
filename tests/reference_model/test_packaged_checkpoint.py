"""The packaged PointZero checkpoint (reference_model/checkpoints/pointzero-reg): what it
holds, that the entry uses it when no checkpoint is named, and the tool that writes it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks.protocol import get_model
from pz_dataset.io.reader import open_dataset
from reference_model import entry as ref_entry
from tools import package_checkpoint as pc

ENVS = ("PZ_CHECKPOINT_REG", "POINTZERO_CHECKPOINT", "POINTZERO_ENTRY_CONFIG")


def test_the_packaged_checkpoint_is_small_and_carded():
    files = {p.name: p.stat().st_size for p in ref_entry.PACKAGED.iterdir()}
    assert set(files) == {"config.json", "model.safetensors", "ema.safetensors", "card.json",
                          "CARD.md"}
    weights = sum(v for k, v in files.items() if k.endswith(".safetensors"))
    assert weights <= 5e6  # issue 33 item 4: at most 5 MB as safetensors
    card = json.loads((ref_entry.PACKAGED / "card.json").read_text())
    assert card["name"] == "pointzero-reg" and card["objective"] == "reg"
    b = card["budget"]
    assert b["samples"] == b["steps"] * b["batch_size"] > 0
    assert card["training_data"]["episodes"] > 0
    assert card["training_data"]["fingerprint"].startswith("sha256:")
    overall = card["scores"]["metrics"]["emd"]["overall"]
    lo, hi = overall["pointzero-reg"][1:]
    assert lo <= overall["pointzero-reg"][0] <= hi and overall["scenes"] > 0


def test_the_entry_falls_back_to_the_packaged_checkpoint(monkeypatch, loader_dir):
    for name in ENVS:
        monkeypatch.delenv(name, raising=False)
    model = get_model("pointzero-reg")
    assert model.card["checkpoint"].endswith("pointzero-reg")
    assert model.card["card"]["budget"]["samples"] > 0  # card.json reaches the results
    from benchmarks.harness import benchmark_scenes, select_entries

    view, entries = select_entries(open_dataset(str(loader_dir)), "all")
    scene, gt = next(iter(benchmark_scenes(view, entries[:1], 64, progress=False)))
    pred = model.predict(scene, 1, np.random.default_rng(0))
    assert pred.shape == (1, *gt.shape) and np.isfinite(pred).all()
    with pytest.raises(RuntimeError, match="no checkpoint given"):  # fm ships none
        get_model("pointzero-fm")


@pytest.fixture(scope="module")
def reg_run(loader_dir, tmp_path_factory):
    from tests.reference_model.test_reference_model import tiny_run

    return tiny_run(loader_dir, tmp_path_factory, "reg", 2)


def test_package_tool_copies_scores_and_cards(reg_run, loader_dir, tmp_path):
    out = tmp_path / "pkg"
    out.mkdir()
    (out / "stale.txt").write_text("replaced whole")
    assert pc.main([str(reg_run), "--heldout", str(loader_dir), "--describe", "the test data",
                    "--out", str(out), "--train-minutes", "0.5", "--num-points", "64"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["CARD.md", "card.json", "config.json",
                                                     "ema.safetensors", "model.safetensors"]
    card = json.loads((out / "card.json").read_text())
    assert card["step"] == 2 and card["budget"] == {
        "steps": 2, "batch_size": 2, "samples": 4, "num_points": 64, "device": "cpu",
        "train_minutes": 0.5}
    assert card["training_data"]["description"] == "the test data"
    emd = card["scores"]["metrics"]["emd"]
    assert "overall" in emd and emd["overall"]["scenes"] == len(open_dataset(str(loader_dir)))
    d = emd["overall"]["difference"]
    assert d[1] <= d[0] <= d[2]
    assert abs(d[0] - (emd["overall"]["pointzero-reg"][0] - emd["overall"]["static"][0])) < 1e-9
    assert "| EMD | overall |" in (out / "CARD.md").read_text()
    # the packaged folder loads as a checkpoint, with its card
    model = ref_entry.PointZeroEntry(out, objective="reg", device="cpu")
    assert model.card["card"]["commit"] == card["commit"]
    assert not list(tmp_path.glob(".pkg.*"))  # no temporary folder left


def test_package_tool_refuses_a_package_over_its_limit(reg_run, loader_dir, tmp_path,
                                                         capsys):
    out = tmp_path / "pkg"
    assert pc.main([str(reg_run), "--heldout", str(loader_dir), "--describe", "x", "--out",
                    str(out), "--max-mb", "0.01", "--num-points", "64"]) == 1
    assert "over the 0.01 MB limit" in capsys.readouterr().err and not out.exists()
