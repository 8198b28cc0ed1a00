"""The generator contract: the shared config, the Simulated result, the one path to an
Episode, the optional capabilities, the gates and the shared math."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest

from generators.cli_options import add_generator_options
from generators.contract import BatchGenerator, GeneratorConfig, SheetVariants, Simulated
from generators.episodes import Made, make_episode, make_episodes
from generators.gates import PartMovesGate, PartSeenGate
from generators.mathutil import log_uniform, smoothstep, smoothstep_rate, uniform
from generators.mix import PAPER_PARTS
from generators.registry import GENERATORS, Rejected, get_generator
from pz_dataset.loader import PAPER_MIX_WEIGHTS
from tests.factories import small_config


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_every_config_derives_the_shared_fields_and_checks(name):
    gen = get_generator(name)
    assert issubclass(gen.config_cls, GeneratorConfig)
    own = [f.name for f in dataclasses.fields(gen.config_cls)]
    assert own[:4] == ["num_frames", "fps", "observer", "split_fractions"]
    assert own.count("observer") == 1
    cfg = gen.config_cls()
    cfg.validate()
    for field, value, message in (("num_frames", 1, "num_frames must be >= 2, got 1"),
                                  ("fps", 0.0, "fps must be > 0, got 0.0")):
        with pytest.raises(ValueError, match=message):
            dataclasses.replace(cfg, **{field: value}).validate()
    bad = dataclasses.replace(cfg, observer=dataclasses.replace(
        cfg.observer, num_cond_probs=(0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="num_cond_probs"):
        bad.validate()  # the observer's checks run too


def test_capabilities_are_typed_protocols():
    cloth, rigid = get_generator("cloth"), get_generator("rigid")
    assert isinstance(cloth, BatchGenerator) and isinstance(cloth, SheetVariants)
    for name in ("rigid", "articulated", "test-scene"):
        gen = get_generator(name)
        assert not isinstance(gen, BatchGenerator) and not isinstance(gen, SheetVariants)
        assert not hasattr(gen, "last_timings")
    assert rigid.packages == ("mujoco", "trimesh", "warp")


def test_simulate_returns_a_scene_and_the_shared_path_makes_the_episode():
    gen = get_generator("test-scene")
    cfg = small_config(num_objects=[2, 2])
    sim = gen.simulate(cfg, np.random.default_rng(7))
    assert isinstance(sim, Simulated) and sim.subtype == "test_scene" and sim.gates == ()
    assert sim.stats == {"num_objects": 2} and set(sim.timings) == {"simulate_s"}
    made = make_episode(gen, cfg, seed=7, episode_id="c7")
    assert isinstance(made, Made)
    ep = made.episode
    assert ep.meta["seed"] == 7 and ep.meta["subtype"] == "test_scene"
    assert ep.meta["stats"]["num_objects"] == 2 and "simulate_s" not in ep.meta["stats"]
    assert ep.meta["physics"] == sim.scene.physics
    assert set(ep.meta["versions"]) == {"pz", "numpy", "warp"}
    assert {"simulate_s", "render_s"} <= set(made.timings)
    assert all(v >= 0 for v in made.timings.values())
    assert ep.equals(gen.generate(cfg, seed=7, episode_id="c7"))
    # the batch entry point gives the same episodes one by one for a plain generator
    [again, other] = make_episodes(gen, cfg, [7, 8], ["c7", "c8"])
    assert again.episode.checksum() == ep.checksum()
    assert other.episode.checksum() != ep.checksum()
    with pytest.raises(ValueError, match="2 seeds but 1 episode ids"):
        make_episodes(gen, cfg, [7, 8], ["c7"])


def test_the_shared_path_validates_the_config():
    with pytest.raises(ValueError, match="num_frames must be >= 2"):
        make_episode(get_generator("test-scene"), small_config(num_frames=1), seed=0,
                     episode_id="x")


def _arrays(part_ids, shift_px):
    """A camera at the origin looking down +z, points at z = 2 m; the points of part 1
    move along x so that their image moves ``shift_px``."""
    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]], dtype=np.float32)
    n = len(part_ids)
    p0 = np.stack([np.linspace(-0.2, 0.2, n), np.zeros(n), np.full(n, 2.0)], axis=1)
    p1 = p0.copy()
    p1[np.asarray(part_ids) == 1, 0] += shift_px * 2.0 / 100.0
    uv = (p0[:, :2] / 2.0) * 100.0 + np.array([32, 24])
    return {"point_part": np.asarray(part_ids, dtype=np.uint16),
            "tracks": np.stack([p0, p1]).astype(np.float32), "K": K,
            "cam_to_world": np.tile(np.eye(4, dtype=np.float32), (2, 1, 1)),
            "track_uv": uv.astype(np.float32)}


def test_part_gates_reject_a_hidden_or_still_part_and_report_figures():
    arrays = _arrays([0, 0, 1, 1, 1], shift_px=4.0)
    assert PartSeenGate(1, 3).check(arrays) == {"moving_points": 3}
    with pytest.raises(Rejected) as err:
        PartSeenGate(1, 4).check(arrays)
    assert err.value.reason == "moving_part_hidden"
    flow = PartMovesGate(1, 3.0).check(arrays)["moving_flow_px"]
    assert flow == pytest.approx(4.0, abs=1e-4)
    with pytest.raises(Rejected) as err:
        PartMovesGate(1, 5.0).check(arrays)
    assert err.value.reason == "invisible_motion"


def test_math_helpers():
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(smoothstep(np.array([-1.0, 0.0, 0.5, 1.0, 2.0])),
                                  [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_array_equal(smoothstep_rate(np.array([0.0, 0.5, 1.0])), [0.0, 1.5, 0.0])
    draws = [uniform(rng, (2.0, 3.0)) for _ in range(200)]
    assert 2.0 <= min(draws) and max(draws) <= 3.0
    logs = np.log10([log_uniform(rng, (1e-3, 1e3)) for _ in range(2000)])
    assert -3 <= logs.min() and logs.max() <= 3 and abs(np.median(logs)) < 0.3


def test_paper_parts_come_from_the_one_weights_table():
    assert [(p.name, p.weight) for p in PAPER_PARTS] == [
        ("cloth/shorts", 0.33), ("cloth/tshirt", 0.33), ("cloth/towel", 0.33),
        ("articulated", 1.0), ("rigid", 0.33)]
    assert [p.weight for p in PAPER_PARTS] == list(PAPER_MIX_WEIGHTS.values())


def test_shared_options_can_be_changed_by_name_only():
    p = argparse.ArgumentParser()
    add_generator_options(p, changes={"num_episodes": {"default": None}})
    args = p.parse_args(["--out", "x"])
    assert args.num_episodes is None and args.seed == 0 and args.set == []
    with pytest.raises(ValueError, match="no shared option frames"):
        add_generator_options(argparse.ArgumentParser(), changes={"frames": {"help": "x"}})
