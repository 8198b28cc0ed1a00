"""tools/perf/cloth_quality.py's statistics (Wilson interval, summaries, the parity
verdicts) and the per-device rows of docs/performance.md sections (tools/perf/report.py)."""

from __future__ import annotations

import json
import math

import pytest

from tools.perf import cloth_quality as cq
from tools.perf import report


def _episode(seed, accepted, reason=None, **fig):
    base = {"strain_p99": 0.05, "strain_p99_outside_grip": 0.04, "strain_max": 0.2,
            "self_intersections": 0, "below_table_m": 5e-4,
            "accepted_outside_grip": accepted or reason == "strain"}
    return {"seed": seed, "accepted": accepted, "reason": reason, **base, **fig}


def _raw(label, episodes):
    return {"device_label": label, "device": label, "machine": f"{label} box",
            "date": "2026-12-24", "worlds": 1, "seeds": [e["seed"] for e in episodes],
            "wall_s": 1.0, "episodes": episodes}


def test_wilson_matches_the_closed_form_and_stays_in_bounds():
    lo, hi = cq.wilson(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    lo, hi = cq.wilson(0, 20)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / (20 + 3.8415), rel=1e-4)
    lo, hi = cq.wilson(20, 20)
    assert hi == 1.0 and lo == pytest.approx(20 / (20 + 3.8415), rel=1e-4)
    assert cq.wilson(0, 0) == (0.0, 1.0)
    # narrower with more trials at the same rate, and containing the rate
    assert (cq.wilson(50, 100)[1] - cq.wilson(50, 100)[0]
            < cq.wilson(5, 10)[1] - cq.wilson(5, 10)[0])
    assert cq.wilson(7, 9)[0] < 7 / 9 < cq.wilson(7, 9)[1]
    with pytest.raises(ValueError):
        cq.wilson(3, 2)


def test_summary_counts_reasons_and_takes_figures_over_accepted_episodes_only():
    eps = [_episode(0, True, strain_p99=0.02), _episode(1, True, strain_p99=0.04),
           _episode(2, True, strain_p99=0.10), _episode(3, False, "strain", strain_p99=0.5),
           _episode(4, False, "strain", strain_p99=0.6),
           _episode(5, False, "through_table")]
    s = cq.summarize(_raw("cpu", eps))
    assert (s["n"], s["accepted"]) == (6, 3)
    assert s["reasons"] == {"strain": 2, "through_table": 1}
    assert s["strain_p99"]["median"] == pytest.approx(0.04)
    assert 0.04 < s["strain_p99"]["p90"] < 0.10
    assert s["wilson"] == cq.wilson(3, 6)
    assert s["accepted_outside_grip"] == 5 and s["wilson_outside_grip"] == cq.wilson(5, 6)
    none = cq.summarize(_raw("cpu", [_episode(0, False, "nan")]))
    assert none["strain_p99"] is None


def test_compare_passes_matching_runs_and_flags_each_disagreement():
    a = _raw("cpu", [_episode(i, True) for i in range(10)])
    same = cq.compare(a, _raw("gpu", [_episode(i, True, strain_p99=0.052)
                                      for i in range(10)]))
    assert all(r["ok"] for r in same)
    # acceptance 10/10 against 1/10: the intervals do not overlap
    worse = _raw("gpu", [_episode(0, True)] + [_episode(i, False, "strain")
                                               for i in range(1, 10)])
    rows = {r["figure"]: r for r in cq.compare(a, worse)}
    assert rows["acceptance"]["ok"] is False
    assert rows["acceptance"]["difference"] == pytest.approx(-0.9)
    # strain median 30 % higher: outside 10 %; self-intersections 0 against 2: within the
    # absolute 2
    b = _raw("gpu", [_episode(i, True, strain_p99=0.065, self_intersections=2)
                     for i in range(10)])
    rows = {r["figure"]: r for r in cq.compare(a, b)}
    assert rows["strain_p99"]["ok"] is False and rows["acceptance"]["ok"] is True
    assert rows["self_intersections"]["ok"] is True
    assert not cq.within("self_intersections", 0.0, 3.0)
    assert cq.within("below_table_m", 0.0, 1e-4) and not cq.within("below_table_m", 0, 2e-4)
    assert cq.within("strain_p99", 0.100, 0.109) and not cq.within("strain_p99", 0.1, 0.12)
    # a run without accepted episodes has no verdict on the figures
    nothing = _raw("gpu", [_episode(0, False, "nan")])
    rows = {r["figure"]: r for r in cq.compare(a, nothing)}
    assert rows["strain_max"]["ok"] is None
    table = cq.parity_table(a, b)
    assert "| strain p99 (worst frame) (median) | 0.050 | 0.065 | 0.015 |" in table
    assert "no accepted episode" in cq.parity_table(a, nothing)


