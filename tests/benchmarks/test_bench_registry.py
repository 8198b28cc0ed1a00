"""One source per benchmark fact: the metric registry, the entry points, the shared
CLI options, and the module seams that used to be import cycles."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from benchmarks import errors, harness, leaderboard, metrics, tables
from benchmarks.metrics import CAMERA_METRICS, METRICS, PAPER_METRICS, Metric
from benchmarks.protocol import ENTRY_POINT_GROUP, Scene, available_models, get_model
from pz_dataset.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]


def test_every_metric_has_a_unit_a_scale_and_labels():
    # the paper's table order, then TAPVid-3D's scores (computed on request)
    assert PAPER_METRICS == ("mse", "mde", "chamfer", "emd")
    assert list(METRICS) == [*PAPER_METRICS, *CAMERA_METRICS]
    for name, m in METRICS.items():
        assert isinstance(m, Metric) and m.name == name and callable(m.fn)
        assert m.unit in (("1",) if m.needs_camera else ("m", "m^2")) and m.scale > 0
        assert m.label and m.display_unit and m.html_unit and m.latex_unit
        assert m.column == f"{m.label} [{m.display_unit}]"
    # the values the four tables held before the registry
    paper = {n: METRICS[n] for n in PAPER_METRICS}
    assert {n: (m.column, m.scale) for n, m in paper.items()} == {
        "mse": ("MSE [1e-2 m^2]", 100.0), "mde": ("MDE [cm]", 100.0),
        "chamfer": ("CD [cm]", 100.0), "emd": ("EMD [cm]", 100.0)}
    assert {n: (m.label, m.html_unit) for n, m in paper.items()} == {
        "mse": ("MSE", "1e-2 m²"), "mde": ("MDE", "cm"), "chamfer": ("CD", "cm"),
        "emd": ("EMD", "cm")}
    assert METRICS["mse"].latex_unit == r"$10^{-2}\,\mathrm{m}^2$"
    assert tables.units_sentence() == "MSE in 1e-2 m^2, MDE, CD and EMD in cm"
    for old in ("UNITS", "_LATEX_UNITS"):
        assert not hasattr(tables, old) and not hasattr(harness, old)
    assert not hasattr(leaderboard, "_LABELS")


def test_a_metric_is_its_function():
    rng = np.random.default_rng(0)
    p, g = rng.normal(size=(2, 5, 3)), rng.normal(size=(2, 5, 3))
    for m in (METRICS[n] for n in PAPER_METRICS):
        np.testing.assert_allclose(m(p, g), m.fn(p, g))
    np.testing.assert_allclose(METRICS["mde"](p, g), np.linalg.norm(p - g, axis=-1).mean(-1))


def _results(scale: float = 0.01) -> dict:
    from benchmarks.stats import summarize

    rng = np.random.default_rng(1)
    errors_ = {m: scale * rng.uniform(0.5, 1.5, size=(2, 3)) for m in PAPER_METRICS}
    medoid = {m: v[0] for m, v in errors_.items()}
    return {"model": "x", "num_scenes": 3,
            "summary": summarize(errors_, medoid, ["rigid", "rigid", "articulated"])}


def test_harness_tables_and_leaderboard_read_the_registry():
    scenes = [{"episode_id": f"e{i}", "category": "rigid", "subtype": "drop",
               **harness.score_scene(np.zeros((1, 2, 4, 3)) + i * 0.01, np.zeros((2, 4, 3)))}
              for i in range(2)]
    res = harness.assemble_results(scenes, model="m")
    assert res["units"] == {n: METRICS[n].unit for n in PAPER_METRICS}  # no camera given
    assert set(res["scenes"][0]["curves"]) == {n for n, m in METRICS.items() if m.default_curves}
    md = tables.markdown_table([_results()]).splitlines()[0]
    assert md == "| rank | entry | " + " | ".join(
        f"{g} {METRICS[m].column}" for g in ("articulated", "rigid", "overall")
        for m in PAPER_METRICS) + " |"
    data = tables.table_data([_results()], "mean")
    raw = _results()["summary"]["mean"]["mse"]["rigid"]
    assert data.values[0][data.columns.index(("rigid", "mse"))] == \
        round(raw * METRICS["mse"].scale, 2)
    tex = tables.latex_table([_results()])
    assert "MSE in $10^{-2}\\,\\mathrm{m}^2$, MDE, CD and EMD in cm" in tex
    assert all(f"({METRICS[m].latex_unit})" in tex for m in PAPER_METRICS)
    board = leaderboard.leaderboard_data([("x.json", _results())])
    assert [(c["label"], c["unit"]) for c in board["columns"][:4]] == [
        (METRICS[m].label, METRICS[m].html_unit) for m in PAPER_METRICS]
    assert "MSE in 1e-2 m², MDE, CD and EMD in cm" in leaderboard.render_page(board)


def test_entries_resolve_through_entry_points_the_analytic_ones_too():
    eps = {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}
    assert eps["static"] == "baselines.analytic:make_static"
    assert eps["nearest-track"] == "baselines.analytic:make_nearest_track"
    assert eps["rigid-fit"] == "baselines.analytic:make_rigid_fit"
    assert available_models() == sorted(eps)
    T, N = 4, 6
    cond = np.zeros((T, 1, 3), np.float32)
    cond[:, 0, 0] = np.arange(T) * 0.1  # one track moving along x
    points = np.random.default_rng(2).normal(size=(N, 3)).astype(np.float32)
    scene = Scene("ep", points, T, np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2), np.float32),
                  np.eye(3), np.eye(4), np.zeros((N, 2)), cond, {})
    for name in ("static", "nearest-track", "rigid-fit"):
        model = get_model(name)
        assert model.name == name and model.deterministic and model.card["parameters"] == 0
        out = model.predict(scene, 2, np.random.default_rng(0))
        assert out.shape == (2, T, N, 3)
        shift = 0.0 if name == "static" else 0.3
        np.testing.assert_allclose(out[1, -1] - points, [[shift, 0, 0]] * N, atol=1e-6)


def _imports(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_benchmarks_and_pz_dataset_import_nothing_above_them():
    for path in (ROOT / "benchmarks").rglob("*.py"):
        bad = {m for m in _imports(path) if m.split(".")[0] in ("baselines", "reference_model",
                                                                "generators", "pz_train")}
        assert not bad, f"{path.name} imports {bad}"
    for path in (ROOT / "pz_dataset").rglob("*.py"):
        bad = {m for m in _imports(path) if m.split(".")[0] in (
            "generators", "benchmarks", "baselines", "reference_model", "pz_train")}
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize(("lower", "upper"), [
    ("benchmarks/emd_torch.py", "benchmarks.metrics"),
    ("benchmarks/splits.py", "benchmarks.harness"),
    ("pz_dataset/io/mcap_episodes.py", "pz_dataset.io.reader"),
    ("pz_dataset/io/metadata.py", "pz_dataset"),
])
def test_the_lower_module_of_a_former_cycle_does_not_import_the_upper(lower, upper):
    assert upper not in _imports(ROOT / lower)


def test_splits_and_emd_torch_load_without_their_former_partners():
    code = ("import sys, json, benchmarks.splits, benchmarks.emd_torch; "
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('benchmarks'))))")
    loaded = json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                       text=True, check=True, cwd=ROOT).stdout)
    assert "benchmarks.harness" not in loaded and "benchmarks.metrics" not in loaded
    assert metrics.MetricInputError is errors.MetricInputError


def _bench(*argv: str):
    return build_parser().parse_args(["bench", *argv])


def test_shared_bench_options_keep_their_defaults():
    run = _bench("run", "--model", "static", "--data", "d", "--out", "o.json")
    pred = _bench("predict", "--model", "static", "--data", "d", "--out", "p.zarr")
    score = _bench("score", "p.zarr", "--data", "d", "--out", "o.json")
    split = _bench("split", "d", "--out", "s.json")
    for args in (run, pred, score, split):
        assert args.split == "test"
    # run, predict, score: None, the split file's count, else 2048 (resolve_num_points)
    assert run.num_points is pred.num_points is score.num_points is None
    assert split.num_points == 2048
    assert _bench("split", "d", "--out", "s.json", "--num-points", "all").num_points == "all"
    for args in (run, pred, score):
        assert args.data == "d" and args.split_file is None and args.samples is None
        assert args.no_progress is False
    assert run.seed == pred.seed == 0 and not hasattr(score, "seed")
    assert split.data == "d" and split.samples == 10 and not hasattr(split, "split_file")
    assert run.workers == score.workers == 1 and run.emd_curves is False
    custom = _bench("run", "--model", "m", "--data", "d", "--out", "o", "--split", "all",
                    "--split-file", "s.json", "--samples", "3", "--seed", "7",
                    "--num-points", "64", "--no-progress")
    assert (custom.split, custom.split_file, custom.samples, custom.seed, custom.num_points,
            custom.no_progress) == ("all", "s.json", 3, 7, 64, True)
