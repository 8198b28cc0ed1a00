"""tools/cloth_trace.py: it reads the episode without changing it."""

from __future__ import annotations

import numpy as np
import pytest

from tools.cloth_trace import main, trace

SMALL = ("garment.target_vertices=100",)


def test_the_trace_reads_the_episode_the_generator_makes():
    from generators.cloth import GENERATOR, ClothConfig
    from generators.cloth.quality import check_gates
    from generators.cloth.recording import record_worlds
    from generators.cloth.sampling import sample_world
    from pz_dataset.config import load_config

    out = trace(3, every=120, sets=SMALL, echo=False)
    rows = out["rows"]
    assert rows and all(r["step"] % 120 == 0 for r in rows)
    assert [r["step"] for r in rows] == sorted(r["step"] for r in rows)
    assert {"settle", "action"} <= {r["phase"] for r in rows}
    for r in rows:
        assert r["crossings"] >= 0 and 0 <= r["strain_p99"] <= r["strain_max"]
        assert r["speed_cap_mps"] == pytest.approx(4.9, abs=0.05)
    assert np.isnan(rows[0]["speed_mps"]) and all(r["speed_mps"] >= 0 for r in rows[1:])
    assert out["verdict"]["accepted"], out["verdict"]
    # the same episode without the trace: the same gates' figures
    config = GENERATOR.config_on_device(load_config(ClothConfig, overrides=["worlds=1", *SMALL]),
                                        "cpu")
    world = sample_world(config, np.random.default_rng(3))
    recs, _ = record_worlds(config, [world])
    assert check_gates(config, world.garment, recs[0]) == out["verdict"]["figures"]


def test_a_mode_without_substeps_is_refused(capsys):
    assert main(["3", "--set", "action_mode=static_equilibrium"]) == 2
    assert "wraps the dynamic mode's substeps" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--every must be >= 1"):
        trace(3, every=0)