def test_device_rows_are_merged_not_overwritten(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "DOC", tmp_path / "performance.md")
    report.write_device_section("fall", "Fall", "intro", ["setting", "x"], "cpu",
                                [["a", "1"]], measured_on="box", date="2026-12-20")
    report.write_device_section("fall", "Fall", "intro", ["setting", "x"], "cuda (H200)",
                                [["a", "2"]], measured_on="gpu box", date="2026-12-24")
    report.write_device_section("fall", "Fall", "intro", ["setting", "x"], "cuda (H200)",
                                [["a", "3"]], measured_on="gpu box", date="2026-12-24")
    text = (tmp_path / "performance.md").read_text()
    assert "| cpu | a | 1 |" in text and "| cuda (H200) | a | 3 |" in text
    assert "| cuda (H200) | a | 2 |" not in text
    assert text.index("| cpu |") < text.index("| cuda (H200) |")
    stored = json.loads((tmp_path / "performance-rows" / "fall.json").read_text())
    assert list(stored) == ["cpu", "cuda (H200)"]
    assert stored["cpu"]["machine"] == "box"


def test_the_quality_section_shows_both_devices_and_the_parity(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "DOC", tmp_path / "performance.md")
    a = _raw("cpu", [_episode(i, i % 2 == 0, None if i % 2 == 0 else "strain")
                     for i in range(4)])
    b = _raw("cuda (H200)", [_episode(i, True) for i in range(4)])
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    cq.main(["--compare", str(pa), str(pb)])
    text = (tmp_path / "performance.md").read_text()
    assert "## Cloth quality by device" in text
    assert "| cpu | 1 | 2 / 4 (50%, 95 % 15%-85%) | strain 2 | 4 / 4 (95 % 51%-100%) |" in text
    assert "| cuda (H200) | 1 | 4 / 4 (100%" in text
    assert "| acceptance (95 % interval) | 50% (15%-85%) | 100% (51%-100%) | +50% |" in text
    assert math.isclose(cq.wilson(2, 4)[0], 0.15, abs_tol=0.005)


def test_compare_uses_only_the_seeds_both_runs_have():
    # 8 CPU seeds all accepted; 16 GPU seeds, the first 8 accepted, the 8 extra rejected:
    # on the shared seeds the two agree exactly
    a = _raw("cpu", [_episode(i, True) for i in range(8)])
    b = _raw("gpu", [_episode(i, True) for i in range(8)]
             + [_episode(i, False, "strain") for i in range(8, 16)])
    ca, cb = cq.common_seeds(a, b)
    assert ca["seeds"] == cb["seeds"] == list(range(8)) and len(cb["episodes"]) == 8
    rows = {r["figure"]: r for r in cq.compare(a, b)}
    assert rows["acceptance"]["a"] == rows["acceptance"]["b"] == 1.0
    body = cq.section_body([a, b], (a, b))
    assert "on the 8 seeds both rows ran (from 0)" in body
    with pytest.raises(ValueError, match="share no seed"):
        cq.compare(a, _raw("gpu", [_episode(100, True)]))


