"""tools/perf/allpoints.py: the timing rows and the board of 2048 against all points
(no timings asserted)."""

from __future__ import annotations

import re

import pytest

from tests.factories import camera, make_dataset


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    """Two test scenes of more than 2048 tracked points (so the counts differ)."""
    path = make_dataset(tmp_path_factory.mktemp("ap") / "data", num_episodes=2,
                        **camera(height=160, width=200, distance_m=[0.6, 0.7]))
    return {"rigid": path}


def test_board_compares_the_two_counts_with_the_files_intervals(paths):
    from pz_dataset import open_dataset
    from tools.perf import allpoints

    # scenes are named by dataset (the datasets' own ids may repeat)
    n_of = {f"rigid/{e.episode_id}": e.N for e in open_dataset(str(paths["rigid"])).entries}
    assert min(n_of.values()) > 2048
    results = allpoints.board_results(paths, 2)
    assert set(results) == set(allpoints.ENTRIES)
    for by in results.values():
        assert {s["num_points"] for s in by["2048"]["scenes"]} == {2048}
        assert {s["episode_id"]: s["num_points"] for s in by["all"]["scenes"]} == n_of
        assert by["all"]["emd"]["largest_points"] == max(n_of.values())
    body = allpoints.board_body(results)  # it checks its intervals against the files'
    rows = [line.split(" | ") for line in body.splitlines() if line.startswith("| static")]
    assert len(rows) == 4 * 2  # four metrics, rigid and overall
    mde = next(r for r in rows if "MDE" in r[1] and r[2] == "overall")
    nums = [float(x) for x in re.findall(r"[-+]?\d+\.\d+", " ".join(mde[4:7]))]
    a, b, d = nums[0], nums[3], nums[6]
    assert d == pytest.approx(b - a, abs=2e-3)  # the paired difference's mean, in cm
    for r in rows:  # each interval holds its mean
        for cell in r[4:7]:
            m, lo, hi = (float(x) for x in re.findall(r"[-+]?\d+\.\d+", cell))
            assert lo - 1e-3 <= m <= hi + 1e-3


def test_timing_rows_and_the_board_block(paths, tmp_path, monkeypatch):
    from benchmarks.emd import EMD_PATHS
    from tools.perf import allpoints

    rows = allpoints.measure(paths, 1, "cpu")
    assert len(rows) == 2 * len(allpoints.ENTRIES)
    assert {r["setting"] for r in rows} == {"2048", "all"}
    assert all(r["n"] == 2048 for r in rows if r["setting"] == "2048")
    assert all(r["emd_path"] in EMD_PATHS and r["emd_gap"] <= 1e-4 for r in rows)
    assert all(r[m] >= 0 for r in rows for m in (*allpoints.METRIC_NAMES, "scene"))
    body = allpoints.timing_body(rows, "cpu", "load average 1.0")
    assert "| 2048 | rigid | 3 |" in body and "| all | overall | 3 |" in body
    assert "pending" in body
    doc = tmp_path / "benchmark.md"
    doc.write_text("a\n<!-- allpoints:board:begin -->\nold\n<!-- allpoints:board:end -->\nb\n")
    monkeypatch.setattr(allpoints, "BENCH_DOC", doc)
    allpoints.write_board("| new |", "cmd", "load 1")
    text = doc.read_text()
    assert text.startswith("a\n<!-- allpoints:board:begin -->\nMeasured ") and "old" not in text
    assert "| new |\n<!-- allpoints:board:end -->\nb\n" in text
    doc.write_text("no block")
    with pytest.raises(SystemExit, match="no <!-- allpoints:board:begin -->"):
        allpoints.write_board("x", "cmd", "load 1")
