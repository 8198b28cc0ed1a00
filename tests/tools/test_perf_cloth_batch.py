"""tools/perf/cloth_batch.py renders its figures per worlds count (no simulation here)."""

from __future__ import annotations

from tools.perf.cloth_batch import render


def _fig(device: str, graph: bool) -> dict:
    sets = ["num_frames=2", f"sim.device={device}"] + (["sim.graph_capture=true"] if graph
                                                         else [])
    return {"device": device, "gpu": "NVIDIA H100" if device != "cpu" else "none (CPU)",
            "host": "test host", "date": "2026-12-24", "sets": sets, "warp": "1.20.1",
            "newton": "1.9.0",
            "rows": [{"worlds": 4, "batch_s": 2.0, "substeps": 100, "command_s": 0.01,
                      "launch_s": 0.5, "sync_s": 1.49, "particles": 1000,
                      "actions": ["drop", "push"], "prefold": True}]}


def test_rows_give_per_episode_and_per_substep_figures_and_the_host_share():
    text = render(_fig("cuda:0", graph=True))
    assert "NVIDIA H100 (device cuda:0), graph replay on" in text
    # 2 s / 4 worlds, 20 ms / substep, 100 us command per substep, 25.5 % host share
    # (a row from before model building was timed: "-")
    assert ("| 4 | 1000 | 100 | 2.00 | 0.500 | 0.00 | - | 20.00 | 100.0 | 5.00 | 1.49 | 0.50 "
            "| 25.5 | drop, push (+ pre-fold) |") in text
    fig = _fig("cuda:0", graph=True)
    fig["rows"][0]["build_s"] = 0.25
    assert "| 0.500 | 0.00 | 0.25 | 20.00 |" in render(fig)
    assert "the host bounds the batch" in text
    cpu = render(_fig("cpu", graph=False))
    assert "on the CPU device, graph replay off" in cpu and "kernels run inside" in cpu


def test_kernel_profile_sums_activities_by_name_and_ranks_them():
    from types import SimpleNamespace

    from tools.perf.cloth_batch import kernel_profile

    res = [SimpleNamespace(name="forward kernel solve", elapsed=3.0),
           SimpleNamespace(name="memcpy DtoH", elapsed=1.0),
           SimpleNamespace(name="forward kernel solve", elapsed=4.0),
           SimpleNamespace(name="forward kernel drag", elapsed=2.0)]
    prof = kernel_profile(res, top=2)
    assert [a["name"] for a in prof] == ["forward kernel solve", "forward kernel drag"]
    assert prof[0]["ms"] == 7.0 and prof[0]["count"] == 2
    assert abs(prof[0]["share"] - 0.7) < 1e-12
    fig = _fig("cuda:0", graph=False)
    fig["profile"] = {"worlds": 4, "substeps": 100, "activities": prof}
    text = render(fig)
    assert "Device time by activity in the 4-world batch" in text
    assert "0.01 s in all, 0.10 ms a substep" in text  # 7 ms is 70 % of 10 ms
    assert "| forward kernel solve | 7.0 | 2 | 70.0 | 70.0 |" in text
    assert "Device time" not in render(_fig("cuda:0", graph=False))


def test_build_profile_ranks_host_functions_of_a_real_build_by_cumulative_time():
    from generators.cloth import ClothConfig
    from generators.cloth.garments import GarmentConfig
    from pz_dataset.config import load_config
    from tools.perf.cloth_batch import build_profile

    cfg = load_config(ClothConfig, overrides=["sim.device=cpu"])
    cfg.garment = GarmentConfig(target_vertices=60)
    prof = build_profile(cfg, 2, seed=0, top=8)
    assert prof["worlds"] == 2 and prof["wall_s"] > 0
    fns = prof["functions"]
    assert len(fns) == 8
    cum = [f["cumtime_s"] for f in fns]
    assert cum == sorted(cum, reverse=True)
    assert any("build_model" in f["function"] for f in fns)
    fig = _fig("cuda:0", graph=False)
    fig["build_profile"] = prof
    text = render(fig)
    assert "Model building of 2 worlds on the host under cProfile" in text
    assert "`sim.py:" in text
