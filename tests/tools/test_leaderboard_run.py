"""``python -m tools.leaderboard_run``: a tiny board end to end (real data, real
training, real scoring), its resumption, and its pieces."""

from __future__ import annotations

import json

import pytest

from tools.leaderboard_run import (
    DATA,
    ENTRIES,
    PAPER_ORDER,
    Board,
    DataStep,
    Entry,
    main,
    ordering,
    ordering_sentence,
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
    assert board.plan(TINY) == {"steps": 10, "batch_size": 16}
    with pytest.raises(ValueError, match="trains 10 steps, not 20"):
        Board(tmp_path, steps=20).plan(TINY)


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