def test_mode_rows_report_cpu_residuals_and_steps_per_action_mode():
    def frames(res):
        return [{"steps": 10, "residual_max": r, "residual_p99": r / 2,
                 "converged": r <= 0.01} for r in res]

    eq = _raw("cpu", [
        {**_episode(0, True), "particles": 1000, "cpu_s": 20.0,
         "equilibrium_frames": frames([0.002, 0.004])},
        {**_episode(1, False, "equilibrium"), "particles": 1100, "cpu_s": 40.0,
         "equilibrium_frames": frames([0.003, 0.5])}])
    eq["action_mode"] = "static_equilibrium"
    eq["equilibrium_solver"] = "newton"
    dyn = _raw("cpu", [{**_episode(0, True), "particles": 1000, "cpu_s": 80.0},
                       {**_episode(1, True), "particles": 1100, "cpu_s": 90.0}])
    dyn["action_mode"] = "dynamic"
    row = cq.mode_row(eq)
    assert row[0] == "static_equilibrium (newton, penalty contact)"
    assert cq.mode_row({**eq, "equilibrium_contact": "ipc"})[0] == (
        "static_equilibrium (newton, ipc contact, barrier 1 weights)")
    assert cq.mode_row({**eq, "equilibrium_contact": "ipc",
                        "equilibrium_barrier_load": 100.0})[0] == (
        "static_equilibrium (newton, ipc contact, barrier 100 weights)")
    assert row[1] == "0-1" and row[2] == "1050"
    assert row[4] == "equilibrium 1"
    assert row[5] == "30.0 (20.0-40.0)"
    assert row[7].endswith("3 / 4 frames converged") and "/ 0.500;" in row[7]
    assert row[8] == "20 (20-20)"
    assert row[9] == "1500 (1000-2000)"  # CPU ms per step: 20 s and 40 s over 20 steps
    drow = cq.mode_row(dyn)
    assert drow[5] == "85.0 (80.0-90.0)" and drow[7] == "-" and drow[8] == "-"
    assert drow[9] == "-"
    # other overrides are named in the label; the contact's are named once
    sets = {"sets": ["equilibrium_contact=ipc", "equilibrium_continue_solves=3"],
            "equilibrium_contact": "ipc", "equilibrium_barrier_load": 100.0}
    assert cq.mode_row({**eq, **sets})[0] == (
        "static_equilibrium (newton, ipc contact, barrier 100 weights, "
        "equilibrium_continue_solves=3)")
    # rows on the seeds the solve was tuned on say so
    assert cq.mode_row({**eq, "seeds": [30000, 30001]})[1] == "30000-30001 (tuned on)"
    body = cq.modes_body([eq, dyn])
    assert "--first 0 --seeds 2" in body and body.count("\n| ") >= 3


def test_saved_runs_are_written_without_measuring(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "DOC", tmp_path / "performance.md")
    a = _raw("cpu", [_episode(i, i != 3, None if i != 3 else "strain") for i in range(4)])
    pa = tmp_path / "a.json"
    pa.write_text(json.dumps(a))
    cq.main(["--from-json", str(pa)])
    text = (tmp_path / "performance.md").read_text()
    assert "| cpu | 1 | 3 / 4 (75%" in text and "strain 1" in text
    assert "Parity" not in text


