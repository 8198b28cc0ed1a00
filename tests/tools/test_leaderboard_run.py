"""``python -m tools.leaderboard_run``: a tiny board end to end (real data, real
training, real scoring), its resumption, and its pieces."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pz_dataset.config import ConfigError
from tools.leaderboard_run import (
    DATA,
    ENTRIES,
    PAPER_ORDER,
    PROTOCOL,
    Board,
    DataStep,
    Entry,
    Protocol,
    check_protocol,
    entry_configs,
    main,
    ordering,
    ordering_sentence,
    protocol_problems,
    write_doc,
)

TINY = Entry("particleformer", "baselines/configs/particleformer.toml",
             ("model.width=32", "model.heads=2", "model.depth=1", "model.num_particles=16",
              "optim.warmup_steps=2"))


def _board(root, **kw):
    return Board(root, steps=12, data_steps=(DataStep("train", "test-scene", 6, 1),
                                             DataStep("heldout", "test-scene", 3, 2)),
                 num_points=64, samples=2, workers=1, log_every=2, lanes=2, **kw)


def test_a_tiny_board_trains_scores_reports_and_resumes(tmp_path, capsys):
    root = tmp_path / "board"
    doc = tmp_path / "leaderboard.md"
    doc.write_text("# Board\n\nprose\n<!-- leaderboard:begin -->\nold\n<!-- leaderboard:end -->\n"
                   "after\n")
    _board(root).run_all((TINY,), write_docs=True, doc=doc)
    plan = json.loads((root / "runs" / "particleformer" / "plan.json").read_text())
    assert plan["done"] and plan["steps"] == 12 and plan["train_wall_s"] > 0
    # the protocol, with the episodes it trained on, in the run folder and in the plan
    record = json.loads((root / "protocol.json").read_text())
    assert record["episodes"] == 6 and record["episodes_fingerprint"].startswith("sha256:")
    assert record["split"] == "all" and record["horizon"] == 10
    assert record["budget_samples"] == 12 * 16 and record["samples"] == 2
    assert plan["protocol"] == record
    ckpt = json.loads(next((root / "runs" / "particleformer" / "checkpoints").glob(
        "*/config.json")).read_text())["config"]
    assert ckpt["data"]["split"] == "all" and ckpt["rollout"]["steps"] == 9
    assert ckpt["batch_size"] == 16 and ckpt["data"]["num_points"] == 64
    split = json.loads((root / "split.json").read_text())
    assert split["num_points"] == 64
    for name in ("particleformer", "static", "nearest-track", "rigid-fit"):
        res = json.loads((root / "results" / f"{name}.json").read_text())
        assert res["num_scenes"] == 3 and res["split_file"]["hash"] == split["hash"]
    learned = json.loads((root / "results" / "particleformer.json").read_text())
    assert learned["card"]["parameters"] > 0 and learned["card"]["step"] == 12
    text = doc.read_text()
    assert text.startswith("# Board\n\nprose\n") and text.endswith("after\n")
    assert "\nold\n" not in text  # the block replaced ("holds" in its text has "old")
    assert "particleformer" in text and "| 12 of 12 | 192 |" in text and "< " in text
    assert "Protocol (`tools.leaderboard_run.Protocol`): every learned entry trains on " \
        "split `all`" in text and record["episodes_fingerprint"] in text
    assert "12 steps of batch 16 = 192 samples of 64 points" in text and "S = 2" in text
    assert (root / "site" / "index.html").is_file()
    out = capsys.readouterr().out
    assert out.count("$ pz train") == 1
    # the throughput script on the finished board
    from tools.perf.baselines import measure

    rows, figures = measure(root, (TINY,), steps=2, scenes=1)
    f = figures["particleformer"]
    assert f["samples_per_s"] > 0 and f["scenes_per_s"] > 0 and f["parameters"] > 0
    assert rows[0][0] == "`particleformer`"
    # a rerun does no training and no scoring: every step is finished
    _board(root).run_all((TINY,))
    again = capsys.readouterr().out
    assert "$ pz train" not in again and "$ pz bench run" not in again
    assert "$ pz generate" in again  # generation is asked, and skips what exists


def test_dry_run_prints_the_recipe(tmp_path, capsys):
    assert main(["--root", str(tmp_path / "b"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    for step in DATA:
        assert f"--seed {step.seed}" in out and f"--num-episodes {step.num_episodes}" in out
    for e in ENTRIES:
        assert f"--model {e.name}" in out and e.config in out
    assert "--split-file" in out and "--workers 2" in out
    assert not (tmp_path / "b" / "data").exists()  # nothing ran
    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path / "b"), "--only", "nope", "--dry-run"])
    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path / "b"), "--steps", "0", "--dry-run"])
    with pytest.raises(SystemExit):
        main(["--root", str(tmp_path / "b"), "--lanes", "0", "--dry-run"])


def test_a_run_folder_keeps_its_budget(tmp_path):
    board = Board(tmp_path, steps=10)
    plan = board.plan(TINY)
    assert plan["steps"] == 10 and plan["batch_size"] == 16
    assert plan["protocol"]["steps"] == 10 and plan["protocol"]["budget_samples"] == 160
    assert plan["protocol"]["episodes_fingerprint"] is None  # no data yet
    with pytest.raises(ValueError, match="trains 10 steps, not 20"):
        Board(tmp_path, steps=20).plan(TINY)


def test_a_run_folder_keeps_its_episodes(tmp_path):
    """A run planned on one training folder is not resumed on other episodes."""
    from pz_dataset.cli import main as pz

    board = Board(tmp_path, steps=10, data_steps=(DataStep("train", "test-scene", 2, 1),))
    assert pz(DataStep("train", "test-scene", 2, 1).argv(tmp_path)) == 0
    plan = board.plan(TINY)
    first = plan["protocol"]["episodes_fingerprint"]
    assert first.startswith("sha256:") and plan["protocol"]["episodes"] == 2
    (tmp_path / "runs" / TINY.name / "plan.json").write_text(json.dumps(
        {**plan, "protocol": {**plan["protocol"], "episodes_fingerprint": "sha256:" + "0" * 64}}))
    with pytest.raises(ConfigError, match="trains on the episodes sha256:0000"):
        board.plan(TINY)


def test_ordering_and_the_doc_block(tmp_path):
    def res(name, v):
        return {"model": name, "summary": {"mean": {"emd": {"overall": v}}}}

    assert ordering([res("a", 0.3), res("b", 0.1), res("c", 0.2)]) == ["b", "c", "a"]
    # without scenes the strict order; with them shared ranks and intervals
    bare = [dict(res("a", 0.3), num_scenes=1), dict(res("b", 0.1), num_scenes=1)]
    assert ordering_sentence(bare) == "Overall EMD ordering here (best first): b < a."
    from tests.factories import PAIRED_MDE, scene_results

    paired = [scene_results(n, PAIRED_MDE[n]) for n in ("cee", "bee", "ay")]
    text = ordering_sentence(paired)  # EMD is twice the MDE there: 35.00, 37.00, 235.00 cm
    assert text.startswith("Overall EMD ordering here (best first; entry, rank")
    assert "ay 1 (35.00 [" in text and "bee 1 (37.00 [" in text and "cee 3 (235.00 [" in text
    assert text.index("ay 1") < text.index("bee 1") < text.index("cee 3")
    assert PAPER_ORDER[0] == "pointzero"
    bad = tmp_path / "bad.md"
    bad.write_text("# no block\n")
    with pytest.raises(ValueError, match="leaderboard:begin"):
        write_doc("x", bad)


def test_every_entry_of_the_board_is_on_one_protocol():
    """The board's configs, built as ``pz train`` gets them: one split, the paper's
    horizon, one budget, one loader; PointZero flow matching among them."""
    configs = check_protocol(ENTRIES)
    assert set(configs) == {"pointzero-reg", "pointzero-fm", "particleformer", "pgnd", "gbnd",
                            "ptv3"}
    assert PROTOCOL.split == "all" and PROTOCOL.horizon == 10 and PROTOCOL.samples == 10
    assert PROTOCOL.budget == 1000 * 16 == 16_000
    for name, cfg in configs.items():
        assert cfg.data.split == "all" and cfg.data.num_points == 512, name
        assert cfg.data.frame == "camera" and cfg.data.samples_per_epoch is None, name
        assert cfg.steps * cfg.batch_size == 16_000 and cfg.time_limit_s == 0, name
        if cfg.task == "pointzero":
            assert cfg.model.num_frames == 10, name
        else:  # GBND and PTv3 trained 5-step rollouts before the protocol
            assert cfg.rollout.num_frames == 10 and cfg.rollout.train_steps == 9, name
    assert configs["pointzero-fm"].objective.kind == "fm"
    assert configs["pointzero-reg"].objective.kind == "reg"
    assert configs["pointzero-fm"].model == configs["pointzero-reg"].model
    datas = {name: {**vars(cfg.data), "num_workers": 0} for name, cfg in configs.items()}
    assert all(d == datas["gbnd"] for d in datas.values())
    # the sentence the board writes states it
    text = PROTOCOL.sentence()
    assert "split `all`" in text and "16,000 samples of 512 points" in text
    assert "H = 10" in text and "9-step rollout" in text and "S = 10" in text


def test_a_deviating_entry_is_refused():
    gbnd = next(e for e in ENTRIES if e.name == "gbnd")
    configs = entry_configs((gbnd,))
    assert protocol_problems(configs) == []
    # the file's own 5-step rollout or another horizon, as a config could have them
    configs["gbnd"].rollout.steps = 5
    assert protocol_problems(configs) == [
        "gbnd: rollout.steps (trained) is 5, the protocol's is 9"]
    # built under another protocol: another split and budget
    other = entry_configs((gbnd,), Protocol(split="train", steps=500))
    problems = protocol_problems(other)
    assert "gbnd: data.split is 'train', the protocol's is 'all'" in problems
    assert "gbnd: steps is 500, the protocol's is 1000" in problems
    # an entry whose own settings select other episodes than the others'
    rigid_only = Entry("gbnd", gbnd.config, ('data.category=["rigid"]',))
    ptv3 = next(e for e in ENTRIES if e.name == "ptv3")
    with pytest.raises(ConfigError, match=r"gbnd: data.category is \['rigid'\], ptv3's is None"):
        check_protocol((ptv3, rigid_only))
    # the protocol's keys come last: an entry cannot set its own split or horizon
    stubborn = Entry("gbnd", gbnd.config, ('data.split="train"', "rollout.steps=5", "steps=3"))
    assert protocol_problems(entry_configs((stubborn,))) == []
    # a deviating entry stops the board before any training
    with pytest.raises(ConfigError, match="deviate from its protocol"):
        Board(Path("/nonexistent"), dry_run=True).train_all((ptv3, rigid_only))


@pytest.mark.parametrize("kw", [{"steps": 0}, {"batch_size": -1}, {"horizon": 1},
                                {"samples": True}, {"num_points": 2.5}])
def test_a_protocol_refuses_bad_values(kw):
    with pytest.raises(ConfigError, match="protocol: "):
        Protocol(**kw)