def test_saved_parts_of_a_modes_run_are_joined_per_mode(tmp_path, monkeypatch):
    monkeypatch.setattr(report, "DOC", tmp_path / "performance.md")

    def part(seeds):
        raw = _raw("cpu", [{**_episode(sd, True), "particles": 1100, "cpu_s": 10.0 + sd,
                            "equilibrium_frames": [{"steps": 5, "residual_max": 0.001,
                                                    "residual_p99": 0.0005,
                                                    "converged": True}]}
                           for sd in seeds])
        raw.update(action_mode="static_equilibrium", equilibrium_solver="newton",
                   seeds=list(seeds), load_avg=[3.5, 3.0, 2.5])
        return raw

    merged = cq.merge_runs([part([1, 3]), part([0, 2])])
    assert len(merged) == 1
    # runs of another contact model are a row of their own
    assert len(cq.merge_runs([part([1]), {**part([0]), "equilibrium_contact": "ipc"}])) == 2
    ipc = {"equilibrium_contact": "ipc"}
    assert len(cq.merge_runs([{**part([1]), **ipc},
                              {**part([0]), **ipc, "equilibrium_barrier_load": 100.0}])) == 2
    # and so are runs with other overrides, or on another block of 1,000 seeds
    cont = {"sets": ["equilibrium_continue_solves=3"]}
    assert len(cq.merge_runs([part([1]), {**part([0]), **cont}])) == 2
    assert len(cq.merge_runs([part([1]), part([1001])])) == 2
    assert merged[0]["seeds"] == [0, 1, 2, 3]
    assert [e["seed"] for e in merged[0]["episodes"]] == [0, 1, 2, 3]
    lines = tmp_path / "parts.jsonl"
    lines.write_text("\n".join(json.dumps(p) for p in (part([1, 3]), part([0, 2]))))
    cq.main(["--modes-from-json", str(lines)])
    text = (tmp_path / "performance.md").read_text()
    assert "static_equilibrium (newton, penalty contact)" in text and "seeds 0-3" in text
    assert "4 / 4 frames converged" in text and "processes 3.5;" in text


def test_config_overrides_are_checked_before_anything_is_simulated():
    from pz_dataset.config import ConfigError
    from tools.perf.cloth_quality import main

    pytest.importorskip("newton")
    with pytest.raises(ConfigError, match="self_contact_detektion"):
        main(["--seeds", "1", "--set", "sim.self_contact_detektion=pre_init", "--no-write"])
    with pytest.raises(ConfigError, match="self_contact_detection"):
        main(["--seeds", "1", "--set", "sim.self_contact_detection=never", "--no-write"])


def test_over_limits_counts_every_limit_whichever_gate_rejected():
    """An episode over the strain and the self-intersection limits is rejected for strain
    (the first gate) but counts under both limits."""
    from tools.perf.cloth_quality import device_row, over_limits

    raw = _raw("cuda", [
        _episode(0, False, "strain", strain_p99=0.3, self_intersections=100),
        _episode(1, False, "self_intersection", strain_p99=0.05, self_intersections=41),
        _episode(2, True, strain_p99=0.05, self_intersections=40),
        _episode(3, False, "through_table", strain_p99=0.05, self_intersections=0,
                 below_table_m=0.01)])
    assert over_limits(raw) == "strain 1, self-intersections 2, below the table 1"
    assert over_limits(raw) in device_row(raw)


def test_speed_cap_names_the_run_cap_and_the_episodes_near_it():
    """The cap follows the run's ``sets`` (a smaller self-contact gap lowers it: 4.9 m/s
    at the default's 24 mm reach, 3.26 at 16 mm) and counts episodes at 90 % of it."""
    from generators.cloth.sim import SimSettings
    from tools.perf.cloth_quality import device_row, speed_cap

    eps = [_episode(0, True, max_speed_mps=1.5), _episode(1, True, max_speed_mps=3.0),
           _episode(2, False, "strain", max_speed_mps=4.6)]
    raw = _raw("cpu", eps)
    cap = SimSettings().vbd_speed_cap_mps()
    assert cap == pytest.approx(0.5 * 0.85 * 0.024 * 480)
    assert speed_cap(raw) == f"4.60 (cap {cap:.2f}); 1 of 3 at 90 % of it"
    small = {**raw, "sets": ["sim.self_contact_gap_m=0.012"]}
    assert speed_cap(small) == "4.60 (cap 3.26); 2 of 3 at 90 % of it"
    assert speed_cap(small) in device_row(small)
    assert speed_cap(_raw("cpu", [_episode(0, True)])) == "-"
